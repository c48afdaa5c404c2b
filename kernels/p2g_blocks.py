"""The MLS-MPM particle-to-grid scatter through shared memory, for particles sorted by grid block.

The grid is cut into blocks of ``BLOCK`` × ``BLOCK`` × ``BLOCK`` cells.  The active particles are
listed block by block (``block_keys`` and a key–value sort give ``order``).  One thread block of
``wp.block_dim()`` threads scatters a chunk of as many consecutive listed particles: it sums their
mass and momentum into a shared-memory box of ``BOX``³ nodes, the 2 × 2 × 2 grid blocks from the
block of the chunk's first particle up (and the stencil's reach of 2 nodes past them), then adds
the box's nodes that received anything to the grid, one global atomic per node and component
instead of one per particle.  A particle of the chunk whose stencil leaves the box (the list
moved on past those blocks) adds to the grid directly.  The sums are those of ``mpm.p2g`` up to
float rounding.  On the CPU a thread block is one thread, so a chunk is one particle.
"""

import warp as wp

from sandwarp.kernels.stencil import affine_momentum, node_momentum, node_weight, scatter_to_node, stencil, stencil_base

wp.set_module_options({"enable_backward": False})

BLOCK = wp.constant(4)  # cells along each edge of a grid block
BOX = wp.constant(10)  # nodes along each edge of a chunk's shared box: two blocks and the stencil's reach


@wp.kernel
def block_keys(
    x: wp.array(dtype=wp.vec3),
    origin: wp.vec3,
    dx: float,
    blocks_y: int,
    blocks_z: int,
    keys: wp.array(dtype=wp.int32),
    order: wp.array(dtype=wp.int32),
):
    """Launch with dim n_active.  keys[p] = linear index (z fastest) of the grid block holding particle
    p's stencil base, order[p] = p (the input of a key–value sort that lists particles block by block)."""
    p = wp.tid()
    b = stencil_base(x[p], origin, 1.0 / dx)
    keys[p] = ((b[0] // BLOCK) * blocks_y + b[1] // BLOCK) * blocks_z + b[2] // BLOCK
    order[p] = p


@wp.kernel
def p2g_blocks(
    order: wp.array(dtype=wp.int32),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    affine: wp.array(dtype=wp.mat33),
    stress: wp.array(dtype=wp.mat33),
    volume: wp.array(dtype=float),
    n_active: wp.array(dtype=wp.int32),
    dt: wp.array(dtype=float),
    density: float,
    origin: wp.vec3,
    dx: float,
    grid_mv: wp.array3d(dtype=wp.vec3),
    grid_m: wp.array3d(dtype=float),
):
    """``mpm.p2g``'s scatter of the listed particles ``order[:n_active]``, a chunk per thread block.

    Launch with ``wp.launch_tiled``, dim ⌈n_active / block size⌉ (the CPU: block size 1).
    """
    chunk, lane = wp.tid()
    size = wp.block_dim()
    h = dt[0]
    n = n_active[0]
    if h <= 0.0 or chunk * size >= n:
        return  # the same for every thread of the block
    inv_dx = 1.0 / dx
    first = stencil_base(x[order[chunk * size]], origin, inv_dx)
    anchor = wp.vec3i((first[0] // BLOCK) * BLOCK, (first[1] // BLOCK) * BLOCK, (first[2] // BLOCK) * BLOCK)
    box = wp.tile_zeros(shape=(BOX, BOX, BOX), dtype=wp.vec4, storage="shared")  # momentum, mass
    s = chunk * size + lane
    live = s < n
    p = int(0)
    if live:
        p = order[s]
    st = stencil(x[p], origin, inv_dx)
    mass = density * volume[p]
    a = affine_momentum(affine[p], stress[p], volume[p], mass, h, inv_dx)
    mv = mass * v[p]
    local = st.base - anchor
    inside = live and local[0] >= 0 and local[1] >= 0 and local[2] >= 0
    inside = inside and local[0] + 2 < BOX and local[1] + 2 < BOX and local[2] + 2 < BOX
    direct = live and not inside
    li = wp.clamp(local[0], 0, BOX - 3)
    lj = wp.clamp(local[1], 0, BOX - 3)
    lk = wp.clamp(local[2], 0, BOX - 3)
    for i in range(3):
        for j in range(3):
            for k in range(3):
                q = node_momentum(st, i, j, k, dx, mv, a)
                m = node_weight(st, i, j, k) * mass
                if direct:
                    scatter_to_node(grid_mv, grid_m, st.base, i, j, k, q, m)
                wp.tile_scatter_add(box, li + i, lj + j, lk + k, wp.vec4(q[0], q[1], q[2], m), inside)
    nx = grid_m.shape[0]
    ny = grid_m.shape[1]
    nz = grid_m.shape[2]
    for e in range(lane, BOX * BOX * BOX, size):
        bi = e // (BOX * BOX)
        bj = (e // BOX) % BOX
        bk = e % BOX
        total = wp.tile_extract(box, bi, bj, bk)
        gi = anchor[0] + bi
        gj = anchor[1] + bj
        gk = anchor[2] + bk
        if total[3] != 0.0 and gi < nx and gj < ny and gk < nz:
            wp.atomic_add(grid_m, gi, gj, gk, total[3])
            wp.atomic_add(grid_mv, gi, gj, gk, wp.vec3(total[0], total[1], total[2]))
