"""Wipe strokes as tool passes on the sand: a finger drawn along the wipe's curve, pushing the sand aside.

In 2D a wipe removes its density from the sand laid before it (S = max(D − W, 0), ``strokes.py``).
On the table it is the studio's wipe tool: a ``Smear`` (``physics.edits``) along the wipe's kernel
centres, in curve order, reaching down to the glass (``depth`` = the grid's height) with full
strength, so the sand under the finger is carried along and thrown to its sides.  Its radius is
the wipe's half width at half removal, √(2 ln 2) · σ_short (where the kernel profile falls to ½),
at least ``MIN_RADIUS_CELLS`` grid cells so the tool reaches grid nodes at all.  The finger moves
at ``FINGER_SPEED`` (a quick stroke: much faster, the sand is thrown about instead of pushed aside),
the wipes one after another in drawing order.

``lift`` keeps the wipes as edits: the particles' ``meta["wipes"]`` holds them as a
``sandwarp.edits/1`` object starting at t = 0, which ``simulate`` (the CLI) runs before the
user's edits (``lifted_wipes``).  In the drawing process (``pour_process``) the finger lifts the sand
off the glass instead (``plan_wipe_removal``, ``WipeRemoval``), so its last frame is the fitted
picture.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from sandwarp.errors import SandwarpError
from sandwarp.kernels import wipe as wipe_kernels
from sandwarp.physics.edits import EDITS_FORMAT, Action, Smear, action_to_json, clamp_to_canvas, parse_edits
from sandwarp.physics.runner import Control
from sandwarp.physics.particles import Domain, Particles
from sandwarp.physics.render import column_maps, gather_at_particles, optical_depth_of
from sandwarp.render import render_strokes
from sandwarp.strokes import DEPOSIT, WIPE, Strokes
from sandwarp.warp_bridge import init_warp

HALF_REMOVAL = math.sqrt(2.0 * math.log(2.0))  # G(q) = ½ at r = this · σ
MIN_RADIUS_CELLS = 1.0
FINGER_SPEED = 1.5  # m/s
REMOVAL_ITERATIONS = 6  # Richardson–Lucy steps of the removal plan
KEEP_TOLERANCE = 1e-3  # keep probabilities this close to 1 are 1 (float rounding of the top view)


def wipes_in_order(strokes: Strokes) -> np.ndarray:
    """(n,) ids of the wipe strokes in drawing order."""
    wipes = np.flatnonzero(strokes.kind == WIPE)
    return wipes[np.argsort(strokes.order[wipes], kind="stable")]


def wipe_windows(strokes: Strokes, begin: float, world_per_pixel: float) -> np.ndarray:
    """(N, 2) (start, end) s of the wipes (other rows 0): one after another in drawing order from
    ``begin``, the finger moving at ``FINGER_SPEED`` along each path (``world_per_pixel`` m a px)."""
    out = np.zeros((strokes.n_strokes, 2))
    wipes = wipes_in_order(strokes)
    if not len(wipes):
        return out
    length = strokes.arc_lengths[wipes] + 1.0
    ends = begin + np.cumsum(length) * world_per_pixel / FINGER_SPEED
    out[wipes, 1] = ends
    out[wipes, 0] = np.concatenate([[begin], ends[:-1]])
    return out


def wipe_radius_px(strokes: Strokes, stroke: int, domain: Domain) -> float:
    """The finger radius (image px) of wipe ``stroke``."""
    short = float(strokes.scales[stroke].min())
    return max(HALF_REMOVAL * short, MIN_RADIUS_CELLS * domain.dx / domain.world_per_pixel)


def wipe_smears(strokes: Strokes, windows: np.ndarray, domain: Domain) -> list[Smear]:
    """One ``Smear`` per wipe stroke, in drawing order, acting during its (start, end) s of ``windows``
    ((N, 2), every stroke's time window) over the sand of ``domain``.

    A fitted curve may run past the picture's edge (its kernels are free to); the finger's path is
    its kernel centres clamped to the canvas, so it runs along the edge of the table there."""
    depth_px = float(domain.interior()[1][2] / domain.world_per_pixel)
    height, width = domain.image_size
    out = []
    for i in wipes_in_order(strokes):
        start, end = (float(v) for v in windows[i])
        path = clamp_to_canvas(strokes.means[strokes.stroke_points(i)], width, height)
        out.append(Smear(start, max(end - start, 1e-6), path, wipe_radius_px(strokes, int(i), domain), depth_px, 1.0))
    return out


def wipe_edits(strokes: Strokes, domain: Domain) -> dict:
    """The wipes as a ``sandwarp.edits/1`` object from t = 0 (for ``Particles.meta["wipes"]``)."""
    smears = wipe_smears(strokes, wipe_windows(strokes, 0.0, domain.world_per_pixel), domain)
    return {"format": EDITS_FORMAT, "actions": [action_to_json(a) for a in smears]}


def lifted_wipes(particles: Particles) -> list[Action]:
    """The validated wipe smears ``lift`` kept in ``particles.meta`` ([] when there are none); their
    paths clamped to the canvas (files lifted before ``wipe_smears`` clamped them)."""
    data = particles.meta.get("wipes")
    return parse_edits(data, particles.domain.image_size, clamp_paths=True) if data is not None else []


def finger_kernels(strokes: Strokes) -> np.ndarray:
    """(K,) ids of the wipe kernels in the order the finger passes them: the wipes in drawing order,
    each along its curve."""
    return strokes.points_of(wipes_in_order(strokes))


def wipe_depths(strokes: Strokes, device: str = "cpu") -> tuple[np.ndarray, np.ndarray]:
    """The (H, W, 3) optical depths (``render.optical_depth_of``) of the deposits' 2D picture C(D) and of
    the wiped one C(S), S = max(D − W, 0): what the top view shows before and after the wipes."""
    deposits = render_strokes(strokes, device, subset=np.flatnonzero(strokes.kind == DEPOSIT))
    return optical_depth_of(deposits, strokes.background), optical_depth_of(render_strokes(strokes, device),
                                                                            strokes.background)


def keep_ratio(depths: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(H, W) share τ(S)/τ(D) of the deposits' optical depth the wiped picture keeps (1 where D lays
    nothing), τ the RGB mean of ``wipe_depths``."""
    before, after = (d.mean(axis=-1) for d in depths)
    return np.where(before > 0.0, np.minimum(after / np.maximum(before, 1e-30), 1.0), 1.0)


def plan_wipe_removal(strokes: Strokes, particles: Particles, depths: tuple[np.ndarray, np.ndarray], sigma: float,
                      device: str = "cpu", seed: int = 0) -> np.ndarray:
    """(M,) int32: for each particle, the finger-order index (into ``finger_kernels``) of the wipe kernel
    that lifts it off the glass, −1 for sand the wipes leave.

    The particles' top view (``render.column_maps``, footprint σ px) must go from the deposits'
    picture to the wiped one (``depths``, from ``wipe_depths``): its optical depth R(x) (RGB mean) to
    t(x)·R(x), t = ``keep_ratio``.
    Each particle gets a keep probability k_p, first the footprint mean of t, then
    ``REMOVAL_ITERATIONS`` Richardson–Lucy steps k_p ← min(1, k_p · Σ_x W_p(x) t(x)R(x) / R_k(x)),
    W_p its normalised footprint and R_k the top view of the volumes k·V.  They take the part of the
    sand near a light line whose footprint reaches into it, which a rule at the particle's centre
    leaves and the blur of the footprint shows as a dark haze over the line.  A particle is then
    lifted off with probability 1 − k_p (k_p within ``KEEP_TOLERANCE`` of 1: kept), by the wipe
    kernel nearest to it (in the kernel's own metric, ``kernels.wipe.nearest_kernel``).
    """
    by = np.full(particles.count, -1, np.int32)
    kernels = finger_kernels(strokes)
    if particles.count == 0 or kernels.size == 0:
        return by
    size, wpp = particles.domain.image_size, particles.domain.world_per_pixel
    ratio = keep_ratio(depths).astype(np.float32)
    optical = lambda volumes: column_maps(particles.positions, volumes, particles.extinction, size, wpp,  # noqa: E731
                                          device, sigma)[1].mean(axis=-1)
    goal = ratio * optical(particles.volumes)
    keep = gather_at_particles(particles.positions, ratio, wpp, sigma, device)
    for _ in range(REMOVAL_ITERATIONS):
        now = optical(particles.volumes * keep)
        correction = np.where(now > 1e-12, goal / np.maximum(now, 1e-12), 1.0).astype(np.float32)
        keep = np.minimum(keep * gather_at_particles(particles.positions, correction, wpp, sigma, device), 1.0)
    keep = np.where(keep >= 1.0 - KEEP_TOLERANCE, 1.0, keep)
    lifted = np.flatnonzero(np.random.default_rng(seed).random(particles.count) >= keep)
    if lifted.size:
        init_warp()
        nearest = wp.zeros(lifted.size, dtype=wp.int32, device=device)
        px = np.ascontiguousarray(particles.positions[lifted, :2] / wpp, np.float32)
        stroke = strokes.point_stroke[kernels]
        wp.launch(wipe_kernels.nearest_kernel, dim=lifted.size, device=device,
                  inputs=[wp.array(px, dtype=wp.vec2, device=device),
                          wp.array(np.ascontiguousarray(strokes.means[kernels], np.float32), dtype=wp.vec2, device=device),
                          wp.array(np.ascontiguousarray(strokes.angles[kernels], np.float32), dtype=float, device=device),
                          wp.array(np.ascontiguousarray(strokes.scales[stroke], np.float32), dtype=wp.vec2, device=device),
                          nearest])
        by[lifted] = nearest.numpy()
    return by


class WipeRemoval(Control):
    """Wipes in the drawing process as a finger lifting the sand off the glass along its path.

    Kernel k of a wipe's K is passed at start + (k+1)/K · duration of the wipe's window; then the
    particles that ``plan_wipe_removal`` gave to it lose their sand (volume 0), in one launch of
    ``kernels.wipe.lift_off`` per stop on the solver's device (the volumes never leave it).

    Args:
        strokes: the strokes (image px); windows: (N, 2) (start, end) s of every wipe stroke.
        lifted_by: (capacity,) int32, per particle slot of the solver, the finger-order index of the
            kernel that lifts it (−1: never); None: given later by ``set_plan``, before the first
            kernel is passed (until then the finger lifts nothing).
    """

    def __init__(self, strokes: Strokes, windows: np.ndarray, lifted_by: np.ndarray | None = None):
        kernels = finger_kernels(strokes)
        stroke = strokes.point_stroke[kernels]
        along = (kernels - strokes.offsets[stroke] + 1) / strokes.counts[stroke]  # (k+1)/K
        self.times = windows[stroke, 0] + along * (windows[stroke, 1] - windows[stroke, 0])  # increasing
        self.lifted_by: np.ndarray | None = None
        self.done = 0
        self.device_arrays: dict | None = None  # made on the solver's device at the first stop
        if lifted_by is not None:
            self.set_plan(lifted_by)

    def set_plan(self, lifted_by: np.ndarray) -> None:
        """The (capacity,) int32 plan (see ``lifted_by`` above) the finger follows from now on."""
        self.lifted_by = np.ascontiguousarray(lifted_by, np.int32)
        self.device_arrays = None

    def stop_times(self, lo: float, hi: float) -> list[float]:
        a, b = np.searchsorted(self.times, [lo, hi], side="left")
        return self.times[a:b + 1].tolist()

    def _arrays(self, solver) -> dict:
        if self.device_arrays is None:
            if self.lifted_by.shape[0] > solver.capacity:
                raise SandwarpError("wipe removal: more planned particles than the solver holds")
            by = np.full(solver.capacity, -1, np.int32)
            by[:self.lifted_by.shape[0]] = self.lifted_by
            init_warp()
            self.device_arrays = {"lifted_by": wp.array(by, dtype=wp.int32, device=solver.device),
                                  "removed": wp.zeros(1, dtype=wp.int32, device=solver.device)}
        return self.device_arrays

    def apply(self, solver, t0: float, t1: float, seed: int) -> None:
        end = int(np.searchsorted(self.times, t1 + 1e-12, side="right"))
        if end <= self.done or self.lifted_by is None:
            return
        a = self._arrays(solver)
        wp.launch(wipe_kernels.lift_off, dim=solver.capacity, device=solver.device,
                  inputs=[solver.vol, solver.n_active_dev, a["lifted_by"], self.done, end, a["removed"]])
        self.done = end

    @property
    def removed(self) -> int:
        """Particles lifted off so far (a device read)."""
        return 0 if self.device_arrays is None else int(self.device_arrays["removed"].numpy()[0])

    def state(self) -> object:
        return (self.done, self.removed)

    def set_state(self, state: object) -> None:
        self.done, removed = state
        if self.device_arrays is not None:
            self.device_arrays["removed"].assign(np.array([removed], np.int32))
