"""``sandwarp simulate``: settle the sand under gravity, apply the timed edits, write SIM_DIR.

SIM_DIR holds ``final.npz`` (sandwarp.particles/1), ``final.png`` (top-down Beer–Lambert
render), ``oblique.png`` (shaded oblique view of the final sand), ``frames/00000.png …`` (one
top-down render every 1/fps simulated seconds, t = 0 first) and ``sim.json`` (format
``sandwarp.sim/1``: fps, seconds, frame count, device, steps, timings, masses).  Everything is
written into a temporary sibling first, so an error or Ctrl-C leaves no partial SIM_DIR.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sandwarp import safe_json
from sandwarp.atomic import atomic_dir
from sandwarp.errors import SandwarpError
from sandwarp.images import save_png
from sandwarp.physics.config import SimConfig
from sandwarp.physics.edits import Action
from sandwarp.physics.particles import Particles, save_particles
from sandwarp.physics.render import beer_lambert, column_maps, footprint_sigma, render_views
from sandwarp.physics.runner import EditRunner
from sandwarp.physics.schedule import EditSchedule, unit_volume
from sandwarp.physics.schedule import pour_particle_count as pour_particle_count  # the CLI's memory estimate
from sandwarp.physics.solver import MAX_CONTACTS, MPMSolver
from sandwarp.progress import progress_bar
from sandwarp.resources import check_disk

SIM_FORMAT = "sandwarp.sim/1"
MAX_FRAMES = 100_000  # frames one simulate run writes
MAX_FPS = 1000.0


@dataclass
class SimResult:
    """What ``simulate`` returns: the final sand and the run's record (as in sim.json)."""

    final: Particles
    record: dict


