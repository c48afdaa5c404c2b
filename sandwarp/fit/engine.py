"""The optimisation loop: Adan + StepLR over curve-guided Gaussian strokes, with topology."""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from sandwarp.fit.adan import Adan, AdanConfig
from sandwarp.fit.config import FitConfig, TopologyConfig
from sandwarp.fit.graph import StepGraph
from sandwarp.fit.init import SeedRegion, init_strokes
from sandwarp.fit.losses import background_loss, geometry_loss, reconstruction_loss
from sandwarp.fit.params import StrokeParams
from sandwarp.fit.topology import HostStrokes, TopologyReport, apply_topology
from sandwarp.splat import PairCapacity, composite, composite_additive, point_strokes, splat_density

REFERENCE_SIZE = 512  # pixel thresholds and radii of the config refer to a fit of this long side

LR_MULTIPLIERS = {"means": "lr_means", "angles": "lr_angles", "log_scales": "lr_scales",
                  "opacity_logits": "lr_opacity"}


@dataclass
class FitStats:
    """Timings and counts gathered while fitting."""

    seconds_optimising: float = 0.0  # all steps, including warm-ups and captures
    seconds_capturing: float = 0.0  # CUDA-graph warm-up steps and captures (part of the above)
    seconds_topology: float = 0.0
    iterations_done: int = 0
    topology: TopologyReport = field(default_factory=TopologyReport)
    topology_passes: int = 0
    cuda_graph_captures: int = 0
    cuda_graph_error: str | None = None


