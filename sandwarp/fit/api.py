"""``fit_image``: image → stylized target → fitted strokes and the files of ``sandwarp fit``."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from sandwarp.atomic import atomic_dir
from sandwarp.colour import ABSORPTION, LIGHT_TABLE
from sandwarp.errors import SandwarpError
from sandwarp.fit.checkpoint import load_checkpoint, save_checkpoint, target_digest
from sandwarp.fit.config import FitConfig
from sandwarp.fit.engine import Fitter
from sandwarp.fit.init import SeedRegion
from sandwarp.fit.wipes import find_marks
from sandwarp.images import load_image, save_png
from sandwarp.metrics.image import psnr, ssim
from sandwarp.order import classify_and_order
from sandwarp.plan import Plan, make_plan, save_plan, stroke_budget
from sandwarp.progress import progress_bar
from sandwarp.strokes import Strokes, coherent_fraction, save_strokes
from sandwarp.stylize import StyleConfig, stylize


@dataclass
class FitResult:
    """What a fit produced: the strokes, the target and its rendering, and the summary of fit.json."""

    strokes: Strokes
    target: np.ndarray  # (H, W, 3)
    reconstruction: np.ndarray  # (H, W, 3)
    summary: dict
    curve: np.ndarray  # (N,) initial curve of every stroke (groups the one-point strokes of CG)


def prepare_target(image_path: str | Path, size: int, style: StyleConfig = StyleConfig()):
    """(photograph at fit size (H, W, 3), stylized target (H, W, 3)); larger images are downscaled."""
    rgb = load_image(image_path, max_side=size)
    return rgb, stylize(rgb, LIGHT_TABLE, ABSORPTION, style)


def image_quality(reconstruction: np.ndarray, target: np.ndarray) -> dict:
    """PSNR (dB) and SSIM of a reconstruction against its target, colours in [0, 1]."""
    return {"psnr": psnr(reconstruction, target), "ssim": ssim(reconstruction, target)}


def run_fitter(fitter: Fitter, progress: bool = True, on_checkpoint: Callable[[Fitter], None] | None = None) -> None:
    """Iterate until ``config.iterations``: steps, topology passes, periodic checkpoints, a progress bar."""
    cfg = fitter.config
    bar = progress_bar(total=cfg.iterations, initial=fitter.iteration, enabled=progress, unit="it",
                       desc="fit", leave=False)
    try:
        while fitter.iteration < cfg.iterations:
            rec = fitter.step()
            if fitter.topology_due():
                fitter.apply_topology()
            if on_checkpoint is not None and fitter.iteration % cfg.checkpoint_every == 0:
                on_checkpoint(fitter)
            bar.update(1)
            if progress and (fitter.iteration % 25 == 0 or fitter.iteration == cfg.iterations):
                bar.set_postfix(psnr=f"{-10 * np.log10(max(float(rec), 1e-12)):.2f}",
                                strokes=fitter.params.n_strokes, refresh=False)
    finally:
        bar.close()


def fitter_strokes(fitter: Fitter, meta: dict) -> Strokes:
    """The fitter's current strokes as a ``Strokes`` (index order, seed regions, layer 0)."""
    h = fitter.params.host()
    n = len(h["opacity"])
    return Strokes(height=fitter.height, width=fitter.width, background=LIGHT_TABLE.copy(),
                   absorption=ABSORPTION.copy(), offsets=h["offsets"].astype(np.int32),
                   means=h["means"], angles=h["angles"], scales=h["scales"], opacity=h["opacity"],
                   region=fitter.params.region.copy(), layer=np.zeros(n, dtype=np.int32),
                   order=np.arange(n, dtype=np.int32), meta=meta, kind=fitter.params.kind.copy())


def seed_regions(plan: Plan, photo: np.ndarray, n_strokes: int) -> list[SeedRegion]:
    """The plan's regions as seed regions: strokes in proportion to area × detail; backdrop and ground regions get the background terms."""
    budget = stroke_budget(plan, n_strokes, photo)
    return [SeedRegion(r.mask, budget[r.id], background=r.is_background, region=r.id) for r in plan.ordered()]


