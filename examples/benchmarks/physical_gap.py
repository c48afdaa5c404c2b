"""How much the physical drawing process loses against the 2D fit: PSNR of each last frame against the target.

    python examples/benchmarks/physical_gap.py [--images chelsea,light_lines,starfield] [--size PX]
        [--strokes N] [--iterations N] [--footprints 1] [--budget N] [--device auto]
        [--json OUT] [--keep DIR]

Each image (a scene of ``sandwarp.wipe_scenes`` or an skimage photograph, made at the fit size)
is fitted once by ``fit_image`` with the automatic wipe budget (as ``sandwarp fit`` does), then
poured as simulated sand by ``physics.pour_process.physical_process_frames`` at the device's
default particle budget (``--budget`` to set one), once per ``--footprints`` value (the top
view's footprint σ as a share of ``render.footprint_sigma``'s).  The figures are the PSNR of the
2D fit's reconstruction and of the physical last frame,
both against the stylized target the fit used, their gap (asked of a process with wipes: within
2 dB) and the PSNR of the physical last frame against the 2D picture; and, to tell the sampling
from the motion, the PSNR against the target of the lifted sand at rest where it was lifted,
with the wipes' removal plan applied in place (``static_psnr_db``).  Defaults: 128 px,
400 strokes, 1200 iterations: the ``preview`` preset's fit (what ``sandwarp fit`` gives on a CPU)
at 128 px.  Measured (2-core CPU, the CPU budget: 155–159k particles; gaps against the 2D fit):
chelsea −0.04 dB (11 wipes), hubble_deep_field −0.02 (161), starfield −0.40 (100) and light_lines
−1.95 (74; 2D 38.01 dB, static 35.96), nearly all of it already in the lifted sand at rest
(sampling, not motion).  At the earlier CPU budget of 80k particles (64–71k lifted) they were
−0.15, −0.55, −1.39 and −7.18 dB, and before the colours were fitted to the picture
(``lift.fit_extinction``) −3.58, −5.30, −9.70 and −13.16 dB.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from fit_suite import add_output_arguments, add_size_arguments, parse_suite_args, run_or_exit
from wipe_gain import config, write_image

from sandwarp.atomic import write_text
from sandwarp.fit.api import fit_image
from sandwarp.metrics import psnr
from sandwarp.physics.lift import lift_strokes
from sandwarp.physics.pour_process import PourStats, default_budget, physical_process_frames, plan_on_the_table
from sandwarp.physics.render import footprint_sigma, render_top
from sandwarp.physics.wipes import wipe_depths
from sandwarp.warp_bridge import resolve_device

DEFAULTS = {"size": 128, "strokes": 400, "iterations": 1200}
ASKED_GAP_DB = 2.0


def static_view(strokes, device: str, budget: int, footprint: float) -> np.ndarray:
    """(H, W, 3) top view of the lifted sand at rest, less what the wipes' removal plan takes, with the
    footprint and colours the physical process gives it (same seeds)."""
    lifted = lift_strokes(strokes, budget=budget, seed=0, device=device, footprint=footprint)
    sigma = footprint * footprint_sigma(lifted.positions, lifted.domain.image_size, lifted.domain.world_per_pixel)
    if not strokes.n_wipes:
        return render_top(lifted, device, sigma)
    lifted_by, kappa = plan_on_the_table(strokes, lifted, wipe_depths(strokes, device), sigma, device, 2)
    kept = replace(lifted, volumes=np.where(lifted_by >= 0, 0.0, lifted.volumes).astype(np.float32), extinction=kappa)
    return render_top(kept, device, sigma)


def pour_row(result, device: str, budget: int | None, footprint: float) -> dict:
    """The physical process of one fit at one footprint share: its last frame's PSNRs, its size and its
    wall time (the process alone)."""
    stats = PourStats()
    t0 = time.perf_counter()
    frames = physical_process_frames(result.strokes, frames=2, device=device, budget=budget, progress=False,
                                     stats=stats, footprint=footprint)
    last = list(frames)[-1]
    wall = time.perf_counter() - t0
    fit_psnr = psnr(result.reconstruction, result.target)
    static = static_view(result.strokes, device, budget or default_budget(last.shape[:2], device), footprint)
    sand_psnr = psnr(last, result.target)
    return {"footprint": footprint, "fit_psnr_db": fit_psnr, "physical_psnr_db": sand_psnr,
            "gap_db": sand_psnr - fit_psnr, "physical_vs_2d_db": psnr(last, result.reconstruction),
            "static_psnr_db": psnr(static, result.target),
            "particles": stats.particles, "steps": stats.steps, "grid": list(stats.grid),
            "wall_s": wall}


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", default="chelsea,light_lines,starfield",
                    help="comma-separated scene names of sandwarp.wipe_scenes or skimage.data names")
    add_size_arguments(ap, "long side of the fits, px (≥ 16)", "strokes of every fit, wipes included (≥ 2)")
    ap.add_argument("--footprints", default="1",
                    help="comma-separated footprint shares of the rule's, each in (0, 4]")
    ap.add_argument("--budget", type=int, default=None, help="particles (default: the device's default budget)")
    ap.add_argument("--device", default="auto")
    add_output_arguments(ap)
    args = parse_suite_args(ap, argv, {"size": 16, "strokes": 2, "iterations": 1, "budget": 1})
    try:
        args.footprints = [float(v) for v in args.footprints.split(",") if v.strip()]
    except ValueError:
        ap.error("--footprints must be numbers")
    if not args.footprints or not all(0 < v <= 4 for v in args.footprints):
        ap.error("--footprints must name values in (0, 4]")
    return args


def run(args) -> None:
    device = resolve_device(args.device)
    sizes = {k: getattr(args, k) if getattr(args, k) is not None else v for k, v in DEFAULTS.items()}
    cfg = config("preview", **sizes, no_wipe=False)
    print(f"device {device}; {cfg.size} px; {cfg.strokes} strokes; {cfg.iterations} iterations; "
          f"budget {args.budget or 'default'}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="sandwarp-physical-gap-") as scratch:
        scratch = Path(scratch)
        out_root = Path(args.keep) if args.keep else scratch / "fits"
        for name in args.images:
            result = fit_image(write_image(name, cfg.size, scratch), out_root / name, cfg, device, progress=False)
            for footprint in args.footprints:
                row = {"image": name, "wipes": int(result.strokes.n_wipes),
                       **pour_row(result, device, args.budget, footprint)}
                rows.append(row)
                print(f"  {name:14s} wipes {row['wipes']:3d} footprint {footprint:.2f}: 2D {row['fit_psnr_db']:.2f} "
                      f"dB, static {row['static_psnr_db']:.2f} dB, physical {row['physical_psnr_db']:.2f} dB, "
                      f"gap {row['gap_db']:+.2f} dB ({row['particles']} particles, {row['wall_s']:.1f} s)")
                sys.stdout.flush()
    with_wipes = [r for r in rows if r["wipes"] > 0]
    worst = {f: min(r["gap_db"] for r in with_wipes if r["footprint"] == f) for f in args.footprints
             if with_wipes}
    for f, gap in worst.items():
        print(f"footprint {f:.2f}: worst gap with wipes {gap:+.2f} dB (asked within {ASKED_GAP_DB} dB): "
              f"{'holds' if gap >= -ASKED_GAP_DB else 'does NOT hold'}")
    if args.json:
        write_text(args.json, json.dumps({"benchmark": "physical_gap", "device": device, "rows": rows,
                                          "worst_gap_db": {str(k): v for k, v in worst.items()}}, indent=2))


def main(argv=None):
    run_or_exit(run, parse_args(argv))


if __name__ == "__main__":
    main()
