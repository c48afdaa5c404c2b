"""Unit tests of the Drucker–Prager return mapping and Hencky helpers (``kernels/plasticity.py`` wp.funcs)."""

import math

import numpy as np
import pytest
import warp as wp

from sandwarp.kernels import plasticity
from sandwarp.physics.material import SandMaterial

MAT = SandMaterial()
MU, LAM, ALPHA = MAT.mu, MAT.lam, MAT.cone_alpha


@wp.kernel
def _project(eps: wp.array(dtype=wp.vec3), mu: float, lam: float, alpha: float, tip: float,
             out: wp.array(dtype=wp.vec3), yield_out: wp.array(dtype=float)):
    i = wp.tid()
    e = plasticity.dp_project(eps[i], mu, lam, alpha, tip)
    out[i] = e
    yield_out[i] = plasticity.dp_yield(e - wp.vec3(tip / 3.0), mu, lam, alpha)


@wp.kernel
def _hencky_of(f: wp.array(dtype=wp.mat33), mu: float, lam: float, eps_out: wp.array(dtype=wp.vec3),
               tau_out: wp.array(dtype=wp.mat33), recon: wp.array(dtype=wp.mat33)):
    i = wp.tid()
    u = wp.mat33()
    s = wp.vec3()
    v = wp.mat33()
    wp.svd3(f[i], u, s, v)
    e = plasticity.log_singular(s)
    eps_out[i] = e
    tau_out[i] = plasticity.hencky_kirchhoff(u, e, mu, lam)
    recon[i] = u * wp.diag(s) * wp.transpose(v)


@wp.kernel
def _return_map(f: wp.array(dtype=wp.mat33), vc: wp.array(dtype=float), mu: float, lam: float, alpha: float,
                deform: wp.array(dtype=wp.mat33), tau: wp.array(dtype=wp.mat33), vc_out: wp.array(dtype=float)):
    i = wp.tid()
    s = plasticity.return_mapping(f[i], vc[i], mu, lam, alpha, 0.0)
    deform[i] = s.deform
    tau[i] = s.stress
    vc_out[i] = s.volume_correction


def return_map(f, vc, device):
    f = np.asarray(f, np.float32).reshape(-1, 3, 3)
    outs = [wp.zeros(len(f), dtype=t, device=device) for t in (wp.mat33, wp.mat33, float)]
    wp.launch(_return_map, dim=len(f), device=device,
              inputs=[wp.array(f, dtype=wp.mat33, device=device), wp.array(np.asarray(vc, np.float32).ravel(),
                      dtype=float, device=device), MU, LAM, ALPHA, *outs])
    return [o.numpy() for o in outs]


def project(eps, device, tip=0.0, mu=MU, lam=LAM, alpha=ALPHA):
    eps = np.atleast_2d(np.asarray(eps, np.float32))
    out = wp.zeros(len(eps), dtype=wp.vec3, device=device)
    yv = wp.zeros(len(eps), dtype=float, device=device)
    wp.launch(_project, dim=len(eps), inputs=[wp.array(eps, dtype=wp.vec3, device=device), mu, lam, alpha, tip, out, yv],
              device=device)
    return out.numpy().astype(np.float64), yv.numpy()


def on_cone(trace, direction):
    """A principal strain with the given (negative) trace on the cone surface, deviatoric along direction."""
    d = np.asarray(direction, np.float64)
    d = d - d.mean()
    d /= np.linalg.norm(d)
    norm = -(3 * LAM + 2 * MU) / (2 * MU) * trace * ALPHA
    return trace / 3.0 + norm * d


def yield_value(eps):
    tr = eps.sum()
    return np.linalg.norm(eps - tr / 3) + (3 * LAM + 2 * MU) / (2 * MU) * tr * ALPHA


@wp.kernel
def _alpha_of(phi: wp.array(dtype=float), out: wp.array(dtype=float)):
    i = wp.tid()
    out[i] = plasticity.dp_alpha(phi[i])


@pytest.mark.parametrize("phi", [25.0, 32.0, 40.0])
def test_simple_shear_yields_at_tan_phi(device, phi):
    """The cone holds a simple shear with equal normal stresses up to τ = tan φ · σ_n (the slope where flows stop)."""
    mat = SandMaterial(friction_angle=phi)
    out = wp.zeros(1, dtype=float, device=device)
    wp.launch(_alpha_of, dim=1, inputs=[wp.array([math.radians(phi)], dtype=float, device=device), out], device=device)
    assert out.numpy()[0] == pytest.approx(mat.cone_alpha, rel=1e-6)
    # σ = −p I + τ (e_x e_zᵀ + e_z e_xᵀ) has principal stresses −p + τ, −p, −p − τ (Pa); its Hencky strain
    # is the deviatoric part over 2μ plus the mean over 3K
    pressure = 200.0
    for ratio, inside in ((0.98, True), (1.02, False)):
        tau = ratio * math.tan(math.radians(phi)) * pressure
        principal = np.array([-pressure + tau, -pressure, -pressure - tau])
        eps = (principal - principal.mean()) / (2 * mat.mu) + principal.mean() / (3 * mat.bulk_modulus)
        out, _ = project([eps], device, mu=mat.mu, lam=mat.lam, alpha=mat.cone_alpha)
        assert (np.abs(out[0] - eps).max() < 1e-9) == inside, ratio
    # the compression-cone match of Klar et al. 2016 is stronger in shear: it holds τ = tan φ · σ_n
    s = math.sin(math.radians(phi))
    assert math.sqrt(2 / 3) * 2 * s / (3 - s) > 1.1 * mat.cone_alpha


