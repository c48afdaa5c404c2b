"""``sandwarp simulate``: settle the sand under gravity, apply the timed edits, write SIM_DIR.

SIM_DIR holds ``final.npz`` (sandwarp.particles/1), ``final.png`` (top-down Beer–Lambert
render), ``oblique.png`` (shaded oblique view of the final sand), ``frames/00000.png …`` (one
top-down render every 1/fps simulated seconds, t = 0 first) and ``sim.json`` (format
``sandwarp.sim/1``: fps, seconds, frame count, device, steps, timings, masses).  Everything is
written into a temporary sibling first, so an error or Ctrl-C leaves no partial SIM_DIR.
"""

from __future__ import annotations

import bisect
import contextlib
import heapq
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
from sandwarp.physics.edits import Action, Freeze, Pour, Smear, path_length, path_position
from sandwarp.physics.particles import Particles, save_particles
from sandwarp.physics.render import beer_lambert, column_maps, footprint_sigma, render_views
from sandwarp.physics.solver import MAX_CONTACTS, Contact, MPMSolver
from sandwarp.progress import progress_bar
from sandwarp.resources import check_disk

SIM_FORMAT = "sandwarp.sim/1"
CONTROL_DT = 0.005  # s: how often moving smears/pours are updated from the host
DEFAULT_EXTINCTION = (2000.0, 2000.0, 2000.0)  # 1/m: 1 mm of sand transmits e^-2 of the light
MIN_POUR_SPEED = 0.2  # m/s: speed of sand leaving a pour head


@dataclass
class SimResult:
    """What ``simulate`` returns: the final sand and the run's record (as in sim.json)."""

    final: Particles
    record: dict


MAX_FREEZES_AT_ONCE = 64  # overlapping freezes (only the first acts; more is a broken file)
MAX_FRAMES = 100_000  # frames one simulate run writes
MAX_FPS = 1000.0


def _control_grid(a: Action) -> tuple[float, float, int]:
    """(first time, step, count) of an action's control times: exactly the values of
    ``np.arange(a.start, a.start + a.duration, CONTROL_DT)`` (whose step is (start + dt) − start)."""
    n = max(0, math.ceil(((a.start + a.duration) - a.start) / CONTROL_DT))
    return a.start, (a.start + CONTROL_DT) - a.start, n


def _control_value(a: Action, first: float, step: float, k: int) -> float:
    return first if k == 0 else (first + CONTROL_DT if k == 1 else first + k * step)


def _control_times_between(a: Action, lo: float, hi: float) -> list[float]:
    """The control times of ``a`` in [lo, hi] (a small margin either side; callers filter exactly)."""
    first, step, n = _control_grid(a)
    if n == 0 or hi < first:
        return []
    k0 = max(0, int(math.floor((lo - first) / step)) - 1)
    k1 = min(n, int(math.ceil((hi - first) / step)) + 2)
    return [v for v in (_control_value(a, first, step, k) for k in range(k0, k1)) if lo - 1e-9 <= v <= hi + 1e-9]


def _control_times_until(a: Action, until: float):
    """The control times of ``a`` up to ``until``, lazily, in increasing order."""
    first, step, n = _control_grid(a)
    for k in range(n):
        v = _control_value(a, first, step, k)
        if v > until:
            return
        yield v


def pour_particle_count(actions: list[Action], density: float, unit_volume: float, until: float = math.inf) -> int:
    """Particles the pours among ``actions`` emit up to time ``until`` (s), with particles of ``unit_volume`` m³."""
    total = 0
    for a in actions:
        if isinstance(a, Pour) and a.start < until:
            span = min(a.duration, until - a.start)
            total += math.ceil(a.rate * 1e-3 * span / density / unit_volume) + 1
    return total


