"""The GPU's grouped particle-to-grid scatter (``p2g_grouped`` after ``cell_keys`` + a sort) and its
shared-memory block scatter (``p2g_blocks`` after ``block_keys`` + a sort) give the same grid as the
one-particle-a-thread ``p2g``, and the solver takes the same steps with each."""

import numpy as np
import pytest
import warp as wp

from sandwarp.kernels import mpm, p2g_blocks
from sandwarp.physics.config import SimConfig
from sandwarp.physics.material import SandMaterial
from sandwarp.physics.particles import Domain, Particles
from sandwarp.physics.solver import MPMSolver


def random_sand(rng, count: int, dom: Domain) -> dict:
    lo, hi = (np.asarray(a, np.float32) for a in dom.interior())
    x = lo + (hi - lo) * rng.random((count, 3), dtype=np.float32) * np.float32(0.9)
    return {
        "x": x,
        "v": rng.normal(0, 0.1, (count, 3)).astype(np.float32),
        "affine": rng.normal(0, 1.0, (count, 3, 3)).astype(np.float32),
        "stress": rng.normal(0, 50.0, (count, 3, 3)).astype(np.float32),
        "vol": rng.uniform(0.5, 1.5, count).astype(np.float32) * np.float32(dom.dx**3 / 8),
    }


def scatter(device, dom: Domain, sand: dict, group: int, n_active: int):
    """(momentum (nx, ny, nz, 3), mass (nx, ny, nz)) after one scatter; group 0 = ``p2g``."""
    count = len(sand["x"])
    arr = {k: wp.array(a, dtype={"x": wp.vec3, "v": wp.vec3, "affine": wp.mat33, "stress": wp.mat33,
                                 "vol": float}[k], device=device) for k, a in sand.items()}
    grid_mv = wp.zeros(dom.resolution, dtype=wp.vec3, device=device)
    grid_m = wp.zeros(dom.resolution, dtype=float, device=device)
    n_dev = wp.array([n_active], dtype=wp.int32, device=device)
    dt = wp.array([1.0e-4], dtype=float, device=device)
    common = [arr["x"], arr["v"], arr["affine"], arr["stress"], arr["vol"], n_dev, dt, 1600.0,
              wp.vec3(*dom.origin), float(dom.dx), grid_mv, grid_m]
    if group == 0:
        wp.launch(mpm.p2g, dim=count, device=device, inputs=common)
    elif group == "blocks":
        nx, ny, nz = dom.resolution
        keys = wp.zeros(2 * count, dtype=wp.int32, device=device)
        order = wp.zeros(2 * count, dtype=wp.int32, device=device)
        b = int(p2g_blocks.BLOCK)
        wp.launch(p2g_blocks.block_keys, dim=n_active, device=device,
                  inputs=[arr["x"], wp.vec3(*dom.origin), float(dom.dx), -(-ny // b), -(-nz // b), keys, order])
        wp.utils.radix_sort_pairs(keys, order, n_active)
        size = 1 if device == "cpu" else 64
        wp.launch_tiled(p2g_blocks.p2g_blocks, dim=[-(-count // size)], device=device, block_dim=size,
                        inputs=[order, *common])
    else:
        nx, ny, nz = dom.resolution
        keys = wp.zeros(2 * count, dtype=wp.int32, device=device)
        order = wp.zeros(2 * count, dtype=wp.int32, device=device)
        wp.launch(mpm.cell_keys, dim=n_active, device=device,
                  inputs=[arr["x"], wp.vec3(*dom.origin), float(dom.dx), ny, nz, keys, order])
        wp.utils.radix_sort_pairs(keys, order, n_active)
        wp.launch(mpm.p2g_grouped, dim=27 * -(-count // group), device=device, inputs=[order, group, *common])
    return grid_mv.numpy(), grid_m.numpy()


@pytest.mark.parametrize("group", [1, 8, 33, "blocks"])
def test_grouped_scatter_equals_one_particle_a_thread(device, rng, group):
    dom = Domain.around_canvas((12, 10), 0.004, 0.004, 0.03)
    sand = random_sand(rng, 3000, dom)
    n_active = 2500  # the rest are not yet poured and must not be scattered
    mv0, m0 = scatter(device, dom, sand, 0, n_active)
    mv1, m1 = scatter(device, dom, sand, group, n_active)
    assert m0.sum() > 0
    np.testing.assert_allclose(m1, m0, rtol=1e-5, atol=1e-6 * m0.max())
    np.testing.assert_allclose(mv1, mv0, rtol=1e-4, atol=1e-5 * np.abs(mv0).max())


@pytest.mark.skipif("cuda:0" not in __import__("conftest").DEVICES, reason="needs a CUDA GPU")
@pytest.mark.parametrize("config", [SimConfig(scatter_group=8), SimConfig(shared_scatter=True)])
def test_solver_steps_the_same_with_grouped_and_plain_scatter(config):
    dom = Domain.around_canvas((16, 16), 0.005, 0.005, 0.05)
    side = np.linspace(0.03, 0.05, 12, dtype=np.float32)
    x = np.stack(np.meshgrid(side, side, side - 0.025, indexing="ij"), -1).reshape(-1, 3)
    m = len(x)
    p = Particles(positions=x, velocities=np.zeros((m, 3), np.float32), volumes=np.full(m, 2e-8, np.float32),
                  stroke=np.full(m, -1, np.int32), gaussian=np.full(m, -1, np.int32),
                  extinction=np.ones((m, 3), np.float32), domain=dom, material=SandMaterial())
    out = []
    for cfg in (SimConfig(), config):
        sol = MPMSolver(p, cfg, "cuda:0")
        sol.advance(0.05)
        out.append((sol.positions(), sol.steps))
    assert out[0][1] == out[1][1]
    np.testing.assert_allclose(out[0][0], out[1][0], atol=1e-4 * dom.dx / 0.005)
