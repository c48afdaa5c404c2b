"""Set-ups and measurements shared by the validation scripts (SI units: m, s, kg/m³, degrees).

Every script builds a laboratory set-up out of sand at rest density on a regular lattice (``ppc``
particles per cell edge, so ppc³ per grid cell, as ``lift`` makes them), runs the ordinary
``MPMSolver`` until the sand is at rest, measures the deposit and writes ``<name>.json`` (the
figures, the law they are compared with, the errors) and ``<name>.png`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from sandwarp.physics.config import SimConfig
from sandwarp.physics.material import SandMaterial
from sandwarp.physics.particles import Domain, Particles
from sandwarp.physics.solver import MPMSolver

PPC = 2  # particles per cell edge: 8 a cell, spacing dx/2


def arguments(description: str) -> argparse.ArgumentParser:
    """The options every validation script takes: ``--fast``, ``--out``, ``--device``, ``--refine``."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--fast", action="store_true", help="the small, coarse version the tests run")
    ap.add_argument("--out", default="out/validation", help="folder for the JSON and the PNG")
    ap.add_argument("--device", default="cpu", help="cpu or cuda:N")
    ap.add_argument("--refine", type=int, default=1, help="cells per default cell along each axis (2: twice finer)")
    return ap


def channel(length: float, width: float, height: float, dx: float) -> Domain:
    """A grid whose canvas is exactly ``length`` (x) by ``width`` (y) m, ``height`` m tall; walls on its edges."""
    nx, ny = round(length / dx), round(width / dx)
    if abs(nx * dx - length) > 1e-9 or abs(ny * dx - width) > 1e-9:
        raise ValueError("channel: length and width must be whole cells")
    return Domain.around_canvas((ny, nx), dx, dx, height)


def lattice(lo, hi, spacing: float) -> np.ndarray:
    """(n, 3) float32 cell centres of a regular lattice filling the box lo..hi (m)."""
    axes = [np.arange(a + spacing / 2, b - spacing / 4, spacing) for a, b in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float32)


def sand(positions: np.ndarray, spacing: float, domain: Domain, material: SandMaterial,
         velocities: np.ndarray | None = None) -> Particles:
    """Particles of volume spacing³ (the sand at rest density) at ``positions`` (m)."""
    m = len(positions)
    v = np.zeros((m, 3), np.float32) if velocities is None else velocities.astype(np.float32)
    return Particles(positions=positions.astype(np.float32), velocities=v, volumes=np.full(m, spacing**3, np.float32),
                     stroke=np.full(m, -1, np.int32), gaussian=np.full(m, -1, np.int32),
                     extinction=np.full((m, 3), 500.0, np.float32), domain=domain, material=material)


def run_to_rest(solver: MPMSolver, t_min: float, t_max: float, speed: float = 5e-3, chunk: float = 0.02,
                progress=None) -> float:
    """Advance until every particle is slower than ``speed`` (m/s), at least ``t_min`` and at most ``t_max`` s;
    ``progress`` is the solver's ``advance`` callback (``Timer.beat``)."""
    solver.advance(t_min, progress)
    end = float(np.float32(t_max))  # the solver's clock is float32: it stops on this value
    while solver.time < end:
        if np.abs(solver.velocities()).max() < speed:
            break
        solver.advance(min(solver.time + chunk, t_max), progress)
    return solver.time


def move_state(src: MPMSolver, dst: MPMSolver) -> None:
    """Copy the elastic state (F, τ, volume correction) of ``src``'s particles into ``dst``'s (same order)."""
    n = src.n_active
    for name in ("deform", "stress", "vcorr"):
        a = getattr(dst, name).numpy()
        a[:n] = getattr(src, name).numpy()[:n]
        getattr(dst, name).assign(a)


