"""The colour model of the renderer, forward and inverse, on numpy arrays and torch tensors alike.

    subtractive:  C = max(b − c·S, 0)   per channel; b (3,) light-table colour, c (3,) absorption,
                                        S ≥ 0 sand density (1 = the darkest sand, C = b − c)
    inverse:      S = (b − I)·c / (c·c)  the density whose colour is nearest I (least squares, unclamped)
    additive:     C = min(k·S, 1)       the SR ablation: sand as light of colour k (3,) on black

Colours are RGB in [0, 1]. Each function is written once for both array types: a torch
tensor stays a (differentiable) tensor on its device, anything else is computed with numpy and
returned as float32. The fused loss kernel (``kernels/composite.py``) evaluates the same
subtractive formula inside one Warp launch (``sandwarp.composite_loss``).
"""

from __future__ import annotations

import sys

import numpy as np

# A warm light table and a dense-sand colour of dark umber: C(S=1) = LIGHT_TABLE − ABSORPTION.
LIGHT_TABLE = np.array([1.0, 0.93, 0.78], dtype=np.float32)
ABSORPTION = np.array([0.94, 0.89, 0.76], dtype=np.float32)


def _torch_of(x):
    """The torch module if ``x`` is a torch tensor, else None (torch is not imported for numpy input)."""
    torch = sys.modules.get("torch")
    return torch if torch is not None and isinstance(x, torch.Tensor) else None


def _like(x, value, float64: bool = False):
    """``value`` as an array of the same kind as ``x`` (a tensor on x's device, or an ndarray), its
    dtype kept or, with ``float64``, converted to float64."""
    torch = _torch_of(x)
    if torch is not None:
        value = torch.as_tensor(value, device=x.device)
        return value.double() if float64 else value
    return np.asarray(value, dtype=np.float64 if float64 else None)


def _float32(x):
    return x.float() if _torch_of(x) is not None else x.astype(np.float32)


def composite(density, background, absorption):
    """Subtractive colour of the sand: (..., H, W) density S → (..., H, W, 3) C = max(b − c·S, 0).

    Args:
        density: (H, W) sand density S (any leading dimensions), a torch tensor or an array.
        background, absorption: (3,) light-table colour b and absorption c.

    Returns:
        A tensor (differentiable w.r.t. S, b and c where they are tensors) for a tensor density,
        else a float32 ndarray.
    """
    colour = _like(density, background) - _like(density, absorption) * density[..., None]
    if _torch_of(colour) is not None:
        return colour.clamp(min=0.0)
    return _float32(np.maximum(colour, 0.0))


def least_squares_density(rgb, background, absorption):
    """The inverse of ``composite``: (..., 3) colours I → (...) S minimising ‖b − c·S − I‖² per
    pixel, S = (b − I)·c / (c·c), unclamped; computed in float64 and returned as float32 (a tensor
    for a tensor ``rgb``, else an ndarray)."""
    c = _like(rgb, absorption, float64=True)
    return _float32((_like(rgb, background, float64=True) - _like(rgb, rgb, float64=True)) @ c / (c @ c))


def full_density(background, absorption) -> float:
    """s_full = max_c b_c / c_c over channels with c_c > 0: every channel of ``composite`` is 0 from
    this density on (inf where no channel absorbs)."""
    ratios = [float(b) / float(a) for b, a in zip(background, absorption) if float(a) > 0]
    return max(ratios) if ratios else float("inf")


def composite_additive(density, colour):
    """Ablation SR: sand as additive light on a black canvas, (..., H, W) S → (..., H, W, 3)
    C = min(k·S, 1) per channel, k the (3,) sand colour (a tensor or a float32 ndarray, as
    ``composite``)."""
    light = _like(density, colour) * density[..., None]
    if _torch_of(light) is not None:
        return light.clamp(max=1.0)
    return _float32(np.minimum(light, 1.0))
