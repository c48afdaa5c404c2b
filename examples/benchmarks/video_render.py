"""Speed of the process-video renderer (frames/s of rendering; encoding excluded).

    python examples/benchmarks/video_render.py [--device auto] [--sizes 1920,512] [--frames 300]
                                               [--strokes strokes.npz] [--json OUT]

The stroke set is the paper preset's size: 700 strokes × 20 points, synthetic (curved strokes
of σ 1.5–15 px on a 16:9 canvas, drawn in ``drawing_order``) unless ``--strokes`` gives a
fitted strokes.npz.  Each row renders a whole video of ``--frames`` frames with
``process_frames`` (incremental: each frame splats only the kernels laid since the previous
one) at the given long side (1920 → 1080p), as float32 frames on the host and as uint8 frames
(the path ``render-video`` uses).  For comparison, "redraw each frame" renders a dozen frames
from scratch (every stroke laid so far, in one splat), which is what the incremental renderer
avoids.  Default sizes: 1920 and 512 on CUDA, 512 on the CPU.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import torch

from sandwarp.order import order_strokes
from sandwarp.render import render_strokes
from sandwarp.strokes import Strokes, load_strokes
from sandwarp.video import output_size, process_frames, schedule_from_order
from sandwarp.warp_bridge import resolve_device


def paper_strokes(n: int = 700, k: int = 20, width: int = 512, height: int = 288, seed: int = 0) -> Strokes:
    """N gently curved strokes of K kernels with fit-like sizes, in drawing order."""
    rng = np.random.default_rng(seed)
    sigma = np.exp(rng.uniform(np.log(1.5), np.log(15.0), n))
    start = rng.uniform([0, 0], [width, height], (n, 2))
    heading = rng.uniform(0, 2 * np.pi, n)
    bend = rng.normal(0, 0.08, n)
    theta = heading[:, None] + bend[:, None] * np.arange(k)[None, :]
    step = 0.8 * sigma[:, None, None] * np.stack([np.cos(theta), np.sin(theta)], -1)
    means = start[:, None, :] + np.cumsum(step, axis=1) - step[:, :1]
    s = Strokes(height=height, width=width, background=np.array([0.96, 0.93, 0.86], np.float32),
                absorption=np.array([0.55, 0.6, 0.7], np.float32), offsets=(np.arange(n + 1) * k).astype(np.int32),
                means=np.clip(means.reshape(-1, 2), 0, [width, height]).astype(np.float32),
                angles=theta.reshape(-1).astype(np.float32),
                scales=np.stack([sigma * rng.uniform(1.0, 2.5, n), sigma], 1).astype(np.float32),
                opacity=rng.uniform(0.05, 0.5, n).astype(np.float32), region=np.full(n, -1, np.int32),
                layer=(sigma < 6).astype(np.int32), order=np.arange(n, dtype=np.int32))
    return order_strokes(s)


def frames_per_second(strokes: Strokes, schedule, n_frames: int, size: int, device: str, as_uint8: bool) -> float:
    t = time.perf_counter()
    count = sum(1 for _ in process_frames(strokes, schedule, n_frames, size=size, device=device, as_uint8=as_uint8))
    return count / (time.perf_counter() - t)


def naive_frames_per_second(strokes: Strokes, n_frames: int, size: int, device: str, samples: int = 12) -> float:
    """For comparison: every frame re-rendered from scratch (all strokes laid so far), at stroke granularity."""
    h, w = output_size(strokes, size)
    seq = np.argsort(strokes.order)
    picks = np.linspace(0, strokes.n_strokes, samples).astype(int)
    threads = torch.get_num_threads()
    if device == "cpu":
        torch.set_num_threads(1)  # as process_frames does on the CPU
    try:
        t = time.perf_counter()
        for m in picks:
            render_strokes(strokes, device, subset=seq[:m], height=h, width=w)
        return samples / (time.perf_counter() - t)
    finally:
        torch.set_num_threads(threads)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="auto")
    ap.add_argument("--sizes", default=None, help="comma-separated long sides, px (default 1920,512 on CUDA, 512 on CPU)")
    ap.add_argument("--frames", type=int, default=300, help="frames per video (10 s at 30 fps)")
    ap.add_argument("--strokes", default=None, help="a strokes.npz to render instead of the synthetic set")
    ap.add_argument("--repeats", type=int, default=2, help="videos per row; the best is reported")
    ap.add_argument("--json", default=None, help="write the rows as JSON here")
    args = ap.parse_args(argv)

    device = resolve_device(args.device)
    sizes = [int(x) for x in (args.sizes or ("1920,512" if device.startswith("cuda") else "512")).split(",")]
    strokes = load_strokes(args.strokes, require_order=True) if args.strokes else paper_strokes()
    schedule = schedule_from_order(strokes)
    list(process_frames(strokes, schedule, 8, size=64, device=device))        # compile / warm up

    rows = []
    for size in sizes:
        h, w = output_size(strokes, size)
        row = {"device": device, "strokes": strokes.n_strokes, "kernels": strokes.n_kernels,
               "width": w, "height": h, "frames": args.frames}
        for key, as_uint8 in (("fps_float32", False), ("fps_uint8", True)):
            row[key] = max(frames_per_second(strokes, schedule, args.frames, size, device, as_uint8)
                           for _ in range(args.repeats))
        row["fps_redraw_each_frame"] = naive_frames_per_second(strokes, args.frames, size, device)
        rows.append(row)

    print(f"{'device':<8} {'strokes':>7} {'kernels':>7} {'frame':>11} {'frames':>6} "
          f"{'frames/s f32':>12} {'frames/s u8':>11} {'redraw each frame':>17}")
    for r in rows:
        print(f"{r['device']:<8} {r['strokes']:>7} {r['kernels']:>7} {r['width']:>5}x{r['height']:<5} "
              f"{r['frames']:>6} {r['fps_float32']:>12.1f} {r['fps_uint8']:>11.1f} {r['fps_redraw_each_frame']:>17.1f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"benchmark": "video_render", "rows": rows}, f, indent=2)
        print(f"wrote {args.json}", file=sys.stderr)


if __name__ == "__main__":
    main()
