"""What wipe strokes gain: every image fitted with and without wipes at the same stroke count.

    python examples/benchmarks/wipe_gain.py [--images starfield,...,coffee] [--preset preview|paper]
        [--size PX] [--strokes N] [--iterations N] [--device auto] [--no-plan] [--json OUT] [--keep DIR]

The images are the light-marks suite of ``sandwarp.wipe_scenes`` (five synthetic scenes of light
marks inside dark areas, made at the fit size, and the skimage photographs of
``wipe_scenes.PHOTOGRAPHS``) and the ordinary photographs of ``wipe_scenes.ORDINARY``, the
control set. Each is written as a PNG and fitted twice by ``fit_image`` (stylize, plan, fit) from
the same seed and the same ``--strokes``: once with the automatic wipe budget (``FitConfig.wipes``
None: the wipes come out of the strokes) and once with ``--no-wipe`` (wipes 0). PSNR and SSIM
are of each reconstruction against the stylized target the fit used.

The table lists per image both PSNRs, the gain, the wipe budget and the final stroke counts;
then the mean gain on the light-marks suite (asked: ≥ 1.5 dB) and the worst loss on the
ordinary photographs (asked: no worse than 0.2 dB). Defaults: on a CPU 128 px, 200 curves ×
12 points, 300 iterations; on CUDA the preset's sizes (preview unless ``--preset``). With fewer
iterations than the preset's, the topology schedule is scaled in the same proportion.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fit_suite import (add_output_arguments, add_size_arguments, fit_sizes, parse_suite_args, run_or_exit,
                       scaled_topology)
from PIL import Image

from sandwarp.atomic import write_text
from sandwarp.cli.options import fit_config_from_options
from sandwarp.fit.api import fit_image
from sandwarp.fit.config import PRESETS, FitConfig
from sandwarp.warp_bridge import resolve_device
from sandwarp.wipe_scenes import ORDINARY, PHOTOGRAPHS, SCENES, suite_image

MARKS = (*SCENES, *PHOTOGRAPHS)
CPU_DEFAULTS = {"size": 128, "strokes": 200, "iterations": 300}
ASKED_GAIN_DB, ASKED_LOSS_DB = 1.5, 0.2


def config(preset: str, size, strokes, iterations, no_wipe: bool) -> FitConfig:
    """The preset with the sizes replaced, ``--no-wipe`` or not, as ``sandwarp fit`` maps them;
    the topology interval and freeze scaled with the iterations."""
    cfg = fit_config_from_options(preset, iterations, strokes, None, size, None, False, False, False, False,
                                  no_wipe=no_wipe)
    return scaled_topology(cfg, preset)


def write_image(name: str, size: int, folder: Path) -> Path:
    """The suite image ``name`` at long side ``size`` (scenes are drawn at it) as a PNG."""
    image = suite_image(name, size)
    path = folder / f"{name}.png"
    Image.fromarray((np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8)).save(path)
    return path


def fit_pair(path: Path, configs: dict[str, FitConfig], device: str, plan: bool, out: Path) -> dict:
    row = {}
    for label, cfg in configs.items():
        result = fit_image(path, out / label, cfg, device, plan="auto" if plan else None, progress=False)
        s = result.summary
        row[label] = {"psnr": s["metrics"]["psnr"], "ssim": s["metrics"]["ssim"], "strokes": s["strokes"],
                      "kernels": s["kernels"], "wipe_budget": s["wipes"]["budget"],
                      "wipe_strokes": s["wipes"]["strokes"], "fit_s": s["timings"]["fit_s"]}
    row["gain_db"] = row["wipe"]["psnr"] - row["no wipe"]["psnr"]
    return row


def print_table(rows: dict[str, dict]) -> None:
    head = (f"{'image':18s} {'set':8s} {'PSNR wipe':>9s} {'PSNR none':>9s} {'gain dB':>8s} {'SSIM w':>7s} "
            f"{'SSIM n':>7s} {'budget':>6s} {'strokes w (wipes)':>17s} {'strokes n':>9s}")
    print(head)
    print("-" * len(head))
    for name, r in rows.items():
        w, n = r["wipe"], r["no wipe"]
        print(f"{name:18s} {r['set']:8s} {w['psnr']:9.2f} {n['psnr']:9.2f} {r['gain_db']:+8.2f} {w['ssim']:7.3f} "
              f"{n['ssim']:7.3f} {w['wipe_budget']:6d} {w['strokes']:10d} ({w['wipe_strokes']:4d}) {n['strokes']:9d}")


def verdict(rows: dict[str, dict]) -> dict:
    marks = [r["gain_db"] for r in rows.values() if r["set"] == "marks"]
    ordinary = [r["gain_db"] for r in rows.values() if r["set"] == "ordinary"]
    out = {"marks_mean_gain_db": float(np.mean(marks)) if marks else None,
           "ordinary_worst_gain_db": float(np.min(ordinary)) if ordinary else None}
    if marks:
        ok = out["marks_mean_gain_db"] >= ASKED_GAIN_DB
        print(f"\nlight marks: mean gain {out['marks_mean_gain_db']:+.2f} dB over {len(marks)} images "
              f"(asked ≥ {ASKED_GAIN_DB} dB): {'holds' if ok else 'does NOT hold'}")
    if ordinary:
        ok = out["ordinary_worst_gain_db"] >= -ASKED_LOSS_DB
        print(f"ordinary photographs: worst {out['ordinary_worst_gain_db']:+.2f} dB, mean "
              f"{np.mean(ordinary):+.2f} dB over {len(ordinary)} (asked no worse than −{ASKED_LOSS_DB} dB): "
              f"{'holds' if ok else 'does NOT hold'}")
    return out


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", default=",".join((*MARKS, *ORDINARY)),
                    help="comma-separated scene names of sandwarp.wipe_scenes or skimage.data names")
    ap.add_argument("--preset", choices=sorted(PRESETS), default=None, help="default: preview")
    add_size_arguments(ap, "long side of the fits, px (≥ 16)", "strokes of every fit, wipes included (≥ 2)")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--no-plan", action="store_true", help="fit without a semantic plan (uniform seeds)")
    add_output_arguments(ap)
    return parse_suite_args(ap, argv, {"size": 16, "strokes": 2, "iterations": 1})


def main(argv=None):
    run_or_exit(run, parse_args(argv))


def run(args) -> None:
    device = resolve_device(args.device)
    on_gpu = device.startswith("cuda")
    preset = args.preset or "preview"
    sizes = fit_sizes(args, on_gpu, CPU_DEFAULTS)
    configs = {"wipe": config(preset, **sizes, no_wipe=False), "no wipe": config(preset, **sizes, no_wipe=True)}
    base = configs["wipe"]
    print(f"device {device}; preset {preset}; size {base.size} px; {base.strokes} strokes (wipes included) x "
          f"{base.points} points; {base.iterations} iterations; topology every {base.topology.every}, frozen last "
          f"{base.topology.freeze_last}; seed {base.seed}; plan {'off' if args.no_plan else 'auto'}")
    sys.stdout.flush()
    rows: dict[str, dict] = {}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="sandwarp-wipe-gain-") as scratch:
        scratch = Path(scratch)
        out_root = Path(args.keep) if args.keep else scratch / "fits"
        for name in args.images:
            path = write_image(name, base.size, scratch)
            row = fit_pair(path, configs, device, not args.no_plan, out_root / name)
            row["set"] = "ordinary" if name in ORDINARY else "marks"
            rows[name] = row
            print(f"  {name}: wipe {row['wipe']['psnr']:.2f} dB, no wipe {row['no wipe']['psnr']:.2f} dB "
                  f"({row['gain_db']:+.2f})", file=sys.stderr, flush=True)
    seconds = time.perf_counter() - t0
    print()
    print_table(rows)
    summary = verdict(rows)
    print(f"\nwall time {seconds:.0f} s")
    if args.json:
        write_text(args.json, json.dumps({"settings": {"device": device, "preset": preset, "plan": not args.no_plan,
                                                       "configs": {k: c.to_dict() for k, c in configs.items()}},
                                          "rows": rows, "summary": summary, "wall_s": seconds}, indent=2))


if __name__ == "__main__":
    sys.exit(main())
