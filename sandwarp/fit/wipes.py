"""Wipe strokes: where the fit seeds them and how many it gets (the wipe budget).

A wipe is a curve of Gaussian kernels like a deposit whose density is taken from the sand laid
before it, S = max(D − W, 0) (``sandwarp.splat``). It is worth a stroke where the target is
lighter than its neighbourhood inside a dark area: deposits alone can leave such a light mark
only by laying sand all around it with kernels finer than the mark, a wipe draws it into a
covered area as a sand artist's finger does.

Marks. With ``s`` the target's sand density under the renderer (least squares along the sand
colour, ``target_density``), the mark depth is the black top-hat of ``s``,

    m = closing_r(s) − s    (grey closing with a disc of radius r = ``wipe_mark_radius`` · σ0),

how much lighter a pixel is than the densest sand around it within r: positive in light dots,
lines and gaps narrower than 2r lying in sand, 0 on broad light areas (deposits just leave them
bare) and on dark marks. σ0 is the initial kernels' σ (``base_sigma``), so r is the reach of the
kernels the fit starts from: a gap they cannot leave. A pixel is a mark pixel where
m ≥ ``wipe_mark_depth`` · s_sat, with s_sat the density at which the first channel is black
(``target_density``), and where it lies inside sand: the mean density around it (a Gaussian
window of σ r/2) is at least ``INSIDE_SHARE`` of closing_r(s), so that covering the
neighbourhood and wiping the mark is the cheaper drawing (a light gap between two dark dots on
a light ground is no mark).

Budget. The mark pixels are covered by square cells of side ℓ, the length of an initial curve
(``init_spacing`` · σ0 · (points − 1)); every cell holding mark pixels is one wipe stroke's worth
of marks, and the automatic budget (``wipes=None``) is the number of such cells, at most
``wipe_max_fraction`` of the strokes: 0 on an image without light marks. The wipes come out of
the same stroke budget as the deposits (``strokes`` in all).

Seeds. One wipe per cell, most mark mass (Σ m) first: a straight curve through the cell's
m-weighted centroid along the principal axis of its mark pixels. The marks' extent along that
axis is a = √12 · its standard deviation and their width w = √(12 · the cross-axis variance + 1)
(a uniform band's); the kernels are σ_across = 0.4 w (at least 1.5 trickles, at most σ0) by
σ_along = 0.4 a (at least σ_across, at most σ0 and ``max_aspect`` σ_across), their centres
``init_spacing`` σ_along apart over a − w (one kernel on a dot, at most ``points``), and their
opacity such that the curve's own kernels remove the cell's mean mark depth (Σ m² / Σ m) at
its centre: where the deposits lay the sand around the mark, the wipe takes out what the mark
lacks. The kernels a wipe does not take (``points`` less its own) lengthen the deposits'
curves (``deposit_points``): a fit has as many strokes and kernels with wipes as without.
A requested budget larger than the cells makes the cells smaller (side halved, down to σ0) and
then takes the pixels of any positive depth.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import binary_dilation, gaussian_filter, grey_closing

from sandwarp.colour import least_squares_density
from sandwarp.fit.config import FitConfig
from sandwarp.fit.init import SeedRegion, base_sigma, straight_curves
from sandwarp.splat import CUTOFF_SIGMA
from sandwarp.stroke_geometry import offsets_from_counts

INSIDE_SHARE = 0.5  # a mark lies inside sand: the mean density around it is at least this share of the closing
MIN_CELL_SIGMAS = 1.0  # the smallest cell side, in σ0
MIN_WIPE_OPACITY, MAX_WIPE_OPACITY = 0.05, 0.9  # bounds of a seeded wipe's α
ACROSS_FROM_WIDTH = 0.4  # σ_across of a wipe kernel per px of the mark's width


@dataclass
class WipeMarks:
    """The target's light marks and the wipe strokes seeded on them, most mark mass first.

    Attributes:
        depth: (H, W) float32 mark depth m (density units).
        mask: (H, W) bool mark pixels.
        centres: (n, 2) float64 seed of each wipe curve (x, y) px.
        directions: (n,) float64 rad, the curve's direction.
        arcs: (n,) float64 px, the curve's length.
        widths: (n,) float64 px, the mark's width under it.
        depths: (n,) float64 mean mark depth of the cell, Σ m² / Σ m (density units).
        mass: (n,) float64 Σ m of the cell.
        budget: the number of wipes the fit takes (``len(centres)``).
        automatic: True when the budget is the automatic one.
    """

    depth: np.ndarray
    mask: np.ndarray
    centres: np.ndarray
    directions: np.ndarray
    arcs: np.ndarray
    widths: np.ndarray
    depths: np.ndarray
    mass: np.ndarray
    automatic: bool

    @property
    def budget(self) -> int:
        return len(self.centres)

    def summary(self) -> dict:
        """What fit.json records of the wipes."""
        return {"budget": self.budget, "automatic": self.automatic,
                "mark_pixels": int(self.mask.sum()), "mark_mass": float(self.depth[self.mask].sum())}


def target_density(target: np.ndarray, background: np.ndarray, absorption: np.ndarray,
                   additive: bool = False) -> tuple[np.ndarray, float]:
    """((H, W) float32 sand density that best explains the (H, W, 3) target, ≥ 0; s_sat).

    Subtractive: C = b − c·S, least squares along c, s_sat = min_c b_c / c_c (the first channel
    reaches 0 there). Additive (ablation SR, C = b·S): least squares along b, s_sat = 1 / max b.
    """
    b = np.asarray(background, dtype=np.float64)
    if additive:
        s = np.asarray(target, dtype=np.float64) @ b / (b @ b)
        sat = 1.0 / max(float(b.max()), 1e-6)
    else:
        c = np.asarray(absorption, dtype=np.float64)
        s = least_squares_density(target, b, c)
        sat = float(np.min(b / np.maximum(c, 1e-6)))
    return np.maximum(s, 0.0).astype(np.float32), sat


def _disc(radius: float) -> np.ndarray:
    r = max(1, int(np.ceil(radius)))
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    return x * x + y * y <= radius * radius


def mark_depth(density: np.ndarray, radius_px: float) -> tuple[np.ndarray, np.ndarray]:
    """((H, W) float32 black top-hat closing_r(s) − s of the (H, W) density, r = ``radius_px``;
    (H, W) bool, inside sand: the mean density around (Gaussian σ r/2) ≥ ``INSIDE_SHARE`` · closing)."""
    closed = grey_closing(density, footprint=_disc(radius_px), mode="nearest")
    inside = gaussian_filter(density, 0.5 * radius_px, mode="nearest") >= INSIDE_SHARE * closed
    return np.maximum(closed - density, 0.0).astype(np.float32), inside


def _cells(depth: np.ndarray, mask: np.ndarray, side: float) -> dict[str, np.ndarray]:
    """Moments of the mark pixels per square cell of ``side`` px: cells with any, by mass."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return {k: np.zeros((0, 2) if k == "centres" else 0) for k in ("centres", "directions", "arcs", "widths",
                                                                       "depths", "mass")}
    w = depth[ys, xs].astype(np.float64)
    x, y = xs + 0.5, ys + 0.5
    nx = int(np.ceil(depth.shape[1] / side))
    cell = (y // side).astype(np.int64) * nx + (x // side).astype(np.int64)
    ids, inv = np.unique(cell, return_inverse=True)
    acc = lambda v: np.bincount(inv, weights=v, minlength=len(ids))  # noqa: E731
    mass = acc(w)
    cx, cy = acc(w * x) / mass, acc(w * y) / mass
    sxx = acc(w * x * x) / mass - cx ** 2
    syy = acc(w * y * y) / mass - cy ** 2
    sxy = acc(w * x * y) / mass - cx * cy
    half = 0.5 * (sxx + syy)
    root = np.sqrt(np.maximum(0.25 * (sxx - syy) ** 2 + sxy ** 2, 0.0))
    major, minor = np.maximum(half + root, 0.0), np.maximum(half - root, 0.0)
    order = np.argsort(-mass, kind="stable")
    return {"centres": np.stack([cx, cy], axis=1)[order], "mass": mass[order],
            "directions": (0.5 * np.arctan2(2.0 * sxy, sxx - syy))[order],
            "arcs": np.sqrt(12.0 * major)[order], "widths": np.sqrt(12.0 * minor + 1.0)[order],
            "depths": (acc(w * w) / mass)[order]}


def find_marks(config: FitConfig, target: np.ndarray, background: np.ndarray, absorption: np.ndarray) -> WipeMarks:
    """The marks of the (H, W, 3) target and the wipe curves the fit seeds (module docstring)."""
    height, width = target.shape[:2]
    sigma0 = base_sigma(config, height, width)
    density, sat = target_density(target, background, absorption, config.additive)
    depth, inside = mark_depth(density, config.wipe_mark_radius * sigma0)
    depth *= inside
    mask = depth >= config.wipe_mark_depth * sat
    side = config.init_spacing * sigma0 * max(config.points - 1, 1)
    cells = _cells(depth, mask, side)
    automatic = config.wipes is None
    if automatic:
        want = min(len(cells["mass"]), int(config.wipe_max_fraction * config.strokes))
    else:
        want = int(config.wipes)
        while len(cells["mass"]) < want and side > MIN_CELL_SIGMAS * sigma0:
            side = max(0.5 * side, MIN_CELL_SIGMAS * sigma0)
            cells = _cells(depth, mask, side)
        if len(cells["mass"]) < want:  # fewer marks than wipes asked for: any lighter-than-around pixel
            mask = depth > 0
            cells = _cells(depth, mask, side)
    cells = {k: v[:want] for k, v in cells.items()}
    return WipeMarks(depth=depth, mask=mask, automatic=automatic, **cells)


def _own_overlap(lengths: np.ndarray, spacing_sigmas: float) -> np.ndarray:
    """(n,) Σ_k G of a straight curve's ``lengths`` kernels at its middle, neighbours
    ``spacing_sigmas`` σ apart along the axis (G the splat's profile, 1 at the centre)."""
    cut = CUTOFF_SIGMA ** 2
    floor = np.exp(-0.5 * cut)
    out = np.zeros(len(lengths))
    for i, k in enumerate(lengths):
        q = ((np.arange(k) - 0.5 * (k - 1)) * spacing_sigmas) ** 2
        out[i] = np.sum(np.where(q < cut, (np.exp(-0.5 * q) - floor) / (1 - floor), 0.0))
    return out


def wipe_curves(marks: WipeMarks, config: FitConfig, height: int, width: int) -> dict[str, np.ndarray]:
    """The initial wipe curves of ``marks``: means (P, 2) px, lengths (n,) points, phi (n,) rad,
    scales (n, 2) σ px (along the curve, across it), opacity (n,)."""
    n = marks.budget
    sigma0 = base_sigma(config, height, width)
    px_scale = max(height, width) / 512.0
    across = np.clip(ACROSS_FROM_WIDTH * marks.widths, 1.5 * config.trickle_px * px_scale, sigma0)
    along = np.clip(ACROSS_FROM_WIDTH * marks.arcs, across, np.minimum(sigma0, config.max_aspect * across))
    spacing = config.init_spacing * along
    span = np.maximum(marks.arcs - marks.widths, 0.0)  # the kernels' centres run along this much of the mark
    lengths = np.clip(np.floor(span / spacing) + 1, 1, max(config.points, 1)).astype(np.int64)
    means = [straight_curves(marks.centres[i:i + 1], marks.directions[i:i + 1],
                             np.array([spacing[i] * (lengths[i] - 1)]), int(lengths[i])).reshape(-1, 2)
             for i in range(n)]
    means = np.concatenate(means) if n else np.zeros((0, 2))
    np.clip(means, [0.0, 0.0], [width, height], out=means)
    opacity = np.clip(marks.depths / _own_overlap(lengths, config.init_spacing), MIN_WIPE_OPACITY, MAX_WIPE_OPACITY)
    return {"means": means, "lengths": lengths, "phi": marks.directions.copy(),
            "scales": np.stack([along, across], axis=1), "opacity": opacity}


def deposit_points(config: FitConfig, marks: WipeMarks, height: int, width: int) -> tuple[int, int]:
    """(points of every initial deposit curve, how many of them get one point more): the
    ``strokes × points`` kernels less the wipes' (``wipe_curves``), shared by the
    ``strokes − budget`` deposits, so a fit has as many strokes and kernels with wipes as
    without; ``(config.points, 0)`` without wipes."""
    if marks.budget == 0:
        return config.points, 0
    wipe_kernels = int(wipe_curves(marks, config, height, width)["lengths"].sum())
    return divmod(config.strokes * config.points - wipe_kernels, config.strokes - marks.budget)


def share_regions(regions: list[SeedRegion], count: int) -> list[SeedRegion]:
    """``regions`` with their counts scaled down to sum to ``count`` (largest remainders) where
    they sum to more: the deposits' share of a stroke budget that also holds wipes."""
    counts = np.array([r.count for r in regions], dtype=np.float64)
    if counts.sum() <= count:
        return regions
    scaled = counts * count / counts.sum()
    out = np.floor(scaled).astype(np.int64)
    out[np.argsort(-(scaled - out), kind="stable")[: count - int(out.sum())]] += 1
    return [replace(r, count=int(c)) for r, c in zip(regions, out)]


def add_wipes(init: dict[str, np.ndarray], marks: WipeMarks, config: FitConfig, height: int, width: int,
              region_map: np.ndarray) -> dict[str, np.ndarray]:
    """``init`` (``init_strokes``' arrays) followed by the wipe strokes of ``marks``, with
    ``kind`` (N,) int8 added (0 for the strokes of ``init``, 1 for the wipes). A wipe takes the
    plan region of its seed's pixel (``region_map`` (H, W) int32), never the background flag,
    the opacity of ``wipe_curves``, and a curve id after theirs; without curve guidance
    (ablation CG) every wipe kernel is its own one-point stroke."""
    n_before = len(init["opacity"])
    c = wipe_curves(marks, config, height, width)
    lengths, scales, opacity = c["lengths"], c["scales"], c["opacity"]
    col = np.clip(marks.centres[:, 0].astype(np.int64), 0, width - 1)
    row = np.clip(marks.centres[:, 1].astype(np.int64), 0, height - 1)
    region = region_map[row, col].astype(np.int32)
    curve = int(init["curve"].max(initial=-1)) + 1 + np.arange(marks.budget, dtype=np.int32)
    if not config.curve_guidance:
        scales, region, curve, opacity = (np.repeat(a, lengths, axis=0) for a in (scales, region, curve, opacity))
        lengths = np.ones(len(c["means"]), dtype=np.int64)
    n = len(lengths)
    offsets = np.concatenate([init["offsets"][:-1], init["offsets"][-1] + offsets_from_counts(lengths)])
    return {"means": np.concatenate([init["means"], c["means"]]).astype(np.float32),
            "angles": np.concatenate([init["angles"], np.repeat(c["phi"], c["lengths"])]).astype(np.float32),
            "scales": np.concatenate([init["scales"], scales]).astype(np.float32),
            "opacity": np.concatenate([init["opacity"], opacity]).astype(np.float32),
            "offsets": offsets.astype(np.int32),
            "background": np.concatenate([init["background"], np.zeros(n, dtype=bool)]),
            "region": np.concatenate([init["region"], region]).astype(np.int32),
            "curve": np.concatenate([init["curve"], curve]).astype(np.int32),
            "kind": np.concatenate([np.zeros(n_before, np.int8), np.ones(n, np.int8)])}


def near_marks(marks: WipeMarks, radius_px: float) -> np.ndarray:
    """(H, W) bool: within ``radius_px`` of a mark pixel (where reseeded wipes may go)."""
    return binary_dilation(marks.mask, structure=_disc(radius_px)) if marks.mask.any() else marks.mask.copy()
