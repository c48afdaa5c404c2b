"""3D MLS-MPM for dry sand: APIC transfers, quadratic B-splines, Mohr–Coulomb plasticity.

Units are SI throughout: positions in m, velocities in m/s, volumes in m³, densities in kg/m³,
stresses in Pa, times in s.  The background grid is dense, ``(nx, ny, nz)`` nodes spaced ``dx``
from ``origin``; node ``(i, j, k)`` sits at ``origin + dx·(i, j, k)``.  The light table is the
plane z = 0 and the walls are the grid's x and y bounds: nodes within ``BOUNDARY`` cells of a
grid face have their velocity into that face removed, the floor nodes (z ≤ 0) with Coulomb
friction.

One step (``solver.py`` launches them in this order, all reading ``dt`` from a device scalar so
a whole step can be captured in a CUDA graph):

1. ``choose_dt``  — one thread: CFL time step from the largest particle speed of the previous
   step, cut so the clock lands exactly on ``t_stop``; moves the contacts.
2. ``clear_grid`` and ``p2g`` — particle mass, APIC momentum and the Kirchhoff stress
   (fused into the affine momentum, MLS-MPM) scattered to the 27 nodes of each particle (on GPUs
   optionally ``p2g_grouped`` or ``kernels.p2g_blocks``, the same sums with fewer atomics).
3. ``grid_update`` — momentum → velocity, gravity, smear contacts, the gate, floor and walls.
4. ``g2p`` — APIC gather, advection (clamped inside the grid and above the table), freeze,
   elastic update F ← (I + dt·C)·F, the return mapping of Klar et al. 2016 on a Mohr–Coulomb
   surface (``kernels.plasticity``) in Hencky strain through ``wp.svd3`` with the volume
   correction of Tampubolon et al. 2017, the new stress, the speed maximum for the next CFL step
   and a non-finite flag.

Particles ``p ≥ n_active[0]`` are inactive (not yet poured): every particle kernel returns early
for them, so arrays can be allocated once with room for later sand.
"""

import warp as wp

from sandwarp.kernels.plasticity import InertialRise, return_mapping, rise_in_step
from sandwarp.kernels.sand_tools import (MAX_CONTACTS, ContactParams, FreezeParams, GateParams, gate_velocity, is_frozen,
                                        smear_velocity)
from sandwarp.kernels.stencil import (affine_momentum, clamp_to_box, node_momentum, node_offset, node_weight,
                                      scatter_to_node, stencil, stencil_base)

wp.set_module_options({"enable_backward": False})

BOUNDARY = wp.constant(3)  # cells of padding at each grid face where boundary conditions act


# ---------------------------------------------------------------------------------------------
# Step kernels
# ---------------------------------------------------------------------------------------------


@wp.kernel
def choose_dt(
    max_speed: wp.array(dtype=float),
    clock: wp.array(dtype=float),
    t_stop: wp.array(dtype=float),
    dt: wp.array(dtype=float),
    step_count: wp.array(dtype=wp.int32),
    contact_center: wp.array(dtype=wp.vec3),
    contact_velocity: wp.array(dtype=wp.vec3),
    dx: float,
    wave_speed: float,
    cfl: float,
    dt_min: float,
    dt_max: float,
):
    """Launch with dim 1.  dt[0] = clamp(cfl·dx / (c + v_max), dt_min, dt_max), never past t_stop.

    ``max_speed[0]`` (m/s) is the largest particle speed of the previous step and is reset here
    for the coming ``g2p`` (not by a no-op step, so the dt after it still follows the CFL rule); ``clock[0]`` (s) advances by dt; the contacts move by velocity·dt.
    dt = 0 once the clock has reached ``t_stop[0]``: every kernel of the step is then a no-op.
    """
    v = max_speed[0]
    step = cfl * dx / (wave_speed + v)
    step = wp.clamp(step, dt_min, dt_max)
    remaining = t_stop[0] - clock[0]
    if remaining <= 0.0:
        step = 0.0
    elif remaining <= step:
        step = remaining
    elif remaining < 2.0 * step:
        step = 0.5 * remaining  # two half steps land on t_stop without a sliver of a step
    dt[0] = step
    if step > 0.0:  # a no-op step keeps the speed estimate for the next real one
        max_speed[0] = 0.0
        clock[0] = clock[0] + step
        step_count[0] = step_count[0] + 1
        for c in range(MAX_CONTACTS):
            contact_center[c] = contact_center[c] + step * contact_velocity[c]