class _Sweep:
    """Which actions are active (start ≤ t < start + duration) at t, for queries mostly in time order.

    Actions are sorted by start once; a query moves a cursor forward over the starts and keeps the
    started ones in a heap by end, so a run of increasing queries costs O((n + queries) log n). A
    query earlier than the last one, or a change of the list, starts the sweep over.
    """

    def __init__(self, actions: list[Action]):
        self.actions = actions
        self.rebuild()

    def rebuild(self) -> None:
        acts = self.actions
        self.order = sorted(range(len(acts)), key=lambda i: acts[i].start)
        self.starts = [acts[i].start for i in self.order]
        self.size = len(acts)
        self._reset()

    def _reset(self) -> None:
        self.cursor = 0
        self.heap: list[tuple[float, int]] = []
        self.last = -math.inf

    def appended(self) -> None:
        """The list grew by one action at its end (the studio records one a tick)."""
        i = len(self.actions) - 1
        a = self.actions[i]
        if self.size == i and (not self.starts or a.start >= self.starts[-1]):
            self.order.append(i)
            self.starts.append(a.start)
            self.size += 1
        else:
            self.rebuild()

    def active(self, t: float) -> list[int]:
        if self.size != len(self.actions):
            self.rebuild()
        if t < self.last:
            self._reset()
        self.last = t
        acts = self.actions
        while self.cursor < self.size and self.starts[self.cursor] <= t:
            i = self.order[self.cursor]
            heapq.heappush(self.heap, (acts[i].start + acts[i].duration, i))
            self.cursor += 1
        while self.heap and self.heap[0][0] <= t:
            heapq.heappop(self.heap)
        return sorted(i for _, i in self.heap)

    def starting_between(self, lo: float, hi: float) -> list[int]:
        """Indices of the actions with lo < start < hi."""
        if self.size != len(self.actions):
            self.rebuild()
        a, b = bisect.bisect_right(self.starts, lo), bisect.bisect_left(self.starts, hi)
        return self.order[a:b]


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
        self._sweep = _Sweep(self.actions)
        top = particles.domain.interior()[1][2]
        for a in actions:
            if isinstance(a, Pour) and a.height * self.wpp > top:
                raise SandwarpError(f"edits: pour height {a.height:g} px ({a.height * self.wpp:.3g} m) is above "
                                    f"the domain's top ({top:.3g} m)")

    def changed(self) -> None:
        """The action list was changed in place (other than by appending): re-index it."""
        self._sweep.rebuild()

    def check_overlaps(self, max_contacts: int) -> None:
        """Refuse more smears and pours acting at once than the solver has contact slots for, or more than
        ``MAX_FREEZES_AT_ONCE`` freezes at once (a sweep over the sorted starts and ends: n log n)."""
        for kinds, limit, what in (((Smear, Pour), max_contacts, "smears/pours"),
                                   ((Freeze,), MAX_FREEZES_AT_ONCE, "freezes")):
            events = []
            for a in self.actions:
                if isinstance(a, kinds):
                    events.append((a.start, 1))
                    events.append((a.start + a.duration, 0))  # at the same time an end comes before a start
            events.sort()
            at_once = 0
            for t, kind in events:
                at_once += 1 if kind else -1
                if at_once > limit:
                    raise SandwarpError(f"edits: {at_once} {what} act at t = {t:g} s; at most {limit} may act at "
                                        f"the same time")

    def breakpoints(self, lo: float = -math.inf, hi: float = math.inf) -> list[float]:
        """Sorted starts and ends of the actions, those in [lo, hi] when given."""
        return sorted({t for a in self.actions for t in (a.start, a.start + a.duration) if lo <= t <= hi})

    def control_times(self, lo: float | None = None, hi: float | None = None) -> list[float]:
        """Host update times inside every moving smear or pour, every CONTROL_DT (those in [lo, hi] when
        given, computed only for the actions that overlap it)."""
        out = []
        if lo is None or hi is None:
            for a in self.actions:
                if isinstance(a, (Smear, Pour)):
                    first, step, n = _control_grid(a)
                    out.extend(_control_value(a, first, step, k) for k in range(n))
            return out
        for i in sorted(set(self._sweep.active(lo)) | set(self._sweep.starting_between(lo, hi + 1e-9))):
            a = self.actions[i]
            if isinstance(a, (Smear, Pour)):
                out.extend(_control_times_between(a, lo, hi))
        return out

    def stops(self, frame_times, seconds: float):
        """Every host stop of a run to ``seconds``, lazily: the frame times, the actions' starts and ends
        and their control times, and ``seconds``, each rounded to 1 ns, sorted, each once."""
        moving = [a for a in self.actions if isinstance(a, (Smear, Pour))]
        sources = [iter(frame_times), iter(self.breakpoints()), iter([seconds])]
        sources += [_control_times_until(a, seconds) for a in moving]
        last = None
        for t in heapq.merge(*sources):
            if t > seconds:
                continue
            r = round(t, 9)
            if r != last:
                last = r
                yield r

    def pour_particles(self, until: float = math.inf) -> int:
        """Particles all pours will emit up to time ``until`` (room the solver must reserve)."""
        return pour_particle_count(self.actions, self.density, self.unit_volume, until)

    def active(self, t: float) -> list[tuple[int, Action]]:
        return [(i, self.actions[i]) for i in self._sweep.active(t)]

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
        candidates = sorted(set(self._sweep.active(t0)) | set(self._sweep.starting_between(t0, t1)))
        for i in candidates:
            a = self.actions[i]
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
    sigma = footprint_sigma(particles.positions, dom.image_size, dom.world_per_pixel) if particles.count else 1.0
    frame_times = (k / fps for k in range(n_frame_times))
    stops = schedule.stops(frame_times, seconds)
    wall0 = time.time()
    bar = progress_bar(total=round(seconds, 6), unit="s", desc="simulate", enabled=progress,
                       bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s sim [{elapsed}<{remaining}]")

    def report(t: float) -> None:
        bar.update(round(min(t, seconds), 6) - bar.n)

    def render() -> np.ndarray:
        _, depth = column_maps(solver.positions(), solver.volumes(), solver.color[: solver.n_active],
                               dom.image_size, dom.world_per_pixel, device, sigma)
        return beer_lambert(depth, solver.background)

    def is_frame(t: float) -> bool:  # t is one of round(k / fps, 9), k < n_frame_times
        k = round(t * fps)
        return 0 <= k < n_frame_times and round(k / fps, 9) == t

    mass0 = float(particles.masses.sum())
    with (atomic_dir(out_dir) if out_dir is not None else contextlib.nullcontext(None)) as tmp:
        if tmp is not None and frames:
            (tmp / "frames").mkdir()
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
                if tmp is not None and frames and is_frame(t):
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
