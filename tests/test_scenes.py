"""The synthetic scene suite and the drawing-order metrics."""

import importlib.util
import time
from pathlib import Path

import numpy as np
import pytest

from sandwarp.metrics.order_quality import (arc_lengths, background_first_fraction, coarse_to_fine_correlation,
                                            needle_fraction, stroke_in_mask, sweep_fraction, trickle_fraction)
from sandwarp.scenes import scene_suite
from sandwarp.strokes import Strokes

BENCHMARK = Path(__file__).resolve().parents[1] / "examples" / "benchmarks" / "scene_order.py"


@pytest.fixture(scope="module")
def suite():
    return scene_suite(128)


def luminance(image):
    return image @ np.array([0.299, 0.587, 0.114], np.float32)


# ------------------------------------------------------------------------------- scenes

def test_suite_is_deterministic_and_the_seed_changes_only_textures(suite):
    again, other = scene_suite(128), scene_suite(128, seed=1)
    for a, b, c in zip(suite, again, other):
        assert a.name == b.name and a.horizon == b.horizon
        assert np.array_equal(a.image, b.image) and np.array_equal(a.subject, b.subject)
        assert np.array_equal(a.subject, c.subject) and not np.array_equal(a.image, c.image)


def test_scenes_have_images_and_consistent_masks(suite):
    assert len(suite) >= 14 and len({s.name for s in suite}) == len(suite)
    for s in suite:
        assert s.image.shape == (128, 128, 3) and s.image.dtype == np.float32
        assert 0 <= s.image.min() and s.image.max() <= 1
        assert s.subject.shape == s.ground.shape == (128, 128)
        assert s.subject.dtype == s.ground.dtype == bool
        assert s.subject.any() and not (s.subject & s.ground).any()
        if s.horizon is None:
            assert not s.ground.any()
        else:
            assert s.ground.any() and not s.ground[:s.horizon].any()
    assert sum(s.horizon is None for s in suite) >= 4, "walls filling the frame"


def test_other_sizes_draw_the_same_composition(suite):
    small = scene_suite(64)
    for a, b in zip(suite, small):
        assert b.image.shape == (64, 64, 3)
        assert abs(a.subject.mean() - b.subject.mean()) < 0.02


def test_subject_sizes_span_small_to_large(suite):
    shares = np.array([s.subject.mean() for s in suite])
    assert np.all((shares > 0.03) & (shares < 0.32)), dict(zip([s.name for s in suite], shares.round(3)))
    assert shares.min() < 0.06 and shares.max() > 0.25


def test_subjects_stand_on_the_ground(suite):
    standing = 0
    for s in suite:
        if s.horizon is not None:
            rows = np.flatnonzero(s.subject.any(axis=1))
            standing += rows.max() >= s.horizon > rows.min()
    assert standing >= 8


def test_subjects_lighter_and_darker_than_their_surroundings(suite):
    contrast = np.array([luminance(s.image)[s.subject].mean() - luminance(s.image)[~s.subject].mean()
                         for s in suite])
    assert (contrast > 0.1).sum() >= 4 and (contrast < -0.1).sum() >= 4


def test_textures_and_shading(suite):
    assert len({s.texture for s in suite}) >= 5
    grey = [luminance(s.image) for s in suite]
    for s, g in zip(suite, grey):
        behind = ~s.subject if s.horizon is None else s.ground
        for name, area in (("subject", s.subject), ("ground or wall", behind)):
            assert g[area].std() > 0.08 * g[area].mean(), f"{s.name}: the {name} is flat"
    for i in range(len(grey)):
        for j in range(i):
            assert np.abs(grey[i] - grey[j]).mean() > 0.05, (suite[i].name, suite[j].name)


def test_suite_is_fast():
    t0 = time.perf_counter()
    scene_suite(128)
    assert time.perf_counter() - t0 < 2.0


# ------------------------------------------------------------------------------- metrics

def make_strokes(curves, scales, order=None, size=20):
    """Strokes from lists of (x, y) kernel centres, (N, 2) σ and a drawing order (default: as given)."""
    return Strokes.from_curves(curves, scales, 0.5, size, size, order=order, absorption=np.full(3, 0.5))