@wp.kernel
def clear_grid(grid_mv: wp.array3d(dtype=wp.vec3), grid_m: wp.array3d(dtype=float), dt: wp.array(dtype=float)):
    """Zero the nodal momentum and mass, unless dt[0] = 0 (a no-op step keeps the last grid)."""
    i, j, k = wp.tid()
    if dt[0] > 0.0:
        grid_mv[i, j, k] = wp.vec3(0.0)
        grid_m[i, j, k] = 0.0


@wp.kernel
def p2g(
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
    """Scatter mass (kg) and momentum (kg·m/s) of each active particle to its 27 nodes.

    MLS-MPM with the stress fused in: the nodal momentum gets w·(m v + (m C − dt V₀ (4/dx²) τ)(x_i − x_p))
    with C the APIC affine velocity (1/s), τ the Kirchhoff stress (Pa) and V₀ the rest volume (m³).
    """
    p = wp.tid()
    if p >= n_active[0] or dt[0] <= 0.0:
        return
    inv_dx = 1.0 / dx
    st = stencil(x[p], origin, inv_dx)
    mass = density * volume[p]
    a = affine_momentum(affine[p], stress[p], volume[p], mass, dt[0], inv_dx)
    mv = mass * v[p]
    for i in range(3):
        for j in range(3):
            for k in range(3):
                scatter_to_node(grid_mv, grid_m, st.base, i, j, k, node_momentum(st, i, j, k, dx, mv, a),
                                node_weight(st, i, j, k) * mass)


@wp.kernel
def cell_keys(
    x: wp.array(dtype=wp.vec3),
    origin: wp.vec3,
    dx: float,
    ny: int,
    nz: int,
    keys: wp.array(dtype=wp.int32),
    order: wp.array(dtype=wp.int32),
):
    """Launch with dim n_active.  keys[p] = linear index of particle p's stencil base node, order[p] = p
    (the input of a key–value sort that lists particles cell by cell)."""
    p = wp.tid()
    b = stencil_base(x[p], origin, 1.0 / dx)
    keys[p] = (b[0] * ny + b[1]) * nz + b[2]
    order[p] = p


@wp.kernel
def p2g_grouped(
    order: wp.array(dtype=wp.int32),
    group: int,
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
    """The scatter of ``p2g`` with fewer atomics: one thread per (group of particles, stencil node).

    Launch with dim ⌈capacity / group⌉ · 27.  Thread t handles stencil node o = t mod 27 of the
    particles ``order[g·group : (g+1)·group]``, g = t div 27, taken in that order (``order`` lists
    the active particles sorted by cell, see ``cell_keys``): consecutive particles with the same
    stencil base add into one register sum, written with one atomic when the base changes.  On
    sorted sand (8 particles a cell) that is several times fewer atomics than ``p2g``, with the
    same sums up to float rounding.
    """
    t = wp.tid()
    if dt[0] <= 0.0:
        return
    g = t // 27
    o = t - 27 * g
    i = o // 9
    j = (o // 3) % 3
    k = o % 3
    start = g * group
    end = wp.min(start + group, n_active[0])
    inv_dx = 1.0 / dx
    h = dt[0]
    acc_mv = wp.vec3(0.0)
    acc_m = float(0.0)
    held = wp.vec3i(0, 0, 0)
    holding = int(0)
    for s in range(start, end):
        p = order[s]
        st = stencil(x[p], origin, inv_dx)
        b = st.base
        if holding != 0 and (b[0] != held[0] or b[1] != held[1] or b[2] != held[2]):
            scatter_to_node(grid_mv, grid_m, held, i, j, k, acc_mv, acc_m)
            acc_mv = wp.vec3(0.0)
            acc_m = 0.0
        held = b
        holding = 1
        mass = density * volume[p]
        a = affine_momentum(affine[p], stress[p], volume[p], mass, h, inv_dx)
        acc_mv += node_momentum(st, i, j, k, dx, mass * v[p], a)
        acc_m += node_weight(st, i, j, k) * mass
    if holding != 0:
        scatter_to_node(grid_mv, grid_m, held, i, j, k, acc_mv, acc_m)


@wp.kernel
def grid_update(
    grid_mv: wp.array3d(dtype=wp.vec3),
    grid_m: wp.array3d(dtype=float),
    dt: wp.array(dtype=float),
    gravity: wp.vec3,
    origin: wp.vec3,
    dx: float,
    floor_k: int,
    floor_friction: float,
    walls: int,
    contact_center: wp.array(dtype=wp.vec3),
    contact_velocity: wp.array(dtype=wp.vec3),
    contact_params: wp.array(dtype=ContactParams),
    grip_time: float,
    gate: wp.array(dtype=GateParams),
):
    """Per node: momentum → velocity (m/s, written back into ``grid_mv``), gravity, contacts, boundaries.

    Smear contacts act first (``sand_tools.smear_velocity``, gripping the sand in ``grip_time`` s),
    then the gate (``gate[0]``, ``sand_tools.gate_velocity``).  The boundaries sit on node planes,
    so the sand (whose particles fill their cells to the cell faces) touches them exactly:
    floor, the nodes with index k ≤ ``floor_k`` (z ≤ 0): downward velocity removed, tangential
    velocity reduced by ``floor_friction``·|removed| (Coulomb, finite: ``MPMSolver.floor_friction``);
    walls (``walls`` ≠ 0), the nodes at or beyond the canvas edges (index ≤ ``BOUNDARY`` or
    ≥ n − 1 − ``BOUNDARY`` along x and y) and at or above the top (k ≥ n_z − 1 − ``BOUNDARY``):
    outward velocity removed, tangential velocity kept (smooth, frictionless walls).
    """
    i, j, k = wp.tid()
    m = grid_m[i, j, k]
    if m <= 0.0 or dt[0] <= 0.0:
        return
    h = dt[0]
    vel = grid_mv[i, j, k] / m + h * gravity
    pos = origin + dx * wp.vec3(float(i), float(j), float(k))
    vel = smear_velocity(vel, pos, h, grip_time, contact_center, contact_velocity, contact_params)
    vel = gate_velocity(vel, pos, dx, gate[0])
    nx = grid_m.shape[0]
    ny = grid_m.shape[1]
    nz = grid_m.shape[2]
    if k <= floor_k and vel[2] < 0.0:
        vn = -vel[2]
        vt = wp.vec3(vel[0], vel[1], 0.0)
        speed_t = wp.length(vt)
        if speed_t <= floor_friction * vn:
            vel = wp.vec3(0.0)
        else:
            vel = vt * (1.0 - floor_friction * vn / speed_t)
    if walls != 0:
        if i <= BOUNDARY and vel[0] < 0.0:
            vel = wp.vec3(0.0, vel[1], vel[2])
        if i >= nx - 1 - BOUNDARY and vel[0] > 0.0:
            vel = wp.vec3(0.0, vel[1], vel[2])
        if j <= BOUNDARY and vel[1] < 0.0:
            vel = wp.vec3(vel[0], 0.0, vel[2])
        if j >= ny - 1 - BOUNDARY and vel[1] > 0.0:
            vel = wp.vec3(vel[0], 0.0, vel[2])
        if k >= nz - 1 - BOUNDARY and vel[2] > 0.0:
            vel = wp.vec3(vel[0], vel[1], 0.0)
    grid_mv[i, j, k] = vel


@wp.kernel
def g2p(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    affine: wp.array(dtype=wp.mat33),
    deform: wp.array(dtype=wp.mat33),
    stress: wp.array(dtype=wp.mat33),
    volume_correction: wp.array(dtype=float),
    n_active: wp.array(dtype=wp.int32),
    dt: wp.array(dtype=float),
    grid_v: wp.array3d(dtype=wp.vec3),
    origin: wp.vec3,
    dx: float,
    mu: float,
    lam: float,
    sine: float,
    tip: float,
    rate: InertialRise,
    freeze: wp.array(dtype=FreezeParams),
    contact_center: wp.array(dtype=wp.vec3),
    contact_params: wp.array(dtype=ContactParams),
    max_speed: wp.array(dtype=float),
    bad: wp.array(dtype=wp.int32),
):
    """Gather velocity and APIC affine velocity, move, update elastic F with plasticity, new stress.

    Freeze (``freeze[0]``, see ``sand_tools.FreezeParams``): a particle farther than the safe
    radius from every active contact and slower than the threshold (the wake threshold when it was
    held still the step before) is held still (v = 0, C = 0, F unchanged) but keeps scattering its
    mass.  Positions are clamped to stay one cell inside the grid and above the table.  ``bad[0]`` is set when a non-finite value appears.
    Plasticity: ``plasticity.return_mapping`` with the μ(I) rise ``rate`` (its ``inertia`` d √ρ_s / μ,
    divided by this step's h here).
    """
    p = wp.tid()
    if p >= n_active[0] or dt[0] <= 0.0:
        return
    h = dt[0]
    inv_dx = 1.0 / dx
    xp = x[p]
    st = stencil(xp, origin, inv_dx)
    b = st.base
    new_v = wp.vec3(0.0)
    new_c = wp.mat33(0.0)
    for i in range(3):
        for j in range(3):
            for k in range(3):
                w = node_weight(st, i, j, k)
                gv = grid_v[b[0] + i, b[1] + j, b[2] + k]
                new_v += w * gv
                new_c += (4.0 * w * inv_dx * inv_dx) * wp.outer(gv, node_offset(st, i, j, k, dx))
    vp = v[p]
    resting = vp[0] == 0.0 and vp[1] == 0.0 and vp[2] == 0.0
    if is_frozen(freeze[0], xp, wp.length(new_v), resting, contact_center, contact_params):
        v[p] = wp.vec3(0.0)
        affine[p] = wp.mat33(0.0)
        return
    nx = grid_v.shape[0]
    ny = grid_v.shape[1]
    nz = grid_v.shape[2]
    lo = origin + wp.vec3(dx)
    lo = wp.vec3(lo[0], lo[1], wp.max(lo[2], 0.0))
    hi = origin + dx * wp.vec3(float(nx - 2), float(ny - 2), float(nz - 2))
    moved = clamp_to_box(xp + h * new_v, lo, hi)
    f_trial = (wp.identity(3, dtype=float) + h * new_c) * deform[p]
    state = return_mapping(f_trial, volume_correction[p], mu, lam, sine, tip, rise_in_step(rate, h))
    tau = state.stress
    speed = wp.length(new_v)
    if not (wp.isfinite(speed) and wp.isfinite(moved[0] + moved[1] + moved[2])
            and wp.isfinite(tau[0, 0] + tau[1, 1] + tau[2, 2] + tau[0, 1] + tau[0, 2] + tau[1, 2])):
        wp.atomic_max(bad, 0, 1)
        return
    x[p] = moved
    v[p] = new_v
    affine[p] = new_c
    deform[p] = state.deform
    stress[p] = tau
    volume_correction[p] = state.volume_correction
    wp.atomic_max(max_speed, 0, speed)


@wp.kernel
def grid_mass_total(grid_m: wp.array3d(dtype=float), total: wp.array(dtype=float)):
    """total[0] += Σ nodal mass (kg); zero ``total`` first."""
    i, j, k = wp.tid()
    m = grid_m[i, j, k]
    if m != 0.0:
        wp.atomic_add(total, 0, m)
