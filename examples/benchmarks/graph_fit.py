"""Whole fits replayed from CUDA graphs against eager fits, in one process.

    python examples/benchmarks/graph_fit.py whole [--images astronaut coffee chelsea] [--seeds 0 1 2]
    python examples/benchmarks/graph_fit.py stress [--iterations 300] [--size 256]

``whole``: for every (image, seed), the planned fit of the preset (plan included) replayed from
CUDA graphs and then eagerly, one after another in this process; prints fit seconds, ms an
iteration, captures and PSNR of both and their difference.

``stress``: the crash hunt, small enough to run under ``compute-sanitizer --tool memcheck``:
two Fitters stepped in turn, topology every 100 iterations (no frozen tail), a pair list that
starts far too small so it grows (and the graphs are captured again) during the fit.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

import numpy as np
import skimage.data
import torch

from sandwarp.fit.api import run_fitter, seed_regions
from sandwarp.fit.config import TopologyConfig, preset_config
from sandwarp.fit.engine import Fitter
from sandwarp.images import resize_long_side
from sandwarp.plan import make_plan
from sandwarp.stylize import ABSORPTION, LIGHT_TABLE, stylize
from sandwarp.warp_bridge import resolve_device


def photograph(name: str, size: int) -> np.ndarray:
    """A skimage.data photograph as (H, W, 3) float32 at ``size`` px on its long side."""
    photo = getattr(skimage.data, name)().astype(np.float32) / 255
    if photo.ndim == 2:
        photo = np.repeat(photo[..., None], 3, axis=2)
    return resize_long_side(photo[..., :3], size)


def psnr(fitter: Fitter) -> float:
    with torch.no_grad():
        mse = float(((fitter.render()[1] - fitter.target) ** 2).mean())
    return -10 * np.log10(max(mse, 1e-12))


def timed_fit(fitter: Fitter) -> float:
    torch.cuda.synchronize()
    t = time.perf_counter()
    run_fitter(fitter, progress=False)
    torch.cuda.synchronize()
    return time.perf_counter() - t


def whole(args, device: str) -> list[dict]:
    rows = []
    for image in args.images:
        for seed in args.seeds:
            config = preset_config(args.preset, seed=seed)
            photo = photograph(image, config.size)
            target = stylize(photo)
            t = time.perf_counter()
            regions = seed_regions(make_plan(photo), photo, config.strokes)
            plan_s = time.perf_counter() - t
            row = {"image": image, "seed": seed, "plan_s": plan_s}
            for mode, graph in (("graph", True), ("eager", False)):
                fitter = Fitter(target, LIGHT_TABLE, ABSORPTION, replace(config, cuda_graph=graph), device, regions)
                seconds = timed_fit(fitter)
                row[mode] = {"fit_s": seconds, "ms_per_iteration": 1000 * seconds / config.iterations,
                             "capture_s": fitter.stats.seconds_capturing,
                             "topology_s": fitter.stats.seconds_topology,
                             "captures": fitter.stats.cuda_graph_captures,
                             "graph_error": fitter.stats.cuda_graph_error,
                             "late_growths": fitter.capacity.late_growths, "psnr": psnr(fitter)}
                print(f"{image:10s} seed {seed} {mode:5s} fit {seconds:6.2f} s "
                      f"({row[mode]['ms_per_iteration']:.3f} ms/it, {row[mode]['captures']} captures "
                      f"{row[mode]['capture_s']:.2f} s, topology {row[mode]['topology_s']:.2f} s) "
                      f"PSNR {row[mode]['psnr']:.2f} dB error {row[mode]['graph_error']}", flush=True)
            row["psnr_difference"] = row["graph"]["psnr"] - row["eager"]["psnr"]
            print(f"{image:10s} seed {seed} plan {plan_s:.1f} s, graph − eager PSNR {row['psnr_difference']:+.3f} dB",
                  flush=True)
            rows.append(row)
    return rows


def stress(args, device: str) -> list[dict]:
    topology = TopologyConfig(every=100, freeze_last=0)
    fitters = []
    for k, image in enumerate(args.images[:2]):
        config = preset_config(args.preset, size=args.size, iterations=args.iterations, strokes=args.strokes,
                               topology=topology, cuda_graph=True, seed=k)
        photo = photograph(image, config.size)
        fitter = Fitter(stylize(photo), LIGHT_TABLE, ABSORPTION, config, device)
        fitter.capacity.capacity = 256  # far too small: forces growths and recaptures
        fitters.append(fitter)
    while any(f.iteration < f.config.iterations for f in fitters):
        for f in fitters:
            if f.iteration < f.config.iterations:
                f.step()
                if f.topology_due():
                    f.apply_topology()
    torch.cuda.synchronize()
    rows = [{"captures": f.stats.cuda_graph_captures, "graph_error": f.stats.cuda_graph_error,
             "pair_capacity": f.capacity.capacity, "late_growths": f.capacity.late_growths,
             "topology_passes": f.stats.topology_passes, "psnr": psnr(f)} for f in fitters]
    for r in rows:
        print(f"stress fitter: {r}", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mode", choices=["whole", "stress"])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--images", nargs="+", default=["astronaut", "coffee", "chelsea"])
    ap.add_argument("--seeds", nargs="+", type=int, default=None, help="whole: seeds (default: 0, 1, 2 in turn)")
    ap.add_argument("--iterations", type=int, default=300, help="stress: iterations per fitter")
    ap.add_argument("--size", type=int, default=256, help="stress: fit size")
    ap.add_argument("--strokes", type=int, default=200, help="stress: strokes per fitter")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    device = resolve_device("cuda")
    print(f"device {device} ({torch.cuda.get_device_name()})", flush=True)
    if args.mode == "whole" and args.seeds is None:
        rows = []
        for k, image in enumerate(args.images):
            rows += whole(replace_args(args, images=[image], seeds=[k]), device)
    else:
        rows = (whole if args.mode == "whole" else stress)(args, device)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"gpu": torch.cuda.get_device_name(), "mode": args.mode, "rows": rows}, f, indent=2)


def replace_args(args: argparse.Namespace, **changes) -> argparse.Namespace:
    return argparse.Namespace(**{**vars(args), **changes})


if __name__ == "__main__":
    sys.exit(main())
