"""The MPM solver with what a live session needs on top: snapshots, growing capacity, stepping in pieces.

``MPMSolver`` steps to a stop in one call; the studio must stay responsive, so ``run_to`` runs
batches of ``SimConfig.substeps_per_launch`` steps and returns between them when asked.  Every
step picks its own dt on the device from the clock, ``t_stop`` and the largest particle speed of
the step before — except that ``choose_dt`` also zeroes that speed on the no-op steps a batch
runs after reaching ``t_stop``, so ``advance``'s result depends on its batch size.  ``run_to``
reproduces the run of ``advance`` with batches of ``replay_batch`` steps (simulate's default)
whatever its own batch size (a divisor of it): after reaching a stop in n steps it zeroes the
speed as those no-op steps would have when n is not a multiple of ``replay_batch``.  That is what
lets ``sandwarp simulate`` replay a recorded session exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import warp as wp

from sandwarp.physics.config import SimConfig
from sandwarp.physics.solver import MPMSolver, SimulationError

REPLAY_BATCH = SimConfig().substeps_per_launch  # steps per batch of ``sandwarp simulate``

_PARTICLE_ARRAYS = ("x", "v", "vol", "affine", "deform", "stress", "vcorr")
_SCALAR_ARRAYS = ("n_active_dev", "max_speed", "clock", "t_stop", "dt", "step_count", "bad",
                  "contact_center", "contact_velocity", "contact_params", "freeze")
_HOST_ARRAYS = ("stroke", "gaussian", "color")


@dataclass(frozen=True)
class SolverSnapshot:
    """Everything that determines the solver's future: particle state (first ``n_active`` rows),
    clock, CFL speed, contacts and freeze, and the host-side labels.  Host memory."""

    n_active: int
    particle: dict
    scalar: dict
    host: dict

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for d in (self.particle, self.scalar, self.host) for a in d.values())


class LiveSolver(MPMSolver):
    """``MPMSolver`` plus ``snapshot``/``restore``, ``reserve`` (more room for poured sand) and ``run_to``."""

    def snapshot(self) -> SolverSnapshot:
        n = self.n_active
        return SolverSnapshot(
            n_active=n,
            particle={k: getattr(self, k).numpy()[:n].copy() for k in _PARTICLE_ARRAYS},
            scalar={k: getattr(self, k).numpy().copy() for k in _SCALAR_ARRAYS},
            host={k: getattr(self, k)[:n].copy() for k in _HOST_ARRAYS},
        )

    def restore(self, snap: SolverSnapshot) -> None:
        """Put the solver back into ``snap`` (capacity may have grown since; it is kept)."""
        n = snap.n_active
        for k in _PARTICLE_ARRAYS:
            arr = getattr(self, k)
            full = arr.numpy()
            full[:n] = snap.particle[k]
            arr.assign(full)
        for k in _SCALAR_ARRAYS:
            getattr(self, k).assign(snap.scalar[k])
        for k in _HOST_ARRAYS:
            getattr(self, k)[:n] = snap.host[k]
        self._n_active = n

    def reserve(self, capacity: int) -> None:
        """Grow the particle arrays to hold at least ``capacity`` particles (contents kept)."""
        if capacity <= self.capacity:
            return
        capacity = max(int(capacity), 2 * self.capacity)
        old = self.capacity
        self.capacity = capacity
        self._check_memory()
        for k in _PARTICLE_ARRAYS:
            arr = getattr(self, k)
            grown = wp.zeros(capacity, dtype=arr.dtype, device=self.device)
            wp.copy(grown, arr, count=old)
            setattr(self, k, grown)
        for k in _HOST_ARRAYS:
            a = getattr(self, k)
            grown = np.zeros((capacity,) + a.shape[1:], a.dtype)
            grown[:old] = a
            setattr(self, k, grown)
        self._graph = None  # a captured graph holds the old arrays

    def run_to(self, t_stop: float, on_batch: Callable[[float], None] | None = None,
               should_pause: Callable[[], bool] | None = None) -> bool:
        """Step toward ``t_stop`` (s) as ``advance`` does; True once the clock reads it.

        After every batch ``on_batch(clock)`` runs (e.g. to render a frame); when
        ``should_pause()`` is then true it returns False and a later call goes on from there.
        """
        if t_stop <= self.time:
            return True
        if REPLAY_BATCH % self.config.substeps_per_launch:
            raise ValueError(f"batch size {self.config.substeps_per_launch} does not divide {REPLAY_BATCH}")
        self.t_stop.assign(np.array([t_stop], dtype=np.float32))
        while True:
            self._launch_batch()
            clock, bad = float(self.clock.numpy()[0]), int(self.bad.numpy()[0])
            if bad:
                raise SimulationError(f"simulation became unstable (non-finite values) near t = {clock:.4g} s "
                                      f"after {self.steps} steps")
            if clock >= np.float32(t_stop):
                return True
            if on_batch is not None:
                on_batch(clock)
            if should_pause is not None and should_pause():
                return False
