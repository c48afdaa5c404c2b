"""GTC, granular texture quality: how far the generated image's grey-level co-occurrence
statistics (GLCM contrast and entropy, Haralick) are from the reference's.

Definition (all fixed; change them and scores are no longer comparable):

1. Grey image g = 0.2125 R + 0.7154 G + 0.0721 B (``skimage.color.rgb2gray``), g ∈ [0, 1].
2. Quantised to L = 32 levels: q = min(⌊32 g⌋, 31).
3. GLCM P_{d,θ} from ``skimage.feature.graycomatrix(q, distances=(1, 2, 4),
   angles=(0, π/4, π/2, 3π/4), levels=32, symmetric=True, normed=True)``: 12 matrices.
4. contrast = mean over the 12 of Σ_ij P_ij (i − j)²  (grey levels², in [0, 31²]);
   entropy  = mean over the 12 of −Σ_ij P_ij ln P_ij  (nats, in [0, ln 1024]),
   both from ``graycoprops``.
5. GTC(generated, reference) = ½ (|C_g − C_r| / max(C_g, C_r) + |E_g − E_r| / max(E_g, E_r)),
   each term 0 when both statistics are 0.

GTC ∈ [0, 1], lower is better: 0 when both images have the same contrast and entropy (e.g.
identical images), 1 when one of them is flat (a constant image has contrast 0 and entropy 0)
and the other is not. It looks only at the grey texture statistics, not at colour or layout.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from skimage.color import rgb2gray
from skimage.feature import graycomatrix, graycoprops

GLCM_LEVELS = 32
GLCM_DISTANCES = (1, 2, 4)
GLCM_ANGLES = (0.0, np.pi / 4, np.pi / 2, 3 * np.pi / 4)


class GlcmStats(NamedTuple):
    contrast: float  # grey levels², mean over distances and angles
    entropy: float   # nats, mean over distances and angles


def quantise_grey(image: np.ndarray, levels: int = GLCM_LEVELS) -> np.ndarray:
    """(H, W, 3) or (H, W) float image in [0, 1] → (H, W) uint8 grey levels in [0, levels)."""
    a = np.clip(np.asarray(image, dtype=np.float64), 0.0, 1.0)
    grey = rgb2gray(a) if a.ndim == 3 else a
    return np.minimum(np.floor(grey * levels), levels - 1).astype(np.uint8)


def glcm_stats(image: np.ndarray) -> GlcmStats:
    """GLCM contrast and entropy of an image (steps 1–4 of the module definition)."""
    q = quantise_grey(image)
    glcm = graycomatrix(q, distances=list(GLCM_DISTANCES), angles=list(GLCM_ANGLES),
                        levels=GLCM_LEVELS, symmetric=True, normed=True)
    return GlcmStats(float(graycoprops(glcm, "contrast").mean()), float(graycoprops(glcm, "entropy").mean()))


def _relative_difference(a: float, b: float) -> float:
    top = max(abs(a), abs(b))
    return 0.0 if top == 0.0 else abs(a - b) / top


def gtc(generated: np.ndarray, reference: np.ndarray) -> float:
    """Granular texture quality difference in [0, 1] (step 5 of the module definition); lower is better."""
    g, r = glcm_stats(generated), glcm_stats(reference)
    return 0.5 * (_relative_difference(g.contrast, r.contrast) + _relative_difference(g.entropy, r.entropy))
