"""The physical drawing process: each stroke's sand is poured in drawing order along its curve.

The strokes are lifted (``lift.lift_strokes``) and every particle gets a release time: stroke of
drawing rank r (of n) is poured during [T·r/n, T·r/n + w], its kernels one after another along
the curve (kernel k of K at the fraction k/K of the window), T the pouring time and w a stroke's
window.  Until its release a particle waits, inactive, ``pour_height`` above the place it was
lifted to; at its release it falls, leaving at ``RELEASE_SPEED``, onto the table or the sand
already there, and the MPM solver lets it bounce, slide and pile.  Wipe strokes (``kind`` 1) lay
no sand: once the last sand has landed they run one after another in drawing order as a finger
moving at ``wipes.FINGER_SPEED`` along each path, lifting off the glass the sand that
``wipes.plan_wipe_removal`` gave to each kernel it passes (``wipes.WipeRemoval``; each wipe comes
after every deposit, as the 2D model has it).  The plan is made then, on the sand as it lies
(``plan_on_the_table``: a plan made on the places the sand was lifted to misses thin lines by what
the landing moved it), and the sand is recoloured to it; from then on sand at rest stays at rest
(no sand lands any more, and the step of sand the finger leaves, a millimetre on the glass, is
stable, though on a grid whose cell is wider than it is high it would creep into the line; 2-core
CPU, light lines at 45k particles: +1.4 dB, at the CPU budget +0.9).  Then the sand settles for
``settle_seconds``.  Once every grain sleeps (the process checks every ``STILL_CHECK_SECONDS``
from the wipes' start), nothing can move any more, and the wipes' stops are taken without
stepping (``EditRunner.run_to``'s static): the frames are those a stepped run gives, and the
wipes cost no steps (2-core CPU, hubble_deep_field with 161 wipes: the process 42 → 15 s at 63k
particles).
Frames are top-down Beer–Lambert renders, evenly spaced in simulated time from the empty table to
the settled sand, whose last frame still reads as the picture.  They are drawn at the strokes'
size, where the sand's colour is calibrated (``lift.calibrated_extinction``, and with wipes
``lift.wiped_extinction``: the sand that stays to the wiped picture, the sand the wipes take to the
rest of the deposits'; a pixel's Beer–Lambert colour is not the mean of its sub-pixels', and the
footprint rule is fitted there), and resized to the video's size.

Sizes follow the video's pixels (W × H frames, w = canvas width / W metres a pixel):

- particles: ``PARTICLES_PER_PIXEL`` · W · H, at most ``MAX_PARTICLES`` of the device (the
  sampling noise of lifted sand falls 2–3 dB per doubling of the particles; thin light lines in
  dark sand need the most: 2-core CPU, 128-px preview fits, the lifted light lines at rest stand
  30.4 dB from the target at 64k particles and 36.0 at 159k, their 2D fit 38.0);
- grid cell: dx = max(the lift's two particle spacings, ``CELL_PIXELS`` · w of the device): finer
  cells resolve motion the video cannot show, while the steps grow as 1/dx (CFL) and the nodes as
  1/dx³.  The top view draws the particles, not the grid, and in the drawing process the grid
  only carries the fall, the landing and the settling, so on the CPU, where the time goes to the
  nodes as much as to the particles, the cell is 4 pixels and the time buys 4× the particles: the
  frames there are limited by the sampling, not the motion (2-core CPU, 128-px fits, the last frame
  against the 2D fit's PSNR: light lines on dark −3.81 → −1.26 dB, a starfield −2.52 → −1.08,
  chelsea −1.87 → −0.42, than at 1.5-pixel cells and 20k particles; the 4-s chelsea video takes
  30 s instead of 43);
- footprint: ``render.footprint_sigma`` of the lifted sand (σ ∝ the particles' spacing), the same with
  and without wipes now that the colours are fitted to the picture: where the colours were only
  matched at the particles, light marks cut into dark sand wanted a footprint 0.75 as wide as photographs
  did (the wider one laid the dark sand beside a line over it), and the colour fit lowers that sand
  instead (2-core CPU, 128-px preview fits, 80k particles, the lifted sand at rest against the
  target: light lines on dark 24.66 → 30.4 dB, a starfield 29.06 → 37.3, hubble_deep_field
  24.94 → 28.8, chelsea 33.39 → 36.1);
- grid height: the waiting sand's top plus ``HEADROOM_CELLS`` cells (sand falling from rest
  never rises above where it started).

Sleeping sand: a particle whose gathered velocity is below v_s = ``SLEEP_FRACTION`` · g · dt, half
of what gravity alone adds in one step (dt the CFL step at the impact speed √(2 g h) of the pour
height h), is held still for that step (the solver's freeze, with no contacts), so sand at rest
skips the plasticity update.  Sand in free fall gains g·dt a step and stays awake, and so does
sand pushed by a net force above ``SLEEP_FRACTION`` · g.  Sleeping sand wakes only when pushed harder,
by a net force above ``WAKE_FRACTION`` · g (its gathered velocity above that share of g·dt): static
friction holds what sliding friction brought to rest, so the sand beside a wiped line stays where it
lies instead of creeping into the line a cell at a time (the grid's cell is wider than the sand is
thick, and a wall of sand one cell high is no wall at all on it).  Sand landing on it pushes far
harder and wakes it.  Sand within about a cell of the table
or of sleeping sand gathers part of its velocity from their still nodes and may sleep there
instead of creeping down the rest of that cell (the grid rests sand about a cell above the table
anyway); the top-down frames do not see heights.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from sandwarp.errors import SandwarpError
from sandwarp.physics.config import SimConfig
from sandwarp.physics.lift import lift_strokes, wiped_extinction
from sandwarp.physics.particles import Domain, Particles
from sandwarp.images import resize_long_side
from sandwarp.physics.render import TopView, footprint_sigma
from sandwarp.physics.runner import STOP_DIGITS, Controls, EditRunner, Releases
from sandwarp.physics.solver import MPMSolver
from sandwarp.physics.wipes import WipeRemoval, plan_wipe_removal, wipe_depths, wipe_windows
from sandwarp.progress import progress_bar
from sandwarp.strokes import Strokes
from sandwarp.video import output_size

CONTROL_DT = 0.005  # s between releases of waiting sand (a few CUDA-graph launches at fine grids)
PARTICLES_PER_PIXEL = 16  # default budget per video pixel (capped by MAX_PARTICLES)
MAX_PARTICLES = {"cpu": 200_000, "cuda": 1_000_000}  # default budget cap per device kind (CPU: a 4-s 128-px video in < 60 s)
CELL_PIXELS = {"cpu": 4.0, "cuda": 1.5}  # the grid cell is at least this many video pixels, per device kind
HEADROOM_CELLS = 2  # grid cells above the top of the waiting sand
SLEEP_FRACTION = 0.5  # sleeping threshold, as a fraction of one step's gravity impulse g·dt
WAKE_FRACTION = 2.0  # the threshold that wakes sleeping sand, the same way
RELEASE_SPEED = 0.05  # m/s, downward: the sand leaving the artist's fingers
STILL_CHECK_SECONDS = 0.01  # simulated s between the checks whether the wiped sand is all asleep
POUR_SECONDS = {"cpu": 0.25, "cuda": 1.0}  # default pouring time, s
SETTLE_SECONDS = {"cpu": 0.1, "cuda": 0.2}  # default settling time after the last stroke, s


@dataclass
class PourStats:
    """What a physical process did, filled while its frames are drawn (times in wall-clock seconds,
    added to: pass a fresh one per process)."""

    particles: int = 0
    grid: tuple[int, int, int] = (0, 0, 0)
    dx_m: float = 0.0
    sleep_speed_m_s: float = 0.0
    simulated_s: float = 0.0
    steps: int = 0
    frames: int = 0
    lift_s: float = 0.0
    simulate_s: float = 0.0
    render_s: float = 0.0
    lifted_height_m: float = 0.0  # mean height of the lifted sand, before it is raised to wait
    height_m: float = 0.0  # mean height of the sand at the last frame
    asleep: float = 0.0  # fraction of the sand held still at the last frame


def _kind(device: str) -> str:
    return "cuda" if device.startswith("cuda") else "cpu"


def default_budget(frame_size: tuple[int, int], device: str) -> int:
    """Particles for frames of (H, W) px: ``PARTICLES_PER_PIXEL`` a pixel, at most the device's cap."""
    return int(min(MAX_PARTICLES[_kind(device)], max(1, round(PARTICLES_PER_PIXEL * frame_size[0] * frame_size[1]))))


