"""StrokeGeometry: the point → stroke map and the measures, the same on the file's and the fit's strokes."""

import numpy as np
import pytest

from sandwarp.fit.topology import HostStrokes
from sandwarp.stroke_geometry import concat_ranges, offsets_from_counts, point_stroke_of
from sandwarp.strokes import Strokes

MEANS = np.array([[0, 0], [3, 4], [10, 10], [20, 0], [20, 2], [20, 5]], np.float32)  # strokes of 2, 1, 3 points
OFFSETS = np.array([0, 2, 3, 6], np.int32)
SCALES = np.array([[1, 4], [2, 2], [0.5, 3]], np.float32)


def file_strokes(kind=None) -> Strokes:
    return Strokes.from_curves(np.split(MEANS, OFFSETS[1:-1]), SCALES, [0.2, 0.5, 0.9], 32, 32, kind=kind,
                               region=[0, 1, 2], order=[2, 0, 1], absorption=np.full(3, 0.5))


def host_strokes() -> HostStrokes:
    return HostStrokes(MEANS, np.zeros(6, np.float32), SCALES, np.array([0.2, 0.5, 0.9], np.float32), OFFSETS,
                       np.array([True, False, False]), np.array([0, 1, 2], np.int32), np.array([7, 8, 9], np.int32),
                       np.array([0, 1, 0], np.int8))


def test_point_stroke_counts_and_ranges():
    s = file_strokes()
    assert list(s.point_stroke) == [0, 0, 1, 2, 2, 2] and list(s.counts) == [2, 1, 3]
    assert list(point_stroke_of(OFFSETS)) == list(s.point_stroke)
    assert list(offsets_from_counts(s.counts)) == list(OFFSETS)
    assert list(s.points_of([2, 0])) == [3, 4, 5, 0, 1]
    assert list(concat_ranges([5, 0], [0, 2])) == [0, 1]
    assert list(s.inside_chords) == [True, False, False, True, True]
    assert s.stroke_points(2) == slice(3, 6) and list(s.kind) == [0, 0, 0] and s.n_wipes == 0


def test_measures():
    s = file_strokes()
    np.testing.assert_allclose(s.centres, [[1.5, 2], [10, 10], [20, 7 / 3]])
    heads, tails = s.ends
    np.testing.assert_array_equal(heads, MEANS[[0, 2, 3]])
    np.testing.assert_array_equal(tails, MEANS[[1, 2, 5]])
    np.testing.assert_allclose(s.arc_lengths, [5, 0, 5])
    sizes = np.sqrt(SCALES[:, 0].astype(np.float64) * SCALES[:, 1])
    np.testing.assert_allclose(s.sizes, sizes)
    np.testing.assert_allclose(s.path_lengths, [5, 0, 5] + 2 * sizes)
    np.testing.assert_allclose(s.extents, [4 + 24, 0 + 12, 5 + 18])
    np.testing.assert_array_equal(s.per_stroke(np.arange(6)), [1, 2, 12])


def test_select_and_concat_carry_every_per_stroke_array():
    h = host_strokes()
    out = h.select(h.points_of([2, 1]), offsets_from_counts([3, 1]), np.array([2, 1]))
    np.testing.assert_array_equal(out.means, MEANS[[3, 4, 5, 2]])
    assert list(out.curve) == [9, 8] and list(out.kind) == [0, 1] and list(out.background) == [False, False]
    assert out.n_wipes == 1 and out.offsets.dtype == np.int32
    joined = out.concat(h)
    assert joined.n_strokes == 5 and list(joined.offsets) == [0, 3, 4, 6, 7, 10]
    assert list(joined.region) == [2, 1, 0, 1, 2]
    f = file_strokes(kind=np.array([0, 1, 0], np.int8)).select(np.arange(3), np.array([0, 2, 3]), np.array([0, 1]))
    assert list(f.order) == [2, 0] and list(f.kind) == [0, 1] and f.height == 32


@pytest.mark.parametrize("name", ["centres", "extents", "arc_lengths", "path_lengths", "sizes", "counts"])
def test_no_strokes(name):
    s = Strokes.from_curves([], np.zeros((0, 2)), np.zeros(0), 8, 8, absorption=np.ones(3))
    assert len(getattr(s, name)) == 0 and len(s.point_stroke) == 0


def test_from_curves_shapes_dtypes_and_defaults():
    from sandwarp.colour import ABSORPTION

    s = Strokes.from_curves([[[1, 2], [3, 4]], np.array([[5.0, 6.0]])], (2, 3), 0.5, 10, 12)
    s.validate()
    assert (s.height, s.width, s.n_strokes, s.n_kernels) == (10, 12, 2, 3) and s.meta == {}
    expected = {"background": ((3,), np.float32), "absorption": ((3,), np.float32), "offsets": ((3,), np.int32),
                "means": ((3, 2), np.float32), "angles": ((3,), np.float32), "scales": ((2, 2), np.float32),
                "opacity": ((2,), np.float32), "region": ((2,), np.int32), "layer": ((2,), np.int32),
                "order": ((2,), np.int32), "kind": ((2,), np.int8)}
    assert {name: (getattr(s, name).shape, getattr(s, name).dtype) for name in expected} == expected
    assert list(s.offsets) == [0, 2, 3] and s.means.tolist() == [[1, 2], [3, 4], [5, 6]]
    assert s.scales.tolist() == [[2, 3], [2, 3]] and s.opacity.tolist() == [0.5, 0.5]
    assert list(s.angles) == [0, 0, 0] and list(s.kind) == [0, 0] and list(s.region) == [-1, -1]
    assert list(s.layer) == [0, 0] and list(s.order) == [0, 1]
    assert list(s.background) == [1, 1, 1] and np.array_equal(s.absorption, ABSORPTION)
    # one (N, K, 2) array of equal curves, and every per-stroke array given
    w = Strokes.from_curves(np.zeros((3, 2, 2)), SCALES, [0.1, 0.2, 0.3], 8, 8, angles=np.arange(6), kind=[0, 1, 0],
                            region=2, layer=[0, 1, 1], order=[2, 1, 0], background=0.9, absorption=[0.5, 0.4, 0.3],
                            meta={"a": 1})
    w.validate()
    assert list(w.offsets) == [0, 2, 4, 6] and w.n_wipes == 1 and list(w.region) == [2, 2, 2]
    assert list(w.order) == [2, 1, 0] and w.angles.dtype == np.float32 and w.meta == {"a": 1}
