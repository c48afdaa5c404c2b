"""Spring and smoothness kernels against the dense reference and finite differences, per device."""

import numpy as np
import torch

from sandwarp.reference import stroke_energies_reference
from sandwarp.regularizers import stroke_energies
from sandwarp.splat import point_strokes


def make(rng, device):
    lengths = np.array([1, 2, 3, 7, 20, 4])
    offsets = torch.tensor(np.concatenate([[0], np.cumsum(lengths)]), dtype=torch.int32, device=device)
    means = torch.tensor(rng.standard_normal((int(lengths.sum()), 2)), dtype=torch.float32, device=device)
    return means, offsets


def test_energies_and_gradients_match_reference(device, rng):
    means, offsets = make(rng, device)
    means.requires_grad_()
    ws, wb = torch.tensor(rng.standard_normal((2, 6)), dtype=torch.float32)
    spring, smooth = stroke_energies(means, offsets, point_strokes(offsets, means.shape[0]))
    (spring.cpu() * ws + smooth.cpu() * wb).sum().backward()
    ref_means = means.detach().cpu().double().requires_grad_()
    rs, rb = stroke_energies_reference(ref_means, offsets.cpu())
    (rs * ws.double() + rb * wb.double()).sum().backward()
    assert torch.allclose(spring.detach().cpu().double(), rs.detach(), rtol=1e-5, atol=1e-5)
    assert torch.allclose(smooth.detach().cpu().double(), rb.detach(), rtol=1e-5, atol=1e-5)
    assert float(rs[0].detach()) == 0.0 and float(rb[1].detach()) == 0.0  # 1 point: no spring; 2 points: no bend
    assert torch.allclose(means.grad.cpu().double(), ref_means.grad, rtol=1e-4, atol=1e-5)


def test_scalar_weighted_sums_match_reference(device, rng):
    """The fit's form, λ_s·Σspring + λ_b·Σsmooth: both incoming grads are expanded scalars."""
    means, offsets = make(rng, device)
    means.requires_grad_()
    spring, smooth = stroke_energies(means, offsets, point_strokes(offsets, means.shape[0]))
    (0.01 * spring.sum() + 0.3 * smooth.sum()).backward()
    ref_means = means.detach().cpu().double().requires_grad_()
    rs, rb = stroke_energies_reference(ref_means, offsets.cpu())
    (0.01 * rs.sum() + 0.3 * rb.sum()).backward()
    assert torch.allclose(means.grad.cpu().double(), ref_means.grad, rtol=1e-4, atol=1e-5)


def test_gradients_match_finite_differences(device, rng):
    means, offsets = make(rng, device)
    stroke = point_strokes(offsets, means.shape[0])
    ws, wb = torch.tensor(rng.standard_normal((2, 6)), dtype=torch.float32, device=device)
    m = means.clone().requires_grad_()
    spring, smooth = stroke_energies(m, offsets, stroke)
    (spring * ws + smooth * wb).sum().backward()
    base = means.cpu().double()

    def loss(x):
        a, b = stroke_energies_reference(x, offsets.cpu())
        return float((a * ws.cpu().double() + b * wb.cpu().double()).sum())

    eps = 1e-6
    for k in rng.choice(base.numel(), size=12, replace=False):
        plus, minus = base.clone(), base.clone()
        plus.view(-1)[k] += eps
        minus.view(-1)[k] -= eps
        fd = (loss(plus) - loss(minus)) / (2 * eps)
        assert abs(fd - float(m.grad.view(-1)[k])) <= 1e-3 * max(1.0, abs(fd))


def test_straight_evenly_spaced_stroke_has_no_bending():
    t = torch.linspace(0, 1, 10)
    means = torch.stack([t, 2 * t], dim=1)
    offsets = torch.tensor([0, 10], dtype=torch.int32)
    spring, smooth = stroke_energies(means, offsets, point_strokes(offsets, 10))
    assert abs(float(smooth[0])) < 1e-10
    assert abs(float(spring[0]) - 9 * (5 / 81)) < 1e-5