def stroke_windows(strokes: Strokes, pour_seconds: float, window: float | None = None) -> np.ndarray:
    """(N, 2) (start, end) s of every stroke's pour: rank r of n pours during [T·r/n, T·r/n + w]."""
    n = strokes.n_strokes
    w = window if window is not None else max(pour_seconds / max(n, 1), 0.25 * pour_seconds / math.sqrt(max(n, 1)))
    start = pour_seconds * strokes.order.astype(np.float64) / max(n, 1)
    return np.stack([start, start + w], axis=1)


def release_times(strokes: Strokes, particles: Particles, pour_seconds: float, rng: np.random.Generator,
                  window: float | None = None) -> np.ndarray:
    """(M,) release time (s) of each lifted particle: strokes in drawing order, kernels along the curve."""
    windows = stroke_windows(strokes, pour_seconds, window)[particles.stroke]
    first = strokes.offsets[particles.stroke]
    k = (particles.gaussian - first).astype(np.float64)
    lengths = strokes.counts[particles.stroke].astype(np.float64)
    along = (k + rng.random(particles.count)) / lengths
    return windows[:, 0] + (windows[:, 1] - windows[:, 0]) * along


def pour_domain(particles: Particles, pour_height: float, frame_pixel: float, cell_pixels: float) -> Domain:
    """The grid for sand waiting ``pour_height`` (m) above ``particles``: cells of max(the lift's dx,
    ``cell_pixels`` · ``frame_pixel`` m), as tall as the waiting sand plus ``HEADROOM_CELLS`` cells."""
    dom = particles.domain
    dx = max(dom.dx, cell_pixels * frame_pixel)
    top = (float(particles.positions[:, 2].max()) if particles.count else 0.0) + pour_height
    return Domain.around_canvas(dom.image_size, dom.world_per_pixel, dx, top + HEADROOM_CELLS * dx)


