"""2D → 3D lifting: every Gaussian kernel of the fitted strokes becomes a cluster of sand particles.

Stroke i with opacity α_i gets the sampling density ρ_i = (1 − e^{−α_i}) / (1 − e^{−1})
(SandSim, Sec. 3.4).  Kernel k of stroke i holds the sand volume
V_ik = h · ρ_i · ∫G_ik dA, with ∫G_ik dA its footprint's area (the compact-support profile of
``kernels.splat``: π s_x s_y · Z / (1 − e^{−Q/2}), Z = 2(1 − e^{−Q/2}) − Q e^{−Q/2}, Q = 9)
and h (m) the thickness of sand that density 1 stands for.  The kernel's n_ik = max(1,
round(V_ik / V)) particles share V_ik exactly (V chosen so all counts fit the budget; samples that
fall off the canvas are dropped, as the 2D render drops that sand too); their
horizontal positions follow the kernel's own shape and angle (stratified: an R2 low-discrepancy
sequence mapped through the profile's radial distribution), so the sand column above a pixel is
D(x) = h · Σ_i ρ_i G_i(x) up to sampling.  Vertically the particles are stacked from the table up,
each column cell (side = particle spacing) filled at rest density, so the sand starts at rest
without overlaps.  Wipe strokes (``kind`` 1) lay no sand: they are tool passes over the lifted
deposits (``physics.wipes``).

Colour: the extinction κ (1/m, per channel, stored per particle in ``Particles.extinction``) is fitted so
the Beer–Lambert render b·exp(−τ) of the particles, τ(x) = Σ_p κ_p V_p W(x − x_p) / w² with the
renderer's footprint W, reproduces the 2D subtractive render C = max(b − c·D, 0) of the deposits, whose
optical depth is τ*(x) = −ln(max(C(x), ε·b)/b) (ε = 1/512, half an 8-bit level, where the 2D render
saturates to black).  A particle at x first gets κ = τ*(x) / D(x), D the particles' own column
(so the sampling noise of D cancels), then ``CALIBRATION_STEPS`` multiplicative corrections
κ ← κ · τ*(x_p) / τ(x_p), each factor and the total change kept within ``CALIBRATION_RANGE``: the
optical depth is matched at the particles.  That blurs what is narrower than the footprint, and
dark sand beside a light line 1–2 px wide lays its optical depth over the line.  So the colours are
then fitted to the picture itself: ``COLOUR_FIT_STEPS`` Adam steps on ln κ minimise the squared
colour error Σ_x,c (b_c e^{−τ_c(x)} − C_c(x))² (what PSNR measures), each κ kept within
``COLOUR_FIT_RANGE`` of its point calibration; the gradient is the footprint map's adjoint
(``render.Footprints``).  In black sand, where the colour no longer changes with τ, the fit lowers
the sand beside light marks to what still reads as black (2-core CPU, 128-px preview fits, 64–71k
particles, the lifted sand at rest with the wipes' removal against the target, each with its best
footprint: light lines on dark 24.66 → 30.39 dB, hubble_deep_field 24.94 → 28.75, chelsea
33.39 → 36.09).  The darkness then travels with the sand when it is smeared or piled.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from sandwarp.errors import SandwarpError
from sandwarp.kernels import colour_fit
from sandwarp.kernels.splat import CUTOFF_Q as SPLAT_CUTOFF_Q
from sandwarp.physics.material import SandMaterial
from sandwarp.physics.particles import Domain, Particles
from sandwarp.physics.render import Footprints, column_maps, footprint_sigma, optical_depth_of
from sandwarp.physics.wipes import wipe_edits
from sandwarp.render import density_to_rgb, render_density
from sandwarp.resources import check_memory
from sandwarp.strokes import DEPOSIT, Strokes

CUTOFF_Q = float(SPLAT_CUTOFF_Q)  # the kernels' support, in squared Mahalanobis radius
_FLOOR = math.exp(-0.5 * CUTOFF_Q)
_G2 = 1.32471795724474602596  # plastic number g (g³ = g + 1): the R2 sequence steps by (1/g, 1/g²)
CALIBRATION_STEPS = 3  # multiplicative refinements of the extinction
CALIBRATION_RANGE = (1.0 / 3.0, 3.0)  # bounds on each refinement factor and on the total change
COLOUR_FIT_STEPS = 60  # Adam steps of the colour fit
COLOUR_FIT_RATE = 0.1  # its step, in ln κ
COLOUR_FIT_RANGE = 10.0  # the colour fit keeps κ within [κ₀ / R, R · κ₀], κ₀ the point calibration's
_ADAM_BETAS = (0.9, 0.999)
R2_STEP = np.array([1.0 / _G2, 1.0 / _G2**2])
LIFT_BYTES_PER_PARTICLE = 600  # peak host memory of a lift per particle of its budget (measured: 585 B at 711k particles)


def check_lift_memory(budget: int, fix: str = "lower --budget") -> None:
    """Refuse a lift to ``budget`` particles that would not fit the available memory."""
    check_memory(int(budget) * LIFT_BYTES_PER_PARTICLE, f"lifting to {int(budget):,} particles", fix)


def sampling_density(opacity: np.ndarray) -> np.ndarray:
    """ρ = (1 − e^{−α}) / (1 − e^{−1}) (dimensionless, 1 at α = 1)."""
    return (1.0 - np.exp(-np.asarray(opacity, np.float64))) / (1.0 - math.exp(-1.0))


def kernel_area(scales: np.ndarray) -> np.ndarray:
    """∫G dA (px²) of the compact-support profile with σ = (s_x, s_y) (…, 2) px."""
    z = 2.0 * (1.0 - _FLOOR) - CUTOFF_Q * _FLOOR
    return math.pi * scales[..., 0] * scales[..., 1] * z / (1.0 - _FLOOR)


def _radial_inverse_cdf(u: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis radius q of the profile G(q) ∝ e^{−q/2} − e^{−Q/2} on [0, Q] at quantiles u."""
    q = np.linspace(0.0, CUTOFF_Q, 4097)
    cdf = 2.0 * (1.0 - np.exp(-0.5 * q)) - _FLOOR * q
    return np.interp(u, cdf / cdf[-1], q)


