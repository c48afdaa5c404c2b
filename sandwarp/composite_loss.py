"""The reconstruction loss of the subtractive renderer in one Warp launch (``kernels/composite.py``).

``composite_mse(density, target, background, absorption)`` equals
``torch.mean((composite(density, background, absorption) − target)²)`` (``sandwarp.colour``) and
is differentiable with respect to the density; the gradient is computed by the same launch as
the loss, so an iteration saves the composite's and the loss's torch kernels and their autograd
graph.

``composite_losses`` also returns the excess sand ``mean_p max(S_p − s_full, 0)²`` from the same
launch, with s_full = max_c b_c / a_c (``sandwarp.colour.full_density``) the density from which
every channel is black: sand beyond it changes no colour, so the squared error has no gradient
there (the fit's ``excess_weight`` term, ``sandwarp.fit.config``).
"""

from __future__ import annotations

import torch
import warp as wp

from sandwarp.colour import full_density
from sandwarp.kernels import composite as K
from sandwarp.warp_bridge import launch_scope, warp_view

BLOCK = int(K.BLOCK)


class _CompositeLosses(torch.autograd.Function):
    @staticmethod
    def forward(ctx, density, target, background, absorption, excess):
        density = density.detach().contiguous()
        n = density.numel()
        blocks = (n + BLOCK - 1) // BLOCK
        partial = torch.zeros(blocks if not excess else 2 * blocks, dtype=torch.float32, device=density.device)
        grad = torch.empty(n if not excess else 2 * n, dtype=torch.float32, device=density.device)
        full = full_density(background, absorption)
        with launch_scope(density.device):
            wp.launch(K.composite_squared_error, dim=n,
                      inputs=[warp_view(density.view(-1)), warp_view(target.detach().contiguous().view(-1, 3), wp.vec3),
                              wp.vec3(*[float(x) for x in background]), wp.vec3(*[float(x) for x in absorption]),
                              min(full, 3.0e38)],
                      outputs=[warp_view(partial[:blocks]), warp_view(grad[:n]), warp_view(partial[blocks:]),
                               warp_view(grad[n:])])
        ctx.save_for_backward(grad)
        ctx.n = n
        ctx.shape = density.shape
        mse = partial[:blocks].sum() / (3 * n)
        return mse, (partial[blocks:].sum() / n if excess else torch.zeros((), device=density.device))

    @staticmethod
    def backward(ctx, grad_mse, grad_excess):
        (grad,) = ctx.saved_tensors
        n = ctx.n
        out = grad[:n] * (grad_mse / (3 * n))
        if grad.numel() > n and grad_excess is not None:
            out = out + grad[n:] * (grad_excess / n)
        return out.view(ctx.shape), None, None, None, None


def composite_losses(density: torch.Tensor, target: torch.Tensor, background, absorption):
    """(mean squared error, mean excess sand) of the composited density against the target.

    Args:
        density: (H, W) float32 sand density S.
        target: (H, W, 3) float32 target colours in [0, 1].
        background, absorption: (3,) light-table colour b and absorption a (host sequences:
            they are launch constants).

    Returns:
        Two scalars, differentiable w.r.t. S: mean over pixels and channels of
        (max(b − a·S, 0) − T)², and mean over pixels of max(S − s_full, 0)², s_full = max_c b_c/a_c.
    """
    return _CompositeLosses.apply(density.float(), target.float(), tuple(background), tuple(absorption), True)


def composite_mse(density: torch.Tensor, target: torch.Tensor, background, absorption) -> torch.Tensor:
    """The mean squared error of ``composite_losses`` alone (the excess term not computed): a
    scalar, differentiable w.r.t. the (H, W) density S."""
    return _CompositeLosses.apply(density.float(), target.float(), tuple(background), tuple(absorption), False)[0]
