"""Dynamic stroke topology (README, The method as implemented: Topology): prune, point merge,
split and stroke merge; the fitter reseeds after them (``append_strokes``).

Each operation works on ``HostStrokes`` and also returns, for every new point and stroke, the
row it came from (``point_src``, ``stroke_src``; −1 for a stroke seeded anew), so the
optimiser's moments follow the parameters they belong to (``Adan.remap``). Every operation
keeps each stroke's kind (deposit or wipe); strokes merge only with strokes of their kind.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from sandwarp.fit.config import TopologyConfig
from sandwarp.stroke_geometry import StrokeGeometry, offsets_from_counts


@dataclass
class HostStrokes(StrokeGeometry):
    """Activated strokes on the host (``StrokeGeometry``: means px, angles rad, scales σ px,
    opacity α, offsets, kind) with the fit's per-stroke attributes.

    Attributes:
        background: (N,) bool, strokes of a background region.
        region: (N,) int32 plan region of the stroke's seed, −1 = none.
        curve: (N,) int32 initial curve the stroke descends from.
    """

    means: np.ndarray
    angles: np.ndarray
    scales: np.ndarray
    opacity: np.ndarray
    offsets: np.ndarray
    background: np.ndarray
    region: np.ndarray
    curve: np.ndarray
    kind: np.ndarray | None = None

    STROKE_FIELDS = ("scales", "opacity", "background", "region", "curve", "kind")


@dataclass
class TopologyReport:
    """What one pass did (counts)."""

    pruned: int = 0
    points_merged: int = 0
    splits: int = 0
    strokes_merged: int = 0
    reseeded: int = 0  # strokes seeded where the error is, from the kernels pruning freed

    def add(self, other: "TopologyReport") -> None:
        for k in vars(self):
            setattr(self, k, getattr(self, k) + getattr(other, k))


def _identity(s: HostStrokes) -> tuple[np.ndarray, np.ndarray]:
    return np.arange(len(s.means)), np.arange(s.n_strokes)


def prune(s: HostStrokes, opacity_min: float, radius_min_px: float):
    """Remove strokes with α < opacity_min or cut-off radius 3σ_long < radius_min_px."""
    keep = (s.opacity >= opacity_min) & (3.0 * s.scales.max(axis=1) >= radius_min_px)
    stroke_src = np.flatnonzero(keep)
    point_src = s.points_of(stroke_src)
    offsets = offsets_from_counts(s.counts[stroke_src])
    return s.select(point_src, offsets, stroke_src), point_src, stroke_src, int((~keep).sum())


def _gaps(s: HostStrokes) -> tuple[np.ndarray, np.ndarray]:
    """Distances between consecutive points, and whether the pair lies in one stroke."""
    return np.linalg.norm(np.diff(s.means, axis=0), axis=1), s.inside_chords


def merge_points(s: HostStrokes, min_gap_px: float):
    """Merge adjacent points of a stroke closer than ``min_gap_px`` into their midpoint."""
    if len(s.means) < 2:
        return s, *_identity(s), 0
    gaps, same = _gaps(s)
    close = np.flatnonzero(same & (gaps < min_gap_px))
    if len(close) == 0:
        return s, *_identity(s), 0
    drop = np.zeros(len(s.means), dtype=bool)
    means = s.means.copy()
    for k in close:  # greedy along the curve: a point merges into the previous kept point
        if not drop[k]:
            drop[k + 1] = True
            means[k] = 0.5 * (means[k] + means[k + 1])
    point_src = np.flatnonzero(~drop)
    offsets = offsets_from_counts(s.per_stroke((~drop).astype(np.int64)))
    out = replace(s, means=means).select(point_src, offsets, np.arange(s.n_strokes))
    return out, point_src, np.arange(s.n_strokes), int(drop.sum())


def split_strokes(s: HostStrokes, factor: float):
    """Cut strokes where adjacent points are farther apart than ``factor`` × σ_long."""
    if len(s.means) < 2:
        return s, *_identity(s), 0
    gaps, same = _gaps(s)
    point_stroke = s.point_stroke
    limit = factor * s.scales.max(axis=1)[point_stroke[:-1]]
    cuts = np.flatnonzero(same & (gaps > limit)) + 1
    if len(cuts) == 0:
        return s, *_identity(s), 0
    offsets = np.union1d(s.offsets, cuts)
    stroke_src = point_stroke[offsets[:-1]]
    return s.select(np.arange(len(s.means)), offsets, stroke_src), np.arange(len(s.means)), stroke_src, len(cuts)


def _end_tangents(s: HostStrokes) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit tangents at heads and tails, (N, 2) each (one-point strokes: their axis)."""
    start, end = s.end_indices
    axis = np.stack([np.cos(s.angles[start]), np.sin(s.angles[start])], axis=1)
    single = end == start
    nxt = np.where(single, start, start + 1)
    prv = np.where(single, end, end - 1)
    head = s.means[start] - s.means[nxt]
    tail = s.means[end] - s.means[prv]
    head[single], tail[single] = -axis[single], axis[single]
    norm = lambda v: v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-9)  # noqa: E731
    return norm(head), norm(tail)