def _counts_within_budget(volumes: np.ndarray, budget: int) -> tuple[np.ndarray, float]:
    """Particle count per kernel, max(1, round(V_k / V)), with V the smallest that keeps Σ ≤ budget."""
    total = float(volumes.sum())
    lo, hi = total / budget / 4.0, total  # hi: one particle each
    for _ in range(100):
        mid = math.sqrt(lo * hi)
        if np.maximum(1, np.rint(volumes / mid)).sum() > budget:
            lo = mid
        else:
            hi = mid
        if hi / lo < 1.0 + 1e-6:
            break
    return np.maximum(1, np.rint(volumes / hi)).astype(np.int64), hi


def _stack_heights(xy: np.ndarray, volumes: np.ndarray, cell: float, rng: np.random.Generator) -> np.ndarray:
    """z (m) of particles piled from the table up in square columns of side ``cell`` at rest density."""
    ij = np.floor(xy / cell).astype(np.int64)
    key = (ij[:, 0] - ij[:, 0].min()) * (int(ij[:, 1].max() - ij[:, 1].min()) + 1) + (ij[:, 1] - ij[:, 1].min())
    order = np.lexsort((rng.random(len(key)), key))
    k_sorted, v_sorted = key[order], volumes[order].astype(np.float64)
    csum = np.cumsum(v_sorted)
    first = np.r_[True, k_sorted[1:] != k_sorted[:-1]]
    group_start = np.maximum.accumulate(np.where(first, np.arange(len(k_sorted)), 0))
    below = csum - v_sorted - np.where(group_start > 0, csum[group_start - 1], 0.0)
    z = np.empty(len(key))
    z[order] = (below + 0.5 * v_sorted) / (cell * cell)
    return z


