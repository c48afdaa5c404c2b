"""Spectral-residual saliency (Hou & Zhang, CVPR 2007) in numpy: no OpenCV contrib module needed."""

from __future__ import annotations

import cv2
import numpy as np

WORK_SIDE = 64  # the method works on a small square image (as OpenCV's StaticSaliencySpectralResidual)


def spectral_residual_saliency(grey: np.ndarray) -> np.ndarray:
    """(H, W) float32 saliency in [0, 1] of an (H, W) grey image.

    The log amplitude spectrum of the image at 64×64 minus its 3×3 local mean (the "spectral
    residual") is recombined with the phase; the squared magnitude of its inverse transform,
    smoothed with a Gaussian (σ = 2.5 work pixels), is resized back and normalised.
    """
    h, w = grey.shape
    small = cv2.resize(np.asarray(grey, np.float32), (WORK_SIDE, WORK_SIDE), interpolation=cv2.INTER_AREA)
    spectrum = np.fft.fft2(small.astype(np.float64))
    log_amplitude = np.log(np.abs(spectrum) + 1e-9)
    residual = log_amplitude - cv2.blur(log_amplitude, (3, 3), borderType=cv2.BORDER_REPLICATE)
    saliency = np.abs(np.fft.ifft2(np.exp(residual + 1j * np.angle(spectrum)))) ** 2
    saliency = cv2.GaussianBlur(saliency.astype(np.float32), (0, 0), 2.5)
    saliency = cv2.resize(saliency, (w, h), interpolation=cv2.INTER_LINEAR)
    span = float(saliency.max() - saliency.min())
    return ((saliency - saliency.min()) / span if span > 1e-12 else np.zeros((h, w))).astype(np.float32)
