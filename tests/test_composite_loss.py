"""The fused composite + loss kernel against the torch composite and MSE, with gradients."""

import numpy as np
import torch

from sandwarp.colour import composite
from sandwarp.composite_loss import composite_mse


def test_fused_loss_matches_torch(device):
    rng = np.random.default_rng(3)
    h, w = 37, 53  # not a multiple of the block
    density = torch.tensor(rng.uniform(0, 3.0, (h, w)), dtype=torch.float32, device=device)  # some clamped
    target = torch.tensor(rng.uniform(0, 1, (h, w, 3)), dtype=torch.float32, device=device)
    b, a = (1.0, 0.97, 0.92), (0.55, 0.6, 0.7)
    ours = density.clone().requires_grad_()
    loss = composite_mse(ours, target, b, a)
    loss.backward()
    ref = density.clone().requires_grad_()
    expected = torch.mean((composite(ref, torch.tensor(b, device=device), torch.tensor(a, device=device)) - target) ** 2)
    expected.backward()
    assert abs(loss.item() - expected.item()) < 1e-5 * max(1.0, expected.item())
    assert torch.allclose(ours.grad, ref.grad, rtol=1e-4, atol=1e-9)
    assert (density * 0.6 > 1.0).any()  # the clamp branch was exercised


def test_fused_gradient_against_finite_differences(device):
    rng = np.random.default_rng(4)
    density = torch.tensor(rng.uniform(0, 1.0, (3, 4)), dtype=torch.float64)  # away from the clamp's kink
    target = torch.tensor(rng.uniform(0, 1, (3, 4, 3)), dtype=torch.float32, device=device)
    b, a = (1.0, 1.0, 1.0), (0.5, 0.7, 0.9)
    x = density.float().to(device).requires_grad_()
    composite_mse(x, target, b, a).backward()
    eps = 1e-2  # the loss is quadratic in S: central differences are exact up to float32 rounding
    for (i, j) in [(0, 0), (1, 2), (2, 3)]:
        plus, minus = density.clone(), density.clone()
        plus[i, j] += eps
        minus[i, j] -= eps
        fd = (float(composite_mse(plus.float().to(device), target, b, a))
              - float(composite_mse(minus.float().to(device), target, b, a))) / (2 * eps)
        assert abs(fd - float(x.grad[i, j])) < 1e-3 * abs(fd) + 1e-5