def _bilinear(image: np.ndarray, xy_px: np.ndarray) -> np.ndarray:
    """Sample an (H, W) image at (M, 2) pixel coordinates (pixel centres at +0.5), clamped at the edges."""
    h, w = image.shape
    x = np.clip(xy_px[:, 0] - 0.5, 0.0, w - 1.0)
    y = np.clip(xy_px[:, 1] - 0.5, 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.int64), w - 2) if w > 1 else np.zeros(len(x), np.int64)
    y0 = np.minimum(np.floor(y).astype(np.int64), h - 2) if h > 1 else np.zeros(len(y), np.int64)
    fx, fy = x - x0, y - y0
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    return ((1 - fy) * ((1 - fx) * image[y0, x0] + fx * image[y0, x1])
            + fy * ((1 - fx) * image[y1, x0] + fx * image[y1, x1]))


def calibrate_extinction(optical_depth: np.ndarray, background, positions: np.ndarray, volumes: np.ndarray,
                         world_per_pixel: float, device: str = "cpu", sigma: float | None = None,
                         fixed_depth: np.ndarray | None = None) -> np.ndarray:
    """(M, 3) κ (1/m) of particles ((M, 3) m, (M,) m³) whose Beer–Lambert top view on the table colour b
    (3,) has the (H, W, 3) ``optical_depth``, over the optical depth ``fixed_depth`` (H, W, 3) other sand
    lays there (default none).  See the module's rule: κ = τ*/D at each particle, ``CALIBRATION_STEPS``
    bounded multiplicative corrections, then the colour fit (``fit_extinction``)."""
    size = optical_depth.shape[:2]
    if sigma is None:
        sigma = footprint_sigma(positions, size, world_per_pixel)
    fixed = np.zeros(optical_depth.shape) if fixed_depth is None else np.asarray(fixed_depth, np.float64)
    own = np.maximum(optical_depth - fixed, 0.0)
    xy_px = positions[:, :2].astype(np.float64) / world_per_pixel
    wanted = np.stack([_bilinear(own[..., ch], xy_px) for ch in range(3)], axis=1)
    column, _ = column_maps(positions, volumes, np.zeros((len(volumes), 3)), size, world_per_pixel, device, sigma)
    first = wanted / np.maximum(_bilinear(column.astype(np.float64), xy_px), 1e-12)[:, None]
    kappa = first
    lo, hi = CALIBRATION_RANGE
    footprints = Footprints(positions, volumes, size, world_per_pixel, sigma, device)
    for _ in range(CALIBRATION_STEPS):
        depth = footprints.depth(kappa)
        got = np.stack([_bilinear(depth[..., ch], xy_px) for ch in range(3)], axis=1)
        factor = np.where(got > 1e-9, wanted / np.maximum(got, 1e-9), 1.0)
        kappa = np.clip(kappa * np.clip(factor, lo, hi), first * lo, first * hi)
    return fit_extinction(np.exp(-optical_depth), background, footprints, kappa, fixed)


def fit_extinction(picture: np.ndarray, background, footprints: Footprints, kappa: np.ndarray,
                   fixed_depth: np.ndarray) -> np.ndarray:
    """(M, 3) κ (1/m) minimising Σ_x,c b_c² (e^{−τ_c(x) − τ_f,c(x)} − P_c(x))² by ``COLOUR_FIT_STEPS``
    Adam steps on ln κ from ``kappa`` (M, 3), each κ kept within ``COLOUR_FIT_RANGE`` of its start
    (``kernels.colour_fit``; the fit runs on the footprints' device, its state never leaves it).

    ``picture`` (H, W, 3): the wanted colour as a share P = C/b of the table's; τ = ``footprints``' depth
    of κ; τ_f: ``fixed_depth`` (H, W, 3), laid by sand that is not fitted."""
    device, n = footprints.device, footprints.n
    if n == 0:
        return np.zeros((0, 3))

    def image(a: np.ndarray) -> wp.array:
        return wp.array(np.ascontiguousarray(a, np.float32), dtype=wp.vec3, device=device)

    weight = wp.vec3(*np.square(np.asarray(background, np.float64)).reshape(3).tolist())
    start, wanted, fixed = image(kappa), image(picture), image(fixed_depth)
    extinction = wp.clone(start)
    log_scale, mean, second = (wp.zeros(n, dtype=wp.vec3, device=device) for _ in range(3))
    residual = wp.empty(wanted.shape, dtype=wp.vec3, device=device)
    beta1, beta2 = _ADAM_BETAS
    for step in range(1, COLOUR_FIT_STEPS + 1):
        footprints.splat(extinction)
        wp.launch(colour_fit.colour_residual, dim=wanted.shape, device=device,
                  inputs=[footprints.optical_depth, fixed, wanted, weight, residual])
        footprints.gather(residual)
        rate = COLOUR_FIT_RATE * math.sqrt(1.0 - beta2**step) / (1.0 - beta1**step)
        wp.launch(colour_fit.adam_log_extinction, dim=n, device=device,
                  inputs=[start, footprints.gathered, footprints.column_scale, n, beta1, beta2, rate,
                          math.log(COLOUR_FIT_RANGE), log_scale, mean, second, extinction])
    return extinction.numpy().astype(np.float64)


