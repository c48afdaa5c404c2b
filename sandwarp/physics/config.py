"""Solver settings that are not material properties: time stepping, boundaries, freeze defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass

from sandwarp.errors import SandwarpError

ROUGH_FLOOR = math.inf  # floor_friction of a rough base: as rough as the sand (the solver caps it at tan φ)


@dataclass(frozen=True)
class SimConfig:
    """How the MPM solver steps.

    Attributes:
        cfl: CFL number; each step dt = cfl · dx / (c + v_max), c the P-wave speed of the
            material and v_max the largest particle speed of the previous step.  The APIC transfer
            damps every flow feature a few cells across a little at each step, so fewer, longer
            steps keep more of a flow's motion: a column collapse 12 cells across on the glass
            (``examples/validation/column_collapse.py``, a = 0.5) runs out 25 % short of Lube et
            al.'s law at cfl 0.4 and 20 % at 0.8, and costs half as much.  The default 0.8 keeps
            to the elastic step's stability: a cohesive (elastic) block kicked on the table stays
            stable up to cfl 1.0 for ν ≤ 0.4 (the default sand: 0.3), 0.9 for ν = 0.45–0.47 and
            0.85 for ν = 0.49–0.495, and blows up at 0.9 there (2-core CPU, 2026).
        dt_min: smallest allowed step, s (a step below it is taken at dt_min; if that is unstable
            the NaN check stops the run).
        dt_max: largest allowed step, s.
        gravity: magnitude of the gravitational acceleration, m/s² (along −z unless ``incline``).
        incline: tilt of the table, degrees: gravity is turned about the y axis so the table slopes
            down toward +x, g = g·(sin θ, 0, −cos θ) (free-surface flows on inclines; pours assume
            a level table).
        floor_friction: Coulomb friction coefficient μ_b of the table, dimensionless: sliding sand
            keeps a tangential velocity reduced by μ_b times the normal velocity the table takes
            away.  The default 0.5 is sand on the glass of a light table (glass ≈ 0.4–0.6, below
            tan φ of the sand, so a heap can spread along the glass).  ``ROUGH_FLOOR`` (∞) is the
            rough base of laboratory tests (grains glued to the plate), where the sand shears
            within itself at its own friction.  The solver caps μ_b at the sand's tan φ
            (``SandMaterial.friction_coefficient``), the most traction the sand next to the table
            can pass on, so a rough floor is a table exactly as rough as the sand.  (Holding the
            table's grid nodes still is not the same: every step it deletes the momentum that the
            grid transfer carries onto them, a drag that grows with the number of steps;
            ``examples/validation/FINDINGS.md`` has the figures.)
        walls: keep the sand inside the canvas (the grid's x/y bounds) with smooth, frictionless
            walls on its edges (the glass or perspex side walls of a laboratory channel).
        substeps_per_launch: steps per CUDA-graph launch (and per host check for NaN and time);
            on the CPU the same count of steps runs between checks.
        use_graph: capture the steps in a CUDA graph on GPUs (ignored on the CPU).
        sort_by_cell: step a copy of the particle state that lies cell by cell: before every batch
            the active particles are sorted by cell (``kernels.mpm.cell_keys`` and a radix sort)
            and copied in that order, the batch steps the copy, and it is copied back, so that
            the grid transfers read neighbouring particles and nodes together and the scatter's
            warps sum each cell's particles in registers before one atomic per node
            (``kernels.mpm.p2g``).  The state keeps its order between batches.  None (default):
            on GPUs; False: the steps work on the state in its memory order (the same sums up to
            float rounding).
        particle_bytes / node_bytes: device memory per particle and per grid node (the solver's
            arrays), used to refuse a domain too large for the device before allocating it.
        host_particle_bytes: host memory per particle of a whole ``simulate`` (the loaded file,
            the solver's host arrays and copies, the renders, the final state): measured peak
            RSS on the CPU, 1.6M particles, 2026 (on the CPU it includes ``particle_bytes``).
    """

    cfl: float = 0.8
    dt_min: float = 1.0e-7
    dt_max: float = 2.0e-3
    gravity: float = 9.81
    incline: float = 0.0
    floor_friction: float = 0.5
    walls: bool = True
    substeps_per_launch: int = 20
    use_graph: bool = True
    sort_by_cell: bool | None = None
    particle_bytes: int = 4 * (2 * (3 + 3 + 9 + 9 + 9 + 1 + 1) + 4)  # state, its by-cell copy, the sort's keys and order
    node_bytes: int = 4 * (3 + 1)
    host_particle_bytes: int = 360

    def __post_init__(self) -> None:
        for name in ("cfl", "dt_min", "dt_max", "gravity", "incline"):
            if not math.isfinite(getattr(self, name)):
                raise SandwarpError(f"sim config: {name} must be finite")
        if math.isnan(self.floor_friction):
            raise SandwarpError("sim config: floor_friction must be a number (inf: a rough floor)")
        if not -90.0 < self.incline < 90.0:
            raise SandwarpError(f"sim config: incline must be in (−90, 90) degrees, got {self.incline}")
        if not 0.0 < self.cfl <= 1.0:
            raise SandwarpError(f"sim config: cfl must be in (0, 1], got {self.cfl}")
        if not 0.0 < self.dt_min <= self.dt_max:
            raise SandwarpError("sim config: need 0 < dt_min ≤ dt_max")
        if self.floor_friction < 0 or self.gravity < 0:
            raise SandwarpError("sim config: floor_friction and gravity must be ≥ 0")
        if self.substeps_per_launch < 1:
            raise SandwarpError("sim config: substeps_per_launch must be ≥ 1")

    @property
    def gravity_vector(self) -> tuple[float, float, float]:
        """Gravitational acceleration (m/s²) in grid axes: (g sin θ, 0, −g cos θ), θ = ``incline``."""
        t = math.radians(self.incline)
        return (self.gravity * math.sin(t), 0.0, -self.gravity * math.cos(t))
