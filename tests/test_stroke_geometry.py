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
    return Strokes(height=32, width=32, background=np.ones(3, np.float32), absorption=np.full(3, 0.5, np.float32),
                   offsets=OFFSETS, means=MEANS, angles=np.zeros(6, np.float32), scales=SCALES,
                   opacity=np.array([0.2, 0.5, 0.9], np.float32), region=np.array([0, 1, 2], np.int32),
                   layer=np.zeros(3, np.int32), order=np.array([2, 0, 1], np.int32), kind=kind)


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
    s = Strokes(height=8, width=8, background=np.ones(3, np.float32), absorption=np.ones(3, np.float32),
                offsets=np.zeros(1, np.int32), means=np.zeros((0, 2), np.float32), angles=np.zeros(0, np.float32),
                scales=np.zeros((0, 2), np.float32), opacity=np.zeros(0, np.float32), region=np.zeros(0, np.int32),
                layer=np.zeros(0, np.int32), order=np.zeros(0, np.int32))
    assert len(getattr(s, name)) == 0 and len(s.point_stroke) == 0
