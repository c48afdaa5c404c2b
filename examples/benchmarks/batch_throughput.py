"""Throughput of ``sandwarp batch`` on the CPU: 8 small images with 2 workers against one after another.

    python examples/benchmarks/batch_throughput.py [--workers 2] [--size 96] [--strokes 60] [--points 6]
                                                   [--iterations 300] [--json OUT]

Eight skimage photographs go through ``run_batch`` (the local engine, ``--device cpu``, a
2-frame video) twice: with one worker, so the images run one after another, and with
``--workers``. A one-image batch first starts the worker server (imports torch and Warp), so
both timed batches measure the images, not the start; one after another in one process is
also cheaper than a loop of ``sandwarp run`` commands, which would import everything per
image. The table gives each batch's wall time and images per hour, and the ratio parallel /
serial (the target is ≤ 0.6 with 2 workers); it also checks that both batches made the same
strokes for every image.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import skimage.data
from PIL import Image

from sandwarp.batch import run_batch

PHOTOS = ("astronaut", "camera", "chelsea", "coffee", "rocket", "immunohistochemistry", "hubble_deep_field", "coins")


def write_photos(folder: Path, side: int = 128) -> list[Path]:
    """The eight photographs as PNGs of at most ``side`` px a side."""
    paths = []
    for name in PHOTOS:
        image = Image.fromarray(getattr(skimage.data, name)())
        image.thumbnail((side, side))
        paths.append(folder / f"{name}.png")
        image.save(paths[-1])
    return paths


def timed_batch(images: list[Path], out: Path, config: dict, workers: int) -> float:
    """Wall time (s) of one batch; every image must be done."""
    t = time.perf_counter()
    result = run_batch(images, out, config, workers=workers, progress=False)
    seconds = time.perf_counter() - t
    if result.failed:
        sys.exit(f"images failed: {result.failed} (see {out / 'manifest.json'})")
    return seconds


def same_strokes(a: Path, b: Path) -> bool:
    with np.load(a) as x, np.load(b) as y:
        return all(np.array_equal(x[k], y[k]) for k in x.files if k != "meta")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--size", type=int, default=96)
    parser.add_argument("--strokes", type=int, default=60)
    parser.add_argument("--points", type=int, default=6)
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    config = {"size": args.size, "strokes": args.strokes, "points": args.points, "iterations": args.iterations,
              "device": "cpu", "fps": 1.0, "seconds": 0.5}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        images = write_photos(tmp)
        timed_batch(images[:1], tmp / "warm-up", config, workers=1)
        serial = timed_batch(images, tmp / "serial", config, workers=1)
        parallel = timed_batch(images, tmp / "parallel", config, workers=args.workers)
        identical = all(same_strokes(tmp / "serial" / p.stem / "strokes.npz", tmp / "parallel" / p.stem / "strokes.npz")
                        for p in images)
    figures = {"images": len(images), "config": config, "workers": args.workers, "serial_s": serial,
               "parallel_s": parallel, "ratio": parallel / serial, "identical_strokes": identical}
    print(f"{'batch':<22}{'wall s':>8}{'images/hour':>13}")
    for label, seconds in (("one after another", serial), (f"{args.workers} workers", parallel)):
        print(f"{label:<22}{seconds:>8.1f}{3600 * len(images) / seconds:>13.0f}")
    print(f"ratio {args.workers} workers / one after another: {figures['ratio']:.2f} (target ≤ 0.6); "
          f"strokes identical: {identical}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
