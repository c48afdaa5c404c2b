"""Ablation study (the paper's Table 2) and the process baselines' DDC against our order.

    python examples/benchmarks/ablation.py [--images astronaut,chelsea,coffee,rocket]
        [--preset preview|paper] [--size PX] [--strokes N] [--iterations N] [--frames N]
        [--device auto] [--lpips-weights FILE] [--per-image] [--keep DIR] [--json OUT]

For every skimage.data photograph it fits the full method and the six ablations
(``sandwarp fit`` with ``--no-plan``, ``--no-curve-guidance``, ``--additive``,
``--no-stroke-merge``, ``--no-stroke-split``, and sandwarp's own ``--no-wipe``: deposits only, the
paper's stroke model; the flags are mapped to a FitConfig by the CLI's own
``fit_config_from_options``) from the same seed, and scores each reconstruction against the
stylized target the fit used:

* LPIPS (only with ``--lpips-weights``, else "—"), SSIM, PSNR: ``sandwarp.metrics.score_image``.
* #strokes relative to the full method on the same image, (N_variant / N_full − 1) in %,
  averaged over images. "—" for w/o CG, whose strokes are single kernels (not comparable; its
  kernel count is in the JSON).
* coherence: the fraction of curves whose neighbouring kernels stay closer than 2 σ_long
  (``sandwarp.strokes.coherent_fraction``). For w/o CG the curves are the initial curves its
  one-point strokes came from (``groups=FitResult.curve``), which is what "kernels stop forming
  strokes" means; for the others it is fit.json's figure (each stroke a curve). The column
  "by-curve" groups every variant's strokes by their initial curve, for a like-for-like view
  (a split that moves the parts of a curve apart counts against it there).

Rows are means over the images (``--per-image`` adds one block per image). After the table,
each direction the paper reports is checked on these numbers and printed as reproduced or not
(w/o SR: PSNR drops; w/o SM: more strokes; w/o CG: coherence drops; w/o SS: fewer strokes), and
sandwarp's own: w/o wipe: PSNR drops (on ordinary photographs the gain is small; the light-marks
suite is ``examples/benchmarks/wipe_gain.py``).

Then the full method's strokes are drawn as process frames (``sandwarp.video.process_frames``,
``--frames`` frames) in our drawing order and in the three baselines' orders
(``sandwarp.baselines``: grid-parallel (Paint Transformer), raster, random), and each process's
distance-to-final curve is compared with ours by DDC (``sandwarp.metrics.ddc``; distance LPIPS
with weights, else 1 − SSIM). Ours against itself is 0 by definition of DDC.

Defaults: on a CPU 128 px, 200 curves × 12 points, 200 iterations (the preview preset otherwise),
which takes about ten minutes for the four default images on a 2-core CPU; on CUDA the
preset's own sizes (``--preset paper``: 512 px, 700 × 20, 10,000 iterations). When the number of
iterations differs from the preset's, the topology schedule (pass interval and the frozen last
iterations) is scaled in the same proportion, so a short fit gets as many topology passes per
iteration as the preset. The settings used are printed first.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import skimage.data
from fit_suite import (add_output_arguments, add_size_arguments, fit_sizes, parse_suite_args, run_or_exit,
                       scaled_topology)
from PIL import Image
from tqdm import tqdm

from sandwarp.atomic import write_text
from sandwarp.baselines import grid_parallel_schedule, random_schedule, raster_schedule
from sandwarp.cli.options import fit_config_from_options
from sandwarp.errors import SandwarpError
from sandwarp.fit.api import fit_image
from sandwarp.fit.config import PRESETS, FitConfig
from sandwarp.metrics import WEIGHT_FREE_DISTANCE, ddc, distance_curve, load_lpips, one_minus_ssim, score_image
from sandwarp.strokes import coherent_fraction
from sandwarp.video import process_frames, schedule_from_order
from sandwarp.warp_bridge import resolve_device

DEFAULT_IMAGES = ("astronaut", "chelsea", "coffee", "rocket")
CPU_DEFAULTS = {"size": 128, "strokes": 200, "iterations": 200}
NO_FLAGS = {"no_curve_guidance": False, "additive": False, "no_stroke_merge": False, "no_stroke_split": False,
            "no_wipe": False}


@dataclass(frozen=True)
class Variant:
    """One row of the table: its label, the ``sandwarp fit`` flags it sets, and whether it plans."""

    label: str
    flags: dict
    plan: bool = True


VARIANTS = (  # the paper's row order; "Ours" last
    Variant("Ours w/o SP", {}, plan=False),
    Variant("Ours w/o CG", {"no_curve_guidance": True}),
    Variant("Ours w/o SR", {"additive": True}),
    Variant("Ours w/o SM", {"no_stroke_merge": True}),
    Variant("Ours w/o SS", {"no_stroke_split": True}),
    Variant("Ours w/o wipe", {"no_wipe": True}),
    Variant("Ours", {}),
)
FULL, NO_CG = "Ours", "Ours w/o CG"
BASELINES = {
    "ours (drawing order)": schedule_from_order,
    "grid-parallel (Paint Transformer)": grid_parallel_schedule,
    "raster": raster_schedule,
    "random": random_schedule,
}
OURS = "ours (drawing order)"


def variant_config(preset: str, variant: Variant, size: int | None, strokes: int | None,
                   iterations: int | None) -> FitConfig:
    """The preset with the sizes replaced and the variant's flags applied as ``sandwarp fit`` applies
    them; the topology interval and freeze scaled with the iterations (see the module docstring)."""
    cfg = fit_config_from_options(preset, iterations, strokes, None, size, None, **{**NO_FLAGS, **variant.flags})
    return scaled_topology(cfg, preset)


def photograph(name: str, folder: Path) -> Path:
    """Write skimage.data.<name>() as a PNG in ``folder`` and return its path."""
    loader = getattr(skimage.data, name, None)
    if not callable(loader):
        raise SandwarpError(f"skimage.data has no image {name!r}")
    image = np.asarray(loader())
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise SandwarpError(f"skimage.data.{name} is not an 8-bit photograph (dtype {image.dtype}, shape {image.shape})")
    path = folder / f"{name}.png"
    Image.fromarray(image).save(path)
    return path


def fit_row(result, lpips) -> dict:
    """Scores of one fit: lpips/ssim/psnr/gtc of reconstruction vs target, counts, coherence."""
    scores = score_image(result.reconstruction, result.target, lpips)
    curve_guided = result.summary["config"]["curve_guidance"]
    coherence = (result.summary["coherent_fraction"] if curve_guided
                 else coherent_fraction(result.strokes, groups=result.curve))
    topo = result.summary["topology"]
    return {**scores, "strokes": result.summary["strokes"], "kernels": result.summary["kernels"],
            "coherence": coherence, "coherence_by_curve": coherent_fraction(result.strokes, groups=result.curve), "strokes_merged": topo["strokes_merged"], "splits": topo["splits"],
            "pruned": topo["pruned"], "fit_s": result.summary["timings"]["fit_s"]}


def process_ddc(strokes, n_frames: int, device: str, against) -> dict:
    """DDC of every baseline order's process against ours (and ours against itself)."""
    curves = {}
    for name, schedule_of in BASELINES.items():
        frames = np.stack(list(process_frames(strokes, schedule_of(strokes), n_frames, device=device,
                                              as_uint8=True)))
        curves[name] = distance_curve(frames, against)
    return {name: ddc(curve, curves[OURS]) for name, curve in curves.items()}


