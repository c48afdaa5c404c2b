"""Topology operations: each one's effect, and optimiser moments following their parameters."""

import numpy as np

from sandwarp.fit.config import TopologyConfig
from sandwarp.fit.topology import HostStrokes, apply_topology, merge_points, merge_strokes, prune, split_strokes


def strokes_from(curves, scale=2.0, opacity=0.5):
    means = np.concatenate([np.asarray(c, dtype=np.float64) for c in curves])
    offsets = np.concatenate([[0], np.cumsum([len(c) for c in curves])])
    n = len(curves)
    return HostStrokes(means, np.zeros(len(means)), np.full((n, 2), scale), np.full(n, opacity),
                       offsets, np.zeros(n, dtype=bool), np.full(n, -1, dtype=np.int32), np.arange(n, dtype=np.int32))


def line(x0, y0, dx, dy, k):
    return [[x0 + i * dx, y0 + i * dy] for i in range(k)]


def test_prune_by_opacity_and_radius():
    s = strokes_from([line(0, 0, 1, 0, 3), line(0, 5, 1, 0, 3), line(0, 9, 1, 0, 2)])
    s.opacity[1] = 0.005
    s.scales[2] = [0.5, 0.9]  # cut-off radius 2.7 px < 3 px
    out, point_src, stroke_src, n = prune(s, 0.01, 3.0)
    assert n == 2 and list(stroke_src) == [0] and list(point_src) == [0, 1, 2]


def test_point_merge_joins_points_closer_than_the_threshold():
    s = strokes_from([[[0, 0], [0.05, 0], [2, 0], [4, 0]]])
    out, point_src, _, n = merge_points(s, 0.1)
    assert n == 1 and len(out.means) == 3 and list(out.offsets) == [0, 3]
    assert np.allclose(out.means[0], [0.025, 0])


def test_split_where_spacing_exceeds_the_long_axis():
    s = strokes_from([line(0, 0, 1, 0, 4) + line(30, 0, 1, 0, 3)], scale=2.0)  # gap of 27 px > 2σ = 4
    out, point_src, stroke_src, n = split_strokes(s, 2.0)
    assert n == 1 and list(out.offsets) == [0, 4, 7] and list(stroke_src) == [0, 0]


def test_merge_joins_aligned_endpoints_and_respects_attributes():
    cfg = TopologyConfig()
    a = line(0, 0, 1, 0, 5)  # ends at (4, 0) heading +x
    b = line(12, 0, -1, 0, 5)  # reversed: its tail (8, 0) heads -x, toward a
    s = strokes_from([a, b])
    out, point_src, stroke_src, n = merge_strokes(s, cfg)
    assert n == 1 and list(out.offsets) == [0, 10]
    xs = out.means[:, 0]
    assert np.all(np.diff(xs) > 0)  # one curve running on
    # dissimilar opacity: no merge
    s2 = strokes_from([a, b])
    s2.opacity[1] = 0.9
    assert merge_strokes(s2, cfg)[3] == 0
    # perpendicular continuation: no merge
    s3 = strokes_from([a, line(6, 0, 0, 1, 5)])
    assert merge_strokes(s3, cfg)[3] == 0


def test_full_pass_composes_source_maps():
    s = strokes_from([line(0, 0, 1, 0, 4) + line(40, 0, 1, 0, 4), line(0, 20, 1, 0, 3)])
    s.opacity[1] = 0.001
    out, point_src, stroke_src, report = apply_topology(s, TopologyConfig(), late=False)
    assert report.pruned == 1 and report.splits == 1
    assert np.allclose(out.means, s.means[point_src])
    assert list(stroke_src) == [0, 0]


def test_append_strokes_marks_new_rows():
    from sandwarp.fit.topology import append_strokes

    s = strokes_from([line(0, 0, 1, 0, 3), line(0, 5, 1, 0, 2)])
    new = strokes_from([line(9, 9, 1, 0, 4)])
    out, point_src, stroke_src = append_strokes(s, new)
    assert list(out.offsets) == [0, 3, 5, 9] and out.n_strokes == 3
    assert list(point_src) == [0, 1, 2, 3, 4, -1, -1, -1, -1] and list(stroke_src) == [0, 1, -1]
    assert np.array_equal(out.means[5:], new.means)


def test_pruned_kernels_are_reseeded_where_sand_is_missing_with_fresh_moments():
    import torch

    from sandwarp.fit.config import preset_config
    from sandwarp.fit.engine import Fitter
    from sandwarp.fit.init import SeedRegion
    from sandwarp.stylize import ABSORPTION, LIGHT_TABLE

    h, w = 48, 96
    target = np.tile(LIGHT_TABLE.astype(np.float32), (h, w, 1))
    target[:, : w // 2] *= 0.3  # the left half needs sand, the right half none
    right = np.zeros((h, w), bool)
    right[:, w // 2 + 12:] = True
    cfg = preset_config("preview", size=96, strokes=20, points=6, iterations=100)
    f = Fitter(target, LIGHT_TABLE, ABSORPTION, cfg, "cpu", [SeedRegion(right, 20, region=3)])
    f.step()
    with torch.no_grad():
        f.params.opacity_logits[:10] = -12.0  # these ten strokes get pruned
    report = f.apply_topology()
    assert report.pruned == 10 and report.reseeded == 60 // 3  # 60 freed kernels, curves of 3 points
    assert f.params.n_points <= f.kernel_budget == 120
    offsets = f.params.offsets.numpy()
    new_points = f.params.means_px().detach().numpy()[offsets[-report.reseeded - 1]:]
    assert np.mean(new_points[:, 0] < w / 2) > 0.9
    assert np.all(f.params.region[-report.reseeded:] == -1)  # seeded outside the plan's regions
    for name in ("means", "log_scales"):
        state = f.optimizer.state[name]["exp_avg_sq"]
        rows = slice(offsets[-report.reseeded - 1], None) if name == "means" else slice(-report.reseeded, None)
        assert torch.all(state[rows] == 0) and torch.any(state[: 10] != 0)
