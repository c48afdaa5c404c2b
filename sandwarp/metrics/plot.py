"""Drawing distance-to-final curves into a PNG with OpenCV (no plotting library needed)."""

from __future__ import annotations

import os

import cv2
import numpy as np

from sandwarp.images import save_png
from sandwarp.metrics.process import normalised_curve

COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40)]  # RGB
PLOT_SIZE = (480, 800)  # H, W px
_MARGIN = dict(left=80, right=30, top=50, bottom=60)


def draw_curves(curves: dict[str, np.ndarray], distance: str, title: str = "") -> np.ndarray:
    """(H, W, 3) uint8 RGB plot of normalised curves (τ, δ) of ``normalised_curve``: one line per
    entry of ``curves`` (label → (T,) distances), x = time t/(T−1), y = distance / its maximum."""
    h, w = PLOT_SIZE
    img = np.full((h, w, 3), 255, np.uint8)
    x0, x1 = _MARGIN["left"], w - _MARGIN["right"]
    y0, y1 = h - _MARGIN["bottom"], _MARGIN["top"]
    font = cv2.FONT_HERSHEY_SIMPLEX

    def to_px(tau, delta):
        return np.stack([x0 + tau * (x1 - x0), y0 + delta * (y1 - y0)], axis=-1)

    for v in np.linspace(0.0, 1.0, 5):
        gx, gy = to_px(np.array(v), np.array(v))
        cv2.line(img, (int(gx), y0), (int(gx), y1), (225, 225, 225), 1)
        cv2.line(img, (x0, int(gy)), (x1, int(gy)), (225, 225, 225), 1)
        cv2.putText(img, f"{v:.2f}", (int(gx) - 16, y0 + 20), font, 0.45, (60, 60, 60), 1, cv2.LINE_AA)
        cv2.putText(img, f"{v:.2f}", (x0 - 45, int(gy) + 5), font, 0.45, (60, 60, 60), 1, cv2.LINE_AA)
    cv2.rectangle(img, (x0, y1), (x1, y0), (0, 0, 0), 1)
    cv2.putText(img, "time (fraction of the process)", (x0 + (x1 - x0) // 2 - 120, h - 18), font, 0.5,
                (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"{distance} to final / max", (8, y1 - 12), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    if title:
        cv2.putText(img, title, (x0 + 150, 24), font, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    for k, (label, curve) in enumerate(curves.items()):
        colour = COLOURS[k % len(COLOURS)]
        pts = to_px(*normalised_curve(curve).T)
        cv2.polylines(img, [np.round(pts).astype(np.int32).reshape(-1, 1, 2)], False, colour, 2, cv2.LINE_AA)
        ly = y1 + 22 + 22 * k
        cv2.line(img, (x1 - 230, ly - 5), (x1 - 200, ly - 5), colour, 2, cv2.LINE_AA)
        cv2.putText(img, f"{label} (max {np.max(curve):.3g})", (x1 - 192, ly), font, 0.45, (0, 0, 0), 1,
                    cv2.LINE_AA)
    return img


def save_curve_plot(path: str | os.PathLike, curves: dict[str, np.ndarray], distance: str, title: str = "") -> None:
    """Write ``draw_curves`` as a PNG, atomically."""
    save_png(path, draw_curves(curves, distance, title).astype(np.float32) / 255.0)