def fit_image(image_path: str | Path, out_dir: str | Path, config: FitConfig, device: str,
              plan: Plan | str | None = "auto", resume: bool = False, progress: bool = True) -> FitResult:
    """Fit strokes to ``image_path`` and write strokes.npz, target.png, reconstruction.png, fit.json.

    Args:
        image_path: any image Pillow reads (16-bit, grey, RGBA, palette; large ones downscaled).
        out_dir: output folder; it also holds ``checkpoint.pt`` while (and after) fitting.
        config: the fit configuration (``config.size`` is the long side of the fit).
        device: torch device string (cpu or cuda:N).
        plan: a Plan (resampled to the fit size), ``"auto"`` to plan the photograph here (the
            plan is written to ``out_dir/plan/``), or None for no planning (ablation SP):
            uniform seeds, no region terms, order by size and position only.
        resume: continue from ``out_dir/checkpoint.pt``.

    Of the ``config.strokes`` strokes, the wipe budget (``config.wipes``, or chosen from the
    target's light marks: ``sandwarp.fit.wipes``) are wipes, seeded on the marks, and the rest
    deposits. With a plan, deposits are seeded per region, background strokes get the region terms, and
    after the fit the stroke classifier gives every stroke its region and layer; then the
    drawing order is computed. Ctrl-C (KeyboardInterrupt) or a crash saves a checkpoint first,
    then propagates.
    """
    out_dir = Path(out_dir)
    t_start = time.perf_counter()
    photo, target = prepare_target(image_path, config.size)
    planned_here = isinstance(plan, str)
    if planned_here:
        if plan != "auto":
            raise ValueError(f"plan must be a Plan, 'auto' or None, not {plan!r}")
        plan = make_plan(photo)
    elif plan is not None:
        plan = plan.resized(*target.shape[:2])
    marks = find_marks(config, target, LIGHT_TABLE, ABSORPTION)
    regions = seed_regions(plan, photo, config.strokes - marks.budget) if plan is not None else None
    digest = target_digest(target)
    fitter = Fitter(target, LIGHT_TABLE, ABSORPTION, config, device, regions, marks)
    if resume:
        state = load_checkpoint(out_dir, digest)
        saved = FitConfig.from_dict(state["config"])
        if replace(saved, iterations=config.iterations, cuda_graph=config.cuda_graph) != config:
            raise SandwarpError("--resume: the checkpoint was made with other fit options "
                                "(only --iterations and --cuda-graph/--no-cuda-graph may change)")
        fitter.load_state_dict(state)

    def checkpoint(f: Fitter) -> None:
        save_checkpoint(out_dir, f.state_dict(), digest)

    t_fit = time.perf_counter()
    try:
        run_fitter(fitter, progress, on_checkpoint=checkpoint)
    except BaseException:
        if fitter.stats.iterations_done:
            checkpoint(fitter)
        raise
    if fitter.device.type == "cuda":
        torch.cuda.synchronize(fitter.device)
    seconds_fit = time.perf_counter() - t_fit
    checkpoint(fitter)

    with torch.no_grad():
        reconstruction = fitter.render()[1].cpu().numpy()
    quality = image_quality(reconstruction, target)
    summary = {
        "format": "sandwarp.fit/1",
        "source": str(image_path), "device": str(fitter.device), "config": config.to_dict(),
        "size": [fitter.height, fitter.width],
        "metrics": quality,
        "strokes": fitter.params.n_strokes, "kernels": fitter.params.n_points,
        "wipes": {**marks.summary(), "strokes": int(np.count_nonzero(fitter.params.kind)),
                  "kernels": int(np.diff(fitter.params.offsets.cpu().numpy())[fitter.params.kind != 0].sum())},
        "timings": {"total_s": None, "fit_s": seconds_fit, "iterations": fitter.stats.iterations_done,
                    "ms_per_iteration": 1000 * fitter.stats.seconds_optimising / max(fitter.stats.iterations_done, 1),
                    "capture_s": fitter.stats.seconds_capturing, "topology_s": fitter.stats.seconds_topology},
        "topology": {**vars(fitter.stats.topology), "passes": fitter.stats.topology_passes},
        "binning": {"pair_capacity": fitter.capacity.capacity, "late_growths": fitter.capacity.late_growths},
        "cuda_graph": {"enabled": config.cuda_graph and fitter.device.type == "cuda",
                       "captures": fitter.stats.cuda_graph_captures, "error": fitter.stats.cuda_graph_error},
    }
    strokes = fitter_strokes(fitter, meta={"source": str(image_path), "config": config.to_dict(),
                                           "metrics": quality, "planned": plan is not None})
    strokes = classify_and_order(strokes, plan)
    summary["plan"] = None if plan is None else {"regions": len(plan.regions), "notes": plan.notes}
    summary["coherent_fraction"] = coherent_fraction(strokes)
    summary["timings"]["total_s"] = time.perf_counter() - t_start
    strokes.meta["coherent_fraction"] = summary["coherent_fraction"]
    with atomic_dir(out_dir) as tmp:
        save_strokes(tmp / "strokes.npz", strokes)
        save_png(tmp / "target.png", target)
        save_png(tmp / "reconstruction.png", reconstruction)
        (tmp / "fit.json").write_text(json.dumps(summary, indent=2))
    if planned_here:
        save_plan(out_dir / "plan", plan, photo)
    return FitResult(strokes, target, reconstruction, summary, fitter.params.curve.copy())
