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
user's edits (``lifted_wipes``).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from sandwarp.errors import SandwarpError
from sandwarp.kernels import wipe as wipe_kernels
from sandwarp.physics.edits import EDITS_FORMAT, Action, Smear, action_to_json, parse_edits
from sandwarp.physics.runner import Control
from sandwarp.physics.particles import Domain, Particles
from sandwarp.physics.render import SATURATION
from sandwarp.strokes import WIPE, Strokes
from sandwarp.warp_bridge import init_warp

HALF_REMOVAL = math.sqrt(2.0 * math.log(2.0))  # G(q) = ½ at r = this · σ
MIN_RADIUS_CELLS = 1.0
FINGER_SPEED = 1.5  # m/s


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
    ((N, 2), every stroke's time window) over the sand of ``domain``."""
    depth_px = float(domain.interior()[1][2] / domain.world_per_pixel)
    out = []
    for i in wipes_in_order(strokes):
        start, end = (float(v) for v in windows[i])
        path = strokes.means[strokes.stroke_points(i)].astype(np.float64)
        out.append(Smear(start, max(end - start, 1e-6), path, wipe_radius_px(strokes, int(i), domain), depth_px, 1.0))
    return out


def wipe_edits(strokes: Strokes, domain: Domain) -> dict:
    """The wipes as a ``sandwarp.edits/1`` object from t = 0 (for ``Particles.meta["wipes"]``)."""
    smears = wipe_smears(strokes, wipe_windows(strokes, 0.0, domain.world_per_pixel), domain)
    return {"format": EDITS_FORMAT, "actions": [action_to_json(a) for a in smears]}


def lifted_wipes(particles: Particles) -> list[Action]:
    """The validated wipe smears ``lift`` kept in ``particles.meta`` ([] when there are none)."""
    data = particles.meta.get("wipes")
    return parse_edits(data, particles.domain.image_size) if data is not None else []


class WipeRemoval(Control):
    """Wipes in the drawing process as a finger lifting the sand off the glass along its path.

    Kernel k of a wipe's K acts when the finger passes it, at start + (k+1)/K · duration of the
    wipe's window, in one launch of ``kernels.wipe.remove_under_wipes`` per stop on the solver's
    device (the particle volumes never leave it).  The sand a pixel keeps is chosen so its top
    view keeps the 2D colour: the 2D model is linear in the density, C(S) = max(b − c·S, 0), the render Beer–Lambert in the column,
    C = b·exp(−τ) with τ ∝ the sand left, and the lift calibrated the particles' κ so that the
    deposits' column shows C(D) (``lift.calibrated_extinction``).  So after the wipe kernels up to k
    the column must keep the share τ(S_k)/τ(D) of its sand, τ(x) = mean over RGB of
    −ln(max(C(x), ``render.SATURATION``·b)/b) and S_k = max(D − W_k, 0), W_k the 2D density of those
    kernels (``strokes.py``).  Kernel k therefore removes (volume set to 0) each particle still
    there at x with probability 1 − τ(S_k(x))/τ(S_{k−1}(x)): D is the deposits' 2D density at x and
    w_k = α G(q_k(x)) the kernel's, S_k = max(S_{k−1} − w_k, 0).  Where the 2D sand stays black
    (S_k beyond full density) the column keeps all its sand; where S_k = 0 it keeps none.

    Args:
        strokes: the strokes (image px); windows: (N, 2) (start, end) s of every wipe stroke.
        deposit_density: (H, W) D at the strokes' size (its colour model: ``strokes.background``,
            ``strokes.absorption``).
        world_per_pixel: m per image px.
        seed: the removal draws.
    """

    def __init__(self, strokes: Strokes, windows: np.ndarray, deposit_density: np.ndarray,
                 world_per_pixel: float, seed: int = 0):
        kernel = strokes.points_of(np.flatnonzero(strokes.kind == WIPE))
        stroke = strokes.point_stroke[kernel]
        along = (kernel - strokes.offsets[stroke] + 1) / strokes.counts[stroke]  # (k+1)/K
        times = windows[stroke, 0] + along * (windows[stroke, 1] - windows[stroke, 0])
        by_time = np.lexsort((stroke, kernel, times))  # time, then kernel: the order the finger passes them
        self.times, kernel, stroke = times[by_time], kernel[by_time], stroke[by_time]
        self.tables = {"means": strokes.means[kernel].reshape(-1, 2), "angles": strokes.angles[kernel],
                       "scales": strokes.scales[stroke].reshape(-1, 2), "opacity": strokes.opacity[stroke]}
        self.deposit = np.ascontiguousarray(deposit_density, dtype=np.float32)
        init_warp()
        self.colour = wipe_kernels.ColourModel()
        self.colour.background = wp.vec3(*(float(v) for v in strokes.background))
        self.colour.absorption = wp.vec3(*(float(v) for v in strokes.absorption))
        self.colour.saturation = float(SATURATION)
        self.wpp = float(world_per_pixel)
        self.seed = int(seed)
        self.done = 0
        self.device_arrays: dict | None = None  # made on the solver's device at the first stop

    def stop_times(self, lo: float, hi: float) -> list[float]:
        a, b = np.searchsorted(self.times, [lo, hi], side="left")
        return self.times[a:b + 1].tolist()

    def _arrays(self, solver) -> dict:
        if self.device_arrays is None:
            dev = solver.device
            types = {"means": wp.vec2, "angles": float, "scales": wp.vec2, "opacity": float}
            self.device_arrays = {k: wp.array(np.ascontiguousarray(v, np.float32), dtype=types[k], device=dev)
                                  for k, v in self.tables.items()}
            self.device_arrays["deposit"] = wp.array(self.deposit, dtype=float, device=dev)
            self.device_arrays["wiped"] = wp.zeros(solver.capacity, dtype=float, device=dev)
            self.device_arrays["removed"] = wp.zeros(1, dtype=wp.int32, device=dev)
        return self.device_arrays

    def apply(self, solver, t0: float, t1: float, seed: int) -> None:
        end = int(np.searchsorted(self.times, t1 + 1e-12, side="right"))
        if end <= self.done:
            return
        a = self._arrays(solver)
        wp.launch(wipe_kernels.remove_under_wipes, dim=solver.capacity, device=solver.device,
                  inputs=[solver.x, solver.vol, solver.n_active_dev, a["deposit"], a["wiped"], a["means"], a["angles"],
                          a["scales"], a["opacity"], self.done, end, self.wpp, self.colour,
                          self.seed * 1_000_003 + self.done, a["removed"]])
        self.done = end

    @property
    def removed(self) -> int:
        """Particles lifted off so far (a device read)."""
        return 0 if self.device_arrays is None else int(self.device_arrays["removed"].numpy()[0])

    def state(self) -> object:
        if self.device_arrays is None:
            return (self.done, None, 0)
        return (self.done, self.device_arrays["wiped"].numpy().copy(), self.removed)

    def set_state(self, state: object) -> None:
        self.done, wiped, removed = state
        if self.device_arrays is not None:
            if wiped is None:
                self.device_arrays["wiped"].zero_()
            else:
                self.device_arrays["wiped"].assign(wiped)
            self.device_arrays["removed"].assign(np.array([removed], np.int32))
        elif wiped is not None:
            raise SandwarpError("wipe removal: a state with wiped sand needs the solver it came from")
