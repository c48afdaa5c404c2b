"""The fit's loss: L = L_rec + λ_x L_excess + λ_g L_geom + λ_s L_scale (README, The method as
implemented: Loss), with its normalisation.

- L_rec: mean squared error over pixels and channels (colours in [0, 1]).
- L_excess: mean over pixels of max(S − s_full, 0)², s_full the density from which every
  channel is black (``composite_losses``; weight ``FitConfig.excess_weight``).
- L_geom: Σ_strokes λ_spring·spring_i + λ_smooth·smooth_i, positions in units of the image's
  long side, so the balance with L_rec does not depend on resolution.
- L_scale, the broad-stroke prior: Σ_i w_i·prior_i / N over all N strokes, where w_i is the
  smoothness of the target under background stroke i (0 for the others, see
  ``detail_smoothness``) and prior_i = λ_radius ((log σ_short/σ_bg)² + (log σ_long/(a·σ_bg))²)
  + λ_horizontal (mean sin² of the kernels' long axes + mean sin² of the curve's chords)
  + λ_sweep (shortfalls of the stroke's length below ``sweep_ratio`` × its width and of its
  point spacing below ``init_spacing`` σ_long)², with a = ``sweep_aspect``: a smooth backdrop
  is laid in broad horizontal sweeps whose kernels line up along the curve.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.ndimage import gaussian_filter

from sandwarp.fit.config import FitConfig
from sandwarp.fit.params import StrokeParams
from sandwarp.regularizers import stroke_energies
from sandwarp.stroke_geometry import point_stroke_of


def reconstruction_loss(image: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return torch.mean((image - target) ** 2)


def geometry_loss(params: StrokeParams, config: FitConfig) -> torch.Tensor:
    spring, smooth = stroke_energies(params.means, params.offsets, params.point_stroke)
    return config.spring_weight * spring.sum() + config.smooth_weight * smooth.sum()


def stroke_regularizers(params: StrokeParams, config: FitConfig, prior_weight: torch.Tensor,
                        background_radius_px: float) -> torch.Tensor | float:
    """λ_g L_geom + λ_s L_scale, the stroke terms of the loss (module docstring), a scalar: the
    curve terms where strokes are curves (not the CG ablation), the broad-stroke prior where any
    stroke is background. ``prior_weight`` (N,) and ``background_radius_px`` as ``background_loss``
    takes them. A new stroke regularizer is a function here, a term below and its weight in
    ``FitConfig``. 0.0 (a float, nothing allocated) when no term applies."""
    total = 0.0
    if config.curve_guidance:
        total = total + geometry_loss(params, config)
    if params.background.any():
        total = total + background_loss(params, prior_weight, background_radius_px, config)
    return total


def detail_smoothness(target: np.ndarray, blur_px: float, window_px: float, tolerance: float) -> np.ndarray:
    """(H, W) float32 in [0, 1]: how well a broad stroke can render the target here (1 = smooth).

    The local detail is the mean over channels of (target − its Gaussian blur of σ ``blur_px``)²,
    averaged by a Gaussian window of σ ``window_px`` (both px of the target); the smoothness is
    exp(−detail / ``tolerance``), so it is 1 on a flat or slowly shaded backdrop and falls
    toward 0 where blurring at the broad strokes' width would lose more than ``tolerance`` of
    squared error.

    Args:
        target: (H, W, C) float colours in [0, 1].
    """
    target = np.asarray(target, dtype=np.float32)
    blur = np.stack([gaussian_filter(target[..., c], blur_px) for c in range(target.shape[2])], axis=-1)
    detail = gaussian_filter(np.mean((target - blur) ** 2, axis=-1), window_px)
    return np.exp(-detail / tolerance).astype(np.float32)


def stroke_smoothness(smoothness: np.ndarray, means_px: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(N,) float32: mean of the (H, W) ``smoothness`` map at the pixels under each stroke's points.

    Args:
        means_px: (P, 2) points (x, y) px; offsets: (N+1,) stroke offsets.
    """
    h, w = smoothness.shape
    means_px = np.asarray(means_px, dtype=np.float64).reshape(-1, 2)
    x = np.clip(np.floor(means_px[:, 0]), 0, w - 1).astype(np.int64)
    y = np.clip(np.floor(means_px[:, 1]), 0, h - 1).astype(np.int64)
    lengths = np.diff(np.asarray(offsets, dtype=np.int64))
    sums = np.bincount(point_stroke_of(offsets), weights=smoothness[y, x].astype(np.float64), minlength=len(lengths))
    return (sums / np.maximum(lengths, 1)).astype(np.float32)


