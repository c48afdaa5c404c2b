"""The stroke classifier (README, Planning, order and the process video): every fitted stroke
gets a plan region and its layer.

A stroke belongs to the region most of its kernel centres fall in (ties go to the region
drawn later, the one on top).  A stroke with no centre in any mask (a plan that does not
cover the image, or a stroke pushed off the canvas) goes to the region that best fits its
place and shape: distance from its centroid to the region, in units of 5 % of the image
diagonal, plus the gap between its log size and log elongation and the medians of the
strokes already in that region.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from sandwarp.plan.planfile import Plan
from sandwarp.strokes import Strokes


def _shape(strokes: Strokes, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """(N,) log geometric-mean σ (plan px) and (N,) log elongation σ_max/σ_min."""
    s = np.maximum(strokes.scales.astype(np.float64) * scale, 1e-6)
    return 0.5 * np.log(s[:, 0] * s[:, 1]), np.abs(np.log(s[:, 0] / s[:, 1]))


def classify_strokes(strokes: Strokes, plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    """Region id and layer of every stroke.

    Args:
        strokes: N strokes (any size of the plan's aspect; coordinates are scaled to the plan).
        plan: the plan whose region ids are used.

    Returns:
        region (N,) int32 plan region ids, layer (N,) int32 their layers.
    """
    n = strokes.n_strokes
    if n == 0:
        return np.zeros(0, np.int32), np.zeros(0, np.int32)
    regions = sorted(plan.regions, key=lambda r: -r.order)  # argmax ties → the region drawn later
    ids = np.array([r.id for r in regions], np.int32)
    layers = np.array([r.layer for r in regions], np.int32)
    masks = np.stack([r.mask for r in regions])
    scale = plan.width / strokes.width
    pts = strokes.means.astype(np.float64) * scale
    ix, iy = np.floor(pts[:, 0]).astype(np.int64), np.floor(pts[:, 1]).astype(np.int64)
    inside = (ix >= 0) & (ix < plan.width) & (iy >= 0) & (iy < plan.height)
    hits = np.zeros((strokes.n_kernels, len(regions)), np.int64)
    hits[inside] = masks[:, iy[inside], ix[inside]].T
    votes = strokes.per_stroke(hits)
    choice = np.argmax(votes, axis=1)
    placed = votes.max(axis=1) > 0

    if not placed.all():
        log_size, elong = _shape(strokes, scale)
        centroid = strokes.centres * scale
        cx = np.clip(np.floor(centroid[:, 0]).astype(np.int64), 0, plan.width - 1)
        cy = np.clip(np.floor(centroid[:, 1]).astype(np.int64), 0, plan.height - 1)
        unit = 0.05 * np.hypot(plan.height, plan.width)
        lost = np.flatnonzero(~placed)
        cost = np.zeros((len(lost), len(regions)))
        for j, m in enumerate(masks):
            dist = ndimage.distance_transform_edt(~m)
            cost[:, j] = dist[cy[lost], cx[lost]] / unit
            members = placed & (choice == j)
            if members.any():
                cost[:, j] += np.abs(log_size[lost] - np.median(log_size[members]))
                cost[:, j] += 0.5 * np.abs(elong[lost] - np.median(elong[members]))
        choice[lost] = np.argmin(cost, axis=1)
    return ids[choice].astype(np.int32), layers[choice].astype(np.int32)
