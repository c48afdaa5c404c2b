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

from sandwarp.atomic import atomic_dir
from sandwarp.errors import SandwarpError
from sandwarp.images import save_png
from sandwarp.physics.config import SimConfig
from sandwarp.physics.edits import Action, Freeze, Pour, Smear, path_length, path_position
from sandwarp.physics.particles import Particles, save_particles
from sandwarp.physics.render import beer_lambert, column_maps, footprint_sigma, render_views
from sandwarp.physics.solver import MAX_CONTACTS, Contact, MPMSolver
from sandwarp.progress import progress_bar

SIM_FORMAT = "sandwarp.sim/1"
CONTROL_DT = 0.005  # s: how often moving smears/pours are updated from the host
DEFAULT_EXTINCTION = (2000.0, 2000.0, 2000.0)  # 1/m: 1 mm of sand transmits e^-2 of the light
MIN_POUR_SPEED = 0.2  # m/s: speed of sand leaving a pour head


@dataclass
class SimResult:
    """What ``simulate`` returns: the final sand and the run's record (as in sim.json)."""

    final: Particles
    record: dict


class EditSchedule:
    """The timed actions of one run, in world units, queried at host control times."""

    def __init__(self, actions: list[Action], particles: Particles, unit_volume: float):
        self.actions = actions
        self.wpp = particles.domain.world_per_pixel
        self.density = particles.material.density
        self.unit_volume = unit_volume
        self.extinction = (tuple(float(v) for v in np.median(particles.color, axis=0)) if particles.count
                           else DEFAULT_EXTINCTION)
        self._carry = [0.0] * len(actions)
        top = particles.domain.interior()[1][2]
        for a in actions:
            if isinstance(a, Pour) and a.height * self.wpp > top:
                raise SandwarpError(f"edits: pour height {a.height:g} px ({a.height * self.wpp:.3g} m) is above "
                                    f"the domain's top ({top:.3g} m)")

    def check_overlaps(self, max_contacts: int) -> None:
        """Refuse more smears and pours acting at once than the solver has contact slots for."""
        moving = [a for a in self.actions if isinstance(a, (Smear, Pour))]
        for a in moving:
            at_once = sum(1 for b in moving if b.start <= a.start < b.start + b.duration)
            if at_once > max_contacts:
                raise SandwarpError(f"edits: {at_once} smears/pours act at t = {a.start:g} s; at most "
                                    f"{max_contacts} may act at the same time")

    def breakpoints(self) -> list[float]:
        return sorted({t for a in self.actions for t in (a.start, a.start + a.duration)})

    def control_times(self) -> list[float]:
        """Host update times inside every moving smear or pour, every CONTROL_DT."""
        out = []
        for a in self.actions:
            if isinstance(a, (Smear, Pour)):
                out.extend(np.arange(a.start, a.start + a.duration, CONTROL_DT).tolist())
        return out

    def pour_particles(self) -> int:
        """Particles all pours will emit (room the solver must reserve)."""
        total = 0
        for a in self.actions:
            if isinstance(a, Pour):
                total += math.ceil(a.rate * 1e-3 * a.duration / self.density / self.unit_volume) + 1
        return total

    def active(self, t: float) -> list[tuple[int, Action]]:
        return [(i, a) for i, a in enumerate(self.actions) if a.start <= t < a.start + a.duration]

    def _head(self, a: Smear | Pour, t: float):
        """World (x, y) of the moving head at time t and its velocity (m/s)."""
        frac = (t - a.start) / a.duration
        pos, tangent = path_position(a.path, frac)
        speed = path_length(a.path) * self.wpp / a.duration
        return pos * self.wpp, tangent * speed

    def contacts(self, t: float) -> list[Contact]:
        out = []
        for _, a in self.active(t):
            if isinstance(a, Smear):
                p, v = self._head(a, t)
                out.append(Contact((p[0], p[1], 0.0), (v[0], v[1], 0.0), a.radius * self.wpp, a.depth * self.wpp,
                                   a.strength))
            elif isinstance(a, Pour):
                p, v = self._head(a, t)
                out.append(Contact((p[0], p[1], 0.0), (v[0], v[1], 0.0), a.radius * self.wpp, 0.0, 0.0))
        return out

    def freeze(self, t: float) -> tuple[bool, float, float]:
        for _, a in self.active(t):
            if isinstance(a, Freeze):
                return True, a.safe_radius * self.wpp, a.speed_threshold
        return False, 0.0, 0.0

    def emit(self, solver: MPMSolver, t0: float, t1: float, seed: int) -> None:
        """Emit the sand every pour released during [t0, t1] (placed where it is at t1)."""
        for i, a in enumerate(self.actions):
            if not isinstance(a, Pour):
                continue
            lo, hi = max(t0, a.start), min(t1, a.start + a.duration)
            if hi <= lo:
                continue
            volume = a.rate * 1e-3 * (hi - lo) / self.density
            exact = self._carry[i] + volume / self.unit_volume
            count = int(exact)
            self._carry[i] = exact - count
            if count == 0:
                continue
            h0, _ = self._head(a, lo)
            h1, _ = self._head(a, min(hi, a.start + a.duration * (1 - 1e-9)))
            radius = a.radius * self.wpp
            speed = max(MIN_POUR_SPEED, 2.0 * a.rate * 1e-3 / self.density / (math.pi * radius * radius))
            z = a.height * self.wpp
            solver.emit_pour((h0[0], h0[1], z), (h1[0], h1[1], z), t1 - lo, radius, speed, count,
                             self.unit_volume, a.extinction or self.extinction, seed=seed * 7919 + i)


