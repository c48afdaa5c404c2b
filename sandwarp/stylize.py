"""Stylization (README, "The method as implemented"): project a photograph onto the colours the
sand renderer can make (``sandwarp.colour``).

With one sand colour the renderer's colours form the line C = b − c·S (S ≥ 0), from the light
table b toward the darkest sand. Each pixel gets the density S that best explains it (least
squares along c), a tone curve stretches S over the renderable range (so the target keeps the
input's contrast), and optional grain adds sand texture. The target is the rendering of that
density, so a perfect fit reproduces it exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sandwarp.colour import ABSORPTION, LIGHT_TABLE, composite, least_squares_density

density_colour = composite  # the colour model under its name in this module (numpy in, float32 out)


@dataclass(frozen=True)
class StyleConfig:
    """Tone curve of the stylization.

    Attributes:
        low_percentile, high_percentile: densities at these percentiles of the least-squares
            density map to 0 (bare light table) and ``max_density``.
        max_density: density of the darkest target pixel (1 = darkest sand colour).
        gamma: exponent of the tone curve on normalised density (1 = linear).
        grain: amplitude of multiplicative sand grain on the density (0 = none).
        seed: grain seed.
    """

    low_percentile: float = 1.0
    high_percentile: float = 99.5
    max_density: float = 1.0
    gamma: float = 1.0
    grain: float = 0.0
    seed: int = 0


def stylize_density(rgb: np.ndarray, background: np.ndarray = LIGHT_TABLE,
                    absorption: np.ndarray = ABSORPTION, config: StyleConfig = StyleConfig()) -> np.ndarray:
    """(H, W, 3) float image in [0, 1] → (H, W) target sand density in [0, max_density]."""
    s = least_squares_density(rgb, background, absorption)
    lo, hi = np.percentile(s, [config.low_percentile, config.high_percentile])
    if hi - lo < 1e-6:
        return np.zeros_like(s)
    t = np.clip((s - lo) / (hi - lo), 0.0, 1.0) ** config.gamma
    if config.grain > 0:
        noise = np.random.default_rng(config.seed).standard_normal(t.shape).astype(np.float32)
        t = np.clip(t * (1.0 + config.grain * noise), 0.0, 1.0)
    return (t * config.max_density).astype(np.float32)


def stylize(rgb: np.ndarray, background: np.ndarray = LIGHT_TABLE, absorption: np.ndarray = ABSORPTION,
            config: StyleConfig = StyleConfig()) -> np.ndarray:
    """(H, W, 3) photograph → (H, W, 3) sand-painting target on the renderer's colour line."""
    return composite(stylize_density(rgb, background, absorption, config), background, absorption)


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luma of (H, W, 3) → (H, W)."""
    return rgb @ np.array([0.2126, 0.7152, 0.0722], dtype=rgb.dtype)
