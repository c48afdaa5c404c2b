"""Adan (Xie et al., 2022) as one Warp kernel per parameter, with the step count on the device.

Keeping the step counter and the StepLR schedule on the device makes an optimiser step free
of host values, so a whole fit iteration can be captured in a CUDA graph. The update is the
one of ``pytorch_optimizer.Adan`` (betas β1, β2, β3 = 0.98, 0.92, 0.99 there):

    d = g − g_prev                       (d = 0 at the first step)
    m ← β1 m + (1 − β1) g
    v ← β2 v + (1 − β2) d
    n ← β3 n + (1 − β3) (g + β2 d)²
    p ← p − lr · (m / c1 + β2 v / c2) / (√n / √c3 + ε),   c_j = 1 − β_j^k

with lr = lr0 · γ^⌊(k − 1) / step_size⌋ at step k (StepLR stepped after every iteration).
``prev`` holds −g_prev, so the state is four arrays the size of the parameter.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def advance_step(step: wp.array(dtype=wp.int32)):
    """step[0] += 1 (launch with dim 1 before the updates of an iteration)."""
    step[0] = step[0] + 1


@wp.kernel
def adan_update(
    param: wp.array(dtype=float),
    grad: wp.array(dtype=float),
    exp_avg: wp.array(dtype=float),
    exp_avg_diff: wp.array(dtype=float),
    exp_avg_sq: wp.array(dtype=float),
    prev: wp.array(dtype=float),
    step: wp.array(dtype=wp.int32),
    lr0: float,
    gamma: float,
    step_size: int,
    beta1: float,
    beta2: float,
    beta3: float,
    eps: float,
):
    """One Adan update of a flattened parameter; one thread per element."""
    i = wp.tid()
    k = step[0]
    lr = lr0 * wp.pow(gamma, float((k - 1) // step_size))
    fk = float(k)
    c1 = 1.0 - wp.pow(beta1, fk)
    c2 = 1.0 - wp.pow(beta2, fk)
    c3 = 1.0 - wp.pow(beta3, fk)
    g = grad[i]
    d = float(0.0)
    if k > 1:
        d = g + prev[i]
    m = beta1 * exp_avg[i] + (1.0 - beta1) * g
    v = beta2 * exp_avg_diff[i] + (1.0 - beta2) * d
    nd = g + beta2 * d
    n = beta3 * exp_avg_sq[i] + (1.0 - beta3) * nd * nd
    denom = wp.sqrt(n) / wp.sqrt(c3) + eps
    param[i] = param[i] - lr * (m / c1 + beta2 * v / c2) / denom
    exp_avg[i] = m
    exp_avg_diff[i] = v
    exp_avg_sq[i] = n
    prev[i] = -g
