"""The optimised stroke set: raw parameters, activations and per-stroke attributes.

Every kernel's σ is bounded by its parameterisation (``ScaleBounds``): no optimiser step can
make a kernel narrower than a sand trickle or more than ``max_aspect`` times longer than wide.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from sandwarp.stroke_geometry import point_stroke_of

ASPECT_MARGIN = 1e-3  # the log-aspect bound lies this far inside log(max_aspect): float32 never reaches it
FLOOR_MARGIN = 1.001  # the σ floor lies this factor above the trickle width, for the same reason
SIZE_LOG_MAX = math.log(1e6)  # λ is clamped here: σ stays finite in float32 for any raw value
# Where the activation flattens, a normalised optimiser (Adan) still steps the raw value by ~lr
# each iteration and it wanders off, to need hundreds of steps back: ``clamp_`` keeps it here.
RHO_MAX = 3.0  # |ρ| ≤ 3: tanh(3) = 0.995, within 0.7 % of the largest aspect
SIZE_BELOW_FLOOR = 4.0  # e^λ ≥ e^−4 · f: the kernel is within 2 % of the floor


@dataclass(frozen=True)
class ScaleBounds:
    """The set every kernel's (σ_x, σ_y) lies in, and the map from raw parameters onto it.

    Raw (ρ, λ) per stroke, any real values, give

        r = R·tanh(ρ),   g = f·e^{|r|/2} + e^λ,   σ_x = g·e^{r/2},   σ_y = g·e^{−r/2}

    with R = log(max_aspect) − ``ASPECT_MARGIN`` and f = floor_px · ``FLOOR_MARGIN``, so that
    σ_short = f + e^λ·e^{−|r|/2} > floor_px and σ_long/σ_short = e^{|r|} < max_aspect. Away from
    the floor λ ≈ log √(σ_x σ_y) and r = log(σ_x/σ_y): steps in (ρ, λ) move σ as steps in
    log σ did.

    Attributes:
        floor_px: the narrowest σ, px at this fit's size (a sand trickle's width).
        max_aspect: the largest σ_long/σ_short of one kernel.
    """

    floor_px: float
    max_aspect: float

    @property
    def log_aspect(self) -> float:
        """R, the bound on |log(σ_x/σ_y)|."""
        return math.log(self.max_aspect) - ASPECT_MARGIN

    @property
    def floor(self) -> float:
        """f, the σ_short that λ → −∞ reaches, px."""
        return self.floor_px * FLOOR_MARGIN

    def activate(self, raw: torch.Tensor) -> torch.Tensor:
        """(N, 2) raw (ρ, λ) → (N, 2) σ px, inside the bounds for every finite or infinite raw."""
        half = 0.5 * self.log_aspect * torch.tanh(raw[:, 0])
        g = self.floor * torch.exp(half.abs()) + torch.exp(raw[:, 1].clamp(max=SIZE_LOG_MAX))
        return torch.stack([g * torch.exp(half), g * torch.exp(-half)], dim=1)

    def clamp_(self, raw: torch.Tensor) -> None:
        """Clamp (N, 2) raw (ρ, λ) in place to where the activation still responds (no grad;
        device ops only, capturable in a CUDA graph); σ moves by under 1 %."""
        raw[:, 0].clamp_(-RHO_MAX, RHO_MAX)
        raw[:, 1].clamp_(math.log(self.floor) - SIZE_BELOW_FLOOR, SIZE_LOG_MAX)

    def project(self, sigma: np.ndarray) -> np.ndarray:
        """(N, 2) σ px → float64 σ inside the parameterised set; σ already inside is unchanged.

        Too elongated a kernel keeps its area σ_x·σ_y (the nearest point in log σ, so it keeps
        its sand) at the aspect that ρ = ±``RHO_MAX`` reaches; then an axis narrower than the
        σ that ``clamp_`` keeps λ to is raised to it.
        """
        sigma = np.maximum(np.asarray(sigma, dtype=np.float64).reshape(-1, 2), 1e-30)
        half = 0.5 * self.log_aspect * math.tanh(RHO_MAX)
        log = np.log(sigma)
        centre = log.mean(axis=1)
        d = np.clip(0.5 * (log[:, 0] - log[:, 1]), -half, half)
        out = np.exp(np.stack([centre + d, centre - d], axis=1))
        out = np.where(np.abs(log[:, :1] - log[:, 1:]) <= 2.0 * half, sigma, out)
        return np.maximum(out, self.floor * (1.0 + math.exp(-SIZE_BELOW_FLOOR)))

    def invert(self, sigma: np.ndarray) -> np.ndarray:
        """(N, 2) σ px → (N, 2) float64 raw (ρ, λ) whose activation is ``project(sigma)``."""
        s = self.project(sigma)
        r = np.log(s[:, 0] / s[:, 1])
        rho = np.arctanh(np.clip(r / self.log_aspect, -math.tanh(RHO_MAX), math.tanh(RHO_MAX)))
        lam = np.log(s.min(axis=1) - self.floor) + 0.5 * np.abs(r)
        return np.stack([rho, lam], axis=1)


@dataclass
class StrokeParams:
    """N strokes, P points, as optimised.

    Attributes:
        means: (P, 2) centres in units of ``unit_px`` (the image's long side), leaf tensor.
        angles: (P,) rad, leaf tensor.
        log_scales: (N, 2) raw scale parameters (ρ, λ) of ``bounds`` (ρ: aspect, λ: about
            log σ px), leaf tensor; ``scales_px()`` gives σ.
        opacity_logits: (N,) logit α, leaf tensor.
        offsets: (N+1,) int32 stroke offsets (on the device).
        point_stroke: (P,) int32 stroke of every point (on the device; ``create`` takes it from
            ``stroke_geometry.point_stroke_of``, the host strokes' map).
        background: (N,) bool, strokes of a background region (host); the broad-stroke prior
            applies to them as far as the target is smooth under them.
        region: (N,) int32 plan region of the stroke's seed, −1 = none (host).
        curve: (N,) int32 initial curve the stroke descends from (host; one-point strokes of
            the CG ablation share their curve's id).
        unit_px: pixels per position unit.
        bounds: the set σ lies in.
        kind: (N,) int8, 0 deposit, 1 wipe (host; default all deposits).
        kind_device: (N,) int32 ``kind`` on the device when any stroke is a wipe, else None (the
            splat's deposit-only path); derived.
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
    bounds: ScaleBounds
    kind: np.ndarray | None = None
    kind_device: torch.Tensor | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        n = self.n_strokes
        self.kind = np.zeros(n, dtype=np.int8) if self.kind is None else np.asarray(self.kind, dtype=np.int8)
        if self.kind.any():
            self.kind_device = torch.as_tensor(self.kind.astype(np.int32), device=self.offsets.device)

    @staticmethod
    def create(means: np.ndarray, angles: np.ndarray, scales: np.ndarray, opacity: np.ndarray,
               offsets: np.ndarray, background: np.ndarray, region: np.ndarray, curve: np.ndarray,
               unit_px: float, bounds: ScaleBounds, device: str, kind: np.ndarray | None = None) -> "StrokeParams":
        """Build leaf tensors on ``device`` from activated values: means px, angles rad, scales σ px
        (projected into ``bounds``), α."""
        f = lambda a: torch.tensor(np.asarray(a, dtype=np.float32), device=device, requires_grad=True)  # noqa: E731
        alpha = np.clip(np.asarray(opacity, dtype=np.float64), 1e-4, 1 - 1e-4)
        index = lambda a: torch.tensor(np.asarray(a, dtype=np.int32), device=device)  # noqa: E731
        return StrokeParams(
            means=f(np.asarray(means) / unit_px), angles=f(angles),
            log_scales=f(bounds.invert(scales)),
            opacity_logits=f(np.log(alpha / (1 - alpha))),
            offsets=index(offsets), point_stroke=index(point_stroke_of(offsets)),
            background=np.asarray(background, dtype=bool), region=np.asarray(region, dtype=np.int32),
            curve=np.asarray(curve, dtype=np.int32),
            unit_px=float(unit_px), bounds=bounds, kind=kind)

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
        """(N, 2) σ px along each stroke's kernel axes, inside ``bounds``."""
        return self.bounds.activate(self.log_scales)

    def opacity(self) -> torch.Tensor:
        return torch.sigmoid(self.opacity_logits)

    def host(self) -> dict[str, np.ndarray]:
        """Activated values on the host: means px, angles, scales px, opacity, offsets."""
        with torch.no_grad():
            return {"means": self.means_px().cpu().numpy(), "angles": self.angles.detach().cpu().numpy(),
                    "scales": self.scales_px().cpu().numpy(), "opacity": self.opacity().cpu().numpy(),
                    "offsets": self.offsets.cpu().numpy()}
