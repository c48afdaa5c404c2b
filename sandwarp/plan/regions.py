"""The classical planner (README, "Planning, order and the process video"): foreground/background,
then a handful of semantic regions.

Offline stand-in for the paper's Director/Planner/Segmenter agents:

1. a foreground score per SLIC superpixel from colour contrast to the image border (the
   border is mostly background), spectral-residual saliency (numpy FFT), sharpness
   (in-focus subjects) and a centre prior;
2. GrabCut seeded with that score gives the foreground; it is cleaned (holes filled, specks
   removed) and split into subjects (connected components); a foreground that differs from
   the rest neither in colour nor in texture is dropped (a featureless image has no subject);
3. background and large subjects are cut into a few regions by merging superpixels
   (colour + position, Ward-like agglomeration over a region graph);
4. detail regions are the edge-dense parts of the subjects (eyes, lettering, ...).

Layers: 0 background (method "fill"), 1 subject parts ("contour"), 2 details ("detail").
Drawing order: by layer, subjects one after another, top to bottom inside each.
The work is done at ``work_side`` px and the label map is resampled to the image size.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage
from skimage.color import rgb2lab
from skimage.filters import threshold_otsu
from skimage.segmentation import slic

from sandwarp.images import resize_long_side
from sandwarp.plan.depth import Bands, analyse_bands, figure_mask, is_ground_band
from sandwarp.plan.planfile import BACKGROUND_LAYERS, LAYER_NAMES, Plan, Region
from sandwarp.plan.saliency import spectral_residual_saliency

WORK_SIDE = 192
MIN_SUBJECT_FRACTION = 0.01   # foreground components below this share of the image are dropped
SPLIT_FRACTION = 0.12         # subjects above this share of the image are split into parts
PART_FRACTION = 0.10          # roughly one part per this share of the image
MIN_DETAIL_FRACTION = 0.004   # detail components below this share are ignored
MERGE_DELTA_E = 12.0          # superpixel groups closer than this (CIE Lab ΔE) always merge
MIN_SUBJECT_DELTA_E = 5.0     # a foreground this close in mean colour to the background …
MIN_SUBJECT_TEXTURE = 1.3     # … and not this much busier is no subject


def _normalise(a: np.ndarray) -> np.ndarray:
    span = float(np.ptp(a))
    return (a - a.min()) / span if span > 1e-12 else np.zeros_like(a)


def _segment_means(seg: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """(n, C) mean of (H, W, C) ``values`` over the labels 0..n−1 of ``seg``."""
    flat = seg.ravel()
    counts = np.maximum(np.bincount(flat, minlength=n), 1).astype(np.float64)
    v = values.reshape(flat.shape[0], -1)
    return np.stack([np.bincount(flat, v[:, c], n) / counts for c in range(v.shape[1])], axis=1)


def foreground_score(rgb: np.ndarray, n_segments: int = 200) -> np.ndarray:
    """(H, W) float in [0, 1]: how likely each pixel belongs to a subject.

    Per SLIC superpixel: 0.45 × Lab contrast to the closest quarter of border superpixels,
    0.15 × spectral-residual saliency, 0.2 × centre prior (σ = 0.25 of the image), 0.2 ×
    sharpness (local |Laplacian|).  Only the blurrier half of the border superpixels stands for
    the background (an in-focus border is often the subject running off the frame).
    """
    h, w = rgb.shape[:2]
    bgr = (np.clip(rgb[..., ::-1], 0, 1) * 255).astype(np.uint8).copy()
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float32) / 255.0
    saliency = cv2.GaussianBlur(spectral_residual_saliency(grey), (0, 0), max(h, w) / 50)
    sharp = np.abs(cv2.Laplacian(cv2.GaussianBlur(grey, (0, 0), 1.0), cv2.CV_32F))
    sharp = cv2.GaussianBlur(sharp, (0, 0), max(h, w) / 40)
    seg = slic(rgb, n_segments=n_segments, compactness=10, start_label=0, channel_axis=-1)
    n = int(seg.max()) + 1
    ys, xs = np.mgrid[0:h, 0:w]
    feats = _segment_means(seg, np.dstack([rgb2lab(rgb), saliency, sharp, xs / w, ys / h]), n)
    lab, sal, foc, cx, cy = feats[:, :3], feats[:, 3], feats[:, 4], feats[:, 5], feats[:, 6]
    border = np.unique(np.concatenate([seg[0], seg[-1], seg[:, 0], seg[:, -1]]))
    border = border[foc[border] <= np.median(foc[border])]
    dist = np.linalg.norm(lab[:, None, :] - lab[None, border, :], axis=2)
    k = max(1, len(border) // 4)
    contrast = np.sort(dist, axis=1)[:, :k].mean(axis=1)
    centre = np.exp(-((cx - 0.5) ** 2 + (cy - 0.5) ** 2) / (2 * 0.25 ** 2))
    score = 0.45 * _normalise(contrast) + 0.15 * _normalise(sal) + 0.2 * centre + 0.2 * _normalise(foc)
    return _normalise(score)[seg].astype(np.float32)


def _clean(mask: np.ndarray, min_fraction: float) -> np.ndarray:
    """Open/close, fill holes, drop components smaller than ``min_fraction`` of the image."""
    side = max(mask.shape)
    k = np.ones((max(3, side // 64),) * 2, np.uint8)
    m = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, k)
    m = cv2.morphologyEx(m, cv2.MORPH_OPEN, k).astype(bool)
    m = ndimage.binary_fill_holes(m)
    lab, n = ndimage.label(m)
    if n == 0:
        return m
    sizes = np.bincount(lab.ravel())[1:]
    keep = np.flatnonzero(sizes >= min_fraction * mask.size) + 1
    return np.isin(lab, keep)


def segment_foreground(rgb: np.ndarray, bands: Bands | None = None, grabcut_iterations: int = 5) -> np.ndarray:
    """(H, W) bool foreground: GrabCut seeded by the depth cues, else by ``foreground_score``.

    With ``bands`` whose figure cue finds figures (what stands out of the backdrop and ground
    bands, see ``depth``), those seed GrabCut as probable foreground, and pixels their band
    explains well (deviation < 1) are sure background. Otherwise the seed is the score above
    the midpoint of Otsu's threshold and the median, with sure background on a 3 % border
    ring where the score is below half that. GrabCut's result is kept when its area is within
    0.35–3× the seed's, else the seed is used. Components that are ground bands (across the
    frame's width, resting on its lower border) are no foreground.
    """
    score = foreground_score(rgb)
    figure = figure_mask(bands) if bands is not None else np.zeros(score.shape, bool)
    gc = np.full(score.shape, cv2.GC_PR_BGD, np.uint8)
    if figure.any():
        seed = figure
        gc[(bands.deviation < 1.0) & ~cv2.dilate(figure.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)] \
            = cv2.GC_BGD
    else:
        thr = 0.5 * (float(threshold_otsu(score)) + float(np.median(score)))
        seed = score > thr
        b = max(2, round(0.03 * max(score.shape)))
        ring = np.zeros(score.shape, bool)
        ring[:b], ring[-b:], ring[:, :b], ring[:, -b:] = True, True, True, True
        gc[ring & (score < 0.5 * thr)] = cv2.GC_BGD
    gc[seed] = cv2.GC_PR_FGD
    fg = seed
    if seed.any() and not seed.all():
        bgr = (np.clip(rgb[..., ::-1], 0, 1) * 255).astype(np.uint8).copy()
        bg_model, fg_model = np.zeros((1, 65)), np.zeros((1, 65))
        cv2.setRNGSeed(0)  # GrabCut's k-means starts from OpenCV's global RNG: plan the same image alike
        cv2.grabCut(bgr, gc, None, bg_model, fg_model, grabcut_iterations, cv2.GC_INIT_WITH_MASK)
        cut = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
        if 0.35 < cut.sum() / seed.sum() < 3.0:
            fg = cut
    fg = _clean(fg, MIN_SUBJECT_FRACTION)
    comps, n = ndimage.label(fg)
    for c in range(1, n + 1):
        if is_ground_band(comps == c):
            fg[comps == c] = False
    return fg


def merge_superpixels(rgb: np.ndarray, mask: np.ndarray, target: int, n_segments: int,
                      position_weight: float, merge_similar: bool = True) -> np.ndarray:
    """Cut ``mask`` into at most ``target`` groups of similar colour and place.

    SLIC superpixels inside the mask are merged greedily, cheapest pair first, with the Ward
    cost n_a n_b / (n_a + n_b) · ‖f_a − f_b‖² over features f = (Lab, position ×
    ``position_weight`` ΔE per image diagonal); pairs that do not touch cost 4× more.  With
    ``merge_similar``, merging goes on below ``target`` while touching groups differ by less
    than MERGE_DELTA_E (so a plain background stays one region).

    Returns:
        (H, W) int32 group index 0..G−1 inside the mask, −1 outside.
    """
    h, w = mask.shape
    out = np.full((h, w), -1, np.int32)
    if not mask.any():
        return out
    seg = slic(rgb, n_segments=n_segments, compactness=10, start_label=1, mask=mask, channel_axis=-1)
    seg = np.where(mask, seg, 0)
    ids = np.unique(seg[seg > 0])
    remap = np.zeros(int(seg.max()) + 1, np.int64)
    remap[ids] = np.arange(len(ids))
    n = len(ids)
    if n == 0:
        out[mask] = 0
        return out
    local = np.where(seg > 0, remap[seg], -1)
    ys, xs = np.mgrid[0:h, 0:w]
    diag = float(np.hypot(h, w))
    vals = np.dstack([rgb2lab(rgb), xs * position_weight / diag, ys * position_weight / diag])
    inside = local >= 0
    size = np.bincount(local[inside], minlength=n).astype(np.float64)
    feat = np.stack([np.bincount(local[inside], vals[..., c][inside], n) for c in range(5)], 1) / size[:, None]
    touch = np.zeros((n, n), bool)
    for a, b in ((local[:, :-1], local[:, 1:]), (local[:-1, :], local[1:, :])):
        pair = (a != b) & (a >= 0) & (b >= 0)
        touch[a[pair], b[pair]] = True
    touch |= touch.T
    group = np.arange(n)
    alive = np.ones(n, bool)
    while alive.sum() > 1:
        idx = np.flatnonzero(alive)
        f, s = feat[idx], size[idx]
        d2 = ((f[:, None, :] - f[None, :, :]) ** 2).sum(-1)
        cost = (s[:, None] * s[None, :] / (s[:, None] + s[None, :])) * d2
        t = touch[np.ix_(idx, idx)]
        cost = np.where(t, cost, 4.0 * cost)
        np.fill_diagonal(cost, np.inf)
        if len(idx) <= target:
            if not merge_similar:
                break
            colour = np.sqrt(((f[:, None, :3] - f[None, :, :3]) ** 2).sum(-1))
            cost = np.where(t & (colour < MERGE_DELTA_E), cost, np.inf)
            if not np.isfinite(cost).any():
                break
        i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
        a, b = idx[i], idx[j]
        feat[a] = (feat[a] * size[a] + feat[b] * size[b]) / (size[a] + size[b])
        size[a] += size[b]
        touch[a] |= touch[b]
        touch[:, a] |= touch[:, b]
        touch[a, a] = False
        alive[b] = False
        group[group == b] = a
    final = np.unique(group)
    relabel = np.zeros(n, np.int32)
    relabel[final] = np.arange(len(final))
    out[inside] = relabel[group[local[inside]]]
    # pixels of the mask SLIC left unlabelled join their nearest group
    missing = mask & (out < 0)
    if missing.any():
        _, (iy, ix) = ndimage.distance_transform_edt(out < 0, return_indices=True)
        out[missing] = out[iy[missing], ix[missing]]
    return out


def detail_mask(rgb: np.ndarray, foreground: np.ndarray, max_details: int) -> np.ndarray:
    """(H, W) int32: up to ``max_details`` edge-dense blobs inside the foreground (0..D−1), −1 elsewhere."""
    out = np.full(foreground.shape, -1, np.int32)
    if max_details < 1 or foreground.sum() < 50:
        return out
    grey = (cv2.cvtColor(np.clip(rgb, 0, 1).astype(np.float32), cv2.COLOR_RGB2GRAY) * 255).astype(np.uint8)
    edges = cv2.Canny(cv2.GaussianBlur(grey, (3, 3), 0), 60, 150).astype(np.float32) / 255.0
    k = max(3, max(grey.shape) // 24)
    density = cv2.blur(edges, (k, k))
    core = cv2.erode(foreground.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    vals = density[core]
    if vals.size == 0 or vals.max() <= 0:
        return out
    thr = max(float(np.quantile(vals, 0.85)), 1.5 * float(vals.mean()))
    blobs = _clean(core & (density > thr), MIN_DETAIL_FRACTION) & core
    lab, n = ndimage.label(blobs)
    if n == 0:
        return out
    sizes = np.bincount(lab.ravel())[1:]
    for rank, comp in enumerate(np.argsort(-sizes)[:max_details]):
        out[lab == comp + 1] = rank
    return out


def distinct_from_background(rgb: np.ndarray, fg: np.ndarray) -> bool:
    """Whether the foreground differs from the rest in colour (mean Lab ΔE ≥ MIN_SUBJECT_DELTA_E)
    or in texture (mean gradient ≥ MIN_SUBJECT_TEXTURE × the background's); otherwise the
    "subject" is only the centre prior of a featureless image."""
    if fg.all():
        return True
    lab = rgb2lab(rgb)
    delta = float(np.linalg.norm(lab[fg].mean(axis=0) - lab[~fg].mean(axis=0)))
    grey = cv2.cvtColor(np.clip(rgb, 0, 1).astype(np.float32), cv2.COLOR_RGB2GRAY)
    grad = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1))
    texture = float(grad[fg].mean()) / max(float(grad[~fg].mean()), 1e-6)
    return delta >= MIN_SUBJECT_DELTA_E or texture >= MIN_SUBJECT_TEXTURE


def _position_word(cy: float, cx: float) -> str:
    vertical = "top" if cy < 1 / 3 else "bottom" if cy > 2 / 3 else "middle"
    horizontal = "left" if cx < 1 / 3 else "right" if cx > 2 / 3 else ""
    return f"{vertical} {horizontal}".strip()


def _background_groups(rgb: np.ndarray, background: np.ndarray, bands: Bands,
                       max_background: int) -> list[tuple[np.ndarray, str]]:
    """The background cut into a few groups, each named ``backdrop`` or ``ground``.

    With a horizon, the part above it is the backdrop and the part below it the ground, each
    merged into its own groups; without one, a group that is a ground band (across the width,
    on the lower border, flat-topped) and not the whole background is ground, the rest backdrop.
    """
    h, w = background.shape
    if bands.horizon is not None:
        below = bands.ground((h, w))
        parts = [(background & ~below, "backdrop"), (background & below, "ground")]
    else:
        parts = [(background, None)]
    groups = []
    for mask, name in parts:
        if not mask.any():
            continue
        share = max(1, round(max_background * mask.sum() / max(background.sum(), 1)))
        labels = merge_superpixels(rgb, mask, share, n_segments=120, position_weight=60.0)
        for g in range(int(labels.max()) + 1):
            gm = labels == g
            if not gm.any():
                continue
            kind = name or ("ground" if is_ground_band(gm) and gm.sum() < 0.9 * background.sum() else "backdrop")
            groups.append((gm, kind))
    return groups


def _part_of(detail: np.ndarray, parts: list[np.ndarray]) -> int:
    """Index of the part a detail blob belongs to: the one holding most of it, or bordering it most."""
    grown = cv2.dilate(detail.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    return int(np.argmax([(grown & p).sum() for p in parts]))


def decompose(image: np.ndarray, max_background: int = 3, max_subjects: int = 3, max_parts: int = 4,
              max_details: int = 3, work_side: int = WORK_SIDE) -> Plan:
    """The unreviewed classical plan of an (H, W, 3) float [0, 1] image (see the module docstring).

    Layers, drawn in this order: 0 backdrop (top to bottom), 1 ground, then every subject from
    the farthest (its base highest in the frame) to the nearest, each as its parts (layer 2,
    top to bottom) with each part's details (layer 3) right after that part.

    Returns a Plan at the image's size whose regions partition it.
    """
    height, width = image.shape[:2]
    rgb = np.asarray(image, dtype=np.float32)
    if max(height, width) > work_side:
        rgb = resize_long_side(rgb, work_side)
    h, w = rgb.shape[:2]
    bands = analyse_bands(rgb)
    fg = segment_foreground(rgb, bands)
    comps, n_comp = ndimage.label(fg)
    sizes = np.bincount(comps.ravel())[1:] if n_comp else np.zeros(0)
    subjects = [int(c) + 1 for c in np.argsort(-sizes)[:max_subjects]]
    fg = np.isin(comps, subjects)
    if fg.any() and not distinct_from_background(rgb, fg):
        fg[:] = False
        subjects = []

    labels = np.full((h, w), -1, np.int32)
    specs = []  # (label, layer name, method) per region index, in drawing order

    def add(mask: np.ndarray, label: str, layer_name: str, method: str) -> None:
        labels[mask & (labels < 0)] = len(specs)
        specs.append((label, layer_name, method))

    groups = _background_groups(rgb, ~fg, bands, max_background)
    for kind in BACKGROUND_LAYERS:  # backdrop, then ground; each top to bottom
        mine = sorted((m for m, k in groups if k == kind), key=lambda m: np.nonzero(m)[0].mean())
        for m in mine:
            add(m, kind, kind, "fill")

    details = detail_mask(rgb, fg, max_details)
    base = {c: np.nonzero(comps == c)[0].max() for c in subjects}
    for s_rank, comp in enumerate(sorted(subjects, key=lambda c: base[c])):
        body = comps == comp
        sub = body & (details < 0)
        if not sub.any():
            continue
        name = "subject" if len(subjects) == 1 else f"subject {s_rank + 1}"
        share = sub.sum() / sub.size
        parts = [sub]
        if share >= SPLIT_FRACTION and max_parts > 1:
            target = int(np.clip(round(share / PART_FRACTION), 2, max_parts))
            cut = merge_superpixels(rgb, sub, target, n_segments=60, position_weight=150.0, merge_similar=False)
            parts = sorted((cut == p for p in range(int(cut.max()) + 1) if (cut == p).any()),
                           key=lambda m: np.nonzero(m)[0].mean())
        blobs = [details == d for d in range(int(details.max()) + 1) if ((details == d) & body).any()]
        owner = [_part_of(b, parts) for b in blobs]
        ys, xs = np.nonzero(sub)
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        for p, pm in enumerate(parts):
            py, px = np.nonzero(pm)
            word = _position_word((py.mean() - y0) / (y1 - y0), (px.mean() - x0) / (x1 - x0))
            add(pm, f"{name} ({word})" if len(parts) > 1 else name, "subject", "contour")
            for b, blob in enumerate(blobs):
                if owner[b] == p:
                    dy, dx = np.nonzero(blob)
                    add(blob, f"detail ({_position_word(dy.mean() / h, dx.mean() / w)})", "detail", "detail")

    full = _resample_labels(labels, len(specs), height, width)
    regions, counts = [], {}
    for i, (label, layer_name, method) in enumerate(specs):
        mask = full == i
        if not mask.any():
            continue
        counts[label] = counts.get(label, 0) + 1
        numbered = label if sum(s[0] == label for s in specs) == 1 else f"{label} {counts[label]}"
        regions.append(Region(id=i, label=numbered, layer=LAYER_NAMES.index(layer_name), order=len(regions),
                              method=method, mask=mask, layer_name=layer_name))
    kinds = [s[1] for s in specs]
    horizon = f"horizon at {bands.horizon / h:.0%} of the height" if bands.horizon is not None else "no horizon"
    found = (f"foreground {fg.mean():.0%} of the image in {len(subjects)} subject(s)" if subjects
             else "no distinct subject found")
    notes = [f"planner: {found}; {horizon}; " + ", ".join(f"{kinds.count(k)} {k}" for k in LAYER_NAMES)
             + " region(s)"]
    return Plan(height=height, width=width, regions=regions, notes=notes,
                meta={"planner": "classical-depth", "work_size": [h, w], "horizon_row":
                      None if bands.horizon is None else round(bands.horizon * height / h)})


def _resample_labels(labels: np.ndarray, n: int, height: int, width: int) -> np.ndarray:
    """(h, w) int labels 0..n−1 → (height, width) by smooth per-label resampling and argmax."""
    if labels.shape == (height, width):
        return labels
    best = np.full((height, width), -np.inf, np.float32)
    out = np.zeros((height, width), np.int32)
    for i in range(n):
        soft = cv2.resize((labels == i).astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR)
        better = soft > best
        out[better] = i
        best[better] = soft[better]
    return out
