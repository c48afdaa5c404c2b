"""``sandwarp fit IMAGE -o OUT_DIR``."""

from __future__ import annotations

from pathlib import Path

import click
from sandwarp.cli.options import configure_fit, echo_outputs, fit_options, image_and_out_dir

from sandwarp.fit.api import fit_image
from sandwarp.plan import load_plan
from sandwarp.resources import check_output_dir


@click.command()
@image_and_out_dir("Output folder: strokes.npz, target.png, reconstruction.png, fit.json (and checkpoint.pt).")
@click.option("--plan", "plan_path", type=click.Path(path_type=Path), default=None,
              help="plan.json (or its folder) to fit by; default: plan the image here (written to OUT_DIR/plan).")
@fit_options
@click.option("--resume", is_flag=True, help="Continue from OUT_DIR/checkpoint.pt (left by Ctrl-C, a crash or a finished fit).")
def fit(image, out_dir, plan_path, no_plan, resume, **fit_flags):
    """Fit curve-guided Gaussian sand strokes to IMAGE."""
    check_output_dir(out_dir)
    if plan_path is not None and no_plan:
        raise click.UsageError("--plan and --no-plan exclude each other")
    device, config = configure_fit(image, **fit_flags)  # the image's size at the fit size first, and a slow fit said
    plan = load_plan(plan_path) if plan_path is not None else (None if no_plan else "auto")
    try:
        result = fit_image(image, out_dir, config, device, plan=plan, resume=resume)
    except KeyboardInterrupt:
        click.echo(f"Interrupted: checkpoint in {out_dir / 'checkpoint.pt'}; continue with --resume.", err=True)
        raise
    m = result.summary
    click.echo(f"fit: {m['strokes']} strokes, {m['kernels']} kernels, PSNR {m['metrics']['psnr']:.2f} dB, "
               f"SSIM {m['metrics']['ssim']:.3f}, {m['timings']['fit_s']:.1f} s")
    echo_outputs(strokes=out_dir / "strokes.npz", target=out_dir / "target.png",
                 reconstruction=out_dir / "reconstruction.png", report=out_dir / "fit.json",
                 **({"plan": out_dir / "plan" / "plan.json"} if plan == "auto" else {}))