def merge_strokes(s: HostStrokes, cfg: TopologyConfig):
    """Join strokes whose endpoints meet (< merge_endpoint_px) with similar attributes.

    Stroke i's end that meets stroke j's end must point on into j (outward tangents opposed,
    cosine ≤ −merge_cos); scales agree within merge_scale_ratio, opacities within
    merge_opacity_diff; same region, background flag and kind; at most merge_max_points points.
    The joined stroke takes length-weighted mean scale and opacity.
    """
    n = s.n_strokes
    if n < 2:
        return s, *_identity(s), 0
    s = replace(s, scales=s.scales.copy(), opacity=s.opacity.copy())
    start, end = s.end_indices
    ends = np.concatenate([s.means[start], s.means[end]])  # rows 0..n-1 heads, n..2n-1 tails
    head_t, tail_t = _end_tangents(s)
    tangents = np.concatenate([head_t, tail_t])
    pairs = cKDTree(ends).query_pairs(cfg.merge_endpoint_px, output_type="ndarray")
    if len(pairs) == 0:
        return s, *_identity(s), 0
    a, b = pairs[:, 0], pairs[:, 1]
    i, j = a % n, b % n
    lengths = s.counts
    ratio = np.maximum(s.scales[i], s.scales[j]) / np.minimum(s.scales[i], s.scales[j])
    ok = ((i != j) & (np.sum(tangents[a] * tangents[b], axis=1) <= -cfg.merge_cos)
          & np.all(ratio <= cfg.merge_scale_ratio, axis=1)
          & (np.abs(s.opacity[i] - s.opacity[j]) <= cfg.merge_opacity_diff)
          & (s.region[i] == s.region[j]) & (s.background[i] == s.background[j]) & (s.kind[i] == s.kind[j])
          & (lengths[i] + lengths[j] <= cfg.merge_max_points))
    a, b = a[ok], b[ok]
    order = np.argsort(np.linalg.norm(ends[a] - ends[b], axis=1), kind="stable")
    used = np.zeros(n, dtype=bool)
    joins: dict[int, list[int]] = {}  # first stroke → [point indices of the joined curve]
    absorbed = np.zeros(n, dtype=bool)
    for k in order:
        ea, eb = int(a[k]), int(b[k])
        si, sj = ea % n, eb % n
        if used[si] or used[sj]:
            continue
        used[si] = used[sj] = True
        pi, pj = s.points_of([si]), s.points_of([sj])
        first = pi if ea >= n else pi[::-1]  # end on the meeting point
        second = pj if eb < n else pj[::-1]  # start at the meeting point
        joins[si] = np.concatenate([first, second])
        absorbed[sj] = True
        wi, wj = lengths[si], lengths[sj]
        s.scales[si] = (wi * s.scales[si] + wj * s.scales[sj]) / (wi + wj)
        s.opacity[si] = (wi * s.opacity[si] + wj * s.opacity[sj]) / (wi + wj)
    if not joins:
        return s, *_identity(s), 0
    stroke_src = np.flatnonzero(~absorbed)
    chunks = [joins.get(int(t), s.points_of([t])) for t in stroke_src]
    point_src = np.concatenate(chunks)
    offsets = offsets_from_counts([len(c) for c in chunks])
    return s.select(point_src, offsets, stroke_src), point_src, stroke_src, len(joins)


def append_strokes(s: HostStrokes, new: HostStrokes):
    """``s`` followed by the strokes ``new``; returns (strokes, point_src, stroke_src) with −1 for
    the rows of ``new`` (no optimiser state to carry)."""
    joined = s.concat(new)
    point_src = np.concatenate([np.arange(len(s.means)), np.full(len(new.means), -1)])
    stroke_src = np.concatenate([np.arange(s.n_strokes), np.full(new.n_strokes, -1)])
    return joined, point_src, stroke_src


def apply_topology(s: HostStrokes, cfg: TopologyConfig, late: bool):
    """One topology pass; returns (strokes, point_src, stroke_src, report) composed over all ops."""
    point_src, stroke_src = _identity(s)
    report = TopologyReport()
    opacity_min = cfg.prune_opacity * (cfg.late_prune_factor if late else 1.0)
    s, ps, ss, report.pruned = prune(s, opacity_min, cfg.prune_radius_px)
    point_src, stroke_src = point_src[ps], stroke_src[ss]
    s, ps, ss, report.points_merged = merge_points(s, cfg.point_merge_px)
    point_src, stroke_src = point_src[ps], stroke_src[ss]
    if cfg.split:
        s, ps, ss, report.splits = split_strokes(s, cfg.split_factor)
        point_src, stroke_src = point_src[ps], stroke_src[ss]
    if cfg.merge:
        s, ps, ss, report.strokes_merged = merge_strokes(s, cfg)
        point_src, stroke_src = point_src[ps], stroke_src[ss]
    return s, point_src, stroke_src, report
