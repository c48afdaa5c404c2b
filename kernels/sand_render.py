"""Rendering sand particles: column-density splat, shading and an oblique view of the height field.

Image grid: H × W pixels of side ``world_per_pixel`` (m); pixel (i, j) covers
x ∈ [j·w, (j+1)·w), y ∈ [i·w, (i+1)·w) with its centre at ((j + 0.5)·w, (i + 0.5)·w).

Footprint: each particle spreads its volume over the pixels with a Gaussian of standard
deviation ``sigma`` px, cut off at 3σ (and at least at the particle's own pixel) and renormalised
over the pixels it reaches, so the splat conserves volume exactly (except for the part of a
footprint that falls outside the image).
"""

from typing import Any

import warp as wp

wp.set_module_options({"enable_backward": False})

FOOTPRINT_CUTOFF = wp.constant(3.0)  # footprint radius in σ


ROW_CACHE = wp.constant(32)  # pixels of a footprint row whose weights are computed once per particle
RowWeights = wp.types.vector(length=int(ROW_CACHE), dtype=float)


@wp.struct
class Footprint:
    """The pixels a particle's footprint reaches, rows i0…i1 and columns j0…j1 (inclusive; empty when
    i0 > i1 or j0 > j1), and its Gaussian e^{−(d² − base)·k} along each axis, k = 1/(2σ²), taken relative
    to the pixel nearest the particle (base_x, base_y: that pixel's squared distance, px²)."""

    i0: int
    i1: int
    j0: int
    j1: int
    k: float
    base_x: float
    base_y: float


@wp.func
def footprint(cx: float, cy: float, sigma: float, h: int, w: int) -> Footprint:
    """The footprint of a particle at (cx, cy) px on an H × W image: 3σ, at least its own pixel."""
    f = Footprint()
    reach = wp.max(FOOTPRINT_CUTOFF * sigma, 0.5)
    f.j0 = wp.max(int(wp.floor(cx - reach)), 0)
    f.j1 = wp.min(int(wp.floor(cx + reach)), w - 1)
    f.i0 = wp.max(int(wp.floor(cy - reach)), 0)
    f.i1 = wp.min(int(wp.floor(cy + reach)), h - 1)
    f.k = 1.0 / (2.0 * sigma * sigma)
    near_x = float(wp.clamp(int(wp.floor(cx)), f.j0, f.j1)) + 0.5 - cx
    near_y = float(wp.clamp(int(wp.floor(cy)), f.i0, f.i1)) + 0.5 - cy
    f.base_x = near_x * near_x
    f.base_y = near_y * near_y
    return f


@wp.func
def axis_weight(pixel: int, centre: float, base: float, k: float) -> float:
    """The footprint's Gaussian along one axis at pixel index ``pixel`` (centre at +0.5 px)."""
    d = float(pixel) + 0.5 - centre
    return wp.exp(-(d * d - base) * k)


@wp.struct
class Columns:
    """The footprint's Gaussian along x for its columns j0…j1: ``weights[j − j0]`` when ``cached`` (at
    most ``ROW_CACHE`` columns), and their sum."""

    weights: RowWeights
    cached: int
    total: float


@wp.func
def column_weights(f: Footprint, cx: float) -> Columns:
    """The x weights of footprint ``f`` of a particle at ``cx`` px, computed once per particle."""
    out = Columns()
    out.cached = wp.where(f.j1 - f.j0 < ROW_CACHE, 1, 0)
    out.total = float(0.0)
    for j in range(f.j0, f.j1 + 1):
        e = axis_weight(j, cx, f.base_x, f.k)
        if out.cached != 0:
            out.weights[j - f.j0] = e
        out.total += e
    return out


@wp.func
def column_weight(c: Columns, f: Footprint, j: int, cx: float) -> float:
    """The x weight of column j (cached, or computed for a footprint wider than ``ROW_CACHE``)."""
    if c.cached != 0:
        return c.weights[j - f.j0]
    return axis_weight(j, cx, f.base_x, f.k)


@wp.kernel
def splat_columns(
    x: wp.array(dtype=wp.vec3),
    volume: wp.array(dtype=float),
    extinction: wp.array(dtype=wp.vec3),
    n: int,
    world_per_pixel: float,
    sigma: float,
    thickness: wp.array2d(dtype=float),
    optical_depth: wp.array2d(dtype=wp.vec3),
):
    """Per particle p < n: add its column thickness V/w² (m) and optical depth κ·V/w² to the pixels.

    ``thickness`` (H, W) m of sand above each pixel if packed at rest density; ``optical_depth``
    (H, W) per RGB channel, dimensionless (κ in 1/m).  Zero both first.  The Gaussian is separable,
    exp(−(dx² + dy²)/(2σ²)) = e_x · e_y, so a footprint up to ``ROW_CACHE`` pixels wide computes its
    row weights e_x once and each row's e_y once (wider ones compute e_x per pixel); the weights are
    taken relative to the pixel nearest the particle, which keeps the renormalisation finite for
    any σ.
    """
    p = wp.tid()
    if p >= n:
        return
    cx = x[p][0] / world_per_pixel
    cy = x[p][1] / world_per_pixel
    f = footprint(cx, cy, sigma, thickness.shape[0], thickness.shape[1])
    if f.j0 > f.j1 or f.i0 > f.i1:
        return
    ex = column_weights(f, cx)
    sum_y = float(0.0)
    for i in range(f.i0, f.i1 + 1):
        sum_y += axis_weight(i, cy, f.base_y, f.k)
    total = ex.total * sum_y
    if total <= 0.0:
        return
    column = volume[p] / (world_per_pixel * world_per_pixel * total)
    kappa = extinction[p]
    for i in range(f.i0, f.i1 + 1):
        row = column * axis_weight(i, cy, f.base_y, f.k)
        for j in range(f.j0, f.j1 + 1):
            c = row * column_weight(ex, f, j, cx)
            wp.atomic_add(thickness, i, j, c)
            wp.atomic_add(optical_depth, i, j, c * kappa)