def calibrated_extinction(strokes: Strokes, positions: np.ndarray, volumes: np.ndarray, world_per_pixel: float,
                          device: str = "cpu", sigma: float | None = None) -> np.ndarray:
    """(M, 3) κ (1/m) of particles ((M, 3) m, (M,) m³) so their Beer–Lambert render matches the 2D render
    of the deposits (the sand laid; wipes act on the sand later, as tool passes)."""
    deposits = np.flatnonzero(strokes.kind == DEPOSIT)
    target = density_to_rgb(render_density(strokes, device, subset=deposits), strokes)
    return calibrate_extinction(optical_depth_of(target, strokes.background), strokes.background, positions, volumes,
                                world_per_pixel, device, sigma)


def wiped_extinction(particles: Particles, depths: tuple[np.ndarray, np.ndarray], lifted: np.ndarray,
                     sigma: float, device: str = "cpu") -> np.ndarray:
    """(M, 3) κ (1/m) of lifted sand of which the wipes will take the particles ``lifted`` ((M,) bool):
    the sand that stays is calibrated to the wiped 2D picture, the sand the wipes take to the rest of
    the deposits' picture (the optical depth the staying sand leaves to it, where positive), so the
    top view shows the deposits before the wipes and the wiped picture after them, both to the
    calibration's accuracy rather than the removal's.  ``depths``: the (deposits, wiped) optical
    depths of ``wipes.wipe_depths``."""
    size, wpp = particles.domain.image_size, particles.domain.world_per_pixel
    deposits, wiped = depths
    kappa = particles.extinction.astype(np.float64).copy()
    stay = ~np.asarray(lifted, bool)
    table = particles.background
    if stay.any():
        kappa[stay] = calibrate_extinction(wiped, table, particles.positions[stay], particles.volumes[stay], wpp,
                                           device, sigma)
    if (~stay).any():
        _, left = column_maps(particles.positions[stay], particles.volumes[stay], kappa[stay], size, wpp, device, sigma)
        kappa[~stay] = calibrate_extinction(deposits, table, particles.positions[~stay], particles.volumes[~stay],
                                            wpp, device, sigma, fixed_depth=left)
    return kappa.astype(np.float32)