def _per_stroke_mean(values: torch.Tensor, stroke: torch.Tensor, n: int,
                     mask: torch.Tensor | None = None) -> torch.Tensor:
    """(n,) mean of ``values`` grouped by ``stroke`` (long indices), over the entries where the
    float ``mask`` is 1 (all without one); 0 for strokes with none."""
    mask = torch.ones_like(values) if mask is None else mask
    sums = torch.zeros(n, device=values.device, dtype=values.dtype).index_add_(0, stroke, values * mask)
    counts = torch.zeros(n, device=values.device, dtype=values.dtype).index_add_(0, stroke, mask)
    return sums / counts.clamp(min=1.0)


def _kernel_sin2(params: StrokeParams, scales: torch.Tensor) -> torch.Tensor:
    """(P,) sin² of each kernel's long axis against the horizontal."""
    long_is_y = (scales[:, 1] > scales[:, 0])[params.point_stroke.long()]
    return torch.where(long_is_y, torch.cos(params.angles) ** 2, torch.sin(params.angles) ** 2)


def _chords(params: StrokeParams) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """((P−1, 2) px from each point to the next, (P−1,) stroke of the first point, (P−1,) float
    1 where both points lie in that stroke). Masks, not boolean indexing: no host sync, so the
    loss stays capturable in a CUDA graph."""
    means = params.means_px()
    stroke = params.point_stroke.long()
    return means[1:] - means[:-1], stroke[:-1], (stroke[1:] == stroke[:-1]).float()


def _sweep_shortfall(chords: torch.Tensor, chord_stroke: torch.Tensor, inside: torch.Tensor, short: torch.Tensor,
                     long: torch.Tensor, config: FitConfig) -> torch.Tensor:
    """(N,) how far each stroke falls short of a sweep: the squared relative shortfall of its
    extent (arc + 2σ_long) below ``sweep_ratio`` × its width 2σ_short, plus the mean squared
    relative shortfall of its gaps below ``init_spacing`` × σ_long (points that bunch up stack
    kernels on one spot: the spring energy would gather a sweep into a blob)."""
    gaps = torch.sqrt(chords.pow(2).sum(dim=1) + 1e-12)
    n = short.shape[0]
    arc = torch.zeros(n, device=gaps.device).index_add_(0, chord_stroke, inside * gaps)
    extent = torch.relu(1.0 - (arc + 2.0 * long) / (config.sweep_ratio * 2.0 * short)).pow(2)
    spacing = torch.relu(1.0 - gaps / (config.init_spacing * long[chord_stroke])).pow(2)
    return extent + _per_stroke_mean(spacing, chord_stroke, n, inside)


def background_loss(params: StrokeParams, weight: torch.Tensor, radius_px: float, config: FitConfig) -> torch.Tensor:
    """The broad-stroke prior L_scale (module docstring), a scalar.

    Args:
        weight: (N,) float prior weight per stroke on the device: the target's smoothness under
            background strokes, 0 for the others.
        radius_px: the target width σ_short at this fit's size (σ_long: ``sweep_aspect`` × it).
    """
    n = params.n_strokes
    scales = params.scales_px()
    short, long = scales.min(dim=1).values, scales.max(dim=1).values
    radius = torch.log(short / radius_px).pow(2) + torch.log(long / (config.sweep_aspect * radius_px)).pow(2)
    chords, chord_stroke, inside = _chords(params)
    chord_len2 = chords.pow(2).sum(dim=1) + 1e-12
    horizontal = (_per_stroke_mean(_kernel_sin2(params, scales), params.point_stroke.long(), n)
                  + _per_stroke_mean(chords[:, 1].pow(2) / chord_len2, chord_stroke, n, inside))
    per_stroke = config.background_radius_weight * radius + config.horizontal_weight * horizontal
    if config.curve_guidance:  # one-point strokes (ablation CG) have no curve to be long along
        per_stroke = per_stroke + config.sweep_weight * _sweep_shortfall(chords, chord_stroke, inside, short, long,
                                                                         config)
    return (weight * per_stroke).sum() / max(n, 1)