@wp.kernel
def gather_footprint(
    x: wp.array(dtype=wp.vec3),
    n: int,
    world_per_pixel: float,
    sigma: float,
    image: wp.array2d(dtype=Any),
    out: wp.array(dtype=Any),
):
    """Per particle p < n: out[p] = the mean of ``image`` (H, W) over p's footprint, weighted as
    ``splat_columns`` spreads it (the adjoint of the splat, per unit of the particle's volume).

    Generic over the pixel type (float, or vec3 for an RGB image); the row weights are computed once
    per particle, as in ``splat_columns``."""
    p = wp.tid()
    if p >= n:
        return
    cx = x[p][0] / world_per_pixel
    cy = x[p][1] / world_per_pixel
    f = footprint(cx, cy, sigma, image.shape[0], image.shape[1])
    if f.j0 > f.j1 or f.i0 > f.i1:
        return
    ex = column_weights(f, cx)
    weighted = image[f.i0, f.j0] * 0.0
    sum_y = float(0.0)
    for i in range(f.i0, f.i1 + 1):
        ey = axis_weight(i, cy, f.base_y, f.k)
        sum_y += ey
        row = image[i, f.j0] * 0.0
        for j in range(f.j0, f.j1 + 1):
            row += column_weight(ex, f, j, cx) * image[i, j]
        weighted += ey * row
    total = ex.total * sum_y
    if total > 0.0:
        out[p] = weighted / total


@wp.kernel
def beer_lambert(optical_depth: wp.array2d(dtype=wp.vec3), background: wp.vec3, rgb: wp.array2d(dtype=wp.vec3)):
    """Per pixel: C = b · exp(−τ), channel by channel (colours in [0, 1])."""
    i, j = wp.tid()
    t = optical_depth[i, j]
    rgb[i, j] = wp.vec3(background[0] * wp.exp(-t[0]), background[1] * wp.exp(-t[1]), background[2] * wp.exp(-t[2]))


@wp.kernel
def shade_height(height: wp.array2d(dtype=float), spacing: float, light: wp.vec3, ambient: float,
                 shade: wp.array2d(dtype=float)):
    """Per pixel: Lambert shading ambient + (1 − ambient)·max(n·l, 0) of the height field.

    ``height`` (H, W) in the same unit as ``spacing`` (the pixel side); ``light`` a unit vector
    (x right, y down the image, z up); the normal comes from central differences.
    """
    i, j = wp.tid()
    h = height.shape[0]
    w = height.shape[1]
    jl = wp.max(j - 1, 0)
    jr = wp.min(j + 1, w - 1)
    iu = wp.max(i - 1, 0)
    idn = wp.min(i + 1, h - 1)
    gx = (height[i, jr] - height[i, jl]) / (float(jr - jl) * spacing + 1.0e-12)
    gy = (height[idn, j] - height[iu, j]) / (float(idn - iu) * spacing + 1.0e-12)
    nrm = wp.normalize(wp.vec3(-gx, -gy, 1.0))
    shade[i, j] = ambient + (1.0 - ambient) * wp.max(wp.dot(nrm, light), 0.0)


@wp.kernel
def oblique_columns(
    height: wp.array2d(dtype=float),
    color: wp.array2d(dtype=wp.vec3),
    elevation_sin: float,
    elevation_cos: float,
    lift: float,
    sky: wp.vec3,
    out: wp.array2d(dtype=wp.vec3),
):
    """One thread per image column: the height field seen obliquely from the near (bottom) edge.

    The viewer looks along +y, tilted down by the elevation angle ε; a surface point at image
    row y (px) and height h (px, already exaggerated) lands on output row
    ``out_h − 1 − ((H − 1 − y)·sin ε + h·cos ε) − lift`` scaled to fit (``lift`` shifts the
    picture up so the nearest row sits on the bottom).  Rows are walked from near to far and
    each draws only above what nearer rows drew (painter's order with a per-column horizon), so
    nearer heaps hide the sand behind them.  ``out`` (out_h, W) starts filled with ``sky``.
    """
    j = wp.tid()
    h = height.shape[0]
    out_h = out.shape[0]
    for r in range(out_h):
        out[r, j] = sky
    horizon = out_h  # lowest output row not yet drawn is horizon - 1
    for step in range(h):
        y = h - 1 - step
        screen = float(step) * elevation_sin + height[y, j] * elevation_cos + lift
        top = out_h - 1 - int(wp.floor(screen))
        top = wp.max(top, 0)
        if top < horizon:
            c = color[y, j]
            for r in range(top, horizon):
                out[r, j] = c
            horizon = top
