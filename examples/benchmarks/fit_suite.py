"""What the benchmarks that fit a list of images share (``ablation.py``, ``wipe_gain.py``): their
common arguments and checks, the sizes they fit at on a CPU, the topology schedule scaled with the
iterations, and the ``Error: …`` exit.

The scripts import it by name: Python puts a script's own folder first on ``sys.path``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Callable

from sandwarp.errors import SandwarpError
from sandwarp.fit.config import PRESETS, FitConfig

MIN_TOPOLOGY_EVERY = 5  # iterations between topology passes at the least, however short the fit


def scaled_topology(cfg: FitConfig, preset: str) -> FitConfig:
    """``cfg`` with the preset's topology interval and frozen last iterations scaled by
    cfg.iterations / the preset's iterations (the interval at least ``MIN_TOPOLOGY_EVERY``), so a
    short fit gets as many topology passes per iteration as the preset; unchanged at the preset's
    iterations."""
    base = PRESETS[preset]
    if cfg.iterations == base.iterations:
        return cfg
    ratio = cfg.iterations / base.iterations
    return replace(cfg, topology=replace(cfg.topology,
                                         every=max(MIN_TOPOLOGY_EVERY, round(base.topology.every * ratio)),
                                         freeze_last=round(base.topology.freeze_last * ratio)))


def add_size_arguments(ap: argparse.ArgumentParser, size_help: str, strokes_help: str) -> None:
    """``--size`` (px), ``--strokes`` and ``--iterations``: unset, the preset's or the CPU default
    (``fit_sizes``)."""
    ap.add_argument("--size", type=int, default=None, help=size_help)
    ap.add_argument("--strokes", type=int, default=None, help=strokes_help)
    ap.add_argument("--iterations", type=int, default=None)


def add_output_arguments(ap: argparse.ArgumentParser) -> None:
    """``--keep`` (a folder for every fit's output) and ``--json`` (a file for all numbers)."""
    ap.add_argument("--keep", default=None, help="keep every fit's output folder under this folder")
    ap.add_argument("--json", default=None, help="write all numbers to this JSON file")


def parse_suite_args(ap: argparse.ArgumentParser, argv, lows: dict[str, int]) -> argparse.Namespace:
    """The parsed arguments, ``--images`` (comma-separated) as a list of names; an argument error
    where it names none or an option of ``lows`` (option name → least value) is set below it."""
    args = ap.parse_args(argv)
    args.images = [s.strip() for s in args.images.split(",") if s.strip()]
    if not args.images:
        ap.error("--images names no image")
    for name, low in lows.items():
        value = getattr(args, name)
        if value is not None and value < low:
            ap.error(f"--{name} must be at least {low}")
    return args


def fit_sizes(args: argparse.Namespace, on_gpu: bool, cpu_defaults: dict[str, int]) -> dict:
    """The options of ``cpu_defaults`` (size, strokes, iterations) as given, or, unset on a CPU, their
    CPU default (None, the preset's own, on a GPU)."""
    return {k: getattr(args, k) if getattr(args, k) is not None or on_gpu else cpu_defaults[k] for k in cpu_defaults}


def run_or_exit(run: Callable[[argparse.Namespace], None], args: argparse.Namespace) -> None:
    """``run(args)``, a ``SandwarpError`` ending the script with its ``Error: …`` line."""
    try:
        run(args)
    except SandwarpError as exc:
        raise SystemExit(f"Error: {exc}") from None
