"""Initial strokes (README, "The method as implemented"): straight curves of K points, seeded
uniformly (per region with a plan).

Strokes of a background region that start where the target is smooth are seeded as sweeps:
long horizontal curves of broad kernels, elongated along the curve. Elsewhere (the foreground,
and detailed parts of the background) a curve runs in a random direction. Topology passes seed
further short curves where the error is (``sample_seeds``), along the local edge
(``edge_tangents``, ``straight_curves``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter

from sandwarp.fit.config import FitConfig
from sandwarp.stroke_geometry import offsets_from_counts

SWEEP_SMOOTHNESS = 0.5  # a background seed becomes a sweep where the target's smoothness reaches this


@dataclass
class SeedRegion:
    """Where strokes are seeded: a mask, how many strokes and the terms its strokes get.

    Attributes:
        mask: (H, W) bool.
        count: number of initial curves seeded in the mask.
        background: strokes get the broad-stroke prior (width → 15 px, horizontal), weighted by
            the target's smoothness under them.
        region: plan region id recorded on the strokes.
    """

    mask: np.ndarray
    count: int
    background: bool = False
    region: int = -1


def base_sigma(config: FitConfig, height: int, width: int) -> float:
    """σ px of an initial kernel: ``init_coverage`` · sqrt(H·W / kernels), so they tile the canvas."""
    return float(config.init_coverage * np.sqrt(height * width / max(config.strokes * config.points, 1)))


def straight_curves(seeds: np.ndarray, phi: np.ndarray, seg: np.ndarray, k: int) -> np.ndarray:
    """(n, k, 2) px: k points evenly along a segment of length ``seg`` (n,) px through each seed
    (n, 2) px, centred on it, in direction ``phi`` (n,) rad."""
    t = np.linspace(-0.5, 0.5, k) if k > 1 else np.zeros(1)
    direction = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    return seeds[:, None, :] + (t[None, :] * seg[:, None])[..., None] * direction[:, None, :]


def edge_tangents(target: np.ndarray, window_px: float) -> np.ndarray:
    """(H, W) float32 rad: the direction along the local edge of the (H, W, C) target, i.e.
    perpendicular to the dominant luminance gradient of its structure tensor (window σ px)."""
    gy, gx = np.gradient(np.asarray(target, dtype=np.float32).mean(axis=-1))
    jxx, jyy, jxy = (gaussian_filter(a, window_px) for a in (gx * gx, gy * gy, gx * gy))
    return (0.5 * np.arctan2(2.0 * jxy, jxx - jyy) + 0.5 * np.pi).astype(np.float32)


def sample_seeds(weight: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """(m, 2) px, m ≤ n: distinct pixels drawn with probability ∝ the (H, W) ``weight`` ≥ 0,
    jittered inside each; none where the weight is 0."""
    p = np.asarray(weight, dtype=np.float64).ravel()
    m = min(n, int(np.count_nonzero(p > 0)))
    if m == 0:
        return np.zeros((0, 2))
    idx = rng.choice(p.size, size=m, replace=False, p=p / p.sum())
    ys, xs = np.divmod(idx, weight.shape[1])
    return np.stack([xs, ys], axis=1) + rng.random((m, 2))


def _sweep_shape(config: FitConfig, px_scale: float, length: float) -> tuple[float, float, float, int]:
    """(σ_short px, σ_long px, arc px, points) of a sweep: half the prior's width, ``sweep_aspect``
    × that along the curve, an arc of twice an ordinary curve's length (and at least twice what
    makes arc + 2σ_long = sweep_ratio · 2σ_short, so a curve clipped to half at the border still
    is), and points ``init_spacing`` σ_long apart along it (at most ``config.points``): broad
    kernels need fewer points, and the kernels saved are reseeded where the error is."""
    short = 0.5 * config.background_radius_px * px_scale
    long = config.sweep_aspect * short
    arc = max(2.0 * length, 2.0 * (config.sweep_ratio * 2.0 * short - 2.0 * long))
    points = int(np.clip(np.ceil(arc / (config.init_spacing * long)) + 1, 2, max(config.points, 2)))
    return short, long, arc, points


def _region_curves(reg: SeedRegion, config: FitConfig, sigma: float, length: float, px_scale: float,
                   smoothness: np.ndarray, rng: np.random.Generator, extra: int = 0) -> dict[str, np.ndarray]:
    """The curves seeded in one region: means (P, 2) px, lengths (n,) points, phi (n,) rad,
    scales (n, 2) px, extra: how many of ``extra`` ordinary curves (the first) got one point more."""
    n = reg.count
    ys, xs = np.nonzero(reg.mask)
    pick = rng.integers(0, len(xs), size=n)
    seeds = np.stack([xs[pick], ys[pick]], axis=1) + rng.random((n, 2))
    phi = rng.uniform(0, np.pi, size=n)
    sweep = np.zeros(n, dtype=bool)
    if reg.background:
        sweep = smoothness[ys[pick], xs[pick]] >= SWEEP_SMOOTHNESS
    short, long, arc, k_sweep = _sweep_shape(config, px_scale, length)
    order = np.concatenate([np.flatnonzero(~sweep), np.flatnonzero(sweep)])  # ordinary curves, then sweeps
    points = np.full(n, config.points)
    points[np.flatnonzero(~sweep)[:extra]] += 1
    ordinary = [straight_curves(seeds[i:i + 1], phi[i:i + 1], np.array([length]), int(points[i])).reshape(-1, 2)
                for i in np.flatnonzero(~sweep)] if extra else \
        [straight_curves(seeds[~sweep], phi[~sweep], np.full((~sweep).sum(), length), config.points).reshape(-1, 2)]
    sweeps = straight_curves(seeds[sweep], np.zeros(sweep.sum()), np.full(sweep.sum(), arc), k_sweep)
    scales = np.where(sweep[:, None], [long, short], sigma)
    return {"means": np.concatenate([*ordinary, sweeps.reshape(-1, 2)]),
            "lengths": np.where(sweep, k_sweep, points)[order],
            "phi": np.where(sweep, 0.0, phi)[order], "scales": scales[order],
            "extra": min(extra, int(np.count_nonzero(~sweep)))}


def init_strokes(config: FitConfig, height: int, width: int, rng: np.random.Generator,
                 regions: list[SeedRegion] | None = None,
                 smoothness: np.ndarray | None = None, extra_points: int = 0) -> dict[str, np.ndarray]:
    """Initial stroke arrays: means (P,2) px, angles (P,), scales (N,2) px, opacity (N,),
    offsets (N+1,), background (N,) bool, region (N,) int32, curve (N,) int32 (initial curve id).

    Every curve is a straight run of ``config.points`` points ``init_spacing`` σ apart, with
    σ = ``init_coverage`` · sqrt(H·W / kernels), centred on a seed drawn uniformly from its region
    (the whole image without a plan), in a random direction, clipped to the image. In a
    background region, a seed where ``smoothness`` ((H, W) in [0, 1], 1 = smooth; None: smooth
    everywhere) is at least ``SWEEP_SMOOTHNESS`` starts a sweep (``_sweep_shape``) instead.
    The first ``extra_points`` ordinary curves (in region order) get one point more. Without
    curve guidance (ablation CG) every point becomes a one-point stroke.
    """
    px_scale = max(height, width) / 512.0
    if regions is None:
        regions = [SeedRegion(np.ones((height, width), dtype=bool), config.strokes)]
    if smoothness is None:
        smoothness = np.ones((height, width), dtype=np.float32)
    sigma = base_sigma(config, height, width)
    length = config.init_spacing * sigma * max(config.points - 1, 1)
    curves = []
    for reg in regions:
        if reg.count > 0 and reg.mask.any():
            curves.append((reg, _region_curves(reg, config, sigma, length, px_scale, smoothness, rng, extra_points)))
            extra_points -= curves[-1][1]["extra"]
    means, lengths, scales, phi = (np.concatenate([c[key] for _, c in curves])
                                   for key in ("means", "lengths", "scales", "phi"))
    np.clip(means, [0.0, 0.0], [width, height], out=means)
    angles = np.repeat(phi, lengths)
    background = np.concatenate([np.full(reg.count, reg.background) for reg, _ in curves])
    region = np.concatenate([np.full(reg.count, reg.region) for reg, _ in curves]).astype(np.int32)
    curve = np.arange(len(lengths))
    if not config.curve_guidance:  # every point its own stroke, of its curve's scale and attributes
        scales, background, region, curve = (np.repeat(a, lengths, axis=0) for a in (scales, background, region, curve))
        lengths = np.ones(len(means), dtype=np.int64)
    return {"means": means.astype(np.float32), "angles": angles.astype(np.float32),
            "scales": scales.astype(np.float32), "opacity": np.full(len(lengths), config.init_opacity, np.float32),
            "offsets": offsets_from_counts(lengths), "background": background,
            "region": region, "curve": curve.astype(np.int32)}
