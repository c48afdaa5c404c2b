"""Fitting the sand's colours to a picture (``physics.lift.fit_extinction``): the colour residual of
the Beer–Lambert top view, per pixel, and Adam steps on ln κ, per particle.

The loss is L = Σ_x,c w_c (s_c(x) − P_c(x))², s = e^{−τ − τ_f} the top view as a share of the table's
colour, P the wanted one, w_c = b_c² the table colour's square (so L is the squared error of the
colours).  Its gradient over ln κ_pc is κ_pc · V_p / w² · Σ_x Ŵ_p(x) g_c(x), g = ∂L/∂τ the residual
below and the sum the footprint's gather (``sand_render.gather_footprint``).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def colour_residual(
    depth: wp.array2d(dtype=wp.vec3),
    fixed: wp.array2d(dtype=wp.vec3),
    picture: wp.array2d(dtype=wp.vec3),
    weight: wp.vec3,
    residual: wp.array2d(dtype=wp.vec3),
):
    """Per pixel: g = ∂L/∂τ = −2 w (s − P) s with s = e^{−τ − τ_f}, channel by channel (τ, τ_f
    dimensionless optical depths, P and s shares of the table's colour)."""
    i, j = wp.tid()
    t = depth[i, j] + fixed[i, j]
    p = picture[i, j]
    g = wp.vec3()
    for c in range(3):
        s = wp.exp(-t[c])
        g[c] = -2.0 * weight[c] * (s - p[c]) * s
    residual[i, j] = g


@wp.func
def adam_update(u: float, m: float, v: float, g: float, beta1: float, beta2: float, rate: float, bound: float):
    """One Adam step of u (bias-corrected ``rate``), kept within ±bound: (u, m, v) after it."""
    m = beta1 * m + (1.0 - beta1) * g
    v = beta2 * v + (1.0 - beta2) * g * g
    u = wp.clamp(u - rate * m / (wp.sqrt(v) + 1.0e-30), -bound, bound)
    return wp.vec3(u, m, v)


@wp.kernel
def adam_log_extinction(
    start: wp.array(dtype=wp.vec3),
    gathered: wp.array(dtype=wp.vec3),
    column_scale: wp.array(dtype=float),
    n: int,
    beta1: float,
    beta2: float,
    rate: float,
    bound: float,
    log_scale: wp.array(dtype=wp.vec3),
    mean: wp.array(dtype=wp.vec3),
    second: wp.array(dtype=wp.vec3),
    extinction: wp.array(dtype=wp.vec3),
):
    """Per particle p < n: one Adam step on u = ln(κ/κ₀) (κ₀ = ``start``, 1/m) with the gradient
    κ · V/w² · ``gathered`` (``column_scale`` = V/w², m), u kept within ±``bound``; writes
    κ = κ₀ e^u into ``extinction``.  ``rate`` is the step with Adam's bias corrections folded in."""
    p = wp.tid()
    if p >= n:
        return
    k = extinction[p]
    g = gathered[p] * column_scale[p]
    u = log_scale[p]
    m = mean[p]
    v = second[p]
    k0 = start[p]
    for c in range(3):
        out = adam_update(u[c], m[c], v[c], g[c] * k[c], beta1, beta2, rate, bound)
        u[c] = out[0]
        m[c] = out[1]
        v[c] = out[2]
        k[c] = k0[c] * wp.exp(out[0])
    log_scale[p] = u
    mean[p] = m
    second[p] = v
    extinction[p] = k
