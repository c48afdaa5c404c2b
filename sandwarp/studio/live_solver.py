"""The MPM solver with what a live session needs on top: snapshots and growing capacity.

The studio stays responsive by stepping with ``MPMSolver.advance(..., should_pause=...)``,
which returns between batches when asked; every step picks its own dt on the device from the
clock, ``t_stop`` and the previous step's largest speed (no-op steps past ``t_stop`` change
nothing), so where a tick paused does not change the result, and ``sandwarp simulate`` replays
a recorded session exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from sandwarp.physics.solver import MPMSolver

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
    """``MPMSolver`` plus ``snapshot``/``restore`` and ``reserve`` (more room for poured sand)."""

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
