"""Stroke geometry: N strokes of P Gaussian kernels on the host, and the measures of them.

The points (kernel centres) of stroke i are ``offsets[i]:offsets[i+1]``, in curve order, at
least one per stroke. ``StrokeGeometry`` is the base of the two host stroke models, the file's
``sandwarp.strokes.Strokes`` and the fit's ``sandwarp.fit.topology.HostStrokes``: the one
point → stroke map, the per-stroke reductions, and every measure the order, the schedule, the
baselines, the metrics and the topology use. Measures are computed on each access from the
arrays as they are (nothing is cached); bind one to a local where it is used more than once.
"""

from __future__ import annotations

from dataclasses import replace
from typing import ClassVar

import numpy as np

DEPOSIT, WIPE = 0, 1  # values of ``kind``


def point_stroke_of(offsets: np.ndarray) -> np.ndarray:
    """(P,) int64 stroke of every point, from (N+1,) offsets (P = offsets[-1])."""
    counts = np.diff(np.asarray(offsets, dtype=np.int64))
    return np.repeat(np.arange(len(counts)), counts)


def offsets_from_counts(counts: np.ndarray) -> np.ndarray:
    """(N+1,) int32 offsets of strokes with (N,) ``counts`` points each."""
    return np.concatenate([[0], np.cumsum(np.asarray(counts, dtype=np.int64))]).astype(np.int32)


