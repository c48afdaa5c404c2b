"""Speed of the fit: tile-binned Warp splat vs a dense torch splat, and one full fit iteration.

    python examples/benchmarks/fit_iteration.py [--preset paper|preview] [--device auto] [--json OUT]

Prints a table. Rows:
- splat fwd+bwd, Warp tile-binned, and the dense torch reference (all pixels × all kernels, in
  chunks of kernels so it fits in memory), on the same strokes (a state after warm-up steps);
- one full iteration of the preset (splat forward + backward, regularizers, Adan step, StepLR);
  on CUDA both eagerly (the default) and replayed from a CUDA graph (``--cuda-graph``);
- the whole fit of the preset (iterations with topology; eager, or from CUDA graphs with
  --cuda-graph), when --full is given.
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

from sandwarp.fit.api import run_fitter
from sandwarp.fit.config import preset_config
from sandwarp.fit.engine import Fitter
from sandwarp.images import resize_long_side
from sandwarp.reference import splat_density_reference
from sandwarp.splat import splat_density
from sandwarp.stylize import ABSORPTION, LIGHT_TABLE, stylize
from sandwarp.warp_bridge import resolve_device


def sync(device):
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def timed(fn, device, repeats):
    fn()
    sync(device)
    t = time.perf_counter()
    for _ in range(repeats):
        fn()
    sync(device)
    return (time.perf_counter() - t) / repeats


def dense_fwd_bwd(means, angles, scales, opacity, offsets, h, w, chunk):
    """Dense torch splat (compact profile) in chunks of strokes, forward + backward of Σ S·g."""
    g = torch.ones(h, w, device=means.device)
    n = scales.shape[0]
    offs = offsets.cpu().numpy()
    for s0 in range(0, n, chunk):
        s1 = min(n, s0 + chunk)
        p0, p1 = int(offs[s0]), int(offs[s1])
        sub = [t.detach().requires_grad_() for t in (means[p0:p1], angles[p0:p1], scales[s0:s1], opacity[s0:s1])]
        local = offsets[s0:s1 + 1] - offsets[s0]
        (splat_density_reference(*sub, local, h, w) * g).sum().backward()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default=None)
    ap.add_argument("--device", default="auto")
    ap.add_argument("--image", default="astronaut", help="a skimage.data photograph")
    ap.add_argument("--warmup", type=int, default=None, help="fit steps before timing (default: 10%% of the preset)")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--full", action="store_true", help="also time the whole fit of the preset")
    ap.add_argument("--cuda-graph", action="store_true", help="the whole fit replayed from CUDA graphs")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    device = resolve_device(args.device)
    preset = args.preset or ("paper" if device.startswith("cuda") else "preview")
    config = preset_config(preset, cuda_graph=args.cuda_graph)
    photo = getattr(skimage.data, args.image)().astype(np.float32) / 255
    if photo.ndim == 2:
        photo = np.repeat(photo[..., None], 3, axis=2)
    target = stylize(resize_long_side(photo, config.size))
    h, w = target.shape[:2]
    fitter = Fitter(target, LIGHT_TABLE, ABSORPTION, config, device)
    warmup = args.warmup if args.warmup is not None else config.iterations // 10
    for _ in range(warmup):
        fitter.step()
        if fitter.topology_due():
            fitter.apply_topology()
    repeats = args.repeats or (200 if device.startswith("cuda") else 20)
    p = fitter.params
    with torch.no_grad():
        tensors = (p.means_px().contiguous(), p.angles.detach().clone(), p.scales_px().contiguous(),
                   p.opacity().contiguous(), p.offsets)

    def warp_fwd_bwd():
        leaves = [t.detach().requires_grad_() for t in tensors[:4]]
        splat_density(*leaves, tensors[4], h, w).sum().backward()

    rows = []

    def row(name, seconds):
        rows.append((name, seconds))
        print(f"{name:52s} {1000 * seconds:10.3f} ms", flush=True)

    cuda = device.startswith("cuda")
    print(f"device {device}; preset {preset}; {h}x{w}; {p.n_strokes} strokes, {p.n_points} kernels; "
          f"whole fit with CUDA graph {'on' if config.cuda_graph and cuda else 'off'}", flush=True)
    t_warp = timed(warp_fwd_bwd, device, repeats)
    row("splat fwd+bwd, Warp tile-binned", t_warp)
    chunk = 64 if device.startswith("cuda") else 16
    t_dense = timed(lambda: dense_fwd_bwd(*tensors, h, w, chunk), device, max(1, repeats // 50))
    row("splat fwd+bwd, dense torch", t_dense)
    for mode, graph in (("eager", False), ("CUDA graph", True)) if cuda else (("eager", False),):
        fitter.config = replace(config, cuda_graph=graph)
        row(f"full iteration, {mode} (splat, regularizers, Adan, StepLR)", timed(fitter.step, device, repeats))
    result = {"device": device, "gpu": torch.cuda.get_device_name() if cuda else None,
              "preset": preset, "size": [h, w], "strokes": p.n_strokes, "kernels": p.n_points,
              "cuda_graph": config.cuda_graph and cuda,
              "ms": {name: 1000 * t for name, t in rows}, "dense_over_warp": t_dense / t_warp}
    if args.full:
        full = Fitter(target, LIGHT_TABLE, ABSORPTION, config, device)
        sync(device)
        t = time.perf_counter()
        run_fitter(full, progress=False)
        sync(device)
        total = time.perf_counter() - t
        with torch.no_grad():
            mse = float(((full.render()[1] - full.target) ** 2).mean())
        row(f"whole fit, {config.iterations} iterations with topology", total)
        result["full_fit_s"] = total
        result["full_fit_ms_per_iteration"] = 1000 * total / config.iterations
        result["full_fit_psnr"] = -10 * np.log10(mse)
    print(f"dense / Warp splat: {t_dense / t_warp:.1f}x")
    if "full_fit_psnr" in result:
        print(f"whole-fit PSNR: {result['full_fit_psnr']:.2f} dB")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    sys.exit(main())
