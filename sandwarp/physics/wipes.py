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

from sandwarp.colour import composite
from sandwarp.kernels.splat import CUTOFF_Q as SPLAT_CUTOFF_Q
from sandwarp.physics.edits import EDITS_FORMAT, Action, Smear, action_to_json, parse_edits
from sandwarp.physics.runner import Control
from sandwarp.physics.particles import Domain, Particles
from sandwarp.physics.render import SATURATION
from sandwarp.strokes import WIPE, Strokes

HALF_REMOVAL = math.sqrt(2.0 * math.log(2.0))  # G(q) = ½ at r = this · σ
MIN_RADIUS_CELLS = 1.0
FINGER_SPEED = 1.5  # m/s


def wipe_windows(strokes: Strokes, begin: float, world_per_pixel: float) -> np.ndarray:
    """(N, 2) (start, end) s of the wipes (other rows 0): one after another in drawing order from
    ``begin``, the finger moving at ``FINGER_SPEED`` along each path (``world_per_pixel`` m a px)."""
    out = np.zeros((strokes.n_strokes, 2))
    wipes = np.flatnonzero(strokes.kind == WIPE)
    if not len(wipes):
        return out
    wipes = wipes[np.argsort(strokes.order[wipes], kind="stable")]
    steps = np.linalg.norm(np.diff(strokes.means.astype(np.float64), axis=0), axis=1)
    length = np.array([steps[strokes.offsets[i]:strokes.offsets[i + 1] - 1].sum() for i in wipes]) + 1.0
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
    for i in np.flatnonzero(strokes.kind == WIPE)[np.argsort(strokes.order[strokes.kind == WIPE], kind="stable")]:
        start, end = (float(v) for v in windows[i])
        path = strokes.means[strokes.offsets[i]:strokes.offsets[i + 1]].astype(np.float64)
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


def _profile(q: np.ndarray) -> np.ndarray:
    """The splat's compact-support Gaussian G(q) (``kernels.splat.taper``), numpy."""
    cut = float(SPLAT_CUTOFF_Q)
    floor = math.exp(-0.5 * cut)
    return np.where(q < cut, (np.exp(-0.5 * np.minimum(q, cut)) - floor) / (1.0 - floor), 0.0)


class WipeRemoval(Control):
    """Wipes in the drawing process as a finger lifting the sand off the glass along its path.

    Kernel k of a wipe's K acts when the finger passes it, at start + (k+1)/K · duration of the
    wipe's window.  The sand a pixel keeps is chosen so its top view keeps the 2D colour: the 2D
    model is linear in the density, C(S) = max(b − c·S, 0), the render Beer–Lambert in the column,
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
        rows = []
        for i in np.flatnonzero(strokes.kind == WIPE):
            a, b = strokes.offsets[i], strokes.offsets[i + 1]
            start, end = windows[i]
            for k in range(a, b):
                rows.append((start + (k - a + 1) / (b - a) * (end - start), k, i))
        rows.sort()
        self.times = np.array([r[0] for r in rows])
        self.kernel = np.array([r[1] for r in rows], np.int64)
        self.stroke = np.array([r[2] for r in rows], np.int64)
        self.strokes = strokes
        self.deposit = deposit_density.astype(np.float64)
        self.background = strokes.background.astype(np.float64)
        self.absorption = strokes.absorption.astype(np.float64)
        self.wpp = float(world_per_pixel)
        self.rng = np.random.default_rng(seed)
        self.done = 0
        self.wiped: np.ndarray | None = None  # (capacity,) W removed so far at each particle
        self.removed = 0

    def optical_depth(self, density: np.ndarray) -> np.ndarray:
        """(n,) τ of the 2D colour of (n,) densities: RGB mean of −ln(max(C, SATURATION·b)/b)."""
        b = self.background
        colour = composite(density, b, self.absorption).astype(np.float64)
        return -np.log(np.maximum(colour, SATURATION * b) / b).mean(axis=-1)

    def stop_times(self, lo: float, hi: float) -> list[float]:
        a, b = np.searchsorted(self.times, [lo, hi], side="left")
        return self.times[a:b + 1].tolist()

    def apply(self, solver, t0: float, t1: float, seed: int) -> None:
        end = int(np.searchsorted(self.times, t1 + 1e-12, side="right"))
        if end <= self.done:
            return
        if self.wiped is None:
            self.wiped = np.zeros(solver.capacity)
        xy = solver.positions()[:, :2].astype(np.float64) / self.wpp
        vol = solver.vol.numpy()
        h, w = self.deposit.shape
        d = self.deposit[np.clip(xy[:, 1].astype(np.int64), 0, h - 1), np.clip(xy[:, 0].astype(np.int64), 0, w - 1)]
        s = self.strokes
        before = self.removed
        for j in range(self.done, end):
            k, i = self.kernel[j], self.stroke[j]
            sx, sy = (float(v) for v in s.scales[i])
            c, sn = math.cos(float(s.angles[k])), math.sin(float(s.angles[k]))
            dx, dy = xy[:, 0] - s.means[k, 0], xy[:, 1] - s.means[k, 1]
            near = np.flatnonzero(dx * dx + dy * dy < float(SPLAT_CUTOFF_Q) * max(sx, sy) ** 2)
            if not len(near):
                continue
            u = c * dx[near] + sn * dy[near]
            v = -sn * dx[near] + c * dy[near]
            g = float(s.opacity[i]) * _profile((u / sx) ** 2 + (v / sy) ** 2)
            left = np.maximum(d[near] - self.wiped[near], 0.0)
            before_tau = self.optical_depth(left)
            keep = self.optical_depth(np.maximum(left - g, 0.0)) / np.maximum(before_tau, 1e-12)
            take = self.rng.random(len(near)) >= np.where(before_tau > 0.0, keep, 0.0)
            gone = near[take & (vol[near] > 0)]
            vol[gone] = 0.0
            self.removed += len(gone)
            self.wiped[near] += g
        if self.removed > before:  # the volumes go back to the device only when sand was lifted
            solver.vol.assign(vol)
        self.done = end

    def state(self) -> object:
        return (self.done, None if self.wiped is None else self.wiped.copy(), self.rng.bit_generator.state,
                self.removed)

    def set_state(self, state: object) -> None:
        self.done, wiped, rng_state, self.removed = state
        self.wiped = None if wiped is None else wiped.copy()
        self.rng.bit_generator.state = rng_state