def add_relative_strokes(rows: dict[str, dict]) -> None:
    """Per image: #strokes of each variant relative to the full method, % (None for w/o CG)."""
    n_full = rows[FULL]["strokes"]
    for label, row in rows.items():
        row["strokes_rel_pct"] = None if label == NO_CG else 100.0 * (row["strokes"] / n_full - 1.0)


def mean_rows(per_image: dict[str, dict[str, dict]]) -> dict[str, dict]:
    """Mean of every numeric column over images, per variant (None stays None)."""
    out = {}
    for v in VARIANTS:
        rows = [per_image[img][v.label] for img in per_image]
        out[v.label] = {k: (None if any(r[k] is None for r in rows) else float(np.mean([r[k] for r in rows])))
                        for k in rows[0]}
    return out


def fmt(value, spec: str) -> str:
    return "—" if value is None else format(value, spec)


def print_table(rows: dict[str, dict], title: str) -> None:
    print(f"\n{title}")
    head = f"{'Method':15s} {'LPIPS↓':>7s} {'SSIM↑':>6s} {'PSNR↑':>7s} {'#Strokes':>9s} {'strokes':>8s} " \
           f"{'kernels':>8s} {'coherence':>9s} {'by-curve':>8s} {'merged':>7s} {'splits':>7s}"
    print(head)
    print("-" * len(head))
    for v in VARIANTS:
        r = rows[v.label]
        rel = fmt(r["strokes_rel_pct"], "+.1f") + ("%" if r["strokes_rel_pct"] is not None else "")
        print(f"{v.label:15s} {fmt(r['lpips'], '7.3f'):>7s} {r['ssim']:6.3f} {r['psnr']:7.2f} {rel:>9s} "
              f"{r['strokes']:8.0f} {r['kernels']:8.0f} {r['coherence']:9.3f} {r['coherence_by_curve']:8.3f} "
              f"{r['strokes_merged']:7.0f} "
              f"{r['splits']:7.0f}")


