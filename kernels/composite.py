"""Fused subtractive composite, squared-error loss and its gradient with respect to the density.

Per pixel ``p`` with sand density ``S_p`` and target colour ``T_p``, per channel ``c``:

    C_pc = max(b_c − a_c · S_p, 0)           (light table b, absorption a)
    L    = Σ_pc (C_pc − T_pc)²                (the caller divides by the count for the mean)
    ∂L/∂S_p = Σ_c 2 (C_pc − T_pc) · (−a_c) · [b_c − a_c S_p > 0]

One thread per pixel writes ``∂L/∂S_p`` and adds its share of ``L`` to ``partial[p / BLOCK]``
(few atomics per block address: the sum stays exact to float32 rounding per block); the
caller sums the partials.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

BLOCK = wp.constant(256)


@wp.kernel
def composite_squared_error(
    density: wp.array(dtype=float),
    target: wp.array(dtype=wp.vec3),
    background: wp.vec3,
    absorption: wp.vec3,
    partial: wp.array(dtype=float),
    grad_density: wp.array(dtype=float),
):
    p = wp.tid()
    s = density[p]
    t = target[p]
    loss = float(0.0)
    grad = float(0.0)
    for c in range(3):
        v = background[c] - absorption[c] * s
        if v > 0.0:
            d = v - t[c]
            loss += d * d
            grad -= 2.0 * d * absorption[c]
        else:
            loss += t[c] * t[c]
    grad_density[p] = grad
    wp.atomic_add(partial, p / BLOCK, loss)