def test_inside_cone_is_left_alone(device, rng):
    # compression with a deviatoric part well inside the cone: no plastic flow
    base = np.array([-0.01, -0.01, -0.01])
    eps = base + 0.3 * np.stack([on_cone(-0.03, rng.normal(size=3)) - (-0.01) for _ in range(16)])
    assert all(yield_value(e) < 0 for e in eps)
    out, _ = project(eps, device)
    np.testing.assert_allclose(out, eps.astype(np.float32), atol=1e-7)


def test_points_on_cone_stay(device, rng):
    eps = np.stack([on_cone(-rng.uniform(0.001, 0.05), rng.normal(size=3)) for _ in range(16)])
    out, yv = project(eps, device)
    np.testing.assert_allclose(out, eps, atol=1e-6)
    np.testing.assert_allclose(yv, 0.0, atol=1e-5)


def test_outside_cone_projects_onto_it_keeping_trace(device, rng):
    eps = np.stack([on_cone(-0.02, rng.normal(size=3)) for _ in range(16)])
    dev = eps - eps.mean(axis=1, keepdims=True)
    outside = eps + 2.0 * dev  # same trace, three times the deviatoric strain
    out, yv = project(outside, device)
    np.testing.assert_allclose(out.sum(axis=1), outside.sum(axis=1), atol=1e-6)
    np.testing.assert_allclose(yv, 0.0, atol=1e-5)
    np.testing.assert_allclose(out, eps, atol=1e-5)  # back onto the cone along the deviatoric direction
    again, _ = project(out, device)
    np.testing.assert_allclose(again, out, atol=1e-6)  # idempotent


def test_tension_goes_to_the_stress_free_tip(device, rng):
    eps = rng.normal(0.0, 0.01, size=(16, 3)) + 0.02  # positive trace
    assert np.all(eps.sum(axis=1) > 0)
    out, _ = project(eps, device)
    np.testing.assert_array_equal(out, 0.0)


def test_cohesion_moves_the_tip_into_tension(device):
    tip = SandMaterial(cohesion=50.0).tip_strain
    assert tip > 0
    out, _ = project([[0.05, 0.04, 0.06]], device, tip=tip)
    np.testing.assert_allclose(out[0], tip / 3, rtol=1e-5)
    # mild tension below the tip is elastic with cohesion
    small = np.full((1, 3), tip / 3 * 0.5)
    out, _ = project(small, device, tip=tip)
    np.testing.assert_allclose(out, small, rtol=1e-6)


def test_hencky_strain_and_stress_of_a_stretched_rotation(device, rng):
    # F = R diag(σ) with a rotation R (scaled rotations trip 2D SVDs; svd3 must get them right)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    sig = np.array([1.02, 0.97, 0.995])
    f = (q @ np.diag(sig)).astype(np.float32)[None]
    eps = wp.zeros(1, dtype=wp.vec3, device=device)
    tau = wp.zeros(1, dtype=wp.mat33, device=device)
    rec = wp.zeros(1, dtype=wp.mat33, device=device)
    wp.launch(_hencky_of, dim=1, inputs=[wp.array(f, dtype=wp.mat33, device=device), MU, LAM, eps, tau, rec], device=device)
    np.testing.assert_allclose(rec.numpy()[0], f[0], atol=1e-5)
    np.testing.assert_allclose(np.sort(eps.numpy()[0]), np.sort(np.log(sig)), atol=1e-5)
    # τ = R diag(2μ ε + λ tr ε) Rᵀ
    e = np.log(sig)
    expected = q @ np.diag(2 * MU * e + LAM * e.sum()) @ q.T
    np.testing.assert_allclose(tau.numpy()[0], expected, rtol=1e-3, atol=1e-2)


def test_volume_correction_keeps_reloosened_sand_stress_free(device):
    stretch = np.diag([1.02] * 3)
    deform, tau, vc = return_map(stretch, [0.0], device)
    np.testing.assert_allclose(deform[0], np.eye(3), atol=1e-6)  # separated: back to the tip
    np.testing.assert_allclose(tau[0], 0.0, atol=1e-6)
    np.testing.assert_allclose(vc[0], 3 * np.log(1.02), rtol=1e-5)
    # compressing by less than it gained: still loose, no pressure
    deform, tau, vc2 = return_map(np.diag([0.99] * 3), vc, device)
    np.testing.assert_allclose(tau[0], 0.0, atol=1e-6)
    np.testing.assert_allclose(vc2[0], vc[0] + 3 * np.log(0.99), rtol=1e-4)
    # compressing further: pressure from the part beyond the regained volume only
    deform, tau, vc3 = return_map(np.diag([0.98] * 3), vc2, device)
    eps = (3 * np.log(0.98) + vc2[0]) / 3
    assert eps < 0
    np.testing.assert_allclose(np.diag(tau[0]), 2 * MU * eps + LAM * 3 * eps, rtol=1e-3)
    np.testing.assert_allclose(deform[0], np.eye(3) * np.exp(eps), atol=1e-6)
    np.testing.assert_allclose(vc3[0], 0.0, atol=1e-6)