def directions(per_image: dict[str, dict[str, dict]], mean: dict[str, dict]) -> list[dict]:
    """The paper's four directions and sandwarp's wipe direction checked on the means, with the
    per-image counts."""
    checks = [  # (paper's statement, variant, column, sign the variant minus full should have)
        ("w/o SR: PSNR drops", "Ours w/o SR", "psnr", -1),
        ("w/o SM: more strokes", "Ours w/o SM", "strokes", +1),
        ("w/o CG: coherence drops", NO_CG, "coherence", -1),
        ("w/o SS: fewer strokes", "Ours w/o SS", "strokes", -1),
        ("w/o wipe: PSNR drops", "Ours w/o wipe", "psnr", -1),  # sandwarp's, not the paper's
    ]
    out = []
    for statement, label, column, sign in checks:
        full, ablated = mean[FULL][column], mean[label][column]
        holds = [np.sign(per_image[i][label][column] - per_image[i][FULL][column]) == sign for i in per_image]
        out.append({"direction": statement, "column": column, "full": full, "ablated": ablated,
                    "difference": ablated - full, "reproduced": bool(np.sign(ablated - full) == sign),
                    "images_agreeing": int(sum(holds)), "images": len(holds)})
    return out


def print_directions(checks: list[dict]) -> None:
    print("\nPaper directions (and sandwarp's wipe direction) on these numbers (means over images):")
    for c in checks:
        verdict = "reproduced" if c["reproduced"] else "NOT reproduced"
        relative = f", {100 * c['difference'] / c['full']:+.1f}%" if c["column"] == "strokes" else ""
        print(f"  {c['direction']:26s} {verdict:15s} {c['column']}: full {c['full']:.3f}, "
              f"ablated {c['ablated']:.3f} (difference {c['difference']:+.3f}{relative}); "
              f"holds on {c['images_agreeing']}/{c['images']} images")


