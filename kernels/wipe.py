"""Wipe strokes on the particles: a finger lifting the sand off the glass along a wipe's kernels.

The sand of a pixel keeps the share of its column that keeps the 2D colour (``physics.wipes``):
after wipe kernels 1…k have passed, τ(S_k)/τ(D) of it, with S_k = max(D − Σ_{j≤k} w_j, 0), D the
deposits' 2D density, w_j = α_j G(q_j) a wipe kernel's 2D density and τ(S) the RGB mean of
−ln(max(b − c·S, s·b)/b), s the top view's darkest share.  Kernel k thus removes each particle
still there with probability 1 − τ(S_k)/τ(S_{k−1}).  Positions are in m on the table, the
strokes in image px (``world_per_pixel`` m a px).
"""

import warp as wp

from sandwarp.kernels.splat import CUTOFF_Q, taper

wp.set_module_options({"enable_backward": False})


@wp.struct
class ColourModel:
    """The 2D colour C = max(b − c·S, 0) and the top view's darkest colour ``saturation`` · b."""

    background: wp.vec3  # b
    absorption: wp.vec3  # c
    saturation: float  # share of b


@wp.func
def optical_depth(density: float, colour: ColourModel) -> float:
    """RGB mean of −ln(max(C(density), saturation·b)/b)."""
    b = colour.background
    tau = float(0.0)
    for ch in range(3):
        c = wp.max(wp.max(b[ch] - colour.absorption[ch] * density, 0.0), colour.saturation * b[ch])
        tau += -wp.log(c / b[ch])
    return tau / 3.0


@wp.kernel
def remove_under_wipes(
    x: wp.array(dtype=wp.vec3),
    volume: wp.array(dtype=float),
    n_active: wp.array(dtype=wp.int32),
    deposit: wp.array2d(dtype=float),
    wiped: wp.array(dtype=float),
    means: wp.array(dtype=wp.vec2),
    angles: wp.array(dtype=float),
    scales: wp.array(dtype=wp.vec2),
    opacity: wp.array(dtype=float),
    first: int,
    last: int,
    world_per_pixel: float,
    colour: ColourModel,
    seed: int,
    removed: wp.array(dtype=wp.int32),
):
    """One thread per particle p: wipe kernels first…last−1 (rows of the per-kernel tables ``means``
    (px), ``angles`` (rad), ``scales`` (σ px) and ``opacity``, in the order the finger passes them)
    act on it in turn; ``wiped[p]`` carries Σ w_j at p between launches, a removed particle gets
    volume 0 and counts in ``removed[0]``."""
    p = wp.tid()
    if p >= n_active[0] or volume[p] <= 0.0:
        return
    px = wp.vec2(x[p][0], x[p][1]) / world_per_pixel
    h = deposit.shape[0]
    w = deposit.shape[1]
    d = deposit[wp.clamp(int(wp.floor(px[1])), 0, h - 1), wp.clamp(int(wp.floor(px[0])), 0, w - 1)]
    taken = wiped[p]
    state = wp.rand_init(seed, p)
    for j in range(first, last):
        r = px - means[j]
        c = wp.cos(angles[j])
        s = wp.sin(angles[j])
        u = (c * r[0] + s * r[1]) / scales[j][0]
        v = (-s * r[0] + c * r[1]) / scales[j][1]
        q = u * u + v * v
        if q < CUTOFF_Q:
            g = opacity[j] * taper(q)
            left = wp.max(d - taken, 0.0)
            before = optical_depth(left, colour)
            keep = float(0.0)
            if before > 0.0:
                keep = optical_depth(wp.max(left - g, 0.0), colour) / before
            taken += g
            if wp.randf(state) >= keep:
                volume[p] = 0.0
                wp.atomic_add(removed, 0, 1)
                break
    wiped[p] = taken