def top_surface(coord: np.ndarray, z: np.ndarray, edges: np.ndarray, spacing: float, q: float = 95.0):
    """(centres, top) of the sand surface: per bin of ``coord``, the q-th percentile height of its
    particles plus half a particle (the sand fills its particle's cell); bins with ≤ 3 particles are left out."""
    idx = np.digitize(coord, edges) - 1
    centres, top = [], []
    for i in range(len(edges) - 1):
        sel = idx == i
        if sel.sum() > 3:
            centres.append(0.5 * (edges[i] + edges[i + 1]))
            top.append(np.percentile(z[sel], q) + spacing / 2)
    return np.asarray(centres), np.asarray(top)


def radial_surface(positions: np.ndarray, axis, spacing: float):
    """(r, top) of a heap's surface around the vertical ``axis`` = (x, y) (m): ``top_surface`` over the
    distance from the axis of ``positions`` (n, 3) m, in bins of one particle spacing."""
    r = np.hypot(positions[:, 0] - axis[0], positions[:, 1] - axis[1])
    return top_surface(r, positions[:, 2], np.arange(0.0, r.max() + spacing, spacing), spacing)


def flank_slope(r: np.ndarray, top: np.ndarray, lo: float = 0.2, hi: float = 0.8,
                within: tuple[float, float] | None = None) -> float:
    """Slope (degrees) of a falling flank: the line through the surface points between lo and hi × the
    peak height, beyond the peak (least squares); ``within`` = (r0, r1) m keeps only the points with
    r0 ≤ r < r1 (the band still relative to the whole surface's peak); NaN with fewer than three points."""
    k = int(np.argmax(top))
    r, top, peak = r[k:], top[k:], top[k]
    sel = (top >= lo * peak) & (top <= hi * peak)
    if within is not None:
        sel &= (r >= within[0]) & (r < within[1])
    if sel.sum() < 3:
        return float("nan")
    return float(np.degrees(np.arctan(-np.polyfit(r[sel], top[sel], 1)[0])))


def relative_error(value: float, reference: float) -> float:
    return float((value - reference) / reference)


def write(out: str | Path, name: str, record: dict, figure) -> tuple[Path, Path]:
    """Write ``record`` as ``<name>.json`` and the matplotlib ``figure`` as ``<name>.png`` into ``out``."""
    png = write_figure(out, name, figure)
    js = Path(out) / f"{name}.json"
    js.write_text(json.dumps(record, indent=2, allow_nan=True))
    return js, png


