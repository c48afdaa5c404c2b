"""Depth cues without a learned model: horizon, background bands and what stands out of them.

A sand artist lays the backdrop (sky, wall, large smooth areas) first, then the ground, then
the subjects. This module finds those layers from cues that need no trained network:

- **horizon**: the row where the per-row median colour and texture of the image change most
  (a two-segment fit of the row profiles, robust to a subject covering part of a row);
- **bands**: above the horizon the backdrop, below it the ground (no horizon: one band);
- **stationarity**: each band is modelled by the median, over a few rows, of its local colour
  and local texture (a background is the same statistics across its width); a pixel's
  *deviation* is how far its local statistics stand out of its band's model, in robust units;
- **figure/ground**: whatever stands out, is compact and is enclosed (it does not span the
  frame's width as a band does) is a subject candidate.

All functions work on a small (H, W, 3) float32 RGB image in [0, 1] (the planner's work size).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage
from skimage.color import rgb2lab

HORIZON_RANGE = (0.12, 0.92)  # the horizon is searched between these fractions of the height
HORIZON_MIN_GAIN = 0.45       # the break must explain this share of the row profiles' variance …
HORIZON_MIN_JUMP = 2.5        # … and step by this many robust units of the rows' own spread
BAND_SPAN = 0.85              # a component covering this share of the width is a band, not a figure
MIN_EXPLAINED = 0.7           # figures count only where the bands explain this share of the rest
FIGURE_THRESHOLD = 3.0        # robust units of deviation from the bands that make a figure
MIN_FIGURE_FRACTION = 0.01    # figures smaller than this share of the image are noise


@dataclass
class Bands:
    """The background bands of an image.

    Attributes:
        horizon: row of the horizon (first ground row), or None without one.
        features: (H, W, F) float32 local statistics (smoothed Lab, log local contrast).
        deviation: (H, W) float32, how far each pixel's statistics stand out of its band's
            model, in robust (MAD) units.
        figures: (H, W) bool, the components standing out of the bands (``_figures``).
    """

    horizon: int | None
    features: np.ndarray
    deviation: np.ndarray
    figures: np.ndarray

    @property
    def explained(self) -> float:
        """Share of the pixels outside the figures that the bands explain (deviation < 1.5)."""
        rest = ~self.figures
        return float(np.mean(self.deviation[rest] < 1.5)) if rest.any() else 0.0

    def ground(self, shape: tuple[int, int]) -> np.ndarray:
        """(H, W) bool rows at or below the horizon (all False without one)."""
        out = np.zeros(shape, bool)
        if self.horizon is not None:
            out[self.horizon:] = True
        return out


def local_features(rgb: np.ndarray, horizon: int | None = None) -> np.ndarray:
    """(H, W, 4) float32: Lab smoothed at σ = side/48 and the log local contrast of L (texture).

    With a ``horizon`` the smoothing stays inside each band (normalised convolution), so the
    statistics of the sky and the ground do not bleed into each other along the horizon.
    """
    h, w = rgb.shape[:2]
    sigma = max(h, w) / 48
    lab = rgb2lab(np.clip(rgb, 0, 1)).astype(np.float32)
    raw = np.dstack([lab, lab[..., :1] ** 2])
    masks = [np.ones((h, w), np.float32)] if horizon is None else \
        [(np.arange(h) < horizon)[:, None] * np.ones((1, w), np.float32),
         (np.arange(h) >= horizon)[:, None] * np.ones((1, w), np.float32)]
    moments = np.zeros_like(raw)
    for m in masks:
        weight = np.maximum(cv2.GaussianBlur(m, (0, 0), sigma), 1e-6)
        blurred = cv2.GaussianBlur(raw * m[..., None], (0, 0), sigma) / weight[..., None]
        moments += blurred * m[..., None]
    var = moments[..., 3] - moments[..., 0] ** 2
    contrast = np.log1p(np.sqrt(np.maximum(var, 0)))
    # texture counts like ~8 ΔE per unit of log contrast (a busy ground against a plain sky)
    return np.dstack([moments[..., :3], 8.0 * contrast]).astype(np.float32)


def _segment_cost(profile: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """cost[k] = weighted SSE of the best straight-line fit (in the row index) of rows 0..k."""
    n = len(profile)
    y = np.arange(n, dtype=np.float64)
    w = weights[:, None]
    sw, swy, swyy = np.cumsum(weights), np.cumsum(weights * y), np.cumsum(weights * y * y)
    sf, syf, sff = np.cumsum(w * profile, 0), np.cumsum(w * y[:, None] * profile, 0), np.cumsum(w * profile ** 2, 0)
    det = sw * swyy - swy ** 2
    det = np.where(np.abs(det) < 1e-9, np.inf, det)
    # least squares f ≈ a + b·y per feature; SSE = Σwf² − (a Σwf + b Σwyf)
    a = (swyy[:, None] * sf - swy[:, None] * syf) / det[:, None]
    b = (sw[:, None] * syf - swy[:, None] * sf) / det[:, None]
    sse = sff - (a * sf + b * syf)
    return np.maximum(sse, 0).sum(axis=1)


def _row_profile(features: np.ndarray, keep: np.ndarray | None) -> np.ndarray:
    """(H, F) per-row median of the features over the ``keep`` pixels (all without it); rows
    with nothing kept take the profile of the nearest row that has."""
    if keep is None:
        return np.median(features, axis=1).astype(np.float64)
    masked = np.where(keep[..., None], features, np.nan).astype(np.float64)
    rows = keep.any(axis=1)
    profile = np.zeros((features.shape[0], features.shape[2]))
    if not rows.any():
        return np.median(features, axis=1).astype(np.float64)
    profile[rows] = np.nanmedian(masked[rows], axis=1)
    known = np.flatnonzero(rows)
    nearest = known[np.clip(np.searchsorted(known, np.arange(len(rows))), 0, len(known) - 1)]
    profile[~rows] = profile[nearest[~rows]]
    return profile


def find_horizon(features: np.ndarray, keep: np.ndarray | None = None) -> int | None:
    """The horizon row of (H, W, F) ``features``, or None.

    Per-row medians (over the ``keep`` pixels: the background as far as it is known; robust
    to a subject covering less than half a row) are fitted by one straight line in the row
    index, and by two with a break at every candidate row; the best break is the horizon when
    it explains HORIZON_MIN_GAIN of the variance left by the one line and the profiles step
    across it by HORIZON_MIN_JUMP robust units.
    """
    h = features.shape[0]
    profile = _row_profile(features, keep)
    ones = np.ones(h)
    head = _segment_cost(profile, ones)
    tail = _segment_cost(profile[::-1], ones)[::-1]
    whole = head[-1]
    lo, hi = max(2, int(HORIZON_RANGE[0] * h)), min(h - 2, int(HORIZON_RANGE[1] * h))
    if hi - lo < 2 or whole <= 1e-9:
        return None
    split = head[lo - 1:hi - 1] + tail[lo:hi]  # rows < y above, rows ≥ y below
    k = int(np.argmin(split))
    y = lo + k
    gain = 1.0 - split[k] / whole
    band = max(2, h // 24)
    above = profile[max(0, y - band):y].mean(axis=0)
    below = profile[y:y + band].mean(axis=0)
    spread = np.median(np.abs(np.diff(profile, axis=0)), axis=0).sum() * band + 1.0
    jump = float(np.linalg.norm(above - below)) / spread
    return y if gain >= HORIZON_MIN_GAIN and jump >= HORIZON_MIN_JUMP else None


def band_deviation(features: np.ndarray, horizon: int | None, keep: np.ndarray | None = None) -> np.ndarray:
    """(H, W) float32: per pixel, the largest feature deviation from its band's model, in MAD units.

    The model of a row is the median of the band's features over rows within ±side/24 of it,
    over the ``keep`` pixels (the whole width without it), so sky gradients and the
    perspective of a ground are followed and a known figure does not model its background.
    """
    h, w, f = features.shape
    out = np.zeros((h, w), np.float32)
    reach = max(2, max(h, w) // 24)
    keep = np.ones((h, w), bool) if keep is None else keep
    bands = [(0, h)] if horizon is None else [(0, horizon), (horizon, h)]
    for top, bottom in bands:
        block, kept = features[top:bottom], keep[top:bottom]
        if kept.sum() < 0.1 * kept.size:
            kept = np.ones_like(kept)
        rows = bottom - top
        model = np.empty((rows, f), np.float32)
        for r in range(rows):
            a, b = max(0, r - reach), min(rows, r + reach + 1)
            sel = kept[a:b]
            model[r] = np.median(block[a:b][sel] if sel.any() else block[a:b].reshape(-1, f), axis=0)
        residual = np.abs(block - model[:, None, :])
        scale = np.median(residual[kept], axis=0) * 1.4826 + np.array([1.5, 1.5, 1.5, 1.0], np.float32)
        out[top:bottom] = (residual / scale).max(axis=2)
    return out


def _bands_from(features_of, start: np.ndarray | None) -> Bands:
    """Bands whose model leaves out ``start`` (a first guess of the figures, dilated); without one,
    the guess is the figures of a first model from whole rows."""
    if start is None:
        horizon = find_horizon(features_of(None))
        start = _figures(band_deviation(features_of(horizon), horizon))
    keep = ~cv2.dilate(start.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    horizon = find_horizon(features_of(None), keep)
    features = features_of(horizon)
    deviation = band_deviation(features, horizon, keep)
    return Bands(horizon, features, deviation, _figures(deviation))


def analyse_bands(rgb: np.ndarray) -> Bands:
    """Horizon and band deviation of an (H, W, 3) image (see the module docstring).

    Two starts: the model from whole rows (a figure narrower than half the frame does not
    move a row's median), and from the outer fifths of the width only (a wide figure in the
    middle of the frame does not either); each is refined by leaving out the figures it finds.
    The start whose bands explain more of the pixels outside its figures wins.
    """
    cache: dict = {}

    def features_of(horizon):
        if horizon not in cache:
            cache[horizon] = local_features(rgb, horizon)
        return cache[horizon]

    h, w = rgb.shape[:2]
    centre = np.zeros((h, w), bool)
    centre[:, w // 5: w - w // 5] = True
    best = None
    for start in (None, centre):
        bands = _bands_from(features_of, start)
        if best is None or bands.explained > best.explained + 0.02:
            best = bands
    return best


def spans_width(mask: np.ndarray, share: float = BAND_SPAN) -> bool:
    """Whether ``mask`` runs from the left to the right border and covers at least ``share`` of
    the image's columns (a band, not a figure)."""
    return bool(mask[:, 0].any() and mask[:, -1].any() and mask.any(axis=0).mean() >= share)


