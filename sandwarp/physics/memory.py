"""What a solver needs of the device's and the host's memory, checked before it allocates anything."""

from __future__ import annotations

import warp as wp

from sandwarp.errors import SandwarpError
from sandwarp.physics.config import SimConfig
from sandwarp.physics.particles import Domain
from sandwarp.resources import available_memory, check_memory


def _free_memory(device: str) -> int:
    """Bytes free on ``device`` (host RAM for the CPU)."""
    if device == "cpu":
        return available_memory()
    return int(wp.get_device(device).free_memory)


def solver_memory(domain: Domain, particles: int, config: SimConfig, device: str) -> tuple[int, int]:
    """(device bytes, host bytes) a solver (and a ``simulate`` around it) of ``particles`` needs;
    on the CPU both are host memory and the first is 0."""
    grid = domain.n_nodes * config.node_bytes
    if device == "cpu":
        return 0, grid + particles * max(config.host_particle_bytes, config.particle_bytes)
    return grid + particles * config.particle_bytes, particles * max(0, config.host_particle_bytes
                                                                     - config.particle_bytes)


def check_solver_memory(domain: Domain, particles: int, config: SimConfig, device: str,
                        fix: str = "lift with a smaller --budget, or shorten the pours") -> None:
    """Refuse a solver that would not fit the device's or the host's memory (before allocating it)."""
    dev_need, host_need = solver_memory(domain, particles, config, device)
    nx, ny, nz = domain.resolution
    what = f"simulating {particles:,} particles on a {nx}x{ny}x{nz} grid"
    if dev_need:
        free = _free_memory(device)
        if dev_need > 0.8 * free:
            raise SandwarpError(f"{what} needs {dev_need / 2**30:.2f} GiB on {device}; only {free / 2**30:.2f} GiB "
                                f"free there ({fix})")
    check_memory(host_need, what, fix)
