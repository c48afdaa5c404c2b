"""The fit's loss: L = L_rec + λ_g L_geom + λ_s L_scale (METHOD §3), with its normalisation.

- L_rec: mean squared error over pixels and channels (colours in [0, 1]).
- L_geom: Σ_strokes λ_spring·spring_i + λ_smooth·smooth_i, positions in units of the image's
  long side, so the balance with L_rec does not depend on resolution.
- L_scale: background strokes only, averaged over all strokes:
  λ_radius (log σ/σ_bg)² summed over both axes, plus λ_horizontal sin²(long-axis angle)
  averaged over the stroke's kernels.
"""

from __future__ import annotations

import torch

from sandwarp.fit.config import FitConfig
from sandwarp.fit.params import StrokeParams
from sandwarp.regularizers import stroke_energies


def reconstruction_loss(image: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return torch.mean((image - target) ** 2)


def geometry_loss(params: StrokeParams, config: FitConfig) -> torch.Tensor:
    spring, smooth = stroke_energies(params.means, params.offsets, params.point_stroke)
    return config.spring_weight * spring.sum() + config.smooth_weight * smooth.sum()


def background_loss(params: StrokeParams, background: torch.Tensor, radius_px: float,
                    config: FitConfig) -> torch.Tensor:
    """``background``: (N,) float 0/1 mask of the strokes under the background terms (on the device);
    ``radius_px``: their target σ at this fit's size."""
    n = max(params.n_strokes, 1)
    radius = torch.log(params.scales_px() / radius_px).pow(2).sum(1)
    long_is_y = (params.log_scales[:, 1] > params.log_scales[:, 0])[params.point_stroke.long()]
    sin2 = torch.where(long_is_y, torch.cos(params.angles) ** 2, torch.sin(params.angles) ** 2)
    per_stroke_sin2 = torch.zeros(params.n_strokes, device=sin2.device).index_add_(
        0, params.point_stroke.long(), sin2)
    lengths = (params.offsets[1:] - params.offsets[:-1]).float()
    per_stroke = config.background_radius_weight * radius + config.horizontal_weight * per_stroke_sin2 / lengths
    return (background * per_stroke).sum() / n
