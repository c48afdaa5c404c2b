"""Drawing order (README, Planning, order and the process video): regions in plan order, coarse
before fine, the hand moving on.

1. Groups: strokes of a plan region are drawn when the plan draws that region (its ``order``:
   backdrop, ground, then each subject's parts, each followed by its details); strokes with
   region −1 are grouped by layer and drawn right after the last planned region of the same or
   a lower layer.  Without a plan, groups are sorted by (layer, region id).
2. A region drawn by its contour (``method == "contour"``: subject parts) starts with its
   silhouette: the strokes near the region's edge, traced once around it (clockwise from the
   top), then its mass.
3. The rest of a group is cut into coarse-to-fine bands by size (``sizes``: the geometric-
   mean σ, √(σ_x σ_y), in px): broad strokes first.
4. Inside a band, the hand sweeps top to bottom in horizontal strips, and inside a strip it
   moves from the pen's position (the end of the last stroke; the top-left corner at first)
   to the nearest start of a stroke not drawn yet, so it moves on to a neighbour instead of
   jumping across the canvas.
5. A wipe (``kind`` 1) is drawn after every deposit it overlaps (the fit removes its density
   from all the sand laid before it, ``strokes.py``): it keeps its place from steps 1–4 unless
   a deposit it overlaps comes later, and then goes right after the last such deposit.  Two
   strokes overlap where two of their kernels' 3σ discs do.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from sandwarp.errors import SandwarpError
from sandwarp.strokes import DEPOSIT, Strokes

MAX_STRIPS = 12          # at most this many top-to-bottom strips per band
STROKES_PER_BAND = 12   # a group gets one size band per this many strokes …
MAX_BANDS = 3           # … up to this many
OUTLINE_REACH = 0.03    # silhouette strokes lie within this share of the image diagonal of the edge


def group_keys(strokes: Strokes, plan=None) -> np.ndarray:
    """(N,) float drawing rank of each stroke's group (regions and region-less layers); lower first."""
    region, layer = strokes.region, strokes.layer
    keys = np.zeros(strokes.n_strokes, np.float64)
    if plan is not None:
        by_id = {r.id: r for r in plan.regions}
        unknown = sorted({int(r) for r in np.unique(region) if r >= 0 and int(r) not in by_id})
        if unknown:
            raise SandwarpError(f"strokes refer to region(s) {unknown} that the plan does not have")
        orders = np.array([r.order for r in plan.regions], np.float64)
        layers = np.array([r.layer for r in plan.regions], np.int64)
        for rid, r in by_id.items():
            keys[region == rid] = r.order
        for lay in np.unique(layer[region < 0]):
            below = orders[layers <= lay]
            keys[(region < 0) & (layer == lay)] = (below.max() if len(below) else -1.0) + 0.5
        return keys
    pairs = sorted({(int(lay), int(reg) if reg >= 0 else np.iinfo(np.int32).max)
                    for lay, reg in zip(layer, region)})
    rank = {p: i for i, p in enumerate(pairs)}
    for i, (lay, reg) in enumerate(zip(layer, region)):
        keys[i] = rank[(int(lay), int(reg) if reg >= 0 else np.iinfo(np.int32).max)]
    return keys


