"""How a sand artist's drawing order looks, in numbers: back before front, coarse
before fine, broad sweeps in the background.

Every function takes a ``sandwarp.strokes.Strokes`` (N strokes, P kernels; ``means`` (P, 2) x, y
in px, ``scales`` (N, 2) σ in px, ``order`` (N,) drawing rank, 0 first). A kernel centre (x, y)
lies in pixel (⌊y⌋, ⌊x⌋) of a mask; a mask of another size with the same aspect is matched by
scaling the centres.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import spearmanr

from sandwarp.strokes import DEPOSIT, Strokes

SUBJECT_SHARE = 0.5     # a stroke with more than this share of its centres in the subject is a subject stroke
BACKGROUND_SHARE = 0.1  # … with less than this share, a background stroke


def stroke_in_mask(strokes: Strokes, mask: np.ndarray) -> np.ndarray:
    """(N,) float in [0, 1]: share of each stroke's kernel centres inside the (H, W) bool ``mask``.

    Centres off the canvas count as outside.
    """
    mask = np.asarray(mask, bool)
    h, w = mask.shape
    ix = np.floor(strokes.means[:, 0].astype(np.float64) * w / strokes.width).astype(np.int64)
    iy = np.floor(strokes.means[:, 1].astype(np.float64) * h / strokes.height).astype(np.int64)
    on = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    inside = np.zeros(strokes.n_kernels)
    inside[on] = mask[iy[on], ix[on]]
    return strokes.per_stroke(inside) / strokes.counts


def background_first_fraction(strokes: Strokes, subject_mask: np.ndarray) -> float:
    """Share of (background deposit, subject deposit) pairs in which the background one is drawn first.

    A subject stroke has more than 50 % of its kernel centres in ``subject_mask`` ((H, W) bool),
    a background stroke less than 10 %; strokes in between are not counted, nor are wipes (they
    take sand away after the sand they cut into, ``order.py``: back to front is the order sand
    is laid in). Counted by ranks in O(N log N). 1.0 when there is no such pair.
    """
    share = stroke_in_mask(strokes, subject_mask)
    laid = strokes.kind == DEPOSIT
    subject = np.sort(strokes.order[laid & (share > SUBJECT_SHARE)])
    background = strokes.order[laid & (share < BACKGROUND_SHARE)]
    pairs = len(subject) * len(background)
    if pairs == 0:
        return 1.0
    later_subjects = len(subject) - np.searchsorted(subject, background, side="right")
    return float(later_subjects.sum() / pairs)


def fineness(strokes: Strokes) -> np.ndarray:
    """(N,) 1/√(σ_x σ_y), 1/px: larger is finer."""
    return 1.0 / strokes.sizes


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    if len(a) < 2 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    return float(spearmanr(a, b).statistic)


def coarse_to_fine_correlation(strokes: Strokes, groups: np.ndarray | None = None) -> float:
    """Spearman rank correlation of drawing rank and fineness; > 0: coarse strokes come first.

    With ``groups`` ((N,) ids, e.g. ``strokes.region`` or ``strokes.layer``): the mean of the
    correlations inside each group, weighted by the group's stroke count, so that the order of
    the groups themselves does not count. NaN when undefined (fewer than two strokes, all of
    one size; with groups: no group of at least three strokes of differing sizes).
    """
    fine = fineness(strokes)
    if groups is None:
        return _spearman(strokes.order, fine)
    groups = np.asarray(groups)
    values, weights = [], []
    for g in np.unique(groups):
        idx = np.flatnonzero(groups == g)
        rho = _spearman(strokes.order[idx], fine[idx]) if len(idx) >= 3 else float("nan")
        if np.isfinite(rho):
            values.append(rho)
            weights.append(len(idx))
    return float(np.average(values, weights=weights)) if values else float("nan")


def arc_lengths(strokes: Strokes) -> np.ndarray:
    """(N,) length of each stroke's polyline through its kernel centres, px (0 for one kernel;
    ``StrokeGeometry.arc_lengths``)."""
    return strokes.arc_lengths


def _selected(strokes: Strokes, mask: np.ndarray | None) -> np.ndarray:
    if mask is None:
        return np.ones(strokes.n_strokes, bool)
    return stroke_in_mask(strokes, mask) > SUBJECT_SHARE


def _share(flags: np.ndarray) -> float:
    return float(flags.mean()) if len(flags) else float("nan")


def sweep_fraction(strokes: Strokes, mask: np.ndarray | None = None) -> float:
    """Share of strokes that are sweeps: extent along the curve ≥ 3 × width.

    Extent = polyline arc length + 2 σ_long, width = 2 σ_short (px, σ_long/σ_short the larger/
    smaller of the stroke's two σ). With ``mask`` ((H, W) bool) only strokes with more than half
    their kernel centres inside it count. NaN when no stroke counts.
    """
    s = strokes.scales.astype(np.float64)
    extent = strokes.arc_lengths + 2 * s.max(axis=1)
    sweeps = extent >= 3 * 2 * s.min(axis=1)
    return _share(sweeps[_selected(strokes, mask)])


def needle_fraction(strokes: Strokes, max_aspect: float = 4.0) -> float:
    """Share of strokes whose kernels are needles: σ_long / σ_short > ``max_aspect``. NaN without strokes."""
    s = strokes.scales.astype(np.float64)
    return _share(s.max(axis=1) > max_aspect * s.min(axis=1))


def trickle_fraction(strokes: Strokes, floor_px: float) -> float:
    """Share of strokes whose kernels are narrower than a floor: σ_short < ``floor_px`` (px).
    NaN without strokes."""
    return _share(strokes.scales.min(axis=1) < floor_px)


def order_report(strokes: Strokes, subject_mask: np.ndarray) -> dict:
    """The figures the scene benchmark prints for one fit against its known (H, W) bool subject mask.

    Keys: background_first, coarse_to_fine (whole order), coarse_to_fine_in_region (per plan
    region), sweep_outside_subject (sweep fraction of strokes mostly outside the subject),
    needles, trickles (σ_short under 1 px).
    """
    return {"background_first": background_first_fraction(strokes, subject_mask),
            "coarse_to_fine": coarse_to_fine_correlation(strokes),
            "coarse_to_fine_in_region": coarse_to_fine_correlation(strokes, strokes.region),
            "sweep_outside_subject": sweep_fraction(strokes, ~np.asarray(subject_mask, bool)),
            "needles": needle_fraction(strokes),
            "trickles": trickle_fraction(strokes, 1.0)}
