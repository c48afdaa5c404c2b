"""Fit configuration and the two presets (README, ``sandwarp fit``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

from sandwarp.errors import SandwarpError


@dataclass(frozen=True)
class TopologyConfig:
    """Dynamic topology (``sandwarp.fit.topology``), applied every ``every`` iterations until ``freeze_last`` remain.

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
        reseed: every pass tops the kernels up to the budget ``strokes × points`` (kernels freed
            by pruning and point merging, or saved by sweeps' fewer points) with short curves
            where adding sand lowers the error most, along the local edge, starting faint: the
            kernel budget is spent where the error is.
        reseed_fraction: a reseeded curve has this fraction of the initial curves' points.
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
    reseed: bool = True
    reseed_fraction: float = 0.5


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
            (in units of the image's long side), angles (rad), the raw scale parameters (ρ, λ) of
            ``ScaleBounds`` (λ ≈ log σ, ρ ≈ log aspect / log 4: one step moves σ about as a
            step in log σ did) and opacity logits.
        lr_step_fraction, lr_gamma: StepLR decays the rate by ``lr_gamma`` every
            ``lr_step_fraction`` × iterations.
        spring_weight, smooth_weight: λ of the spring and smoothness energies (paper: 0.01, 0.3).
            Energies are summed over each stroke's terms and over strokes, with positions in
            units of the image's long side; the reconstruction term is the mean squared error
            over pixels and channels. Both are therefore resolution-independent.
        excess_weight: λ of the excess-sand term λ · mean_p max(S_p − s_full, 0)², s_full the
            density from which every channel is black (max_c b_c / c_c): sand beyond it changes no
            colour, so the squared error has no gradient there and overlapping kernels pile up
            unchecked (without the term, a 128-px preview fit of the ``starfield`` scene left 42 %
            of its pixels at a mean S of 2.8, with 64 % of its error there), and a wipe over such
            sand cannot reach the table. The term keeps the sand where the colour still answers.
        trickle_px: the narrowest σ of any kernel, px at 512 px: sand runs from the funnel or the
            fingers in a trickle about this wide, so nothing finer can be laid. Bounded by the
            parameterisation (``ScaleBounds``), not by a penalty.
        max_aspect: the largest σ_long/σ_short of one kernel (dimensionless): a single pour of
            sand is at most about this elongated; a longer line comes from its stroke's curve.
        background_radius_px, background_radius_weight: the broad-stroke prior's radius term:
            a background stroke's width σ_short is pulled toward 15 px and its kernels' length
            σ_long toward ``sweep_aspect`` × 15 px, weight 0.1 on each (log σ/σ_target)²,
            averaged over strokes (the paper's term, on a kernel elongated along its curve).
        sweep_aspect: σ_long/σ_short of a background kernel under the prior (dimensionless):
            sweeps are bands of kernels lying along the curve, so that neighbouring points
            overlap (the stroke stays one stroke) and no single kernel needs to be long.
        horizontal_weight: background kernels' long axes and their curves' chords toward
            horizontal, weight 1.0 on sin²θ (paper), each averaged over the stroke.
        sweep_weight, sweep_ratio: background strokes keep at least ``sweep_ratio`` times their
            width in length (arc + 2σ_long ≥ sweep_ratio · 2σ_short) and their points at least
            ``init_spacing`` σ_long apart: weight on each squared relative shortfall, so the
            spring energy cannot gather a sweep into a blob of stacked kernels.
        prior_detail_px: σ, px at 512 px, of the window over which the target's detail is
            averaged to decide where the broad-stroke prior applies.
        prior_tolerance: the local detail (mean squared difference between the target and its
            blur at ``background_radius_px``, colours in [0, 1]) at which the prior's weight has
            fallen to 1/e: weight = exp(−detail / tolerance), 1 on a smooth backdrop, → 0 where
            a broad stroke would blur detail (an object in the back). 3e-4 is the squared error
            of a 35-dB fit: where blurring would lose more than that, the prior mostly yields,
            so the plan-aware fit stays about as close to the target as one without a plan
            (preview preset on skimage photographs; 1e-3 cost 0.8 dB on coffee).
        init_coverage: initial σ of every kernel as a multiple of sqrt(image area / kernels)
            (so the initial kernels tile the canvas at any size and count); init_opacity: initial α;
        init_spacing: initial distance between neighbouring points of a curve, in σ.
        curve_guidance: False = ablation CG: every kernel its own one-point stroke, no spring or
            smoothness.
        wipes: the number of wipe strokes (their kernels remove the sand of the deposits,
            S = max(D − W, 0)); they come out of ``strokes``, which counts both kinds. None: chosen
            from the image, one per curve-sized cell holding light marks inside dark areas, at most
            ``wipe_max_fraction`` of the strokes, 0 without marks (``sandwarp.fit.wipes``); 0: a
            deposit-only fit (the w/o wipe ablation). A wipe has a deposit's parameters and
            regularizers, never the broad-stroke prior, and merges only with wipes.
        wipe_max_fraction: the automatic budget's cap, as a fraction of ``strokes``.
        wipe_mark_radius: a light mark is lighter than the densest sand within this many σ0 (the
            initial kernels' σ) of it: the closing radius of the mark depth.
        wipe_mark_depth: …by at least this fraction of the darkest sand's density. A shallower light
            mark is left to the deposits, which draw it by laying less sand there: a wipe costs a
            deposit stroke, and pays for it only where the sand must be taken away almost to the glass.
        additive: True = ablation SR: additive light on a dark canvas instead of absorption.
        topology: see TopologyConfig.
        checkpoint_every: iterations between checkpoints.
        cuda_graph: on CUDA, capture an iteration in a CUDA graph (once per stroke topology and
            pair-list size) and replay it: an eager iteration is bound by host and launch
            overhead. Experimental, so off by default: a replay must read only the pair slots
            that binning wrote, and a whole paper fit replayed from graphs is not confirmed on a
            GPU. Ignored on the CPU. An execution choice,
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
    sweep_aspect: float = 2.0
    sweep_weight: float = 1.0
    sweep_ratio: float = 3.0
    excess_weight: float = 1.0
    trickle_px: float = 0.8
    max_aspect: float = 4.0
    prior_detail_px: float = 12.0
    prior_tolerance: float = 3e-4
    init_coverage: float = 0.6
    init_opacity: float = 0.15
    init_spacing: float = 0.8
    curve_guidance: bool = True
    additive: bool = False
    wipes: int | None = None
    wipe_max_fraction: float = 0.4
    wipe_mark_radius: float = 3.0
    wipe_mark_depth: float = 0.4
    topology: TopologyConfig = field(default_factory=TopologyConfig)
    checkpoint_every: int = 500
    cuda_graph: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        if self.wipes is not None and not 0 <= self.wipes < self.strokes:
            raise SandwarpError(f"wipes must be at least 0 and fewer than the strokes ({self.strokes}): "
                                f"wipes come out of the stroke budget, which needs a deposit; got {self.wipes}")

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