def concat_ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(Σ counts,) int64: the ranges ``starts[i] : starts[i] + counts[i]`` one after another."""
    starts, counts = np.asarray(starts, dtype=np.int64), np.asarray(counts, dtype=np.int64)
    before = np.cumsum(counts) - counts  # entries of the earlier ranges
    return np.repeat(starts - before, counts) + np.arange(counts.sum())


class StrokeGeometry:
    """Base of the host stroke models: their arrays' layout and the measures of the strokes.

    A subclass is a dataclass with at least these fields, and names its per-stroke arrays in
    ``STROKE_FIELDS`` (what ``select`` and ``concat`` index besides ``means`` and ``angles``):

    Attributes:
        means: (P, 2) kernel centres (x, y), px.
        angles: (P,) per-kernel angles of the σ_x axis from +x, rad.
        scales: (N, 2) per-stroke σ (x, y), px.
        opacity: (N,) per-stroke α in [0, 1].
        offsets: (N+1,) int; the points of stroke i are offsets[i]:offsets[i+1].
        kind: (N,) int8, 0 deposit, 1 wipe (None at construction: all deposits).
    """

    means: np.ndarray
    angles: np.ndarray
    scales: np.ndarray
    opacity: np.ndarray
    offsets: np.ndarray
    kind: np.ndarray | None
    POINT_FIELDS: ClassVar[tuple[str, ...]] = ("means", "angles")
    STROKE_FIELDS: ClassVar[tuple[str, ...]] = ("scales", "opacity", "kind")

    def __post_init__(self) -> None:
        if self.kind is None:
            self.kind = np.zeros(self.n_strokes, dtype=np.int8)

    @property
    def n_strokes(self) -> int:
        return int(self.offsets.shape[0] - 1)

    @property
    def n_kernels(self) -> int:
        return int(self.means.shape[0])

    @property
    def n_wipes(self) -> int:
        return int(np.count_nonzero(self.kind == WIPE))

    @property
    def counts(self) -> np.ndarray:
        """(N,) number of kernels of each stroke."""
        return np.diff(self.offsets)

    @property
    def point_stroke(self) -> np.ndarray:
        """(P,) int64 stroke of every point."""
        return point_stroke_of(self.offsets)

    def stroke_points(self, i: int) -> slice:
        """The points of stroke ``i``."""
        return slice(int(self.offsets[i]), int(self.offsets[i + 1]))

    def points_of(self, strokes: np.ndarray) -> np.ndarray:
        """(Σ counts,) int64 the points of ``strokes`` ((n,) ids), stroke after stroke."""
        strokes = np.asarray(strokes, dtype=np.int64)
        return concat_ranges(self.offsets[:-1][strokes], self.counts[strokes])

    @property
    def inside_chords(self) -> np.ndarray:
        """(max(P − 1, 0),) bool: points k and k + 1 lie in one stroke."""
        inside = np.ones(max(self.n_kernels - 1, 0), dtype=bool)
        inside[self.offsets[1:-1] - 1] = False
        return inside

    def per_stroke(self, values: np.ndarray, op: np.ufunc = np.add) -> np.ndarray:
        """(N, …) ``op`` reduced over each stroke's points of (P, …) ``values`` (``np.add``: sums)."""
        values = np.asarray(values)
        if self.n_strokes == 0:
            return np.zeros((0,) + values.shape[1:], dtype=values.dtype)
        return op.reduceat(values, self.offsets[:-1].astype(np.int64), axis=0)

    @property
    def end_indices(self) -> tuple[np.ndarray, np.ndarray]:
        """(N,) first and (N,) last point of every stroke."""
        return self.offsets[:-1], self.offsets[1:] - 1

    @property
    def ends(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) float64 first and (N, 2) last kernel centre of every stroke, px."""
        first, last = self.end_indices
        return self.means[first].astype(np.float64), self.means[last].astype(np.float64)

    @property
    def centres(self) -> np.ndarray:
        """(N, 2) float64 mean kernel centre (x, y) of every stroke, px."""
        return self.per_stroke(self.means.astype(np.float64)) / self.counts[:, None]

    @property
    def sizes(self) -> np.ndarray:
        """(N,) float64 breadth √(σ_x σ_y) of every stroke, px (negative σ count as 0)."""
        s = np.maximum(self.scales.astype(np.float64), 0.0)
        return np.sqrt(s[:, 0] * s[:, 1])

    @property
    def extents(self) -> np.ndarray:
        """(N,) float64 footprint of every stroke, px: the longer side of its kernel centres'
        bounding box plus 6 σ (the 3σ visible reach on both sides) of its larger scale."""
        m = self.means.astype(np.float64)
        side = np.maximum(self.per_stroke(m, np.maximum) - self.per_stroke(m, np.minimum), 0.0)
        return side.max(axis=1) + 6.0 * self.scales.astype(np.float64).max(axis=1)

    @property
    def arc_lengths(self) -> np.ndarray:
        """(N,) float64 length of every stroke's polyline through its kernel centres, px (0 for one kernel)."""
        steps = np.linalg.norm(np.diff(self.means.astype(np.float64), axis=0), axis=1)
        inside = self.inside_chords
        return np.bincount(self.point_stroke[:-1][inside], weights=steps[inside], minlength=self.n_strokes)

    @property
    def path_lengths(self) -> np.ndarray:
        """(N,) float64 drawing length of every stroke, px: its polyline plus its breadth 2√(σ_x σ_y)
        (the breadth keeps a one-kernel dot from taking no time)."""
        return self.arc_lengths + 2.0 * self.sizes

    def select(self, point_src: np.ndarray, offsets: np.ndarray, stroke_src: np.ndarray):
        """The strokes rebuilt from source rows: the point arrays at (P',) ``point_src`` grouped by
        (N'+1,) ``offsets``, the per-stroke arrays at (N',) ``stroke_src``; other fields kept."""
        rows = {name: getattr(self, name)[point_src] for name in self.POINT_FIELDS}
        rows.update({name: getattr(self, name)[stroke_src] for name in self.STROKE_FIELDS})
        return replace(self, offsets=np.asarray(offsets).astype(np.int32), **rows)

    def concat(self, other):
        """These strokes followed by ``other``'s (of the same class); other fields are this one's."""
        rows = {name: np.concatenate([getattr(self, name), getattr(other, name)])
                for name in self.POINT_FIELDS + self.STROKE_FIELDS}
        offsets = np.concatenate([self.offsets[:-1], self.offsets[-1] + np.asarray(other.offsets)])
        return replace(self, offsets=offsets.astype(np.int32), **rows)
