"""``sandwarp run IMAGE -o OUT_DIR``: plan → fit → process video [→ lift → simulate → physical video]."""

from __future__ import annotations

import click
from sandwarp.cli.options import configure_fit, echo_outputs, fit_options, image_and_out_dir

from sandwarp.fit.api import fit_image
from sandwarp.physics.lift import lift_strokes
from sandwarp.physics.particles import save_particles
from sandwarp.physics.pour_process import physical_process_frames
from sandwarp.physics.simulate import simulate
from sandwarp.physics.wipes import lifted_wipes
from sandwarp.resources import check_output_dir
from sandwarp.video import render_process_video, write_video


@click.command()
@image_and_out_dir("Output folder for every stage's files.")
@fit_options
@click.option("--fps", type=click.FloatRange(1, 240), default=30.0, show_default=True, help="Video frame rate.")
@click.option("--seconds", type=click.FloatRange(0.5, 3600), default=12.0, show_default=True,
              help="Length of the drawing-process video.")
@click.option("--physics", is_flag=True,
              help="Also lift the strokes to sand particles, settle them (sim/), and pour them as simulated sand "
                   "(physical.mp4).")
def run(image, out_dir, no_plan, fps, seconds, physics, **fit_flags):
    """Turn IMAGE into a sand-painting process: every stage, on the preset that suits the device."""
    check_output_dir(out_dir)
    device, config = configure_fit(image, **fit_flags)
    click.echo("[1/2] plan + fit" if not physics else "[1/4] plan + fit", err=True)
    result = fit_image(image, out_dir, config, device, plan=None if no_plan else "auto")
    m = result.summary
    click.echo(f"fit: {m['strokes']} strokes, PSNR {m['metrics']['psnr']:.2f} dB, {m['timings']['fit_s']:.1f} s",
               err=True)
    click.echo("[2/2] drawing-process video" if not physics else "[2/4] drawing-process video", err=True)
    video = render_process_video(result.strokes, out_dir / "process.mp4", fps=fps, seconds=seconds, device=device)
    outputs = {"plan": out_dir / "plan" / "plan.json"} if not no_plan else {}
    outputs.update(strokes=out_dir / "strokes.npz", target=out_dir / "target.png",
                   reconstruction=out_dir / "reconstruction.png", report=out_dir / "fit.json", video=video)
    if physics:
        click.echo("[3/4] lift + settle the sand", err=True)
        on_gpu = device.startswith("cuda")
        particles = lift_strokes(result.strokes, budget=1_000_000 if on_gpu else 20_000)
        save_particles(out_dir / "particles.npz", particles)
        wipes = lifted_wipes(particles)  # the wipes as finger passes over the lifted sand, then it settles
        settle = (0.5 if on_gpu else 0.1) + max((a.start + a.duration for a in wipes), default=0.0)
        simulate(particles, wipes, seconds=settle, device=device, out_dir=out_dir / "sim")
        click.echo("[4/4] physical drawing process", err=True)
        n_frames = max(2, round(fps * seconds))
        frames = physical_process_frames(result.strokes, frames=n_frames, device=device)
        physical = write_video(frames, out_dir / "physical.mp4", fps=fps, total=n_frames)
        outputs.update(particles=out_dir / "particles.npz", simulation=out_dir / "sim", physical_video=physical)
    echo_outputs(**outputs)