def is_ground_band(mask: np.ndarray) -> bool:
    """A component that runs across the frame's width and rests on its lower border with a flat top.

    Its top edge (first row per covered column) varies by less than 15 % of the image height,
    and it touches the bottom row along at least half the width.
    """
    h, _ = mask.shape
    if not spans_width(mask) or mask[-1].mean() < 0.5:
        return False
    cols = mask.any(axis=0)
    top = np.argmax(mask[:, cols], axis=0)
    return bool(np.std(top) < 0.15 * h)


def _figures(deviation: np.ndarray) -> np.ndarray:
    """Components of ``deviation > FIGURE_THRESHOLD`` of at least MIN_FIGURE_FRACTION of the image
    that do not span the width, holes filled."""
    stand_out = cv2.morphologyEx((deviation > FIGURE_THRESHOLD).astype(np.uint8), cv2.MORPH_CLOSE,
                                 np.ones((3, 3), np.uint8)).astype(bool)
    lab, n = ndimage.label(stand_out)
    out = np.zeros_like(stand_out)
    for c in range(1, n + 1):
        comp = lab == c
        if comp.sum() >= MIN_FIGURE_FRACTION * comp.size and not spans_width(comp):
            out |= comp
    return ndimage.binary_fill_holes(out)


def figure_mask(bands: Bands) -> np.ndarray:
    """(H, W) bool: the figures of ``bands``: pixels standing out of their band by more than
    FIGURE_THRESHOLD robust units, in components of at least MIN_FIGURE_FRACTION of the image
    that do not span the width as bands do, with their holes filled.

    Empty unless the band model explains (deviation < 1.5) at least MIN_EXPLAINED of the
    pixels outside the figures: in a busy photograph the bands are no model of the background
    and standing out of them means nothing.
    """
    if bands.figures.any() and bands.explained < MIN_EXPLAINED:
        return np.zeros_like(bands.figures)
    return bands.figures.copy()
