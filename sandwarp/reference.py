"""Dense pure-torch references of the Warp kernels, for tests (all pairs of pixels × kernels)."""

from __future__ import annotations

import math

import torch

from sandwarp.splat import CUTOFF_SIGMA, point_strokes


def splat_density_reference(means, angles, scales, opacity, offsets, height, width,
                            compact: bool = True) -> torch.Tensor:
    """Same contract as ``sandwarp.splat_density``, in the dtype of ``means``; O(H·W·P) memory.

    ``compact=True`` uses the kernels' 3σ compact-support profile, ``False`` the plain Gaussian.
    """
    stroke = point_strokes(offsets.to(means.device), means.shape[0]).long()
    s = scales[stroke]
    a = opacity[stroke]
    ys = torch.arange(height, dtype=means.dtype, device=means.device) + 0.5
    xs = torch.arange(width, dtype=means.dtype, device=means.device) + 0.5
    dx = xs.view(1, 1, -1) - means[:, 0].view(-1, 1, 1)
    dy = ys.view(1, -1, 1) - means[:, 1].view(-1, 1, 1)
    cs = torch.cos(angles).view(-1, 1, 1)
    sn = torch.sin(angles).view(-1, 1, 1)
    u = cs * dx + sn * dy
    v = -sn * dx + cs * dy
    q = (u / s[:, 0].view(-1, 1, 1)) ** 2 + (v / s[:, 1].view(-1, 1, 1)) ** 2
    g = torch.exp(-0.5 * q)
    if compact:
        cut = CUTOFF_SIGMA ** 2
        floor = math.exp(-0.5 * cut)
        g = torch.where(q < cut, (g - floor) / (1.0 - floor), torch.zeros_like(g))
    live = ((a > 0) & (s[:, 0] > 0) & (s[:, 1] > 0)).to(means.dtype).view(-1, 1, 1)
    return (a.view(-1, 1, 1) * live * g).sum(0)


def stroke_energies_reference(means: torch.Tensor, offsets: torch.Tensor):
    """(spring (N,), smooth (N,)) per stroke, as in ``kernels/strokes.py``."""
    spring, smooth = [], []
    for i in range(offsets.shape[0] - 1):
        m = means[int(offsets[i]):int(offsets[i + 1])]
        d = m[1:] - m[:-1]
        spring.append((d ** 2).sum())
        b = m[:-2] - 2 * m[1:-1] + m[2:]
        smooth.append((b ** 2).sum())
    return torch.stack(spring), torch.stack(smooth)
