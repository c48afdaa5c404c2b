"""Evaluation metrics (METHOD.md §8): PSNR, SSIM, GTC, DDC, LPIPS, FID.

* ``image``: ``psnr``, ``ssim`` (scikit-image, documented settings).
* ``texture``: ``gtc``, granular texture quality from GLCM contrast and entropy.
* ``process``: ``distance_curve`` (per-frame distance to the last frame), ``ddc``.
* ``perceptual``: ``load_lpips``/``LPIPS`` and ``load_inception``/``InceptionFeatures``, ``fid``,
  ``patch_fid`` (network code in plain torch, user-given weights).
* ``order_quality``: how artist-like a drawing order is on scenes with known subject masks
  (background first, coarse to fine, sweeps, needles).
* ``evaluate``: ``score_image`` (one image vs its target) and ``evaluate_process``, everything
  ``sandwarp evaluate`` reports.
"""

from sandwarp.metrics.evaluate import Evaluation, evaluate_process, match_target, score_image
from sandwarp.metrics.image import psnr, ssim
from sandwarp.metrics.perceptual import LPIPS, InceptionFeatures, fid, load_inception, load_lpips, patch_fid
from sandwarp.metrics.process import WEIGHT_FREE_DISTANCE, ddc, distance_curve, dtw, normalised_curve, one_minus_ssim
from sandwarp.metrics.texture import glcm_stats, gtc

__all__ = [
    "Evaluation", "InceptionFeatures", "LPIPS", "WEIGHT_FREE_DISTANCE", "ddc", "distance_curve", "dtw",
    "evaluate_process", "fid", "glcm_stats", "gtc", "load_inception", "load_lpips", "match_target",
    "normalised_curve", "one_minus_ssim", "patch_fid", "psnr", "score_image", "ssim",
]