def write_figure(out: str | Path, name: str, figure) -> Path:
    """Save the matplotlib ``figure`` as ``<name>.png`` in ``out`` (made if missing) and close it."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    png = folder / f"{name}.png"
    figure.savefig(png, dpi=110, bbox_inches="tight")
    pyplot().close(figure)
    return png


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


class Timer:
    """Wall time of a ``with`` block (``seconds``), and a heartbeat for the long runs inside it.

    ``beat(t)`` (a solver's ``progress`` callback: ``t`` the simulated time, s) prints
    ``  <label>: t = … s simulated, … s`` to stderr at most once every ``every`` seconds of wall time,
    so an hour-long refined run shows it is alive; the first ``every`` seconds stay quiet.
    """

    def __init__(self, label: str = "", every: float = 60.0):
        self.label, self.every = label, every

    def __enter__(self):
        self.t0 = self.last = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.seconds = time.perf_counter() - self.t0

    def beat(self, t: float) -> None:
        now = time.perf_counter()
        if now - self.last >= self.every:
            self.last = now
            print(f"  {self.label}: t = {t:.3f} s simulated, {now - self.t0:.0f} s", file=sys.stderr, flush=True)


class ParticleMaps:
    """Side views (x–z) of a run's particles at moments through it: their pressure, and the separated sand.

    ``record(solver, t)`` (call it from the solver's ``progress``) keeps a snapshot of the active
    particles, x and z (m), the pressure −tr τ / 3 (Pa) and whether they are separated (``vcorr`` > 0,
    carrying no stress), once every ``period`` s of simulated time.  At most ``MAX_SNAPSHOTS`` are
    kept: when full, every other one goes (the first and the newest stay) and the period doubles, so
    a run of any length holds a bounded record spread over all of it.  ``figure(scale, label, unit)`` draws ``PANELS`` of them,
    evenly spread, with positions over ``scale`` (m), a length named ``unit`` on the axes.
    """

    MAX_SNAPSHOTS = 32
    PANELS = 8
    SEPARATED = 1e-5  # vcorr (log-volume) above which a particle counts as separated

    def __init__(self, period: float):
        if not period > 0.0:
            raise ValueError("ParticleMaps: the period must be positive")
        self.period, self.snapshots = float(period), []

    def record(self, solver, t: float, force: bool = False) -> None:
        """Snapshot ``solver``'s particles at simulated time ``t`` (s) if a period has passed, or if ``force``."""
        if not force and self.snapshots and t - self.snapshots[-1][0] < self.period:
            return
        n = solver.n_active
        x = solver.positions()
        tau = solver.stress.numpy()[:n]
        pressure = -(tau[:, 0, 0] + tau[:, 1, 1] + tau[:, 2, 2]) / 3.0
        separated = solver.vcorr.numpy()[:n] > self.SEPARATED
        self.snapshots.append((float(t), x[:, 0].astype(np.float32), x[:, 2].astype(np.float32),
                               pressure.astype(np.float32), separated))
        if len(self.snapshots) >= self.MAX_SNAPSHOTS:  # thin out, keeping the first and the newest
            self.snapshots = self.snapshots[:-1:2] + self.snapshots[-1:]
            self.period *= 2.0

    def figure(self, scale: float, label: str, unit: str = "m", marks: tuple = ()):
        """The figure of up to ``PANELS`` snapshots (none recorded: ValueError); a thin vertical line at
        each x of ``marks`` (in ``unit``s: a gate's place)."""
        if not self.snapshots:
            raise ValueError("ParticleMaps: nothing recorded")
        plt = pyplot()
        picks = sorted(set(np.linspace(0, len(self.snapshots) - 1, self.PANELS).round().astype(int)))
        rows = -(-len(picks) // 2)
        fig, axes = plt.subplots(rows, 2, figsize=(12, 2.8 * rows), squeeze=False, layout="constrained")
        x_hi = max(float(s[1].max()) for s in self.snapshots) / scale
        z_hi = max(float(s[2].max()) for s in self.snapshots) / scale
        for ax in axes.flat[len(picks):]:
            ax.set_visible(False)
        for ax, i in zip(axes.flat, picks):
            t, x, z, pressure, separated = self.snapshots[i]
            held = ~separated
            dots = ax.scatter(x[held] / scale, z[held] / scale, s=2, c=np.log10(np.maximum(pressure[held], 1.0)),
                              cmap="viridis", vmin=0.0, vmax=3.0)
            ax.scatter(x[separated] / scale, z[separated] / scale, s=2, c="tab:red")
            for mark in marks:
                ax.axvline(mark, color="0.5", lw=0.6)
            ax.set(xlim=(0.0, 1.02 * x_hi), ylim=(0.0, 1.05 * z_hi), aspect="equal", xlabel=f"x / {unit}",
                   ylabel=f"z / {unit}",
                   title=f"{label}: t = {t:.2f} s, {100 * separated.mean():.0f} % separated (red)")
            ax.title.set_fontsize(8)
        fig.colorbar(dots, ax=axes, shrink=0.6, label="log10 pressure (Pa) of the sand in contact")
        return fig


def material(phi: float, friction_rise: float = SandMaterial.friction_rise) -> SandMaterial:
    """The default sand with friction angle ``phi`` (degrees) and μ(I) rise ``friction_rise`` (0: none)."""
    return SandMaterial(friction_angle=float(phi), friction_rise=float(friction_rise))


def config(floor: float, incline: float = 0.0, cfl: float = SimConfig.cfl) -> SimConfig:
    """The default solver settings with floor friction ``floor`` (``ROUGH_FLOOR`` for a rough base), the
    table tilted by ``incline`` degrees and the CFL number ``cfl``."""
    return SimConfig(floor_friction=float(floor), incline=float(incline), cfl=float(cfl))


def degrees_of(tan_value: float) -> float:
    return math.degrees(math.atan(tan_value))
