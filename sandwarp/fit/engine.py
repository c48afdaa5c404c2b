"""The optimisation loop: Adan + StepLR over curve-guided Gaussian strokes, with topology.

Strokes are deposits and wipes (``sandwarp.fit.wipes``): ``config.strokes`` curves in all, of
which the wipe budget are wipes, and ``strokes × points`` kernels in all, as without wipes. A
wipe is seeded as long as its mark (a dot: one kernel); the kernels it does not take lengthen
the deposits' initial curves (``deposit_points``). Reseeding refills the wipes' kernels where
taking sand away lowers the error, and the rest of the budget, with what the wipes cannot use,
with deposits where adding sand does.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
import torch
from scipy.ndimage import gaussian_filter

from sandwarp.colour import composite, composite_additive
from sandwarp.composite_loss import composite_losses
from sandwarp.fit.adan import Adan, AdanConfig
from sandwarp.fit.config import FitConfig, TopologyConfig
from sandwarp.fit.graph import StepGraph
from sandwarp.fit.init import SeedRegion, base_sigma, edge_tangents, init_strokes, sample_seeds, straight_curves
from sandwarp.fit.losses import (detail_smoothness, reconstruction_loss, stroke_regularizers,
                                 stroke_smoothness)
from sandwarp.fit.params import ScaleBounds, StrokeParams
from sandwarp.fit.topology import HostStrokes, TopologyReport, append_strokes, apply_topology
from sandwarp.fit.wipes import WipeMarks, add_wipes, deposit_points, find_marks, near_marks, share_regions
from sandwarp.splat import PairCapacity, point_strokes, splat_density
from sandwarp.stroke_geometry import offsets_from_counts
from sandwarp.strokes import DEPOSIT, WIPE

REFERENCE_SIZE = 512  # pixel thresholds and radii of the config refer to a fit of this long side
RESEED_OPACITY = 0.05  # α of a reseeded stroke: faint at first, so that a pass does not set the fit back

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
        regions: optional seed regions of the deposits from a plan; counts summing to more than
            ``strokes`` minus the wipe budget are scaled down to it (None: that many uniformly
            over the image).
        marks: the target's light marks and wipe seeds (None: ``find_marks`` of the target).
    """

    def __init__(self, target: np.ndarray, background: np.ndarray, absorption: np.ndarray,
                 config: FitConfig, device: str, regions: list[SeedRegion] | None = None,
                 marks: WipeMarks | None = None):
        self.config = config
        self.device = torch.device(device)
        self.height, self.width = target.shape[:2]
        self.target = torch.as_tensor(target, dtype=torch.float32, device=self.device)
        self.background_colour = torch.as_tensor(background, dtype=torch.float32, device=self.device)
        self.absorption = torch.as_tensor(absorption, dtype=torch.float32, device=self.device)
        self.colours = (tuple(float(x) for x in background), tuple(float(x) for x in absorption))  # launch constants
        self.full_additive = 1.0 / max(min(float(x) for x in background), 1e-6)
        self.capacity = PairCapacity()
        self.px_scale = max(self.height, self.width) / REFERENCE_SIZE
        self.iteration = 0
        self.stats = FitStats()
        self.scale_bounds = ScaleBounds(config.trickle_px * self.px_scale, config.max_aspect)
        self.smoothness = detail_smoothness(target, config.background_radius_px * self.px_scale,
                                            config.prior_detail_px * self.px_scale, config.prior_tolerance)
        self.sigma0 = base_sigma(config, self.height, self.width)
        self.tangents = edge_tangents(target, self.sigma0)
        self.region_map, self.background_map = region_maps(regions, self.height, self.width)
        self.marks = marks if marks is not None else find_marks(config, target, background, absorption)
        self.wipe_region = near_marks(self.marks, config.wipe_mark_radius * self.sigma0)
        n_deposits = config.strokes - self.marks.budget
        regions = share_regions(regions, n_deposits) if regions is not None else \
            [SeedRegion(np.ones((self.height, self.width), dtype=bool), n_deposits)]
        rng = np.random.default_rng(config.seed)
        points, extra = deposit_points(config, self.marks, self.height, self.width)
        # the deposits' curves, σ tiling their own kernels (``base_sigma`` of their count)
        deposits = replace(config, strokes=n_deposits, wipes=0, points=points)
        init = init_strokes(deposits, self.height, self.width, rng, regions, self.smoothness, extra)
        init = add_wipes(init, self.marks, config, self.height, self.width, self.region_map)
        self.kernel_budget = config.strokes * config.points  # reseeding refills the kernels up to this
        self.wipe_kernel_budget = int(np.diff(init["offsets"])[init["kind"] == WIPE].sum())  # the wipes' share
        if self.device.type == "cpu":
            # Warp's CPU backend is single-threaded and the tensors are small: torch's thread pool
            # spinning beside it cost 5x per iteration on a busy 2-core machine (56 vs 312 ms)
            torch.set_num_threads(1)
        self._graph: StepGraph | None = None
        self._capture_stream: torch.cuda.Stream | None = None
        self._set_params(StrokeParams.create(**init, unit_px=max(self.height, self.width), bounds=self.scale_bounds,
                                             device=device))
        step_size = max(1, int(config.lr_step_fraction * config.iterations))
        self.optimizer = Adan(self.params.leaves(),
                              {name: config.lr * getattr(config, attr) for name, attr in LR_MULTIPLIERS.items()},
                              AdanConfig(gamma=config.lr_gamma, step_size=step_size))

    def _set_params(self, params: StrokeParams, prior_weight: np.ndarray | None = None) -> None:
        """Take ``params``; ``prior_weight`` (N,) is the broad-stroke prior's weight per stroke
        (None: the smoothness of the target under each background stroke's points now)."""
        self.params = params
        if prior_weight is None:
            prior_weight = self._prior_weight(params)
        self.prior_weight = torch.as_tensor(prior_weight, dtype=torch.float32, device=self.device)
        self.capacity.check_now()
        self._graph = None  # shapes changed: capture again

    def _prior_weight(self, params: StrokeParams) -> np.ndarray:
        """(N,) float32: mean target smoothness under each background stroke, 0 for the others."""
        h = params.host()
        return stroke_smoothness(self.smoothness, h["means"], h["offsets"]) * params.background

    # -- rendering and loss -------------------------------------------------------------------
    def density(self) -> torch.Tensor:
        """(H, W) sand density of the current strokes, differentiable."""
        p = self.params
        return splat_density(p.means_px(), p.angles, p.scales_px(), p.opacity(), p.offsets,
                             self.height, self.width, point_stroke=p.point_stroke, capacity=self.capacity,
                             kind=p.kind_device)

    def render(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(density (H, W), colour (H, W, 3)) of the current strokes, differentiable."""
        density = self.density()
        if self.config.additive:
            return density, composite_additive(density, self.background_colour)
        return density, composite(density, self.background_colour, self.absorption)

    def loss(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(total loss, reconstruction loss): the reconstruction loss is the data term of the
        rendering alone, L_rec + λ_x L_excess (the squared error and the excess sand). The
        subtractive composite, its squared error and the excess are one Warp launch
        (``composite_losses``); the additive ablation composites in torch (its sand is full where
        every channel reaches 1, S = max_c 1/k_c)."""
        if self.config.additive:
            density, image = self.render()
            mse = reconstruction_loss(image, self.target)
            excess = torch.relu(density - self.full_additive).pow(2).mean()
        else:
            mse, excess = composite_losses(self.density(), self.target, *self.colours)
        rec = mse + self.config.excess_weight * excess
        total = rec + stroke_regularizers(self.params, self.config, self.prior_weight,
                                          self.config.background_radius_px * self.px_scale)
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
            self.params.bounds.clamp_(self.params.log_scales)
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
                           self.params.background.copy(), self.params.region.copy(), self.params.curve.copy(),
                           self.params.kind.copy())

    def apply_topology(self) -> TopologyReport:
        """One topology pass (prune, merge, split, then reseed up to the kernel budget);
        optimiser moments follow their points and strokes, reseeded ones start at zero."""
        t0 = time.perf_counter()
        cfg = self.config.topology
        phase_end = self.config.iterations - cfg.freeze_last
        late = self.iteration > phase_end * 2 / 3
        needs = self.density_needs() if cfg.reseed else None  # of the rendering now: pruned strokes are faint
        s, point_src, stroke_src, report = apply_topology(self.host_strokes(), scaled_topology(cfg, self.px_scale), late)
        if needs is not None:
            s, new_points, new_strokes = self._reseed(s, *needs)
            point_src, stroke_src = _follow(point_src, new_points), _follow(stroke_src, new_strokes)
            report.reseeded = int(np.count_nonzero(new_strokes < 0))
        if s.n_strokes == 0:  # a pass that would remove every stroke is skipped
            return report
        old = self.params.leaves()
        new = StrokeParams.create(s.means, s.angles, s.scales, s.opacity, s.offsets, s.background,
                                  s.region, s.curve, self.params.unit_px, self.scale_bounds, str(self.device),
                                  kind=s.kind)
        for name in old:
            self.optimizer.remap(name, point_src if name in ("means", "angles") else stroke_src)
        self._set_params(new)
        self.stats.topology.add(report)
        self.stats.topology_passes += 1
        self.stats.seconds_topology += time.perf_counter() - t0
        return report

    def density_needs(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(H, W) float32 maps ≥ 0 of the rendering now, smoothed at the initial kernels' σ: how
        much more sand would lower the reconstruction error at each pixel (−∂L_rec/∂S where
        negative, else 0), and, with a wipe budget, how much less sand would, where there is sand
        to take and near the light marks (∂L_rec/∂S where positive and S > 0; None without)."""
        density, image = self.render()
        (grad,) = torch.autograd.grad(reconstruction_loss(image, self.target), density)
        need = gaussian_filter(torch.relu(-grad).detach().cpu().numpy(), self.sigma0)
        if not self.wipe_kernel_budget:
            return need, None
        excess = (torch.relu(grad) * (density > 0)).detach().cpu().numpy()
        return need, gaussian_filter(excess, self.sigma0) * self.wipe_region

    def _reseed(self, s: HostStrokes, need: np.ndarray,
                excess: np.ndarray | None = None) -> tuple[HostStrokes, np.ndarray, np.ndarray]:
        """``s`` plus short curves: wipes seeded ∝ ``excess`` up to the wipes' kernel share, then
        deposits ∝ ``need`` up to the budget ``strokes × points`` (maps of ``density_needs``);
        (strokes, point_src, stroke_src) of the append (−1 = new)."""
        cfg = self.config
        k = max(2, round(cfg.topology.reseed_fraction * cfg.points)) if cfg.points > 1 else 1
        first = int(s.curve.max(initial=-1)) + 1
        new = self._detail_strokes(np.zeros((0, 2)), k, first)
        if excess is not None:
            wipe_kernels = int(s.counts[s.kind == WIPE].sum())
            free = min(self.wipe_kernel_budget - wipe_kernels, self.kernel_budget - len(s.means))
            rng = np.random.default_rng([cfg.seed, self.iteration, WIPE])
            new = self._detail_strokes(sample_seeds(excess, max(0, free) // k, rng), k, first, WIPE)
        rng = np.random.default_rng([cfg.seed, self.iteration])  # the same pass of a resumed fit seeds the same
        seeds = sample_seeds(need, max(0, self.kernel_budget - len(s.means) - len(new.means)) // k, rng)
        deposits = self._detail_strokes(seeds, k, int(new.curve.max(initial=first - 1)) + 1)
        return append_strokes(s, append_strokes(deposits, new)[0])

    def _detail_strokes(self, seeds: np.ndarray, k: int, first_curve: int, kind: int = DEPOSIT) -> HostStrokes:
        """New strokes of ``kind``: a straight curve of ``k`` points through each seed (n, 2) px
        along the local edge, kernels σ0 along it and σ0/2 across, region and background flag of
        the seed's pixel (a wipe: never background), curve ids from ``first_curve`` (one-point
        strokes without curve guidance)."""
        n = len(seeds)
        col = np.clip(seeds[:, 0].astype(np.int64), 0, self.width - 1)
        row = np.clip(seeds[:, 1].astype(np.int64), 0, self.height - 1)
        phi = self.tangents[row, col].astype(np.float64)
        means = straight_curves(seeds, phi, np.full(n, self.config.init_spacing * self.sigma0 * (k - 1)), k)
        means = np.clip(means.reshape(-1, 2), [0.0, 0.0], [self.width, self.height])
        per_curve = {"scales": np.tile([self.sigma0, 0.5 * self.sigma0], (n, 1)),
                     "opacity": np.full(n, RESEED_OPACITY),
                     "background": self.background_map[row, col] & (kind == DEPOSIT),
                     "region": self.region_map[row, col], "curve": first_curve + np.arange(n, dtype=np.int32)}
        per_stroke = k if not self.config.curve_guidance else 1  # CG: every kernel its own stroke
        per_curve = {key: np.repeat(v, per_stroke, axis=0) for key, v in per_curve.items()}
        lengths = np.full(n * per_stroke, k // per_stroke)
        return HostStrokes(means.astype(np.float32), np.repeat(phi, k).astype(np.float32),
                           per_curve["scales"].astype(np.float32), per_curve["opacity"].astype(np.float32),
                           offsets_from_counts(lengths),
                           per_curve["background"].astype(bool), per_curve["region"].astype(np.int32),
                           per_curve["curve"].astype(np.int32), np.full(n * per_stroke, kind, dtype=np.int8))

    # -- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything to continue this fit exactly, as tensors, numbers, strings, lists and dicts
        only (so that it loads with ``torch.load(weights_only=True)``)."""
        p = self.params
        return {"iteration": self.iteration, "config": self.config.to_dict(),
                "leaves": {k: v.detach().cpu() for k, v in p.leaves().items()},
                "offsets": p.offsets.cpu(), "background": torch.as_tensor(p.background),
                "region": torch.as_tensor(p.region), "curve": torch.as_tensor(p.curve),
                "kind": torch.as_tensor(p.kind),
                "prior_weight": self.prior_weight.cpu(), "unit_px": p.unit_px,
                "optimizer": self.optimizer.state_dict(), "capacity": self.capacity.capacity}

    def load_state_dict(self, state: dict) -> None:
        leaves = state["leaves"]
        offsets = state["offsets"].to(self.device)
        params = StrokeParams(**{k: v.to(self.device).requires_grad_() for k, v in leaves.items()},
                              offsets=offsets, point_stroke=point_strokes(offsets, leaves["means"].shape[0]),
                              background=state["background"].numpy().astype(bool),
                              region=state["region"].numpy().astype(np.int32),
                              curve=state["curve"].numpy().astype(np.int32),
                              unit_px=float(state["unit_px"]), bounds=self.scale_bounds,
                              kind=state["kind"].numpy() if "kind" in state else None)
        self.optimizer.load_state_dict(state["optimizer"])
        self.capacity.capacity = int(state["capacity"])
        self.iteration = int(state["iteration"])
        self._set_params(params, state["prior_weight"].numpy())


def _follow(src: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Source rows after a further remap: ``src[rows]``, with −1 (a new row) kept."""
    out = np.full(len(rows), -1, dtype=np.int64)
    out[rows >= 0] = src[rows[rows >= 0]]
    return out


def region_maps(regions: list[SeedRegion] | None, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """((H, W) int32 region id, −1 outside every region; (H, W) bool background flag) of the seed regions."""
    region = np.full((height, width), -1, dtype=np.int32)
    background = np.zeros((height, width), dtype=bool)
    for reg in regions or []:
        region[reg.mask] = reg.region
        background[reg.mask] = reg.background
    return region, background


def scaled_topology(cfg: TopologyConfig, px_scale: float) -> TopologyConfig:
    """The topology thresholds in pixels of a fit ``px_scale`` times the reference size."""
    return replace(cfg, point_merge_px=cfg.point_merge_px * px_scale,
                   merge_endpoint_px=cfg.merge_endpoint_px * px_scale,
                   prune_radius_px=cfg.prune_radius_px * px_scale)
