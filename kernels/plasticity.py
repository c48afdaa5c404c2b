"""Mohr–Coulomb plasticity of dry sand in Hencky strain (wp.funcs for ``kernels.mpm.g2p``).

The return mapping of Klar et al. 2016 (principal Hencky strains through ``wp.svd3``, the volume
correction of Tampubolon et al. 2017) on a Mohr–Coulomb yield surface in place of their
Drucker–Prager cone.  Sand's strength depends on the Lode angle: in triaxial compression (the
state under a growing heap) it takes a larger deviator than in simple shear (a surface flow), and
a cone cannot have both (one matched to surface flows holds poured heaps 6–10° under their angle of
repose; one matched to compression lets flows run on 4° too steep).  With compressive principal
stresses c₁ ≥ c₂ ≥ c₃ the surface is c₁ − c₃ = (c₁ + c₃) sin φ_MC, with sin φ_MC = tan φ
(``mc_sine``), so that a steady simple shear (c₂ the mean, the flow's state) yields at
τ = tan φ · σ_n and surface flows stop at the slope φ.  In a flow the friction rises with the
inertial number I = γ̇ d / √(p/ρ_s) (the μ(I) rheology of GDR MiDi 2004 and Jop, Forterre &
Pouliquen 2006: μ(I) = μ_s + Δμ · I / (I₀ + I)), solved implicitly with the return
(``inertial_sine``, ``InertialRise``).  The plastic flow is deviatoric (no dilatancy, the
critical state of a flowing sand).  Units: stresses in Pa, strains dimensionless.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

SIGMA_MIN = wp.constant(1.0e-6)  # floor on singular values before the logarithm
MAX_SINE = wp.constant(0.98)  # most sin φ_MC the rate rise reaches (c_b ≥ 0.01 c_a on the surface)
MAX_RISE_ARGUMENT = wp.constant(1.0e8)  # B in ``inertial_sine`` beyond which μ(I) is saturated


@wp.struct
class InertialRise:
    """The μ(I) rise of the friction in one time step (``SandMaterial`` fields; 0 ``rise``: rate-independent).

    rise: Δμ = μ₂ − μ_s, dimensionless; i0: I₀, dimensionless; inertia: d √ρ_s / (μ h), with d the
    grain diameter (m), ρ_s the grains' density (kg/m³), μ the shear modulus (Pa) and h the step
    (s), so that a return that takes δ Pa off the shear stress, a plastic shear rate
    γ̇ = δ / (μ h), has the inertial number I = inertia · δ / √p at the mean pressure p (Pa).
    """

    rise: float
    i0: float
    inertia: float


@wp.func
def rise_in_step(rate: InertialRise, h: float) -> InertialRise:
    """``rate`` whose ``inertia`` is d √ρ_s / μ (the solver's, for any step) for a step of h seconds."""
    out = InertialRise()
    out.rise = rate.rise
    out.i0 = rate.i0
    out.inertia = rate.inertia / h
    return out


@wp.func
def inertial_sine(f: float, s_sum: float, p: float, sine: float, rate: InertialRise) -> float:
    """sin φ_MC at the plastic shear rate of the return itself: the μ(I) of a yielding state.

    ``f`` > 0 is the trial yield value (c_a − c_b) − (c_a + c_b) sin φ_MC (Pa) at the quasi-static
    surface ``sine``, ``s_sum`` = c_a + c_b and ``p`` the mean pressure (Pa).  The face return takes
    δ = y·f/2 off c_a − c_b and must end on the surface of μ(I(δ)):
    f (1 − y) = s_sum · Δμ · B y / (1 + B y), B = inertia · f / (2 I₀ √p), whose root in (0, 1]
    is y = 2 / (q + √(q² + 4B)), q = 1 + B (A − 1), A = s_sum Δμ / f (the other form of the same
    root for q < 0; B and B·A are capped at ``MAX_RISE_ARGUMENT``, where μ(I) is saturated).
    Returns sine + Δμ · B y / (1 + B y), at most ``MAX_SINE``.
    """
    if rate.rise <= 0.0:
        return sine
    per_stress = rate.inertia / (2.0 * rate.i0 * wp.sqrt(wp.max(p, 1.0e-12)))  # B per Pa of f
    b = wp.min(per_stress * f, MAX_RISE_ARGUMENT)
    q = 1.0 + wp.min(per_stress * s_sum * rate.rise, MAX_RISE_ARGUMENT) - b  # 1 + B (A − 1), no division by f
    root = wp.sqrt(q * q + 4.0 * b)
    y = float(0.0)
    if q >= 0.0:
        y = 2.0 / (q + root)
    else:
        y = (root - q) / (2.0 * b)
    return wp.min(sine + rate.rise * b * y / (1.0 + b * y), MAX_SINE)


@wp.func
def mc_sine(friction_angle: float) -> float:
    """sin φ_MC = tan φ of the Mohr–Coulomb surface for a friction angle φ (rad, below 45°).

    In simple shear with equal normal stresses σ_n (the Mohr circle centred on σ_n, radius τ) the
    surface yields at τ = sin φ_MC · σ_n = tan φ · σ_n: the friction law τ = tan φ · p of steady
    granular flows (GDR MiDi 2004; Jop, Forterre & Pouliquen 2006), so flows stop at the slope φ
    (Pouliquen 1999).  Davis 1968 gives the same relation for a non-dilatant Mohr–Coulomb soil
    failing along a plane.
    """
    return wp.tan(friction_angle)


@wp.func
def compressive_stresses(eps: wp.vec3, mu: float, lam: float) -> wp.vec3:
    """Principal compressive stresses c = −(2μ ε + λ tr ε) (Pa) of principal Hencky strains ε."""
    tr = eps[0] + eps[1] + eps[2]
    return -(2.0 * mu * eps + wp.vec3(lam * tr))


@wp.func
def mc_yield(eps: wp.vec3, mu: float, lam: float, sine: float) -> float:
    """Yield value (c₁ − c₃) − (c₁ + c₃) sin φ_MC (Pa) of principal Hencky strains ε (≤ 0: elastic)."""
    c = compressive_stresses(eps, mu, lam)
    c_max = wp.max(c[0], wp.max(c[1], c[2]))
    c_min = wp.min(c[0], wp.min(c[1], c[2]))
    return (c_max - c_min) - (c_max + c_min) * sine


@wp.func
def mc_project(eps: wp.vec3, mu: float, lam: float, sine: float, tip: float, rate: InertialRise) -> wp.vec3:
    """Return principal Hencky strains ε to the Mohr–Coulomb surface at their mean stress.

    ``tip`` is the trace of the strain at the apex (0 without cohesion; cohesion c moves it to
    c·cot φ / K, K the bulk modulus).  On the apex-shifted strain: under tension (tr > 0) ε goes
    to the apex (stress-free without cohesion); inside the surface it is returned unchanged;
    otherwise the plastic strain is deviatoric, so the mean stress p stays.  With the principal
    compressions sorted c_a ≥ c_m ≥ c_b and yield value f, the return to the face takes f/2 from
    c_a and gives it to c_b (the potential c_a − c_b, c_m kept).  If that passes c_m the state
    returns to an edge instead, where two faces meet at the same p: triaxial extension
    (c_a = c_m = 3p(1 + s)/(3 + s), c_b = 3p(1 − s)/(3 + s)) or triaxial compression, the state
    under a heap (c_a = 3p(1 + s)/(3 − s), c_m = c_b = 3p(1 − s)/(3 − s)), s = sin φ_MC.  A state
    beyond the quasi-static surface ``sine`` returns to the surface of its own shear rate
    (``inertial_sine``; the same s for the edges).
    """
    shift = wp.vec3(tip / 3.0)
    e = eps - shift
    tr = e[0] + e[1] + e[2]
    if tr > 0.0:
        return shift
    c = compressive_stresses(e, mu, lam)
    ia = int(0)  # largest compression
    if c[1] > c[ia]:
        ia = 1
    if c[2] > c[ia]:
        ia = 2
    ib = int(2)  # smallest compression, another index than ia
    if ia == 2:
        ib = 1
    for i in range(3):
        if i != ia and c[i] < c[ib]:
            ib = i
    im = 3 - ia - ib
    ca = c[ia]
    cb = c[ib]
    f = (ca - cb) - (ca + cb) * sine
    if f <= 0.0:
        return eps
    p = (c[0] + c[1] + c[2]) / 3.0
    sine = inertial_sine(f, ca + cb, p, sine, rate)
    f = (ca - cb) - (ca + cb) * sine
    if f <= 0.0:  # inside the surface of MAX_SINE
        return eps
    new_a = ca - 0.5 * f
    new_b = cb + 0.5 * f
    new_m = c[im]
    if new_a < new_m:
        new_a = 3.0 * p * (1.0 + sine) / (3.0 + sine)
        new_m = new_a
        new_b = 3.0 * p * (1.0 - sine) / (3.0 + sine)
    elif new_b > new_m:
        new_a = 3.0 * p * (1.0 + sine) / (3.0 - sine)
        new_b = 3.0 * p * (1.0 - sine) / (3.0 - sine)
        new_m = new_b
    out = wp.vec3()
    out[ia] = new_a
    out[ib] = new_b
    out[im] = new_m
    # back to strains at the same trace: ε = (−c − λ tr) / (2μ)
    return -(out + wp.vec3(lam * tr)) / (2.0 * mu) + shift


@wp.func
def hencky_kirchhoff(u: wp.mat33, eps: wp.vec3, mu: float, lam: float) -> wp.mat33:
    """Kirchhoff stress τ = U diag(2μ ε + λ tr ε) Uᵀ (Pa) of the Hencky model, F = U exp(ε) Vᵀ."""
    tr = eps[0] + eps[1] + eps[2]
    d = 2.0 * mu * eps + wp.vec3(lam * tr)
    return u * wp.diag(d) * wp.transpose(u)


@wp.func
def log_singular(sig: wp.vec3) -> wp.vec3:
    """Principal Hencky strains log σ (σ floored at SIGMA_MIN)."""
    return wp.vec3(wp.log(wp.max(sig[0], SIGMA_MIN)), wp.log(wp.max(sig[1], SIGMA_MIN)),
                   wp.log(wp.max(sig[2], SIGMA_MIN)))


@wp.struct
class ElasticState:
    """A particle's state after plasticity: elastic F, Kirchhoff stress τ (Pa), volume correction (log J)."""

    deform: wp.mat33
    stress: wp.mat33
    volume_correction: float


@wp.func
def return_mapping(f_trial: wp.mat33, vc: float, mu: float, lam: float, sine: float, tip: float,
                   rate: InertialRise) -> ElasticState:
    """Mohr–Coulomb plasticity (``mc_project``) of a trial elastic deformation gradient, with volume correction.

    F_trial = U diag(σ) Vᵀ (``wp.svd3``), ε = log σ.  The volume correction v_c (Tampubolon et al.
    2017) is the log-volume the sand gained by separating (projections to the tip); it is added to
    the trace before the projection, so re-compressed loose sand carries no pressure until it is
    back to its packed volume: ε_new = P(ε + v_c/3), v_c ← v_c + tr ε − tr ε_new.  Returns
    F = U exp(ε_new) Vᵀ, τ = U diag(2μ ε_new + λ tr ε_new) Uᵀ and the new v_c.
    """
    u = wp.mat33()
    sig = wp.vec3()
    vv = wp.mat33()
    wp.svd3(f_trial, u, sig, vv)
    eps_trial = log_singular(sig)
    eps = mc_project(eps_trial + wp.vec3(vc / 3.0), mu, lam, sine, tip, rate)
    out = ElasticState()
    out.deform = u * wp.diag(wp.vec3(wp.exp(eps[0]), wp.exp(eps[1]), wp.exp(eps[2]))) * wp.transpose(vv)
    out.stress = hencky_kirchhoff(u, eps, mu, lam)
    out.volume_correction = vc + (eps_trial[0] + eps_trial[1] + eps_trial[2]) - (eps[0] + eps[1] + eps[2])
    return out
