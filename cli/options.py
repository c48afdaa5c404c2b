"""Options shared by several commands (fit's options are also run's)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import click

from sandwarp.cli.common import device_option
from sandwarp.errors import SandwarpError
from sandwarp.fit.config import PRESETS, FitConfig, preset_config
from sandwarp.warp_bridge import resolve_device

FIT_OPTIONS = [
    click.option("--preset", type=click.Choice(sorted(PRESETS)), default=None,
                 help="paper: 700 strokes × 20 points, 10,000 iterations at 512 px; preview: minutes on a CPU. "
                      "Default: paper on a GPU, preview on a CPU."),
    click.option("--iterations", type=click.IntRange(1, 1_000_000), default=None, help="Optimisation steps."),
    click.option("--strokes", type=click.IntRange(1, 200_000), default=None, help="Initial number of curves."),
    click.option("--points", type=click.IntRange(1, 500), default=None, help="Gaussian points per curve."),
    click.option("--size", type=click.IntRange(16, 8192), default=None, help="Long side of the fit, px."),
    device_option,
    click.option("--seed", type=int, default=None, help="Random seed of the initialisation."),
    click.option("--no-curve-guidance", is_flag=True,
                 help="Ablation CG: every kernel its own stroke; no shared scale/opacity, spring or smoothness."),
    click.option("--additive", is_flag=True,
                 help="Ablation SR: additive light on a dark canvas instead of subtractive absorption."),
    click.option("--no-stroke-merge", is_flag=True, help="Ablation SM: no stroke merging."),
    click.option("--no-stroke-split", is_flag=True, help="Ablation SS: no stroke splitting."),
    click.option("--no-plan", is_flag=True,
                 help="Ablation SP: no semantic plan (uniform seeds, no region terms, order by size and place)."),
    click.option("--wipes", type=click.IntRange(0, 200_000), default=None,
                 help="Wipe strokes (they take sand away, S = max(D − W, 0)), out of --strokes. "
                      "Default: chosen from the image's light marks inside dark areas (0 without any)."),
    click.option("--no-wipe", is_flag=True, help="Ablation: deposits only (the same as --wipes 0)."),
    click.option("--cuda-graph/--no-cuda-graph", default=FitConfig.cuda_graph, show_default=True,
                 help="On CUDA, replay each iteration from a captured CUDA graph (experimental; "
                      "an iteration 14x faster on an H100), or run it eagerly."),
]


def fit_options(command):
    """Decorate a command with the fit options above."""
    for option in reversed(FIT_OPTIONS):
        command = option(command)
    return command


def image_and_out_dir(out_help: str):
    """Decorate a command with the IMAGE argument (a file) and the required ``-o/--out`` folder,
    passed as ``image`` and ``out_dir`` (``Path``s); ``out_help`` says what the folder receives."""
    def decorate(command):
        command = click.option("-o", "--out", "out_dir", required=True, type=click.Path(path_type=Path),
                               help=out_help)(command)
        return click.argument("image", type=click.Path(dir_okay=False, path_type=Path))(command)
    return decorate


def device_and_preset(device: str, preset: str | None) -> tuple[str, str]:
    """Resolve ``--device`` and the default preset, saying which were taken."""
    resolved = resolve_device(device)
    chosen = preset or ("paper" if resolved.startswith("cuda") else "preview")
    click.echo(f"device: {resolved}; preset: {chosen}{'' if preset else ' (default for this device)'}", err=True)
    return resolved, chosen


def fit_config_from_options(preset: str, iterations, strokes, points, size, seed, no_curve_guidance,
                            additive, no_stroke_merge, no_stroke_split, cuda_graph=FitConfig.cuda_graph,
                            wipes: int | None = None, no_wipe: bool = False):
    """The preset with the command-line overrides applied.

    Raises:
        SandwarpError: ``--wipes`` with ``--no-wipe``, or not fewer than the strokes.
    """
    if no_wipe and wipes not in (None, 0):
        raise SandwarpError(f"--no-wipe and --wipes {wipes} exclude each other")
    config = preset_config(preset, iterations=iterations, strokes=strokes, points=points, size=size, seed=seed)
    topology = replace(config.topology, merge=not no_stroke_merge and not no_curve_guidance,
                       split=not no_stroke_split and not no_curve_guidance)
    if wipes is not None and wipes >= config.strokes:
        raise SandwarpError(f"--wipes {wipes}: wipes come out of the {config.strokes} strokes (--strokes), "
                            "so there must be fewer")
    return replace(config, curve_guidance=not no_curve_guidance, additive=additive, topology=topology,
                   cuda_graph=cuda_graph, wipes=0 if no_wipe else wipes)


# One fit iteration on the CPU, measured on a 2-core development machine (preview preset, 4,800
# kernels, 85x128 to 300x451 px): about 0.59 µs per pixel plus 3.4 µs per kernel.
CPU_SECONDS_PER_PIXEL = 0.59e-6
CPU_SECONDS_PER_KERNEL = 3.4e-6
SLOW_FIT_SECONDS = 600.0  # warn before a fit expected to take longer than this


def fit_seconds_estimate(fit_width: int, fit_height: int, config) -> float:
    """Rough wall time (s) of a CPU fit of ``config`` at fit_width × fit_height px."""
    per_iteration = (fit_width * fit_height * CPU_SECONDS_PER_PIXEL
                     + config.strokes * config.points * CPU_SECONDS_PER_KERNEL)
    return per_iteration * config.iterations


def _duration(seconds: float) -> str:
    if seconds >= 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 60:.0f} min" if seconds >= 60 else f"{seconds:.0f} s"


def configure_fit(image, preset: str | None, device: str, **flags) -> tuple[str, FitConfig]:
    """(device, FitConfig) of the fit options: the device and preset resolved and said on stderr,
    the preset with ``flags`` (``fit_config_from_options``'s overrides) applied, and IMAGE checked
    against it (``check_fit_image``)."""
    device, preset = device_and_preset(device, preset)
    config = fit_config_from_options(preset, **flags)
    check_fit_image(image, config, device)
    return device, config


def check_fit_image(image, config, device: str) -> None:
    """Refuse a bad IMAGE from its header alone (missing, not an image, too small at the fit size, too
    large), and on the CPU warn, before starting, when the fit will take long."""
    from sandwarp.images import image_header, resized_size

    width, height = image_header(image, config.size)
    fw, fh = resized_size(width, height, config.size)
    if device != "cpu":
        return
    estimate = fit_seconds_estimate(fw, fh, config)
    if estimate > SLOW_FIT_SECONDS:
        click.secho(f"warning: a fit at {fw}x{fh} px with {config.iterations:,} iterations takes about "
                    f"{_duration(estimate)} on this CPU (a rough estimate); a smaller --size or --iterations, or a "
                    f"GPU (--device cuda), is faster. Ctrl-C keeps a checkpoint for --resume.", fg="yellow", err=True)


def echo_outputs(**paths) -> None:
    for name, path in paths.items():
        click.echo(f"{name:>15}: {path}")

