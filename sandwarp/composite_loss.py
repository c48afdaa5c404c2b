"""The reconstruction loss of the subtractive renderer in one Warp launch (``kernels/composite.py``).

``composite_mse(density, target, background, absorption)`` equals
``torch.mean((composite(density, background, absorption) − target)²)`` and is differentiable
with respect to the density; the gradient is computed by the same launch as the loss, so an
iteration saves the composite's and the loss's torch kernels and their autograd graph.
"""

from __future__ import annotations

import torch
import warp as wp

from sandwarp.kernels import composite as K
from sandwarp.warp_bridge import launch_scope, warp_view

BLOCK = int(K.BLOCK)


class _CompositeMSE(torch.autograd.Function):
    @staticmethod
    def forward(ctx, density, target, background, absorption):
        density = density.detach().contiguous()
        n = density.numel()
        partial = torch.zeros((n + BLOCK - 1) // BLOCK, dtype=torch.float32, device=density.device)
        grad = torch.empty_like(density)
        with launch_scope(density.device):
            wp.launch(K.composite_squared_error, dim=n,
                      inputs=[warp_view(density.view(-1)), warp_view(target.detach().contiguous().view(-1, 3), wp.vec3),
                              wp.vec3(*[float(x) for x in background]), wp.vec3(*[float(x) for x in absorption])],
                      outputs=[warp_view(partial), warp_view(grad.view(-1))])
        ctx.save_for_backward(grad)
        ctx.count = 3 * n
        return partial.sum() / ctx.count

    @staticmethod
    def backward(ctx, grad_loss):
        (grad,) = ctx.saved_tensors
        return grad * (grad_loss / ctx.count), None, None, None


def composite_mse(density: torch.Tensor, target: torch.Tensor, background, absorption) -> torch.Tensor:
    """Mean squared error of the composited density against the target.

    Args:
        density: (H, W) float32 sand density S.
        target: (H, W, 3) float32 target colours in [0, 1].
        background, absorption: (3,) light-table colour b and absorption a (host sequences:
            they are launch constants).

    Returns:
        Scalar mean over pixels and channels of (max(b − a·S, 0) − T)², differentiable w.r.t. S.
    """
    return _CompositeMSE.apply(density.float(), target.float(), tuple(background), tuple(absorption))
