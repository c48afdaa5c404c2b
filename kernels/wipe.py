"""Wipe strokes on the particles: the finger's kernels lifting the sand off the glass (``physics.wipes``).

Positions are in m on the table, the strokes in image px (``world_per_pixel`` m a px); the wipe
kernels are listed in the order the finger passes them.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def nearest_kernel(
    px: wp.array(dtype=wp.vec2),
    means: wp.array(dtype=wp.vec2),
    angles: wp.array(dtype=float),
    scales: wp.array(dtype=wp.vec2),
    nearest: wp.array(dtype=wp.int32),
):
    """Per point p (px): the index of the kernel (means px, angles rad, scales σ px) of the smallest squared
    Mahalanobis distance q = |R(θ)ᵀ(x − μ) / σ|², the first of equals."""
    p = wp.tid()
    best = int(0)
    best_q = float(1.0e30)
    for j in range(means.shape[0]):
        r = px[p] - means[j]
        c = wp.cos(angles[j])
        s = wp.sin(angles[j])
        u = (c * r[0] + s * r[1]) / scales[j][0]
        v = (-s * r[0] + c * r[1]) / scales[j][1]
        q = u * u + v * v
        if q < best_q:
            best_q = q
            best = j
    nearest[p] = best


@wp.kernel
def lift_off(
    volume: wp.array(dtype=float),
    n_active: wp.array(dtype=wp.int32),
    lifted_by: wp.array(dtype=wp.int32),
    first: int,
    last: int,
    removed: wp.array(dtype=wp.int32),
):
    """Per particle p: when the kernel that lifts it (``lifted_by[p]``, −1: none) is one of first…last−1,
    its sand is gone (volume 0) and it counts in ``removed[0]``."""
    p = wp.tid()
    if p >= n_active[0] or volume[p] <= 0.0:
        return
    k = lifted_by[p]
    if k >= first and k < last:
        volume[p] = 0.0
        wp.atomic_add(removed, 0, 1)
