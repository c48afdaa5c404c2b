"""Plan-aware initialisation helpers for the fit: strokes per region and where to start them.

A region's share of the initial strokes is proportional to its area times its detail,
``area_r · (DETAIL_FLOOR + g_r / ḡ)`` with g_r the mean gradient magnitude of the image inside
the region and ḡ that of the whole image (flat regions get few strokes, busy ones many), and
every region gets at least one stroke when there are enough.
"""

from __future__ import annotations

import cv2
import numpy as np

from sandwarp.plan.planfile import Plan

DETAIL_FLOOR = 0.5


def region_detail(plan: Plan, image: np.ndarray) -> dict[int, float]:
    """Region id → mean gradient magnitude inside it over that of the whole (H, W, 3) image."""
    grey = cv2.cvtColor(np.asarray(image[..., :3], np.float32), cv2.COLOR_RGB2GRAY)
    if grey.shape != (plan.height, plan.width):
        grey = cv2.resize(grey, (plan.width, plan.height), interpolation=cv2.INTER_AREA)
    grad = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1))
    mean = float(grad.mean()) or 1.0
    return {r.id: float(grad[r.mask].mean()) / mean for r in plan.regions}


def stroke_budget(plan: Plan, n_strokes: int, image: np.ndarray | None = None) -> dict[int, int]:
    """Region id → number of initial strokes, summing to ``n_strokes`` (largest-remainder rounding).

    Without ``image`` the shares follow area alone.
    """
    detail = region_detail(plan, image) if image is not None else {r.id: 1.0 - DETAIL_FLOOR for r in plan.regions}
    ids = [r.id for r in plan.regions]
    weight = np.array([r.area * (DETAIL_FLOOR + detail[r.id]) for r in plan.regions], np.float64)
    if weight.sum() <= 0:
        weight = np.ones(len(ids))
    floor = 1 if n_strokes >= len(ids) else 0
    spare = n_strokes - floor * len(ids)
    exact = spare * weight / weight.sum()
    count = np.floor(exact).astype(np.int64)
    for i in np.argsort(-(exact - count))[: spare - int(count.sum())]:
        count[i] += 1
    return {rid: int(c) + floor for rid, c in zip(ids, count)}


def sample_in_region(plan: Plan, region_id: int, n: int, rng: np.random.Generator,
                     height: int | None = None, width: int | None = None) -> np.ndarray:
    """(n, 2) float32 points (x, y) in px, uniform over the region's pixels (jittered inside each).

    ``height``/``width`` rescale the points from the plan's size to another of the same aspect.
    """
    ys, xs = np.nonzero(plan.region(region_id).mask)
    pick = rng.integers(0, len(xs), n)
    pts = np.stack([xs[pick], ys[pick]], 1) + rng.uniform(0.0, 1.0, (n, 2))
    if width is not None:
        pts *= width / plan.width
    return pts.astype(np.float32)


def background_mask(plan: Plan) -> np.ndarray:
    """(H, W) bool: pixels of backdrop and ground regions — where the region-aware scale term applies."""
    out = np.zeros((plan.height, plan.width), bool)
    for r in plan.regions:
        if r.is_background:
            out |= r.mask
    return out
