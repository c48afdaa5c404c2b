"""Process baselines: valid schedules; grid-parallel is concurrent and coarse to fine; raster
follows position; random is seeded."""

import numpy as np
import pytest

from sandwarp.baselines import (grid_parallel_schedule, pt_levels, random_ranks, random_schedule,
                                raster_ranks, raster_schedule)
from sandwarp.errors import SandwarpError
from sandwarp.strokes import Strokes
from sandwarp.video import check_schedule, stroke_lengths

H, W = 64, 96


def make_strokes(n=120, k=4, seed=0):
    rng = np.random.default_rng(seed)
    centre = rng.random((n, 1, 2)) * [W, H]
    direction = rng.normal(0, 1, (n, 1, 2))
    curves = centre + direction * np.arange(k)[None, :, None] * 1.5  # (n, k, 2)
    return Strokes.from_curves(curves, rng.random((n, 2)) * 4 + 0.5, 0.4, H, W, absorption=np.full(3, 0.6))


def overlaps(s, i, j):
    return s[i, 0] < s[j, 1] and s[j, 0] < s[i, 1]


@pytest.mark.parametrize("make", [grid_parallel_schedule, raster_schedule, random_schedule])
def test_schedules_are_valid(make):
    strokes = make_strokes()
    s = check_schedule(make(strokes), strokes.n_strokes)
    assert np.all(s[:, 1] > s[:, 0]) and s.min() == 0.0 and s.max() == pytest.approx(1.0)
    held = make(strokes, hold=0.25)
    assert held.max() == pytest.approx(0.75)


def test_stroke_geometry():
    strokes = make_strokes(n=3, k=2)
    np.testing.assert_allclose(strokes.centres[1], strokes.means[2:4].mean(0), rtol=1e-6)
    m = strokes.means[0:2]
    expected = np.ptp(m, axis=0).max() + 6 * strokes.scales[0].max()
    assert strokes.extents[0] == pytest.approx(expected, rel=1e-6)


def test_grid_parallel_is_concurrent_and_coarse_to_fine():
    strokes = make_strokes(n=200)
    levels = pt_levels(200)
    assert levels == 3  # 8 · (1 + 4 + 16) = 168 ≤ 200 < 8 · 85
    s = grid_parallel_schedule(strokes)
    level = np.floor(s[:, 0] * levels + 1e-9).astype(int)
    assert np.array_equal(np.unique(level), np.arange(levels))
    assert np.all(s[:, 1] <= (level + 1) / levels + 1e-12)  # a stroke stays inside its level's slot
    extent = strokes.extents
    for k in range(levels - 1):
        assert extent[level == k].min() >= extent[level == k + 1].max()
    centres = strokes.centres
    concurrent_pairs = 0
    for k in range(1, levels):
        g = 2 ** k
        cell = (np.clip((centres[:, 1] * g / H).astype(int), 0, g - 1) * g
                + np.clip((centres[:, 0] * g / W).astype(int), 0, g - 1))
        members = np.flatnonzero(level == k)
        for a in members:
            for b in members:
                if a < b and overlaps(s, a, b):
                    assert cell[a] != cell[b]  # a cell lays one stroke at a time …
                    concurrent_pairs += 1
        assert len(np.unique(s[members, 0])) < len(members)  # … but all cells at once
    assert concurrent_pairs > 100


def test_grid_parallel_small_and_bad_input():
    strokes = make_strokes(n=5)
    assert pt_levels(5) == 1
    s = grid_parallel_schedule(strokes)
    np.testing.assert_allclose(np.sort(s[:, 0]), np.arange(5) / 5)  # one cell: one after another
    with pytest.raises(SandwarpError, match="levels"):
        grid_parallel_schedule(strokes, levels=0)


def test_raster_is_monotone_in_position():
    strokes = make_strokes()
    rows = 8
    s = raster_schedule(strokes, rows=rows)
    seq = np.argsort(s[:, 0])
    assert np.all(np.diff(s[seq, 0]) > 0) and np.allclose(s[seq[1:], 0], s[seq[:-1], 1])  # sequential
    c = strokes.centres[seq]
    row = np.clip(np.floor(c[:, 1] * rows / H).astype(int), 0, rows - 1)  # off-canvas centres: edge rows
    assert np.all(np.diff(row) >= 0)
    same_row = np.diff(row) == 0
    assert np.all(np.diff(c[:, 0])[same_row] >= 0)
    assert np.array_equal(np.sort(raster_ranks(strokes)), np.arange(strokes.n_strokes))


def test_sequential_baselines_are_timed_by_stroke_length():
    strokes = make_strokes()
    s = raster_schedule(strokes)
    length = stroke_lengths(strokes)
    np.testing.assert_allclose(s[:, 1] - s[:, 0], length / length.sum(), rtol=1e-9)


def test_random_is_seeded():
    strokes = make_strokes()
    a, b, c = random_schedule(strokes, seed=3), random_schedule(strokes, seed=3), random_schedule(strokes, seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    np.testing.assert_array_equal(np.argsort(a[:, 0]), np.argsort(random_ranks(strokes.n_strokes, 3)))


def test_baseline_processes_render_and_score():
    """Rendered with the video renderer, the baselines' processes differ in pace (DDC > 0)."""
    from sandwarp.metrics import ddc, distance_curve
    from sandwarp.video import process_frames

    strokes = make_strokes(n=60, seed=1)
    curves = {name: distance_curve(np.stack(list(process_frames(strokes, make(strokes), 9, device="cpu"))))
              for name, make in (("grid", grid_parallel_schedule), ("raster", raster_schedule))}
    assert ddc(curves["grid"], curves["grid"]) == 0.0
    assert ddc(curves["grid"], curves["raster"]) > 0.0
