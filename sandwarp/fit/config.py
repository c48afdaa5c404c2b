"""Fit configuration and the two presets (DESIGN.md, Command line)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace


@dataclass(frozen=True)
class TopologyConfig:
    """Dynamic topology (METHOD §5), applied every ``every`` iterations until ``freeze_last`` remain.

    Attributes:
        every: iterations between topology passes.
        freeze_last: no topology in the last this many iterations (the paper: 1,000).
        point_merge_px: adjacent points of a stroke closer than this merge (paper: 0.1 px).
        merge_endpoint_px: strokes whose endpoints are this close may merge (paper: 5 px).
        merge_scale_ratio: …if their scales agree within this ratio per axis,
        merge_opacity_diff: …their opacities within this difference,
        merge_cos: …and their end tangents point on with at least this cosine.
        merge_max_points: a merged stroke has at most this many points.
        split_factor: a stroke splits where adjacent points are farther apart than
            ``split_factor`` × σ_long (the long axis; paper: spacing above the long axis, 2σ).
        prune_opacity: strokes with α below this are removed (paper: 0.01) …
        prune_radius_px: …and strokes whose cut-off radius (3σ_long) is below this (paper: 3 px).
        late_prune_factor: in the last third of the topology phase, the opacity threshold is
            multiplied by this ("more pruning late").
        merge, split: switches for the ablations (SM, SS).
    """

    every: int = 100
    freeze_last: int = 1000
    point_merge_px: float = 0.1
    merge_endpoint_px: float = 5.0
    merge_scale_ratio: float = 1.3
    merge_opacity_diff: float = 0.15
    merge_cos: float = 0.7
    merge_max_points: int = 40
    split_factor: float = 2.0
    prune_opacity: float = 0.01
    prune_radius_px: float = 3.0
    late_prune_factor: float = 2.0
    merge: bool = True
    split: bool = True


@dataclass(frozen=True)
class FitConfig:
    """Everything that decides a fit (recorded in fit.json and strokes.npz ``meta``).

    Pixel lengths (radii, σ, topology thresholds) are the paper's, for a 512-px fit; a fit of
    another size scales them by size/512 so that presets behave alike at every resolution.

    Attributes:
        size: long side of the fit in pixels (the image is resized to it).
        strokes, points: initial curves and Gaussian points per curve.
        iterations: optimisation steps.
        lr: Adan base learning rate (paper: 0.005); per-parameter multipliers below.
        lr_means, lr_angles, lr_scales, lr_opacity: multipliers of ``lr`` for kernel centres
            (in units of the image's long side), angles (rad), log σ and opacity logits.
        lr_step_fraction, lr_gamma: StepLR decays the rate by ``lr_gamma`` every
            ``lr_step_fraction`` × iterations.
        spring_weight, smooth_weight: λ of the spring and smoothness energies (paper: 0.01, 0.3).
            Energies are summed over each stroke's terms and over strokes, with positions in
            units of the image's long side; the reconstruction term is the mean squared error
            over pixels and channels. Both are therefore resolution-independent.
        background_radius_px, background_radius_weight: background strokes are pulled toward
            σ = 15 px with weight 0.1 on (log σ/15)², averaged over strokes (paper).
        horizontal_weight: background kernels toward horizontal, weight 1.0 on sin²θ (paper).
        init_coverage: initial σ of every kernel as a multiple of sqrt(image area / kernels)
            (so the initial kernels tile the canvas at any size and count); init_opacity: initial α;
        init_spacing: initial distance between neighbouring points of a curve, in σ.
        curve_guidance: False = ablation CG: every kernel its own one-point stroke, no spring or
            smoothness.
        additive: True = ablation SR: additive light on a dark canvas instead of absorption.
        topology: see TopologyConfig.
        checkpoint_every: iterations between checkpoints.
        cuda_graph: on CUDA, capture an iteration in a CUDA graph (once per stroke topology and
            pair-list size) and replay it: an eager iteration is bound by host and launch
            overhead. Experimental, so off by default: a whole paper fit replayed from graphs
            once failed with an illegal address, and the fix (only the pair slots binning wrote
            are read) is not yet confirmed on a GPU. Ignored on the CPU. An execution choice,
            not part of the fit: results agree with eager ones to float rounding, and
            ``--resume`` may change it.
        seed: random seed of the initialisation.
    """

    size: int = 512
    strokes: int = 700
    points: int = 20
    iterations: int = 10_000
    lr: float = 0.005
    lr_means: float = 1.0
    lr_angles: float = 4.0
    lr_scales: float = 2.0
    lr_opacity: float = 4.0
    lr_step_fraction: float = 0.3
    lr_gamma: float = 0.5
    spring_weight: float = 0.01
    smooth_weight: float = 0.3
    background_radius_px: float = 15.0
    background_radius_weight: float = 0.1
    horizontal_weight: float = 1.0
    init_coverage: float = 0.6
    init_opacity: float = 0.15
    init_spacing: float = 0.8
    curve_guidance: bool = True
    additive: bool = False
    topology: TopologyConfig = field(default_factory=TopologyConfig)
    checkpoint_every: int = 500
    cuda_graph: bool = False
    seed: int = 0

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> "FitConfig":
        d = dict(d)
        d["topology"] = TopologyConfig(**d.get("topology", {}))
        return FitConfig(**d)


PRESETS: dict[str, FitConfig] = {
    # The paper's setting: 700 curves × 20 points, 10,000 iterations, Adan lr 0.005 + StepLR.
    "paper": FitConfig(),
    # Small enough to finish in minutes on a laptop CPU.
    "preview": FitConfig(size=256, strokes=400, points=12, iterations=1200,
                         topology=TopologyConfig(every=60, freeze_last=200),
                         checkpoint_every=200),
}


def preset_config(name: str, **overrides) -> FitConfig:
    """The named preset with fields replaced by the non-None ``overrides``."""
    base = PRESETS[name]
    return replace(base, **{k: v for k, v in overrides.items() if v is not None})
