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
