"""Speed of the process-video renderer (frames/s of rendering; encoding excluded), and of the physical one.

    python examples/benchmarks/video_render.py [--device auto] [--sizes 1920,512] [--frames 300]
                                               [--strokes strokes.npz] [--json OUT]
    python examples/benchmarks/video_render.py --physics [--seconds 4] [--fps 30] [--size 128]
                                               [--device cpu] [--strokes strokes.npz] [--json OUT]

The stroke set is the paper preset's size: 700 strokes × 20 points, synthetic (curved strokes
of σ 1.5–15 px on a 16:9 canvas, drawn in ``drawing_order``) unless ``--strokes`` gives a
fitted strokes.npz.  Each row renders a whole video of ``--frames`` frames with
``process_frames`` (incremental: each frame splats only the kernels laid since the previous
one) at the given long side (1920 → 1080p), as float32 frames on the host and as uint8 frames
(the path ``render-video`` uses).  For comparison, "redraw each frame" renders a dozen frames
from scratch (every stroke laid so far, in one splat), which is what the incremental renderer
avoids.  Default sizes: 1920 and 512 on CUDA, 512 on the CPU.

``--physics`` times what ``render-video --physics --seconds S --fps F --size N`` does (after a
small warm-up run that compiles the kernels): the physical process (``physics.pour_process``)
with its stage breakdown (lift and solver set-up, MPM steps, frame rendering), then the H.264
encoding of its frames, and the PSNR of its last frame against the 2D picture at the same size.
Its synthetic strokes are the preview preset's size: 400 strokes × 12 points of σ 0.4–4 px on a
128 × 85 canvas.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from sandwarp.order import order_strokes
from sandwarp.render import render_strokes
from sandwarp.strokes import Strokes, load_strokes
from sandwarp.video import output_size, process_frames, schedule_from_order
from sandwarp.warp_bridge import resolve_device


def paper_strokes(n: int = 700, k: int = 20, width: int = 512, height: int = 288, seed: int = 0,
                  sigma_px: tuple[float, float] = (1.5, 15.0)) -> Strokes:
    """N gently curved strokes of K kernels with fit-like sizes (σ log-uniform in ``sigma_px``), in drawing order."""
    rng = np.random.default_rng(seed)
    sigma = np.exp(rng.uniform(np.log(sigma_px[0]), np.log(sigma_px[1]), n))
    start = rng.uniform([0, 0], [width, height], (n, 2))
    heading = rng.uniform(0, 2 * np.pi, n)
    bend = rng.normal(0, 0.08, n)
    theta = heading[:, None] + bend[:, None] * np.arange(k)[None, :]
    step = 0.8 * sigma[:, None, None] * np.stack([np.cos(theta), np.sin(theta)], -1)
    means = start[:, None, :] + np.cumsum(step, axis=1) - step[:, :1]
    s = Strokes.from_curves(np.clip(means, 0, [width, height]), np.stack([sigma * rng.uniform(1.0, 2.5, n), sigma], 1),
                            rng.uniform(0.05, 0.5, n), height, width, angles=theta.reshape(-1), layer=sigma < 6,
                            background=[0.96, 0.93, 0.86], absorption=[0.55, 0.6, 0.7])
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


def physics_row(strokes: Strokes, seconds: float, fps: float, size: int | None, device: str) -> dict:
    """Time one physical process video as ``render-video --physics`` makes it; stage seconds are wall clock."""
    from sandwarp.physics.pour_process import PourStats, physical_process_frames
    from sandwarp.video import write_video

    n_frames = max(2, round(fps * seconds))
    list(physical_process_frames(strokes, frames=2, device=device, budget=strokes.n_kernels, pour_seconds=0.002,
                                 settle_seconds=0.0, size=size, progress=False))  # compile / warm up
    stats = PourStats()
    start = time.perf_counter()
    frames = list(physical_process_frames(strokes, frames=n_frames, device=device, size=size, progress=False,
                                          stats=stats))
    process_s = time.perf_counter() - start
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        write_video(frames, Path(tmp) / "physical.mp4", fps=fps, total=n_frames, progress=False)
        encode_s = time.perf_counter() - t
    h, w = frames[-1].shape[:2]
    picture = render_strokes(strokes, device, height=h, width=w)
    mse = float(np.mean((frames[-1].astype(np.float64) - picture) ** 2))
    return {"device": device, "strokes": strokes.n_strokes, "width": w, "height": h, "frames": n_frames,
            "particles": stats.particles, "grid": list(stats.grid), "dx_mm": 1e3 * stats.dx_m,
            "simulated_s": stats.simulated_s, "steps": stats.steps, "sleep_speed_mm_s": 1e3 * stats.sleep_speed_m_s,
            "lift_s": stats.lift_s, "simulate_s": stats.simulate_s, "render_s": stats.render_s,
            "other_s": process_s - stats.lift_s - stats.simulate_s - stats.render_s, "encode_s": encode_s,
            "total_s": process_s + encode_s, "last_frame_psnr_db": 10.0 * np.log10(1.0 / max(mse, 1e-20))}


def print_physics(r: dict) -> None:
    print(f"physical process video, {r['device']}: {r['strokes']} strokes, {r['frames']} frames of "
          f"{r['width']}x{r['height']} px")
    print(f"  {r['particles']:,} particles, grid {'x'.join(map(str, r['grid']))} (dx {r['dx_mm']:.2f} mm), "
          f"{r['steps']:,} steps over {r['simulated_s']:.3f} s simulated, sleeping below {r['sleep_speed_mm_s']:.2f} mm/s")
    for key, label in (("lift_s", "lift + solver set-up"), ("simulate_s", "MPM steps + releases"),
                       ("render_s", "frame rendering"), ("other_s", "other"), ("encode_s", "H.264 encoding"),
                       ("total_s", "total")):
        print(f"  {label:<22} {r[key]:8.2f} s")
    print(f"  {'per step':<22} {1e3 * r['simulate_s'] / max(r['steps'], 1):8.2f} ms")
    print(f"  last frame vs the 2D picture: {r['last_frame_psnr_db']:.2f} dB PSNR")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="auto")
    ap.add_argument("--sizes", default=None, help="comma-separated long sides, px (default 1920,512 on CUDA, 512 on CPU)")
    ap.add_argument("--frames", type=int, default=300, help="frames per video (10 s at 30 fps)")
    ap.add_argument("--strokes", default=None, help="a strokes.npz to render instead of the synthetic set")
    ap.add_argument("--repeats", type=int, default=2, help="videos per row; the best is reported")
    ap.add_argument("--json", default=None, help="write the rows as JSON here")
    ap.add_argument("--physics", action="store_true", help="time the physical process video instead")
    ap.add_argument("--seconds", type=float, default=4.0, help="--physics: video length, s")
    ap.add_argument("--fps", type=float, default=30.0, help="--physics: frames per second")
    ap.add_argument("--size", type=int, default=128, help="--physics: long side of the video, px")
    args = ap.parse_args(argv)

    device = resolve_device(args.device)
    if args.physics:
        strokes = (load_strokes(args.strokes, require_order=True) if args.strokes
                   else paper_strokes(n=400, k=12, width=128, height=85, sigma_px=(0.4, 4.0)))
        row = physics_row(strokes, args.seconds, args.fps, args.size, device)
        print_physics(row)
        if args.json:
            with open(args.json, "w") as f:
                json.dump({"benchmark": "video_render_physics", "rows": [row]}, f, indent=2)
            print(f"wrote {args.json}", file=sys.stderr)
        return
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
