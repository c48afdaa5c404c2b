"""Initial strokes (METHOD §5): straight curves of K points, seeded uniformly (per region with a plan)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sandwarp.fit.config import FitConfig


@dataclass
class SeedRegion:
    """Where strokes are seeded: a mask, how many strokes and the terms its strokes get.

    Attributes:
        mask: (H, W) bool.
        count: number of initial curves seeded in the mask.
        background: strokes get the background terms (σ → 15 px, horizontal).
        region: plan region id recorded on the strokes.
    """

    mask: np.ndarray
    count: int
    background: bool = False
    region: int = -1


def init_strokes(config: FitConfig, height: int, width: int, rng: np.random.Generator,
                 regions: list[SeedRegion] | None = None) -> dict[str, np.ndarray]:
    """Initial stroke arrays: means (P,2) px, angles (P,), scales (N,2) px, opacity (N,),
    offsets (N+1,), background (N,) bool, region (N,) int32, curve (N,) int32 (initial curve id).

    Every curve is a straight run of ``config.points`` points ``init_spacing`` σ apart, with
    σ = ``init_coverage`` · sqrt(H·W / kernels), centred on a seed drawn uniformly from its region (the whole image without
    a plan), in a random direction (horizontal for background regions), clipped to the image.
    Without curve guidance (ablation CG) every point becomes a one-point stroke.
    """
    long_side = max(height, width)
    if regions is None:
        regions = [SeedRegion(np.ones((height, width), dtype=bool), config.strokes)]
    k = config.points
    sigma = config.init_coverage * np.sqrt(height * width / max(config.strokes * config.points, 1))
    length = config.init_spacing * sigma * max(config.points - 1, 1)
    t = np.linspace(-0.5, 0.5, k) if k > 1 else np.zeros(1)
    means, angles, background, region, scales = [], [], [], [], []
    for reg in regions:
        n = reg.count
        if n == 0 or not reg.mask.any():
            continue
        ys, xs = np.nonzero(reg.mask)
        pick = rng.integers(0, len(xs), size=n)
        seeds = np.stack([xs[pick], ys[pick]], axis=1) + rng.random((n, 2))
        phi = np.zeros(n) if reg.background else rng.uniform(0, np.pi, size=n)
        direction = np.stack([np.cos(phi), np.sin(phi)], axis=1)
        seg = length if not reg.background else 2.0 * length
        pts = seeds[:, None, :] + t[None, :, None] * seg * direction[:, None, :]
        means.append(pts.reshape(-1, 2))
        angles.append(np.repeat(phi, k))
        # background strokes start at half the radius their term pulls them toward
        s = 0.5 * config.background_radius_px * long_side / 512.0 if reg.background else sigma
        scales.append(np.full((n, 2), s))
        background.append(np.full(n, reg.background))
        region.append(np.full(n, reg.region))
    means = np.concatenate(means)
    np.clip(means, [0.0, 0.0], [width, height], out=means)
    angles = np.concatenate(angles)
    scales = np.concatenate(scales)
    background = np.concatenate(background)
    region = np.concatenate(region).astype(np.int32)
    if not config.curve_guidance:
        scales = np.repeat(scales, k, axis=0)
        background, region = np.repeat(background, k), np.repeat(region, k)
        curve = np.repeat(np.arange(len(means) // k), k)
        k = 1
    else:
        curve = np.arange(len(means) // k)
    n_total = len(means) // k
    return {"means": means.astype(np.float32), "angles": angles.astype(np.float32),
            "scales": scales.astype(np.float32), "opacity": np.full(n_total, config.init_opacity, np.float32),
            "offsets": (np.arange(n_total + 1) * k).astype(np.int32), "background": background,
            "region": region, "curve": curve.astype(np.int32)}
