"""Curve-guidance regularizers (spring, smoothness) as torch autograd over ``kernels/strokes.py``."""

from __future__ import annotations

import torch
import warp as wp

from sandwarp.kernels import strokes as K
from sandwarp.warp_bridge import launch_scope, warp_view


class _StrokeEnergies(torch.autograd.Function):
    @staticmethod
    def forward(ctx, means, point_stroke, offsets):
        means = means.detach().contiguous()
        n = offsets.shape[0] - 1
        spring = torch.zeros(n, dtype=torch.float32, device=means.device)
        smooth = torch.zeros_like(spring)
        if means.shape[0]:
            with launch_scope(means.device):
                wp.launch(K.stroke_energy_forward, dim=means.shape[0],
                          inputs=[warp_view(means, wp.vec2), warp_view(point_stroke), warp_view(offsets)],
                          outputs=[warp_view(spring), warp_view(smooth)])
        ctx.save_for_backward(means, point_stroke, offsets)
        return spring, smooth

    @staticmethod
    def backward(ctx, grad_spring, grad_smooth):
        means, point_stroke, offsets = ctx.saved_tensors
        g = torch.zeros_like(means)
        # the grads of ``energy.sum()`` are expanded scalars: the kernel reads dense copies
        grad_spring = grad_spring.contiguous().float()
        grad_smooth = grad_smooth.contiguous().float()
        if means.shape[0]:
            with launch_scope(means.device):
                wp.launch(K.stroke_energy_backward, dim=means.shape[0],
                          inputs=[warp_view(means, wp.vec2), warp_view(point_stroke), warp_view(offsets),
                                  warp_view(grad_spring), warp_view(grad_smooth)],
                          outputs=[warp_view(g, wp.vec2)])
        return g, None, None


def stroke_energies(means: torch.Tensor, offsets: torch.Tensor, point_stroke: torch.Tensor):
    """Per-stroke spring Σ‖μ_{k+1}−μ_k‖² and smoothness Σ‖μ_{k−1}−2μ_k+μ_{k+1}‖².

    Args:
        means: (P, 2) float32 points, any length unit (the energies are in that unit squared).
        offsets: (N+1,) int32 stroke offsets into the points.
        point_stroke: (P,) int32 stroke of every point.

    Returns:
        (spring (N,), smooth (N,)) float32, differentiable w.r.t. means.
    """
    return _StrokeEnergies.apply(means.float(), point_stroke.to(torch.int32).contiguous(),
                                 offsets.to(device=means.device, dtype=torch.int32).contiguous())
