"""Drawing order on the synthetic scene suite : is the background drawn first?

    python examples/benchmarks/scene_order.py [--size 128] [--strokes 150] [--points 8]
        [--iterations 300] [--scenes dog-meadow,star-wall] [--seed 0] [--device cpu] [--json OUT]

For every scene of ``sandwarp.scenes.scene_suite(size, seed)`` the scene is written to a PNG and
fitted by the real pipeline, ``sandwarp.fit.api.fit_image(..., plan="auto")``, with the
preview preset at the given size, strokes, points and iterations (the topology interval and
the frozen last iterations scaled with the iterations, as in ablation.py). Columns:

* regions: the plan's regions in drawing order (``OUT/plan/plan.json``), each as its layer
  number and the initial of its layer name (backdrop, ground, subject, detail): "0b 1g 2s 3d";
* subj IoU: intersection over union of the plan's subject and detail regions (those that are
  not ``is_background``) and the true subject;
* bg first: ``background_first_fraction`` against the true subject mask;
* c2f, c2f/reg: ``coarse_to_fine_correlation`` of the whole order and inside each plan region;
* sweeps bg: ``sweep_fraction`` of the strokes mostly outside the subject;
* PSNR (dB) of the reconstruction against the stylized target, seconds of ``fit_image``.

Then the minimum background-first fraction and how many scenes reach 0.90.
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

from sandwarp.atomic import write_text
from sandwarp.fit.api import fit_image
from sandwarp.fit.config import PRESETS, FitConfig, preset_config
from sandwarp.images import save_png
from sandwarp.metrics.order_quality import order_report
from sandwarp.plan import load_plan
from sandwarp.scenes import Scene, scene_suite

PRESET = "preview"
MIN_TOPOLOGY_EVERY = 5
TARGET = 0.90  # background-first fraction a scene should reach


def scene_config(size: int, strokes: int, points: int, iterations: int) -> FitConfig:
    """The preview preset at these sizes, its topology schedule scaled with the iterations."""
    cfg = preset_config(PRESET, size=size, strokes=strokes, points=points, iterations=iterations)
    ratio = iterations / PRESETS[PRESET].iterations
    topo = PRESETS[PRESET].topology
    return replace(cfg, topology=replace(cfg.topology, every=max(MIN_TOPOLOGY_EVERY, round(topo.every * ratio)),
                                         freeze_last=round(topo.freeze_last * ratio)))


def run_scene(scene: Scene, config: FitConfig, folder: Path, device: str = "cpu") -> dict:
    """Fit ``scene`` in ``folder`` and return its row of the table (see the module docstring)."""
    image_path = folder / f"{scene.name}.png"
    save_png(image_path, scene.image)
    t0 = time.perf_counter()
    result = fit_image(image_path, folder / scene.name, config, device=device, plan="auto", progress=False)
    seconds = time.perf_counter() - t0
    plan = load_plan(folder / scene.name / "plan", *scene.subject.shape)
    planned_subject = np.zeros_like(scene.subject)
    for r in plan.regions:
        if not r.is_background:
            planned_subject |= r.mask
    iou = (planned_subject & scene.subject).sum() / max((planned_subject | scene.subject).sum(), 1)
    return {"scene": scene.name,
            "regions": [{"label": r.label, "layer": r.layer, "layer_name": r.layer_name, "area": r.area}
                        for r in plan.ordered()],
            "subject_iou": float(iou), **order_report(result.strokes, scene.subject),
            "psnr": result.summary["metrics"]["psnr"], "strokes": result.strokes.n_strokes, "seconds": seconds}


COLUMNS = [  # title, key, alignment and width, number format
    ("scene", "scene", "<15", ""), ("regions", "regions", "<20", ""), ("subj IoU", "subject_iou", ">8", ".2f"),
    ("bg first", "background_first", ">8", ".3f"), ("c2f", "coarse_to_fine", ">5", ".2f"),
    ("c2f/reg", "coarse_to_fine_in_region", ">7", ".2f"), ("sweeps bg", "sweep_outside_subject", ">9", ".2f"),
    ("PSNR", "psnr", ">6", ".2f"), ("strokes", "strokes", ">7", "d"), ("s", "seconds", ">5", ".1f")]


def format_table(rows: list[dict]) -> str:
    """The rows as a text table, a header line first."""
    lines = ["  ".join(f"{title:{width}}" for title, _, width, _ in COLUMNS)]
    for row in rows:
        cells = dict(row, regions=" ".join(f"{r['layer']}{r['layer_name'][0]}" for r in row["regions"]))
        lines.append("  ".join(f"{cells[key]:{width}{fmt}}" for _, key, width, fmt in COLUMNS))
    return "\n".join(lines)


def summary(rows: list[dict]) -> dict:
    """Minimum background-first fraction, and how many scenes reach TARGET."""
    values = [r["background_first"] for r in rows]
    return {"min_background_first": float(min(values)), "at_target": sum(v >= TARGET for v in values),
            "scenes": len(rows), "target": TARGET}


def format_summary(s: dict) -> str:
    return (f"background-first fraction: minimum {s['min_background_first']:.3f}; "
            f"{s['at_target']} of {s['scenes']} scenes ≥ {s['target']:.2f}")


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=128, help="scene and fit size, px")
    ap.add_argument("--strokes", type=int, default=150)
    ap.add_argument("--points", type=int, default=8)
    ap.add_argument("--iterations", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0, help="seed of the scene suite")
    ap.add_argument("--scenes", default=None, help="comma-separated scene names (default: all)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", default=None, help="write the settings, rows and summary to this JSON file")
    return ap.parse_args(argv)


def main(argv=None) -> None:
    args = parse_args(argv)
    config = scene_config(args.size, args.strokes, args.points, args.iterations)
    scenes = scene_suite(args.size, args.seed)
    if args.scenes:
        wanted = args.scenes.split(",")
        unknown = set(wanted) - {s.name for s in scenes}
        if unknown:
            raise SystemExit(f"Error: no scene named {', '.join(sorted(unknown))}")
        scenes = [s for s in scenes if s.name in wanted]
    print(f"{len(scenes)} scenes at {args.size} px; preset {PRESET}, {config.strokes} curves x {config.points} "
          f"points, {config.iterations} iterations, topology every {config.topology.every}, frozen last "
          f"{config.topology.freeze_last}; device {args.device}", flush=True)
    with tempfile.TemporaryDirectory(prefix="sandwarp-scenes-") as folder:
        rows = [run_scene(s, config, Path(folder), args.device) for s in scenes]
    print(format_table(rows))
    figures = summary(rows)
    print(format_summary(figures))
    if args.json:
        write_text(args.json, json.dumps({"settings": {**vars(args), "config": config.to_dict()},
                                          "rows": rows, "summary": figures}, indent=2))


if __name__ == "__main__":
    sys.exit(main())
