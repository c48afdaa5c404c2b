"""``sandwarp render-video STROKES|SIM_DIR -o VIDEO``: the drawing process as .mp4 or .gif."""

from __future__ import annotations

from pathlib import Path

import click

from sandwarp.errors import SandwarpError
from sandwarp.strokes import load_strokes
from sandwarp.video import check_frames_dir, check_video_path, process_frames, schedule_from_order, write_video
from sandwarp.warp_bridge import resolve_device


def _physical_frames(source: Path, strokes_path: Path | None, n_frames: int, size, device: str, marker: bool):
    """Frames of the physical (MPM sand) process, from the physics package."""
    try:
        from sandwarp.physics.pour_process import physical_process_frames
    except ImportError:
        raise SandwarpError("the physical process video is not available in this build "
                            "(sandwarp.physics.pour_process.physical_process_frames is missing)") from None
    if strokes_path is None:
        raise SandwarpError(f"{source} holds no strokes.npz to pour")
    strokes = load_strokes(strokes_path, require_order=True)
    return physical_process_frames(strokes, n_frames=n_frames, size=size, device=device, marker=marker)


@click.command("render-video")
@click.argument("source", type=click.Path(path_type=Path))
@click.option("-o", "--out", "out", required=True, type=click.Path(path_type=Path),
              help="Video file: .mp4 (H.264, plays in browsers) or .gif.")
@click.option("--fps", type=click.FloatRange(1, 240), default=30.0, show_default=True, help="Frames per second.")
@click.option("--seconds", type=click.FloatRange(0.1, 3600), default=10.0, show_default=True,
              help="Length of the video.")
@click.option("--hold", type=click.FloatRange(0, 60), default=1.0, show_default=True,
              help="Seconds the finished picture stays at the end (at most half the video).")
@click.option("--size", type=click.IntRange(16, 8192), default=None,
              help="Long side of the video, px (default: the strokes' image size).")
@click.option("--frames", "frames_dir", type=click.Path(path_type=Path), default=None,
              help="Also write every frame as a PNG into this folder.")
@click.option("--marker/--no-marker", default=False, show_default=True, help="A dot where sand is falling.")
@click.option("--device", default="auto", show_default=True, help="auto, cpu or cuda[:N].")
@click.option("--physics", is_flag=True, help="Pour the strokes as simulated sand (MPM) instead of the 2D rendering.")
def render_video(source, out, fps, seconds, hold, size, frames_dir, marker, device, physics):
    """Render the drawing process of SOURCE (strokes.npz, a fit folder, or a simulation folder)."""
    check_video_path(out)
    if frames_dir is not None:
        check_frames_dir(frames_dir)
    try:
        device = resolve_device(device)
    except ValueError as exc:
        raise SandwarpError(str(exc)) from None
    n_frames = max(2, round(fps * seconds))
    if source.is_dir():
        strokes_path = source / "strokes.npz" if (source / "strokes.npz").is_file() else None
        is_sim = (source / "final.npz").is_file()
        if not is_sim and strokes_path is None:
            raise SandwarpError(f"{source} holds neither strokes.npz (a fit) nor final.npz (a simulation)")
    elif source.is_file():
        strokes_path, is_sim = source, False
    else:
        raise SandwarpError(f"strokes file not found: {source}")
    if physics or is_sim:
        frames = _physical_frames(source, strokes_path, n_frames, size, device, marker)
        label = "physical"
    else:
        strokes = load_strokes(strokes_path, require_order=True)
        schedule = schedule_from_order(strokes, hold=min(hold / seconds, 0.5))
        frames = process_frames(strokes, schedule, n_frames, size=size, device=device, marker=marker, as_uint8=True)
        label = f"{strokes.n_strokes} strokes"
    click.echo(f"device: {device}; {n_frames} frames at {fps:g} fps ({label})", err=True)
    write_video(frames, out, fps=fps, total=n_frames, frames_dir=frames_dir)
    click.echo(f"{'video':>15}: {out}")
    if frames_dir is not None:
        click.echo(f"{'frames':>15}: {frames_dir}")