def lift_strokes(strokes: Strokes, budget: int = 250_000, seed: int = 0, canvas_width: float = 0.3,
                 thickness: float = 1.0e-3, height: float = 0.02, material: SandMaterial | None = None,
                 device: str = "cpu", footprint: float = 1.0) -> Particles:
    """Lift fitted strokes to sand particles at rest on the light table.

    Args:
        strokes: the fitted strokes (image pixels).
        budget: most particles to make (at least one per kernel with opacity > 0).
        seed: sampling seed (same seed, same particles).
        canvas_width: width of the picture on the table, m (sets world_per_pixel = width / W).
        thickness: sand thickness (m) that density ρ·G = 1 stands for.
        height: room above the table the grid must give (m); more is added for tall sand.
        material: the sand (default dry sand).
        device: for the calibration render.
        footprint: the top view's footprint σ the colours are fitted for, as a share of
            ``render.footprint_sigma``'s for these particles (in (0, 4]).

    Returns:
        Particles with the grid cell dx = twice the particle spacing (≈ 8 particles per filled cell).
    """
    strokes.validate()
    if budget < 1:
        raise SandwarpError(f"lift: budget must be ≥ 1, got {budget}")
    check_lift_memory(budget)
    if not (canvas_width > 0 and thickness > 0 and height > 0 and 0 < footprint <= 4):
        raise SandwarpError("lift: canvas_width, thickness and height must be positive, footprint in (0, 4]")
    if np.any(strokes.background <= 0):
        raise SandwarpError("lift: the light table colour (background) must be above 0 in every channel: sand on "
                            "a black table has no colour to calibrate")
    material = material or SandMaterial()
    wpp = canvas_width / strokes.width
    rho = sampling_density(strokes.opacity) * (strokes.kind == DEPOSIT)  # wipes lay no sand
    stroke_of = strokes.point_stroke
    kernel_volume = thickness * rho[stroke_of] * kernel_area(strokes.scales[stroke_of].astype(np.float64)) * wpp**2
    live = np.flatnonzero(kernel_volume > 0)
    if live.size == 0:
        raise SandwarpError("lift: the strokes hold no sand (all opacities are 0)")
    if live.size > budget:
        raise SandwarpError(f"lift: budget {budget} is below the {live.size} kernels with sand; raise --budget")
    counts, unit_volume = _counts_within_budget(kernel_volume[live], budget)
    kernel = np.repeat(live, counts)
    m = kernel.size
    rng = np.random.default_rng(seed)
    # stratified samples inside each kernel: R2 sequence, random shift per kernel
    first = np.repeat(np.cumsum(counts) - counts, counts)
    index = np.arange(m) - first
    u = (rng.random((live.size, 2))[np.repeat(np.arange(live.size), counts)] + (index[:, None] + 1) * R2_STEP) % 1.0
    q = _radial_inverse_cdf(u[:, 0])
    phi = 2.0 * math.pi * u[:, 1]
    s = strokes.scales[stroke_of[kernel]].astype(np.float64)
    a = np.sqrt(q) * s[:, 0] * np.cos(phi)
    b = np.sqrt(q) * s[:, 1] * np.sin(phi)
    th = strokes.angles[kernel].astype(np.float64)
    mu = strokes.means[kernel].astype(np.float64)
    xy_px = mu + np.stack([np.cos(th) * a - np.sin(th) * b, np.sin(th) * a + np.cos(th) * b], axis=1)
    volumes = (kernel_volume[kernel] / counts.repeat(counts)).astype(np.float64)
    inside = np.all((xy_px > 0) & (xy_px < np.array([strokes.width, strokes.height])), axis=1)
    xy_px, volumes, kernel = xy_px[inside], volumes[inside], kernel[inside]  # sand off the canvas is not kept
    m = kernel.size
    if m == 0:
        raise SandwarpError("lift: no sand falls on the canvas")
    spacing = unit_volume ** (1.0 / 3.0)
    xy = xy_px * wpp
    z = _stack_heights(xy, volumes, spacing, rng)
    dx = 2.0 * spacing
    domain = Domain.around_canvas((strokes.height, strokes.width), wpp, dx, max(height, 3.0 * float(z.max())))
    domain.validate()
    positions = np.column_stack([xy, z]).astype(np.float32)
    sigma = footprint * footprint_sigma(positions, (strokes.height, strokes.width), wpp)
    kappa = calibrated_extinction(strokes, positions, volumes, wpp, device, sigma)
    particles = Particles(
        positions=positions, velocities=np.zeros((m, 3), np.float32), volumes=volumes.astype(np.float32),
        stroke=stroke_of[kernel].astype(np.int32), gaussian=kernel.astype(np.int32),
        extinction=kappa.astype(np.float32), domain=domain, material=material,
        background=strokes.background.astype(np.float32).copy(),
        meta={"source": "lift", "budget": int(budget), "seed": int(seed), "canvas_width_m": canvas_width,
              "thickness_per_density_m": thickness, "median_extinction_per_m": np.median(kappa, axis=0).tolist(),
              "particle_spacing_m": spacing, "kernels": int(live.size)},
    )
    if strokes.n_wipes:
        particles.meta["wipes"] = wipe_edits(strokes, domain)
    particles.validate()
    return particles
