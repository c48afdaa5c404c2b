"""Semantic planning (README, "Planning, order and the process video"): regions with layers,
methods and a drawing order.

``make_plan(image)`` runs the classical planner and the reviewer (and SAM when asked);
``save_plan``/``load_plan`` read and write ``plan.json``; ``stroke_budget`` and
``sample_in_region`` place a fit's initial strokes; ``classify_strokes`` gives fitted strokes
their region and layer.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sandwarp.plan.budget import background_mask, sample_in_region, stroke_budget
from sandwarp.plan.classify import classify_strokes
from sandwarp.plan.planfile import LAYER_NAMES, METHODS, PLAN_FORMAT, Plan, Region, load_plan, save_plan
from sandwarp.plan.regions import decompose
from sandwarp.plan.review import review_plan
from sandwarp.plan.sam import refine_with_sam


def make_plan(image: np.ndarray, sam_checkpoint: str | Path | None = None, sam_device: str = "cpu",
              max_background: int = 3, max_subjects: int = 3, max_parts: int = 4, max_details: int = 3,
              min_area_fraction: float = 0.003) -> Plan:
    """Plan an (H, W, 3) float [0, 1] image: classical decomposition, optional SAM, review.

    Returns a Plan at the image's size whose regions partition it, ordered back to front.
    """
    image = np.asarray(image, dtype=np.float32)
    if image.ndim != 3 or image.shape[2] < 3:
        raise ValueError(f"make_plan expects an (H, W, 3) image, got shape {image.shape}")
    image = image[..., :3]
    plan = decompose(image, max_background=max_background, max_subjects=max_subjects,
                     max_parts=max_parts, max_details=max_details)
    if sam_checkpoint is not None:
        plan = refine_with_sam(image, plan, sam_checkpoint, device=sam_device)
    return review_plan(plan, min_area_fraction=min_area_fraction)


__all__ = ["LAYER_NAMES", "METHODS", "PLAN_FORMAT", "Plan", "Region", "background_mask", "classify_strokes", "decompose",
           "load_plan", "make_plan", "refine_with_sam", "review_plan", "sample_in_region", "save_plan",
           "stroke_budget"]
