"""The physical drawing process: each stroke's sand is poured in drawing order along its curve.

The strokes are lifted (``lift.lift_strokes``) and every particle gets a release time: stroke of
drawing rank r (of n) is poured during [T·r/n, T·r/n + w], its kernels one after another along
the curve (kernel k of K at the fraction k/K of the window), T the pouring time and w a stroke's
window.  Until its release a particle waits, inactive, ``pour_height`` above the place it was
lifted to; at its release it falls from rest onto the table or the sand already there, and the
MPM solver lets it bounce, slide and pile.  After the last stroke the sand settles for
``settle_seconds``.  Frames are top-down Beer–Lambert renders, evenly spaced in simulated time
from the empty table to the settled sand, whose last frame still reads as the picture.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from sandwarp.errors import SandwarpError
from sandwarp.physics.config import SimConfig
from sandwarp.physics.lift import lift_strokes
from sandwarp.physics.particles import Domain, Particles
from sandwarp.physics.render import beer_lambert, column_maps, footprint_sigma
from sandwarp.physics.solver import MPMSolver
from sandwarp.progress import progress_bar
from sandwarp.strokes import Strokes

CONTROL_DT = 0.005  # s between releases of waiting sand (a few CUDA-graph launches at fine grids)


def release_times(strokes: Strokes, particles: Particles, pour_seconds: float, rng: np.random.Generator,
                  window: float | None = None) -> np.ndarray:
    """(M,) release time (s) of each lifted particle: strokes in drawing order, kernels along the curve."""
    n = strokes.n_strokes
    w = window if window is not None else max(pour_seconds / max(n, 1), 0.25 * pour_seconds / math.sqrt(max(n, 1)))
    rank = strokes.order[particles.stroke].astype(np.float64)
    start = pour_seconds * rank / max(n, 1)
    first = strokes.offsets[particles.stroke]
    k = (particles.gaussian - first).astype(np.float64)
    lengths = strokes.lengths[particles.stroke].astype(np.float64)
    along = (k + rng.random(particles.count)) / lengths
    return start + w * along


def _raised(particles: Particles, pour_height: float) -> Particles:
    """The particles lifted by ``pour_height``, in a domain tall enough to hold them."""
    positions = particles.positions.copy()
    positions[:, 2] += pour_height
    dom = particles.domain
    top = float(positions[:, 2].max()) if particles.count else pour_height
    if top > dom.interior()[1][2]:
        dom = Domain.around_canvas(dom.image_size, dom.world_per_pixel, dom.dx, 1.5 * top)
    return replace(particles, positions=positions, domain=dom)


def physical_process_frames(strokes: Strokes, frames: int = 90, device: str = "cpu", budget: int | None = None,
                            seed: int = 0, pour_seconds: float | None = None, settle_seconds: float = 0.2,
                            pour_height: float = 0.005, config: SimConfig = SimConfig(), canvas_width: float = 0.3,
                            thickness: float = 1e-3, progress: bool = True) -> Iterator[np.ndarray]:
    """Yield ``frames`` (H, W, 3) float32 frames of the strokes' sand poured in drawing order.

    Args:
        strokes: fitted strokes with a drawing order.
        frames: number of frames (≥ 2), evenly spaced over pour_seconds + settle_seconds.
        device: ``"cpu"`` or ``"cuda:N"``.
        budget, seed, canvas_width, thickness: passed to ``lift_strokes`` (budget default: 1M
            particles on a GPU, 20k on the CPU).
        pour_seconds: simulated time over which all strokes are poured, s (each stroke takes
            about pour_seconds / n_strokes, strokes overlapping slightly; default 1 s on a GPU,
            0.5 s on the CPU).
        settle_seconds: simulated time after the last stroke, s.
        pour_height: height the sand falls from, above its place in the lifted layer, m.
        config: solver settings.
        progress: tqdm bar on stderr.
    """
    gpu = device.startswith("cuda")
    budget = budget if budget is not None else (1_000_000 if gpu else 20_000)
    pour_seconds = pour_seconds if pour_seconds is not None else (1.0 if gpu else 0.5)
    if frames < 2:
        raise SandwarpError("physical process: need at least 2 frames")
    if not (pour_seconds > 0 and settle_seconds >= 0 and pour_height > 0):
        raise SandwarpError("physical process: pour_seconds and pour_height must be > 0, settle_seconds ≥ 0")
    lifted = lift_strokes(strokes, budget=budget, seed=seed, canvas_width=canvas_width, thickness=thickness,
                          device=device)
    rng = np.random.default_rng(seed + 1)
    times = release_times(strokes, lifted, pour_seconds, rng)
    order = np.argsort(times, kind="stable")
    times = times[order]
    sorted_particles = replace(
        lifted, positions=lifted.positions[order], velocities=lifted.velocities[order], volumes=lifted.volumes[order],
        stroke=lifted.stroke[order], gaussian=lifted.gaussian[order], color=lifted.color[order])
    dom = lifted.domain
    sigma = footprint_sigma(lifted.positions, dom.image_size, dom.world_per_pixel)
    raised = _raised(sorted_particles, pour_height)
    solver = MPMSolver(raised, config, device, active=0)
    total = float(times[-1]) + settle_seconds if times.size else settle_seconds
    frame_times = np.linspace(0.0, total, frames)
    stops = np.union1d(frame_times, np.arange(0.0, total, CONTROL_DT))
    frame_set = set(frame_times.tolist())
    bar = progress_bar(total=round(total, 6), unit="s", desc="pour", enabled=progress,
                       bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s sim [{elapsed}<{remaining}]")
    try:
        for t in stops:
            solver.advance(float(t))
            solver.set_active(int(np.searchsorted(times, t, side="right")))
            bar.update(round(float(t), 6) - bar.n)
            if t in frame_set:
                n = solver.n_active
                _, depth = column_maps(solver.positions(), solver.volumes(), solver.color[:n], dom.image_size,
                                       dom.world_per_pixel, device, sigma)
                yield beer_lambert(depth, solver.background)
    finally:
        bar.close()
