"""Rendering fitted strokes (no gradients): density and subtractive colour images."""

from __future__ import annotations

import numpy as np
import torch

from sandwarp.colour import composite
from sandwarp.splat import splat_density
from sandwarp.stroke_geometry import offsets_from_counts
from sandwarp.strokes import DEPOSIT, Strokes


def stroke_tensors(strokes: Strokes, device: str | torch.device, subset: np.ndarray | None = None,
                   scale: float = 1.0):
    """(means, angles, scales, opacity, offsets) tensors of all strokes or of ``subset`` (stroke ids).

    ``scale`` multiplies positions and σ (render at another resolution).
    """
    if subset is None:
        means, angles, offsets = strokes.means, strokes.angles, strokes.offsets
        scales, opacity = strokes.scales, strokes.opacity
    else:
        subset = np.asarray(subset, dtype=np.int64)
        idx = strokes.points_of(subset)
        means, angles = strokes.means[idx], strokes.angles[idx]
        scales, opacity = strokes.scales[subset], strokes.opacity[subset]
        offsets = offsets_from_counts(strokes.counts[subset])
    t = lambda a, dt=torch.float32: torch.as_tensor(np.ascontiguousarray(a), dtype=dt, device=device)  # noqa: E731
    return (t(means) * scale, t(angles), t(scales) * scale, t(opacity), t(offsets, torch.int32))


@torch.no_grad()
def render_density(strokes: Strokes, device: str | torch.device = "cpu", subset=None,
                   height: int | None = None, width: int | None = None) -> np.ndarray:
    """(H, W) float32 sand density S = max(D − W, 0) of the strokes, or of the strokes ``subset``
    (``strokes.py``; optionally at another size, same aspect)."""
    height = height or strokes.height
    width = width or strokes.width
    scale = width / strokes.width
    means, angles, scales, opacity, offsets = stroke_tensors(strokes, device, subset, scale)
    kind = strokes.kind if subset is None else strokes.kind[np.asarray(subset, dtype=np.int64)]
    wipes = torch.as_tensor(kind.astype(np.int32), device=means.device) if np.any(kind != DEPOSIT) else None
    return splat_density(means, angles, scales, opacity, offsets, height, width, kind=wipes).cpu().numpy()


def density_to_rgb(density: np.ndarray, strokes: Strokes) -> np.ndarray:
    """(H, W) density → (H, W, 3) float32 colour with the strokes' light table and absorption."""
    d = torch.as_tensor(density)
    return composite(d, torch.as_tensor(strokes.background), torch.as_tensor(strokes.absorption)).numpy()


def render_strokes(strokes: Strokes, device: str | torch.device = "cpu", **kw) -> np.ndarray:
    """(H, W, 3) float32 subtractive rendering C = max(b − c·S, 0) of the strokes."""
    return density_to_rgb(render_density(strokes, device, **kw), strokes)