def print_process(per_image: dict[str, dict[str, float]], distance: str, show_images: bool) -> None:
    print(f"\nProcess baselines: DDC of each order's process against ours (distance {distance}; lower = "
          f"closer to our pace), full method's strokes")
    images = list(per_image)
    cols = images if show_images else []
    print(f"{'order':34s} {'mean DDC':>9s}" + "".join(f" {i[:10]:>10s}" for i in cols))
    for name in BASELINES:
        values = [per_image[i][name] for i in images]
        print(f"{name:34s} {np.mean(values):9.3f}" + "".join(f" {v:10.3f}" for v in (values if cols else [])))


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", default=",".join(DEFAULT_IMAGES), help="comma-separated skimage.data names")
    ap.add_argument("--preset", choices=sorted(PRESETS), default=None,
                    help="default: paper on CUDA, preview on a CPU")
    add_size_arguments(ap, "long side of the fits, px", "initial curves")
    ap.add_argument("--frames", type=int, default=48, help="process frames per order")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--lpips-weights", default=None, help="LPIPS state_dict (see sandwarp.metrics.lpips)")
    ap.add_argument("--per-image", action="store_true", help="also print one table per image")
    add_output_arguments(ap)
    args = parse_suite_args(ap, argv, {"size": 16, "strokes": 1, "iterations": 1})
    if args.frames < 2:
        ap.error("--frames must be at least 2")
    return args


def main(argv=None):
    run_or_exit(run, parse_args(argv))


def run(args) -> None:
    device = resolve_device(args.device)
    on_gpu = device.startswith("cuda")
    preset = args.preset or ("paper" if on_gpu else "preview")
    sizes = fit_sizes(args, on_gpu, CPU_DEFAULTS)
    configs = {v.label: variant_config(preset, v, **sizes) for v in VARIANTS}
    base = configs[FULL]
    lpips = load_lpips(args.lpips_weights, device) if args.lpips_weights else None
    against = lpips.against if lpips is not None else one_minus_ssim
    distance = "lpips" if lpips is not None else WEIGHT_FREE_DISTANCE
    print(f"device {device}; preset {preset}; size {base.size} px; {base.strokes} curves x {base.points} points; "
          f"{base.iterations} iterations; topology every {base.topology.every}, frozen last "
          f"{base.topology.freeze_last}; seed {base.seed}; images {', '.join(args.images)}; "
          f"{args.frames} process frames; LPIPS {'on' if lpips is not None else 'off (no weights)'}")
    sys.stdout.flush()

    per_image: dict[str, dict[str, dict]] = {}
    process: dict[str, dict[str, float]] = {}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="sandwarp-ablation-") as scratch:
        scratch = Path(scratch)
        out_root = Path(args.keep) if args.keep else scratch / "fits"
        images = {}
        for name in args.images:
            images[name] = photograph(name, scratch)
        bar = tqdm(total=len(images) * len(VARIANTS), desc="ablation fits", unit="fit", file=sys.stderr)
        for name, path in images.items():
            rows = {}
            for v in VARIANTS:
                bar.set_postfix_str(f"{name}: {v.label}")
                result = fit_image(path, out_root / name / v.label.replace(" ", "_").replace("/", ""),
                                   configs[v.label], device, plan="auto" if v.plan else None,
                                   progress=False)
                rows[v.label] = fit_row(result, lpips)
                if v.label == FULL:
                    full_strokes = result.strokes
                bar.update(1)
            add_relative_strokes(rows)
            per_image[name] = rows
            process[name] = process_ddc(full_strokes, args.frames, device, against)
        bar.close()
    seconds = time.perf_counter() - t0

    mean = mean_rows(per_image)
    if args.per_image:
        for name, rows in per_image.items():
            print_table(rows, f"{name}:")
    print_table(mean, f"Ablation (Table 2 shape), mean over {len(per_image)} images; #Strokes relative to Ours:")
    checks = directions(per_image, mean)
    print_directions(checks)
    print_process(process, distance, args.per_image)
    print(f"\nwall time {seconds:.0f} s")
    if args.json:
        write_text(args.json, json.dumps({
            "settings": {"device": device, "preset": preset, "configs": {k: c.to_dict() for k, c in configs.items()}, "images": args.images,
                         "frames": args.frames, "distance": distance, "lpips": lpips is not None},
            "table": mean, "per_image": per_image, "directions": checks,
            "process_ddc": {"mean": {n: float(np.mean([process[i][n] for i in process])) for n in BASELINES},
                            "per_image": process},
            "wall_s": seconds}, indent=2))


if __name__ == "__main__":
    sys.exit(main())