def left_half(size=20):
    mask = np.zeros((size, size), bool)
    mask[:, :size // 2] = True
    return mask


def test_stroke_in_mask_counts_kernel_centres():
    s = make_strokes([[(2.5, 5), (12, 5), (15, 5), (30, 5)], [(9.99, 0.0)]], [(1, 1), (1, 1)])
    assert np.allclose(stroke_in_mask(s, left_half()), [0.25, 1.0])  # off the canvas counts outside
    fine = np.repeat(np.repeat(left_half(), 2, 0), 2, 1)
    assert np.allclose(stroke_in_mask(s, fine), [0.25, 1.0])


def test_background_first_fraction_on_three_strokes():
    subject = left_half()
    strokes = make_strokes([[(15, 5)], [(5, 5)], [(15, 9)], [(5, 1), (15, 1), (15, 2), (16, 3)]],
                           [(1, 1)] * 4, order=[0, 1, 2, 3])  # background, subject, background, 25 % in
    assert background_first_fraction(strokes, subject) == 0.5
    assert background_first_fraction(strokes.with_order([2, 0, 1, 3]), subject) == 0.0
    assert background_first_fraction(strokes.with_order([0, 3, 1, 2]), subject) == 1.0
    assert background_first_fraction(make_strokes([[(15, 5)]], [(1, 1)]), subject) == 1.0  # no pair


def test_background_first_fraction_matches_all_pairs():
    rng = np.random.default_rng(0)
    curves = [list(map(tuple, rng.uniform(0, 20, (rng.integers(1, 6), 2)))) for _ in range(200)]
    s = make_strokes(curves, np.ones((200, 2)), order=rng.permutation(200))
    share = stroke_in_mask(s, left_half())
    bg, fg = s.order[share < 0.1], s.order[share > 0.5]
    assert len(bg) > 10 and len(fg) > 10
    assert np.isclose(background_first_fraction(s, left_half()), (bg[:, None] < fg[None, :]).mean())


def test_coarse_to_fine_correlation():
    sigma = np.array([8.0, 4.0, 2.0, 1.0])
    s = make_strokes([[(5, 5)]] * 4, np.stack([sigma, sigma], 1))
    assert coarse_to_fine_correlation(s) == pytest.approx(1.0)
    assert coarse_to_fine_correlation(s.with_order([3, 2, 1, 0])) == pytest.approx(-1.0)
    # two groups, each coarse to fine, the group of finer strokes first: only the groups see it
    sigma = np.array([2.0, 1.5, 1.0, 8.0, 6.0, 4.0])
    s = make_strokes([[(5, 5)]] * 6, np.stack([sigma, sigma], 1), order=[0, 1, 2, 3, 4, 5])
    groups = np.array([0, 0, 0, 1, 1, 1])
    assert coarse_to_fine_correlation(s) < 0
    assert coarse_to_fine_correlation(s, groups) == pytest.approx(1.0)
    assert np.isnan(coarse_to_fine_correlation(make_strokes([[(5, 5)]] * 3, np.ones((3, 2)))))


def test_sweep_fraction():
    s = make_strokes([[(2, 2), (2, 12)],  # extent 10 + 4 = 14 ≥ 3 × 2: a sweep
                      [(3, 3)],           # extent 4 < 3 × 4: a dab
                      [(15, 5)],          # extent 6 = 3 × 2: a sweep, exactly
                      [(15, 15)]],        # extent 5.8 < 6: a dab
                     [(2, 1), (2, 2), (3, 1), (2.9, 1)])
    assert np.allclose(arc_lengths(s), [10, 0, 0, 0])
    assert sweep_fraction(s) == 0.5
    assert sweep_fraction(s, left_half()) == 0.5
    assert sweep_fraction(s, ~left_half()) == 0.5
    assert np.isnan(sweep_fraction(s, np.zeros((20, 20), bool)))


def test_needle_and_trickle_fractions():
    s = make_strokes([[(5, 5)]] * 4, [(5, 1), (4, 1), (0.5, 3), (2, 2)])
    assert needle_fraction(s) == 0.5  # aspects 5, 4, 6, 1: > 4 for two
    assert needle_fraction(s, max_aspect=5.5) == 0.25
    assert trickle_fraction(s, 1.0) == 0.25 and trickle_fraction(s, 1.5) == 0.75


# ------------------------------------------------------------------------------- acceptance

def test_acceptance_background_first_on_every_scene(tmp_path):
    """The acceptance check: the real pipeline (96 px, 100 curves, 150 iterations) on every
    scene draws the background first (≥ 0.90 of the pairs) and coarse strokes before fine ones."""
    spec = importlib.util.spec_from_file_location("scene_order", BENCHMARK)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    config = bench.scene_config(size=96, strokes=100, points=8, iterations=150)
    rows = [bench.run_scene(s, config, tmp_path) for s in scene_suite(96)]
    print("\n" + bench.format_table(rows) + "\n" + bench.format_summary(bench.summary(rows)))
    assert all(r["background_first"] >= bench.TARGET for r in rows)
    assert all(r["coarse_to_fine"] > 0 for r in rows)