class Fitter:
    """Fits strokes to a target image (H, W, 3) on one device.

    Args:
        target: (H, W, 3) float32 target colours in [0, 1].
        background, absorption: (3,) light-table and sand colours of the renderer.
        config: the fit's configuration.
        device: torch device string.
        regions: optional seed regions from a plan (None: uniform over the image).
    """

    def __init__(self, target: np.ndarray, background: np.ndarray, absorption: np.ndarray,
                 config: FitConfig, device: str, regions: list[SeedRegion] | None = None):
        self.config = config
        self.device = torch.device(device)
        self.height, self.width = target.shape[:2]
        self.target = torch.as_tensor(target, dtype=torch.float32, device=self.device)
        self.background_colour = torch.as_tensor(background, dtype=torch.float32, device=self.device)
        self.absorption = torch.as_tensor(absorption, dtype=torch.float32, device=self.device)
        self.capacity = PairCapacity()
        self.px_scale = max(self.height, self.width) / REFERENCE_SIZE
        self.iteration = 0
        self.stats = FitStats()
        rng = np.random.default_rng(config.seed)
        init = init_strokes(config, self.height, self.width, rng, regions)
        if self.device.type == "cpu":
            # Warp's CPU backend is single-threaded and the tensors are small: torch's thread pool
            # spinning beside it cost 5x per iteration on a busy 2-core machine (56 vs 312 ms)
            torch.set_num_threads(1)
        self._graph: StepGraph | None = None
        self._capture_stream: torch.cuda.Stream | None = None
        self._set_params(StrokeParams.create(**init, unit_px=max(self.height, self.width), device=device))
        step_size = max(1, int(config.lr_step_fraction * config.iterations))
        self.optimizer = Adan(self.params.leaves(),
                              {name: config.lr * getattr(config, attr) for name, attr in LR_MULTIPLIERS.items()},
                              AdanConfig(gamma=config.lr_gamma, step_size=step_size))

    def _set_params(self, params: StrokeParams) -> None:
        self.params = params
        self.background_mask = torch.as_tensor(params.background, dtype=torch.float32, device=self.device)
        self.capacity.check_now()
        self._graph = None  # shapes changed: capture again

    # -- rendering and loss -------------------------------------------------------------------
    def render(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(density (H, W), colour (H, W, 3)) of the current strokes, differentiable."""
        p = self.params
        density = splat_density(p.means_px(), p.angles, p.scales_px(), p.opacity(), p.offsets,
                                self.height, self.width, point_stroke=p.point_stroke, capacity=self.capacity)
        if self.config.additive:
            return density, composite_additive(density, self.background_colour)
        return density, composite(density, self.background_colour, self.absorption)

    def loss(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(total loss, reconstruction loss)."""
        _, image = self.render()
        rec = reconstruction_loss(image, self.target)
        total = rec
        if self.config.curve_guidance:
            total = total + geometry_loss(self.params, self.config)
        if self.params.background.any():
            total = total + background_loss(self.params, self.background_mask,
                                            self.config.background_radius_px * self.px_scale, self.config)
        return total, rec

    # -- optimisation -------------------------------------------------------------------------
    def _iterate(self) -> torch.Tensor:
        """Forward, backward, Adan + StepLR, angle wrap: the body of one iteration (capturable)."""
        leaves = self.params.leaves()
        for t in leaves.values():
            t.grad = None
        total, rec = self.loss()
        total.backward()
        self.optimizer.step(leaves)
        with torch.no_grad():  # keep angles in (−π, π] so float32 keeps its precision
            self.params.angles.copy_(torch.remainder(self.params.angles + math.pi, 2 * math.pi) - math.pi)
        return rec.detach()

    def step(self) -> torch.Tensor:
        """One iteration; returns the reconstruction loss (a device scalar, valid until the next step).

        On CUDA (with ``config.cuda_graph``) the iteration is captured once per stroke topology
        in a CUDA graph and replayed; the pair list's size is polled every
        ``capacity.check_every`` iterations, between replays.
        """
        t0 = time.perf_counter()
        if self.device.type == "cuda" and self.config.cuda_graph and self.stats.cuda_graph_error is None:
            rec = self._graph_step()
        else:
            rec = self._iterate()
        self.iteration += 1
        self.stats.iterations_done += 1
        self.stats.seconds_optimising += time.perf_counter() - t0
        return rec

    def _graph_step(self) -> torch.Tensor:
        if self._graph is None:
            t0 = time.perf_counter()
            if self._capture_stream is None:
                self._capture_stream = torch.cuda.Stream(self.device)
            rec = StepGraph.warm_up(self._iterate, self.capacity, self._capture_stream)  # this step
            try:
                self._graph = StepGraph.capture(self._iterate, self.capacity, self._capture_stream)
                self.stats.cuda_graph_captures += 1
            except RuntimeError as exc:  # keep fitting, eagerly, and say why in fit.json
                self.stats.cuda_graph_error = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                warnings.warn(f"CUDA graph capture failed, fitting without it: {self.stats.cuda_graph_error}")
            self.stats.seconds_capturing += time.perf_counter() - t0
            return rec
        rec = self._graph.replay()
        if self.iteration % self.capacity.check_every == 0 and self.capacity.poll(self.device):
            self._graph = None  # the pair list grew: capture again at the next step
        return rec

    def topology_due(self) -> bool:
        cfg = self.config.topology
        remaining = self.config.iterations - self.iteration
        return cfg.every > 0 and self.iteration % cfg.every == 0 and remaining > cfg.freeze_last

    def host_strokes(self) -> HostStrokes:
        h = self.params.host()
        return HostStrokes(h["means"], h["angles"], h["scales"], h["opacity"], h["offsets"],
                           self.params.background.copy(), self.params.region.copy(), self.params.curve.copy())

    def apply_topology(self) -> TopologyReport:
        """One topology pass; optimiser moments follow their points and strokes."""
        t0 = time.perf_counter()
        cfg = self.config.topology
        phase_end = self.config.iterations - cfg.freeze_last
        late = self.iteration > phase_end * 2 / 3
        s, point_src, stroke_src, report = apply_topology(self.host_strokes(), scaled_topology(cfg, self.px_scale), late)
        if s.n_strokes == 0:  # a pass that would remove every stroke is skipped
            return report
        old = self.params.leaves()
        new = StrokeParams.create(s.means, s.angles, s.scales, s.opacity, s.offsets, s.background,
                                  s.region, s.curve, self.params.unit_px, str(self.device))
        for name in old:
            self.optimizer.remap(name, point_src if name in ("means", "angles") else stroke_src)
        self._set_params(new)
        self.stats.topology.add(report)
        self.stats.topology_passes += 1
        self.stats.seconds_topology += time.perf_counter() - t0
        return report

    # -- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict:
        p = self.params
        return {"iteration": self.iteration, "config": self.config.to_dict(),
                "leaves": {k: v.detach().cpu() for k, v in p.leaves().items()},
                "offsets": p.offsets.cpu(), "background": p.background, "region": p.region,
                "curve": p.curve,
                "unit_px": p.unit_px,
                "optimizer": self.optimizer.state_dict(), "capacity": self.capacity.capacity}

    def load_state_dict(self, state: dict) -> None:
        leaves = state["leaves"]
        offsets = state["offsets"].to(self.device)
        params = StrokeParams(**{k: v.to(self.device).requires_grad_() for k, v in leaves.items()},
                              offsets=offsets, point_stroke=point_strokes(offsets, leaves["means"].shape[0]),
                              background=np.asarray(state["background"]), region=np.asarray(state["region"]),
                              curve=np.asarray(state["curve"]),
                              unit_px=float(state["unit_px"]))
        self.optimizer.load_state_dict(state["optimizer"])
        self.capacity.capacity = int(state["capacity"])
        self.iteration = int(state["iteration"])
        self._set_params(params)


def scaled_topology(cfg: TopologyConfig, px_scale: float) -> TopologyConfig:
    """The topology thresholds in pixels of a fit ``px_scale`` times the reference size."""
    return replace(cfg, point_merge_px=cfg.point_merge_px * px_scale,
                   merge_endpoint_px=cfg.merge_endpoint_px * px_scale,
                   prune_radius_px=cfg.prune_radius_px * px_scale)
