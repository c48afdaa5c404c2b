"""The optimised stroke set: raw parameters, activations and per-stroke attributes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from sandwarp.splat import point_strokes


@dataclass
class StrokeParams:
    """N strokes, P points, as optimised.

    Attributes:
        means: (P, 2) centres in units of ``unit_px`` (the image's long side), leaf tensor.
        angles: (P,) rad, leaf tensor.
        log_scales: (N, 2) log σ in px, leaf tensor.
        opacity_logits: (N,) logit α, leaf tensor.
        offsets: (N+1,) int32 stroke offsets (on the device).
        point_stroke: (P,) int32 stroke of every point (on the device).
        background: (N,) bool, strokes under the background region terms (host).
        region: (N,) int32 plan region of the stroke's seed, −1 = none (host).
        curve: (N,) int32 initial curve the stroke descends from (host; one-point strokes of
            the CG ablation share their curve's id).
        unit_px: pixels per position unit.
    """

    means: torch.Tensor
    angles: torch.Tensor
    log_scales: torch.Tensor
    opacity_logits: torch.Tensor
    offsets: torch.Tensor
    point_stroke: torch.Tensor
    background: np.ndarray
    region: np.ndarray
    curve: np.ndarray
    unit_px: float

    @staticmethod
    def create(means: np.ndarray, angles: np.ndarray, scales: np.ndarray, opacity: np.ndarray,
               offsets: np.ndarray, background: np.ndarray, region: np.ndarray, curve: np.ndarray,
               unit_px: float,
               device: str) -> "StrokeParams":
        """Build leaf tensors on ``device`` from activated values: means px, angles rad, scales σ px, α."""
        f = lambda a: torch.tensor(np.asarray(a, dtype=np.float32), device=device, requires_grad=True)  # noqa: E731
        alpha = np.clip(np.asarray(opacity, dtype=np.float64), 1e-4, 1 - 1e-4)
        offs = torch.tensor(np.asarray(offsets, dtype=np.int32), device=device)
        return StrokeParams(
            means=f(np.asarray(means) / unit_px), angles=f(angles),
            log_scales=f(np.log(np.maximum(scales, 1e-3))),
            opacity_logits=f(np.log(alpha / (1 - alpha))),
            offsets=offs, point_stroke=point_strokes(offs, int(np.asarray(means).shape[0])),
            background=np.asarray(background, dtype=bool), region=np.asarray(region, dtype=np.int32),
            curve=np.asarray(curve, dtype=np.int32),
            unit_px=float(unit_px))

    @property
    def n_strokes(self) -> int:
        return int(self.offsets.shape[0] - 1)

    @property
    def n_points(self) -> int:
        return int(self.means.shape[0])

    def leaves(self) -> dict[str, torch.Tensor]:
        return {"means": self.means, "angles": self.angles, "log_scales": self.log_scales,
                "opacity_logits": self.opacity_logits}

    def means_px(self) -> torch.Tensor:
        return self.means * self.unit_px

    def scales_px(self) -> torch.Tensor:
        return torch.exp(self.log_scales)

    def opacity(self) -> torch.Tensor:
        return torch.sigmoid(self.opacity_logits)

    def host(self) -> dict[str, np.ndarray]:
        """Activated values on the host: means px, angles, scales px, opacity, offsets."""
        with torch.no_grad():
            return {"means": self.means_px().cpu().numpy(), "angles": self.angles.detach().cpu().numpy(),
                    "scales": self.scales_px().cpu().numpy(), "opacity": self.opacity().cpu().numpy(),
                    "offsets": self.offsets.cpu().numpy()}
