"""Optional SAM refinement of a plan's masks (used only when ``segment_anything`` imports).

The paper's Segmenter prompts SAM with boxes; here each region's bounding box and its
innermost point prompt SAM, and SAM's mask replaces the classical one when they agree
(IoU ≥ ``min_iou``), so SAM sharpens boundaries without changing what the regions are.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from sandwarp.errors import SandwarpError
from sandwarp.images import to_uint8
from sandwarp.plan.planfile import Plan

MODEL_TYPES = ("vit_h", "vit_l", "vit_b")


def sam_available() -> bool:
    """Whether the ``segment_anything`` package imports."""
    try:
        import segment_anything  # noqa: F401
    except ImportError:
        return False
    return True


def _model_type(checkpoint: Path, model_type: str | None) -> str:
    if model_type is not None:
        if model_type not in MODEL_TYPES:
            raise SandwarpError(f"unknown SAM model type {model_type!r} (use {', '.join(MODEL_TYPES)})")
        return model_type
    for name in MODEL_TYPES:
        if name in checkpoint.name.lower():
            return name
    return "vit_b"


def _innermost_point(mask: np.ndarray) -> tuple[int, int]:
    dist = cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
    y, x = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return int(x), int(y)


def refine_with_sam(image: np.ndarray, plan: Plan, checkpoint: str | Path,
                    model_type: str | None = None, device: str = "cpu", min_iou: float = 0.5) -> Plan:
    """Refine the non-background masks of ``plan`` with SAM; returns a new plan with a note.

    Args:
        image: (H, W, 3) float [0, 1] at the plan's size.
        checkpoint: SAM checkpoint file (``sam_vit_b_01ec64.pth`` etc.); the model type is read
            from its name unless ``model_type`` is given.
        device: torch device for SAM.

    The result may overlap or leave gaps; run ``review_plan`` on it.  Without
    ``segment_anything`` installed the plan is returned unchanged with a note saying so.

    Raises:
        SandwarpError: the checkpoint is missing or cannot be loaded.
    """
    checkpoint = Path(checkpoint)
    if not checkpoint.is_file():
        raise SandwarpError(f"SAM checkpoint not found: {checkpoint}")
    if not sam_available():
        return replace(plan, notes=plan.notes + ["SAM refinement skipped: segment_anything is not installed"])
    from segment_anything import SamPredictor, sam_model_registry

    kind = _model_type(checkpoint, model_type)
    try:
        model = sam_model_registry[kind](checkpoint=str(checkpoint))
    except (RuntimeError, OSError, KeyError, ValueError) as exc:
        raise SandwarpError(f"cannot load SAM checkpoint {checkpoint} as {kind}: {exc}") from None
    model.to(device)
    model.eval()
    predictor = SamPredictor(model)
    predictor.set_image(to_uint8(image[..., :3]))
    regions, refined = [], 0
    for r in plan.regions:
        if r.is_background:
            regions.append(r)
            continue
        x, y = _innermost_point(r.mask)
        x0, y0, x1, y1 = r.bbox
        masks, _scores, _logits = predictor.predict(point_coords=np.array([[x, y]], dtype=np.float32),
                                                    point_labels=np.array([1]),
                                                    box=np.array([x0, y0, x1 - 1, y1 - 1], dtype=np.float32),
                                                    multimask_output=True)
        masks = np.asarray(masks, dtype=bool)
        inter = (masks & r.mask[None]).sum(axis=(1, 2))
        union = (masks | r.mask[None]).sum(axis=(1, 2))
        iou = inter / np.maximum(union, 1)
        best = int(np.argmax(iou))
        if iou[best] >= min_iou and masks[best].any():
            regions.append(replace(r, mask=masks[best]))
            refined += 1
        else:
            regions.append(r)
    note = f"SAM ({kind}, {checkpoint.name}) refined {refined} of {sum(r.layer > 0 for r in plan.regions)} subject masks"
    return replace(plan, regions=regions, notes=plan.notes + [note])
