"""Stroke regularizers over variable-length strokes in one flat point array.

Stroke ``i`` owns points ``offsets[i] : offsets[i+1]``.  Per stroke:

    spring_i = Σ_{k=0}^{K−2} ‖μ_{k+1} − μ_k‖²
    smooth_i = Σ_{k=1}^{K−2} ‖μ_{k−1} − 2μ_k + μ_{k+1}‖²

in whatever units the caller passes ``means`` in.  Forward writes the per-stroke energies
(``(N,)`` each, which must be zeroed first); backward gathers, per point, the gradient of
``Σ_i g_spring[i]·spring_i + g_smooth[i]·smooth_i`` without atomics.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def link(means: wp.array(dtype=wp.vec2), k: int) -> wp.vec2:
    """μ_{k+1} − μ_k (the spring term's difference starting at point k)."""
    return means[k + 1] - means[k]


@wp.func
def bend(means: wp.array(dtype=wp.vec2), k: int) -> wp.vec2:
    """μ_{k−1} − 2μ_k + μ_{k+1} (the smoothness term's second difference centred at point k)."""
    return means[k - 1] - 2.0 * means[k] + means[k + 1]


@wp.kernel
def stroke_energy_forward(
    means: wp.array(dtype=wp.vec2),
    point_stroke: wp.array(dtype=wp.int32),
    offsets: wp.array(dtype=wp.int32),
    spring: wp.array(dtype=float),
    smooth: wp.array(dtype=float),
):
    """One thread per point p: the spring term (p, p+1) and the smoothness term centred at p."""
    p = wp.tid()
    s = point_stroke[p]
    end = offsets[s + 1]
    if p + 1 < end:
        d = link(means, p)
        wp.atomic_add(spring, s, wp.dot(d, d))
        if p > offsets[s]:
            b = bend(means, p)
            wp.atomic_add(smooth, s, wp.dot(b, b))


@wp.kernel
def stroke_energy_backward(
    means: wp.array(dtype=wp.vec2),
    point_stroke: wp.array(dtype=wp.int32),
    offsets: wp.array(dtype=wp.int32),
    grad_spring: wp.array(dtype=float),
    grad_smooth: wp.array(dtype=float),
    grad_means: wp.array(dtype=wp.vec2),
):
    """One thread per point: d/dμ_p of the weighted energies of its stroke."""
    p = wp.tid()
    s = point_stroke[p]
    start = offsets[s]
    end = offsets[s + 1]
    gs = grad_spring[s]
    gb = grad_smooth[s]
    g = wp.vec2(0.0, 0.0)
    if p + 1 < end:
        g -= 2.0 * gs * link(means, p)
    if p - 1 >= start:
        g += 2.0 * gs * link(means, p - 1)
    # smoothness terms centred at k = p-1, p, p+1 (valid for start < k < end-1)
    if p - 1 > start:
        g += 2.0 * gb * bend(means, p - 1)
    if p > start and p + 1 < end:
        g -= 4.0 * gb * bend(means, p)
    if p + 1 < end - 1:
        g += 2.0 * gb * bend(means, p + 1)
    grad_means[p] = g