def unit_volume(particles: Particles) -> float:
    if particles.count:
        return float(np.median(particles.volumes))
    return (particles.domain.dx / 2.0) ** 3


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
    if not (math.isfinite(fps) and fps > 0):
        raise SandwarpError(f"simulate: fps must be positive, got {fps}")
    unit = unit_volume(particles)
    schedule = EditSchedule(edits, particles, unit)
    schedule.check_overlaps(MAX_CONTACTS)
    solver = MPMSolver(particles, config, device, capacity=particles.count + schedule.pour_particles())
    dom = particles.domain
    sigma = footprint_sigma(particles.positions, dom.image_size, dom.world_per_pixel) if particles.count else 1.0
    frame_times = [k / fps for k in range(int(math.floor(seconds * fps + 1e-9)) + 1)]
    stops = sorted({round(t, 9) for t in frame_times + schedule.breakpoints() + schedule.control_times() + [seconds]
                    if t <= seconds})
    wall0 = time.time()
    bar = progress_bar(total=round(seconds, 6), unit="s", desc="simulate", enabled=progress,
                       bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s sim [{elapsed}<{remaining}]")

    def report(t: float) -> None:
        bar.update(round(min(t, seconds), 6) - bar.n)

    def render() -> np.ndarray:
        _, depth = column_maps(solver.positions(), solver.volumes(), solver.color[: solver.n_active],
                               dom.image_size, dom.world_per_pixel, device, sigma)
        return beer_lambert(depth, solver.background)

    mass0 = float(particles.masses.sum())
    with (atomic_dir(out_dir) if out_dir is not None else contextlib.nullcontext(None)) as tmp:
        if tmp is not None and frames:
            (tmp / "frames").mkdir()
        frame_set = {round(t, 9) for t in frame_times}
        n_frames = 0
        prev = 0.0
        try:
            for k, t in enumerate(stops):
                if t > prev:
                    solver.advance(t, report)
                    schedule.emit(solver, prev, t, seed + k)
                    prev = t
                solver.set_contacts(schedule.contacts(t))
                solver.set_freeze(*schedule.freeze(t))
                if t in frame_set and tmp is not None and frames:
                    save_png(tmp / "frames" / f"{n_frames:05d}.png", render())
                    n_frames += 1
            if prev < seconds:
                solver.advance(seconds, report)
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
        record = json.loads(record_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SandwarpError(f"cannot read {record_path}: {exc}") from None
    if not isinstance(record, dict) or record.get("format") != SIM_FORMAT:
        raise SandwarpError(f"{record_path} has format {record.get('format') if isinstance(record, dict) else None!r}; "
                            f"this sandwarp reads {SIM_FORMAT!r}")
    paths = sorted((sim_dir / "frames").glob("*.png"))
    if not paths:
        raise SandwarpError(f"{sim_dir} has no frames (simulate wrote none)")
    return paths, float(record["fps"])