def sleep_speed(domain: Domain, particles: Particles, config: SimConfig, pour_height: float) -> float:
    """Speed (m/s) below which sand is held still: ``SLEEP_FRACTION`` · g · dt, dt the CFL step at impact."""
    impact = math.sqrt(2.0 * config.gravity * pour_height)
    dt = config.cfl * domain.dx / (particles.material.wave_speed + impact)
    return SLEEP_FRACTION * config.gravity * min(max(dt, config.dt_min), config.dt_max)


def plan_on_the_table(strokes: Strokes, sand: Particles, depths: tuple[np.ndarray, np.ndarray], sigma: float,
                      device: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The wipes' removal plan and colours, made on the sand as it lies (the drawing process: the
    solver's particles once the last sand has landed): (M,) int32 wipe kernel lifting each particle
    (``wipes.plan_wipe_removal``, −1: none) and their (M, 3) κ 1/m (``lift.wiped_extinction``)."""
    lifted_by = plan_wipe_removal(strokes, sand, depths, sigma, device, seed)
    return lifted_by, wiped_extinction(sand, depths, lifted_by >= 0, sigma, device)


def _waiting(particles: Particles, order: np.ndarray, pour_height: float, domain: Domain) -> Particles:
    """The particles in release ``order``, lifted by ``pour_height``, on the pour grid."""
    positions = particles.positions[order].copy()
    positions[:, 2] += pour_height
    velocities = np.zeros_like(particles.velocities)
    velocities[:, 2] = -RELEASE_SPEED
    return replace(particles, positions=positions, velocities=velocities,
                   volumes=particles.volumes[order], stroke=particles.stroke[order],
                   gaussian=particles.gaussian[order], extinction=particles.extinction[order], domain=domain)


def physical_process_frames(strokes: Strokes, frames: int = 90, device: str = "cpu", budget: int | None = None,
                            seed: int = 0, pour_seconds: float | None = None, settle_seconds: float | None = None,
                            pour_height: float = 0.005, config: SimConfig = SimConfig(), canvas_width: float = 0.3,
                            thickness: float = 1e-3, progress: bool = True, size: int | None = None,
                            stats: PourStats | None = None, footprint: float = 1.0
                            ) -> Iterator[np.ndarray]:
    """Yield ``frames`` (H, W, 3) float32 frames of the strokes' sand poured in drawing order.

    Args:
        strokes: fitted strokes with a drawing order.
        frames: number of frames (≥ 2), evenly spaced over pour_seconds + settle_seconds.
        device: ``"cpu"`` or ``"cuda:N"``.
        budget, seed, canvas_width, thickness: passed to ``lift_strokes`` (budget default:
            ``default_budget`` of the frame size: 16 particles a pixel, at most 1M on a GPU and
            200k on the CPU).
        pour_seconds: simulated time over which all strokes are poured, s (each stroke takes
            about pour_seconds / n_strokes, strokes overlapping slightly; default 1 s on a GPU,
            0.25 s on the CPU).
        settle_seconds: simulated time after the last stroke, s (default 0.2 s on a GPU, 0.1 s on
            the CPU).
        pour_height: height the sand falls from, above its place in the lifted layer, m.
        config: solver settings.
        progress: tqdm bar on stderr.
        size: long side of the frames, px (default: the strokes' image size); it sets the default
            budget and the grid cell (see the module's rules).
        stats: filled with the particle count, grid, steps and the time spent lifting,
            simulating and rendering as the frames are drawn.
        footprint: the top view's footprint σ as a share of ``render.footprint_sigma``'s.
    """
    kind = _kind(device)
    pour_seconds = pour_seconds if pour_seconds is not None else POUR_SECONDS[kind]
    settle_seconds = settle_seconds if settle_seconds is not None else SETTLE_SECONDS[kind]
    if frames < 2:
        raise SandwarpError("physical process: need at least 2 frames")
    if not (pour_seconds > 0 and settle_seconds >= 0 and pour_height > 0 and 0 < footprint <= 4):
        raise SandwarpError("physical process: pour_seconds and pour_height must be > 0, settle_seconds ≥ 0, "
                            "footprint in (0, 4]")
    stats = stats if stats is not None else PourStats()
    frame_size = output_size(strokes, size)
    frame_pixel = canvas_width / frame_size[1]
    budget = budget if budget is not None else default_budget(frame_size, device)
    clock = time.perf_counter()
    wiping = strokes.n_wipes > 0
    lifted = lift_strokes(strokes, budget=budget, seed=seed, canvas_width=canvas_width, thickness=thickness,
                          device=device, footprint=footprint)
    sigma = footprint * footprint_sigma(lifted.positions, lifted.domain.image_size, lifted.domain.world_per_pixel)
    depths = wipe_depths(strokes, device) if wiping else None  # the wipes' plan waits for the sand to land
    rng = np.random.default_rng(seed + 1)
    times = release_times(strokes, lifted, pour_seconds, rng)
    order = np.argsort(times, kind="stable")
    times = times[order]
    domain = pour_domain(lifted, pour_height, frame_pixel, CELL_PIXELS[kind])
    waiting = _waiting(lifted, order, pour_height, domain)
    solver = MPMSolver(waiting, config, device, active=0)
    sleep = sleep_speed(domain, lifted, config, pour_height)
    view = TopView(waiting.extinction, lifted.domain.image_size, lifted.domain.world_per_pixel, waiting.background,
                   device, sigma)
    resize = size is not None and frame_size != tuple(lifted.domain.image_size)
    poured = float(times[-1]) if times.size else 0.0
    wipe_begin = poured + math.sqrt(2.0 * pour_height / config.gravity)  # the last sand has landed
    windows = wipe_windows(strokes, wipe_begin, domain.world_per_pixel)
    total = (float(windows[:, 1].max()) if wiping else poured) + settle_seconds
    solver.set_freeze(sleep > 0.0, 0.0, sleep, sleep * WAKE_FRACTION / SLEEP_FRACTION)
    control = Releases(times, CONTROL_DT, until=total)
    removal = WipeRemoval(strokes, windows) if wiping else None
    if removal is not None:
        control = Controls(control, removal)
    stats.particles, stats.grid, stats.dx_m = lifted.count, tuple(domain.resolution), domain.dx
    stats.sleep_speed_m_s, stats.simulated_s = sleep, total
    stats.lifted_height_m = float(lifted.positions[:, 2].mean())
    stats.lift_s += time.perf_counter() - clock
    runner = EditRunner(solver, control)
    frame_times = np.linspace(0.0, total, frames)
    bar = progress_bar(total=round(total, 6), unit="s", desc="pour", enabled=progress,
                       bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s sim [{elapsed}<{remaining}]")

    def advance(now: float) -> None:
        bar.update(round(min(now, total), 6) - bar.n)

    still = False  # the sand is a fixed point of the steps (``EditRunner.run_to``'s static)
    try:
        for t in frame_times:
            clock = time.perf_counter()
            if removal is not None and removal.lifted_by is None and t > wipe_begin:  # the sand has landed
                runner.run_to(wipe_begin, progress=advance)
                stats.simulate_s += time.perf_counter() - clock
                clock = time.perf_counter()
                lifted_by, kappa = plan_on_the_table(strokes, solver.to_particles(), depths, sigma, device,
                                                     seed + 2)
                removal.set_plan(lifted_by)
                view.set_extinction(kappa)
                solver.set_freeze(sleep > 0.0, 0.0, sleep, math.inf)  # the sand the finger leaves lies still
                stats.lift_s += time.perf_counter() - clock
                clock = time.perf_counter()
            target = round(float(t), STOP_DIGITS)
            while removal is not None and removal.lifted_by is not None and sleep > 0.0 and not still \
                    and runner.time < target:  # in short runs until all the sand sleeps: none can wake any more
                runner.run_to(min(target, runner.time + STILL_CHECK_SECONDS), progress=advance)
                still = not solver.velocities().any()
            runner.run_to(float(t), progress=advance, static=still)  # once still, the steps change nothing
            stats.steps = solver.steps
            stats.simulate_s += time.perf_counter() - clock
            clock = time.perf_counter()
            frame = view.render(solver.x, solver.vol, solver.n_active)
            frame = resize_long_side(frame, size) if resize else frame
            stats.frames += 1
            if t == frame_times[-1] and solver.n_active:
                stats.height_m = float(solver.positions()[:, 2].mean())
                stats.asleep = float(np.mean(~solver.velocities().any(axis=1)))
            stats.render_s += time.perf_counter() - clock
            yield frame
    finally:
        bar.close()
