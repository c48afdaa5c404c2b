"""The reviewer (README, "Planning, order and the process video"): checks a plan and fixes what it
can, writing a note for each fix.

Checks, in this order:
- overlaps: pixels claimed by several regions go to the region drawn last (it covers the others);
- coverage: pixels of no region join the nearest region;
- tiny regions: below ``min_area_fraction`` of the image they merge into the neighbour sharing
  most of their boundary;
- containment: a region enclosed by another (the ring around it, its holes filled, lies ≥ 95 %
  in the other, and it does not touch the image border) is drawn right after its container;
- layer order: regions drawn before a region of a lower layer are noted.
Orders are finally renumbered 0..R−1 in drawing sequence.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
from scipy import ndimage

from sandwarp.plan.planfile import Plan, Region, check_plan

ENCLOSED_SHARE = 0.95


def _ring(mask: np.ndarray, width: int = 2) -> np.ndarray:
    """Pixels within ``width`` px outside ``mask`` (on an image padded by one pixel: border pixels count)."""
    padded = np.pad(mask, 1).astype(np.uint8)
    grown = cv2.dilate(padded, np.ones((2 * width + 1,) * 2, np.uint8)).astype(bool)
    return grown & ~padded.astype(bool)


def container_of(region: Region, others: list[Region]) -> Region | None:
    """The region that encloses ``region`` (≥ 95 % of the ring around it, holes filled, and no
    image border in that ring), or None."""
    ring = _ring(ndimage.binary_fill_holes(region.mask))
    border = ring.copy()
    border[1:-1, 1:-1] = False
    if border.any() or not ring.any():
        return None
    inner = ring[1:-1, 1:-1]
    total = inner.sum()
    for other in others:
        if other.id != region.id and (other.mask & inner).sum() >= ENCLOSED_SHARE * total:
            return other
    return None


def _resolve_overlaps(plan: Plan, notes: list[str]) -> list[Region]:
    masks = plan.masks()
    overlap = masks.sum(axis=0) > 1
    if not overlap.any():
        return list(plan.regions)
    labels = plan.label_map()
    notes.append(f"reviewer: {int(overlap.sum())} px ({overlap.mean():.1%}) were in several regions; "
                 "each now belongs to the region drawn last")
    return [replace(r, mask=labels == r.id) for r in plan.regions]


def _fill_coverage(plan: Plan, regions: list[Region], notes: list[str]) -> list[Region]:
    labels = replace(plan, regions=regions).label_map()
    empty = labels < 0
    if not empty.any():
        return regions
    _, (iy, ix) = ndimage.distance_transform_edt(empty, return_indices=True)
    filled = labels[iy, ix]
    notes.append(f"reviewer: {int(empty.sum())} px ({empty.mean():.1%}) were in no region; "
                 "each joined the nearest region")
    return [replace(r, mask=filled == r.id) for r in regions]


def _merge_tiny(regions: list[Region], min_area: float, notes: list[str]) -> list[Region]:
    regions = list(regions)
    while len(regions) > 1:
        tiny = [r for r in regions if r.area < min_area]
        if not tiny:
            break
        small = min(tiny, key=lambda r: r.area)
        ring = _ring(small.mask)[1:-1, 1:-1]
        others = [r for r in regions if r.id != small.id]
        shares = [(r.mask & ring).sum() for r in others]
        target = others[int(np.argmax(shares))] if max(shares) > 0 else max(others, key=lambda r: r.area)
        notes.append(f"reviewer: region {small.id} ({small.label}, {small.area} px) is tiny; "
                     f"merged into region {target.id} ({target.label})")
        regions = [replace(r, mask=r.mask | small.mask) if r.id == target.id else r for r in others]
    return regions


def _containment(regions: list[Region], notes: list[str]) -> list[Region]:
    sequence = sorted(regions, key=lambda r: r.order)
    boxes = {r.id: container_of(r, regions) for r in regions}
    for _ in range(len(sequence) ** 2):
        pos = {x.id: i for i, x in enumerate(sequence)}
        late = next((r for r in sequence if boxes[r.id] is not None and pos[r.id] < pos[boxes[r.id].id]), None)
        if late is None:
            break
        box = boxes[late.id]
        sequence.pop(pos[late.id])
        sequence.insert(pos[box.id], late)  # the container moved one up: this is right after it
        notes.append(f"reviewer: region {late.id} ({late.label}) is enclosed by region {box.id} "
                     f"({box.label}); now drawn after it")
    return [replace(r, order=i) for i, r in enumerate(sequence)]


def review_plan(plan: Plan, min_area_fraction: float = 0.003) -> Plan:
    """Check and fix ``plan`` (see the module docstring); returns a new plan with notes added.

    The result's regions partition the image, none is smaller than ``min_area_fraction`` of it
    (unless it is the only one), enclosed regions follow their containers and orders are 0..R−1.
    """
    check_plan(plan)
    notes: list[str] = []
    regions = _resolve_overlaps(plan, notes)
    regions = [r for r in regions if r.mask.any()]
    regions = _fill_coverage(plan, regions, notes)
    regions = _merge_tiny(regions, min_area_fraction * plan.height * plan.width, notes)
    regions = _containment(regions, notes)
    top = -1
    for r in sorted(regions, key=lambda r: r.order):
        if r.layer < top:
            notes.append(f"reviewer: region {r.id} ({r.label}, layer {r.layer}) is drawn after a layer-{top} region")
        top = max(top, r.layer)
    if not notes:
        notes.append("reviewer: coverage, overlaps, sizes and containment are fine")
    return replace(plan, regions=regions, notes=list(plan.notes) + notes)