def simulate(particles: Particles, edits: list[Action] | None = None, seconds: float = 1.0, device: str = "cpu",
             out_dir: str | os.PathLike | None = None, fps: float = 30.0, frames: bool = True,
             config: SimConfig = SimConfig(), progress: bool = True, seed: int = 0) -> SimResult:
    """Simulate ``seconds`` of sand with ``edits``; write SIM_DIR to ``out_dir`` when given.

    Args:
        particles: the sand at t = 0 (its domain and material are used).
        edits: validated actions (``edits.load_edits``).
        seconds: simulated time, s.
        device: ``"cpu"`` or ``"cuda:N"``.
        out_dir: SIM_DIR to write (None: only return the result).
        fps: frames per simulated second.
        frames: write frames/ (False: only the final state).
        config: solver settings.
        progress: tqdm bar on stderr.
        seed: seed of the pour emission.
    """
    edits = list(edits or [])
    if not (math.isfinite(seconds) and seconds > 0):
        raise SandwarpError(f"simulate: seconds must be positive, got {seconds}")
    if not (math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise SandwarpError(f"simulate: fps must be in (0, {MAX_FPS:g}], got {fps}")
    n_frame_times = int(math.floor(seconds * fps + 1e-9)) + 1
    if n_frame_times > MAX_FRAMES:
        raise SandwarpError(f"simulate: {seconds:g} s at {fps:g} fps is {n_frame_times:,} frames; at most "
                            f"{MAX_FRAMES:,} (lower --seconds or --fps)")
    unit = unit_volume(particles)
    schedule = EditSchedule(edits, particles, unit)
    schedule.check_overlaps(MAX_CONTACTS)
    dom = particles.domain
    if out_dir is not None:
        h, w = dom.image_size
        png = h * w * 3 // 2 + 4096  # a frame's PNG, generously (sand pictures compress to less)
        need = (n_frame_times * png if frames else 0) + 3 * png + 64 * (particles.count + 1)
        check_disk(Path(out_dir).absolute().parent, need, "simulate's frames and final state",
                   "lower --seconds or --fps")
    solver = MPMSolver(particles, config, device, capacity=particles.count + schedule.pour_particles(seconds))
    runner = EditRunner(solver, schedule, seed)
    sigma = footprint_sigma(particles.positions, dom.image_size, dom.world_per_pixel) if particles.count else 1.0
    wall0 = time.time()
    bar = progress_bar(total=round(seconds, 6), unit="s", desc="simulate", enabled=progress,
                       bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s sim [{elapsed}<{remaining}]")

    def report(t: float) -> None:
        bar.update(round(min(t, seconds), 6) - bar.n)

    def render() -> np.ndarray:
        _, depth = column_maps(solver.positions(), solver.volumes(), solver.extinction[: solver.n_active],
                               dom.image_size, dom.world_per_pixel, device, sigma)
        return beer_lambert(depth, solver.background)

    mass0 = float(particles.masses.sum())
    with (atomic_dir(out_dir) if out_dir is not None else contextlib.nullcontext(None)) as tmp:
        if tmp is not None and frames:
            (tmp / "frames").mkdir()
        n_frames = 0
        try:
            for k in range(n_frame_times):
                if k / fps > seconds:
                    break
                runner.run_to(k / fps, progress=report)
                if tmp is not None and frames:
                    save_png(tmp / "frames" / f"{n_frames:05d}.png", render())
                    n_frames += 1
            runner.run_to(seconds, progress=report)
        finally:
            bar.close()
        final = solver.to_particles(meta={**particles.meta, "simulated_seconds": seconds})
        record = {
            "format": SIM_FORMAT, "seconds": seconds, "fps": fps, "frames": n_frames, "device": device,
            "steps": solver.steps, "wall_seconds": round(time.time() - wall0, 3),
            "particles": {"initial": particles.count, "final": final.count},
            "mass_kg": {"initial": mass0, "final": float(final.masses.sum())},
            "edits": [type(a).__name__.lower() for a in edits], "footprint_sigma_px": sigma,
        }
        if tmp is not None:
            save_particles(tmp / "final.npz", final)
            top, oblique = render_views(final, device, sigma)
            save_png(tmp / "final.png", top)
            save_png(tmp / "oblique.png", oblique)
            (tmp / "sim.json").write_text(json.dumps(record, indent=2))
    if out_dir is not None:
        _drop_stale_frames(Path(out_dir), n_frames)
    return SimResult(final, record)


def _drop_stale_frames(sim_dir: Path, n_frames: int) -> None:
    """Remove frames an earlier, longer run left in SIM_DIR/frames (this run wrote 0 … n_frames − 1)."""
    for path in sorted((sim_dir / "frames").glob("*.png"))[n_frames:]:
        path.unlink()


def sim_frames(sim_dir: str | os.PathLike) -> tuple[list[Path], float]:
    """(frame PNG paths in time order, fps) of a SIM_DIR, for ``render-video SIM_DIR``."""
    sim_dir = Path(sim_dir)
    record_path = sim_dir / "sim.json"
    if not record_path.is_file():
        raise SandwarpError(f"{sim_dir} is not a simulation folder (no sim.json; run `sandwarp simulate`)")
    try:
        record = safe_json.load_path(record_path, max_bytes=1 << 20)
    except (OSError, safe_json.JSONLimitError) as exc:
        raise SandwarpError(f"cannot read {record_path}: {exc}") from None
    if not isinstance(record, dict) or record.get("format") != SIM_FORMAT:
        fmt = record.get("format") if isinstance(record, dict) else None
        raise SandwarpError(f"{record_path} has format {str(fmt)[:60]!r}; this sandwarp reads {SIM_FORMAT!r}")
    fps = record.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps <= MAX_FPS:
        raise SandwarpError(f"{record_path}: fps must be a number in (0, {MAX_FPS:g}]")
    paths = sorted((sim_dir / "frames").glob("*.png"))
    if not paths:
        raise SandwarpError(f"{sim_dir} has no frames (simulate wrote none)")
    return paths, float(fps)