def size_bands(size: np.ndarray) -> np.ndarray:
    """(n,) band of each stroke of a group, 0 = broadest.

    Up to MAX_BANDS bands (one per STROKES_PER_BAND strokes) cut at quantiles of the size;
    strokes of equal size share a band.
    """
    n = len(size)
    n_bands = int(np.clip(n // STROKES_PER_BAND, 1, MAX_BANDS))
    fineness = -np.log(np.maximum(size, 1e-9))
    edges = np.quantile(fineness, np.arange(1, n_bands) / n_bands) if n_bands > 1 else np.zeros(0)
    band = np.searchsorted(edges, fineness, side="left")
    _, dense = np.unique(band, return_inverse=True)
    return dense.reshape(-1)


def silhouette(centres: np.ndarray, size: np.ndarray, mask: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Split strokes of a contour region into (silhouette, mass) index arrays.

    Args:
        centres: (n, 2) stroke centres, px of the strokes' image.
        size: (n,) stroke breadth (geometric-mean σ), px of the strokes' image.
        mask: (H, W) bool region mask at the plan's size.
        scale: plan px per strokes' px.

    A stroke is on the silhouette when its centre lies within max(OUTLINE_REACH × diagonal,
    its breadth) of the region's edge (the image border is no edge); the silhouette is ordered
    by angle around the region's centre, clockwise from the top.
    """
    h, w = mask.shape
    inside = np.pad(mask, 1, mode="edge")
    depth = ndimage.distance_transform_edt(inside)[1:-1, 1:-1]
    p = centres * scale
    ix = np.clip(np.floor(p[:, 0]).astype(np.int64), 0, w - 1)
    iy = np.clip(np.floor(p[:, 1]).astype(np.int64), 0, h - 1)
    reach = np.maximum(OUTLINE_REACH * np.hypot(h, w), size * scale)
    edge = depth[iy, ix] <= reach
    ys, xs = np.nonzero(mask)
    cy, cx = (ys.mean(), xs.mean()) if len(ys) else (h / 2, w / 2)
    angle = np.mod(np.arctan2(p[:, 0] - cx, cy - p[:, 1]), 2 * np.pi)  # 0 at the top, clockwise
    outline = np.flatnonzero(edge)
    return outline[np.argsort(angle[outline], kind="stable")], np.flatnonzero(~edge)


def chain(starts: np.ndarray, ends: np.ndarray, pen: np.ndarray) -> np.ndarray:
    """Sweep-and-chain sequence of strokes given (n, 2) starts and ends, from ``pen``; returns indices.

    The strokes are cut into horizontal strips by their midpoint height (about √n / 2 strips,
    at most MAX_STRIPS); strips go top to bottom, and inside a strip the next stroke is always
    the one whose start is nearest the pen.
    """
    n = len(starts)
    mid_y = 0.5 * (starts[:, 1] + ends[:, 1])
    n_strips = int(np.clip(round(np.sqrt(n) / 2), 1, MAX_STRIPS))
    lo, hi = mid_y.min(), mid_y.max()
    strip = np.minimum(((mid_y - lo) / max(hi - lo, 1e-9) * n_strips).astype(np.int64), n_strips - 1)
    seq = []
    for s in range(n_strips):
        idx = np.flatnonzero(strip == s)
        left = np.ones(len(idx), bool)
        for _ in range(len(idx)):
            d = np.linalg.norm(starts[idx] - pen, axis=1)
            d[~left] = np.inf
            j = int(np.argmin(d))
            left[j] = False
            seq.append(idx[j])
            pen = ends[idx[j]]
    return np.asarray(seq, np.int64)


def drawing_order(strokes: Strokes, plan=None) -> np.ndarray:
    """(N,) int32 drawing rank of every stroke, 0 first (see the module docstring).

    Args:
        strokes: strokes with ``region`` and ``layer`` set (e.g. by ``classify_strokes``).
        plan: the ``Plan`` whose region ``order`` ranks the regions, or None.

    Raises:
        SandwarpError: a stroke's region is not in the plan.
    """
    n = strokes.n_strokes
    order = np.empty(n, np.int32)
    if n == 0:
        return order
    keys = group_keys(strokes, plan)
    size = strokes.sizes
    starts, ends = strokes.ends
    contours = {} if plan is None else {r.order: r for r in plan.regions if r.method == "contour"}
    centres = strokes.centres if contours else None
    pen = np.zeros(2)
    sequence = []
    for key in np.unique(keys):
        members = np.flatnonzero(keys == key)
        if key in contours:
            outline, mass = silhouette(centres[members], size[members], contours[key].mask,
                                       plan.width / strokes.width)
            if len(outline):
                sequence.append(members[outline])
                pen = ends[members[outline[-1]]]
            members = members[mass]
            if not len(members):
                continue
        bands = size_bands(size[members])
        for b in range(int(bands.max()) + 1):
            idx = members[bands == b]
            seq = idx[chain(starts[idx], ends[idx], pen)]
            sequence.append(seq)
            pen = ends[seq[-1]]
    sequence = np.concatenate(sequence)
    order[sequence] = np.arange(n, dtype=np.int32)
    return wipes_after_deposits(strokes, order)


def last_overlapped_deposit(strokes: Strokes, order: np.ndarray) -> np.ndarray:
    """(N,) int64: for every wipe, the latest rank in ``order`` of a deposit it overlaps (−1: none);
    −1 for deposits.  Kernels overlap where their 3σ discs (radius 3·max σ of their stroke) meet."""
    n = strokes.n_strokes
    out = np.full(n, -1, np.int64)
    point_stroke = strokes.point_stroke
    wiping = strokes.kind[point_stroke] != DEPOSIT
    if not wiping.any() or wiping.all():
        return out
    reach = 3.0 * strokes.scales.max(axis=1).astype(np.float64)[point_stroke]
    means = strokes.means.astype(np.float64)
    dep, wip = np.flatnonzero(~wiping), np.flatnonzero(wiping)
    tree = cKDTree(means[dep])
    near = tree.query_ball_point(means[wip], reach[wip] + reach[dep].max())
    rank = np.asarray(order, np.int64)
    for w, cand in zip(wip, near):
        if not cand:
            continue
        cand = dep[np.asarray(cand)]
        hit = cand[np.linalg.norm(means[cand] - means[w], axis=1) < reach[cand] + reach[w]]
        if len(hit):
            s = point_stroke[w]
            out[s] = max(out[s], int(rank[point_stroke[hit]].max()))
    return out


def wipes_after_deposits(strokes: Strokes, order: np.ndarray) -> np.ndarray:
    """(N,) int32 ``order`` with every wipe moved right after the last deposit it overlaps, where
    that deposit came later (module docstring, step 5); deposits keep their relative order."""
    order = np.asarray(order, np.int64)
    last = last_overlapped_deposit(strokes, order)
    key = order.astype(np.float64)
    wipe = strokes.kind != DEPOSIT
    key[wipe] = np.maximum(order[wipe], last[wipe]) + 0.5
    seq = np.lexsort((order, key))
    out = np.empty(len(order), np.int32)
    out[seq] = np.arange(len(order), dtype=np.int32)
    return out


def wipes_follow_deposits(strokes: Strokes) -> bool:
    """True when, in ``strokes.order``, every wipe comes after every deposit it overlaps."""
    last = last_overlapped_deposit(strokes, strokes.order)
    wipe = strokes.kind != DEPOSIT
    return bool(np.all(strokes.order[wipe] > last[wipe]))


def order_strokes(strokes: Strokes, plan=None) -> Strokes:
    """The strokes with ``order`` set by ``drawing_order``."""
    return strokes.with_order(drawing_order(strokes, plan))


def classify_and_order(strokes: Strokes, plan=None) -> Strokes:
    """After a fit: ``region``/``layer`` from the plan's stroke classifier (kept as they are
    without a plan), then ``order`` by ``drawing_order``."""
    if plan is not None:
        from sandwarp.plan.classify import classify_strokes

        region, layer = classify_strokes(strokes, plan)
        strokes = replace(strokes, region=region, layer=layer)
    return order_strokes(strokes, plan)


def travel(strokes: Strokes, order: np.ndarray | None = None) -> float:
    """Total pen travel between strokes (end of one to start of the next) in drawing order, px."""
    order = strokes.order if order is None else np.asarray(order)
    seq = np.argsort(order, kind="stable")
    starts, ends = strokes.ends
    return float(np.linalg.norm(starts[seq[1:]] - ends[seq[:-1]], axis=1).sum())
