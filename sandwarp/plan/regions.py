"""The classical planner (METHOD §2): foreground/background, then a handful of semantic regions.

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
from sandwarp.plan.planfile import Plan, Region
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


def segment_foreground(rgb: np.ndarray, grabcut_iterations: int = 5) -> np.ndarray:
    """(H, W) bool foreground: GrabCut seeded by ``foreground_score``.

    Seeds: probable foreground above the midpoint of Otsu's threshold and the median score;
    sure background on a 3 % border ring where the score is below half that. GrabCut's result
    is kept when its area is within 0.35–3× the seed's, else the seed is used.
    """
    score = foreground_score(rgb)
    thr = 0.5 * (float(threshold_otsu(score)) + float(np.median(score)))
    seed = score > thr
    gc = np.full(score.shape, cv2.GC_PR_BGD, np.uint8)
    gc[seed] = cv2.GC_PR_FGD
    b = max(2, round(0.03 * max(score.shape)))
    ring = np.zeros(score.shape, bool)
    ring[:b], ring[-b:], ring[:, :b], ring[:, -b:] = True, True, True, True
    gc[ring & (score < 0.5 * thr)] = cv2.GC_BGD
    fg = seed
    if seed.any() and not seed.all():
        bgr = (np.clip(rgb[..., ::-1], 0, 1) * 255).astype(np.uint8).copy()
        bg_model, fg_model = np.zeros((1, 65)), np.zeros((1, 65))
        cv2.grabCut(bgr, gc, None, bg_model, fg_model, grabcut_iterations, cv2.GC_INIT_WITH_MASK)
        cut = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
        if 0.35 < cut.sum() / seed.sum() < 3.0:
            fg = cut
    return _clean(fg, MIN_SUBJECT_FRACTION)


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


def decompose(image: np.ndarray, max_background: int = 3, max_subjects: int = 3, max_parts: int = 4,
              max_details: int = 3, work_side: int = WORK_SIDE) -> Plan:
    """The unreviewed classical plan of an (H, W, 3) float [0, 1] image (see the module docstring).

    Returns a Plan at the image's size whose regions partition it.
    """
    height, width = image.shape[:2]
    rgb = np.asarray(image, dtype=np.float32)
    if max(height, width) > work_side:
        rgb = resize_long_side(rgb, work_side)
    h, w = rgb.shape[:2]
    fg = segment_foreground(rgb)
    comps, n_comp = ndimage.label(fg)
    sizes = np.bincount(comps.ravel())[1:] if n_comp else np.zeros(0)
    subjects = [int(c) + 1 for c in np.argsort(-sizes)[:max_subjects]]
    fg = np.isin(comps, subjects)
    if fg.any() and not distinct_from_background(rgb, fg):
        fg[:] = False
        subjects = []

    labels = np.full((h, w), -1, np.int32)
    specs = []  # (layer, group, cy, cx, label, method) per region index

    def add(mask: np.ndarray, layer: int, group: int, label: str, method: str) -> None:
        ys, xs = np.nonzero(mask)
        labels[mask] = len(specs)
        specs.append((layer, group, float(ys.mean()) / h, float(xs.mean()) / w, label, method))

    bg_groups = merge_superpixels(rgb, ~fg, max_background, n_segments=120, position_weight=60.0)
    n_bg = int(bg_groups.max()) + 1
    for g in range(n_bg):
        add(bg_groups == g, 0, 0, "background", "fill")

    details = detail_mask(rgb, fg, max_details)
    for s_rank, comp in enumerate(subjects):
        sub = (comps == comp) & (details < 0)
        if not sub.any():
            continue
        name = "subject" if len(subjects) == 1 else f"subject {s_rank + 1}"
        share = sub.sum() / sub.size
        if share >= SPLIT_FRACTION and max_parts > 1:
            target = int(np.clip(round(share / PART_FRACTION), 2, max_parts))
            parts = merge_superpixels(rgb, sub, target, n_segments=60, position_weight=150.0,
                                     merge_similar=False)
            ys, xs = np.nonzero(sub)
            y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
            for p in range(int(parts.max()) + 1):
                pm = parts == p
                py, px = np.nonzero(pm)
                word = _position_word((py.mean() - y0) / (y1 - y0), (px.mean() - x0) / (x1 - x0))
                add(pm, 1, s_rank + 1, f"{name} ({word})", "contour")
        else:
            add(sub, 1, s_rank + 1, name, "contour")
    for d in range(int(details.max()) + 1):
        dm = details == d
        ys, xs = np.nonzero(dm)
        add(dm, 2, 99, f"detail ({_position_word(ys.mean() / h, xs.mean() / w)})", "detail")

    full = _resample_labels(labels, len(specs), height, width)
    rank = sorted(range(len(specs)), key=lambda i: (specs[i][0], specs[i][1], specs[i][2]))
    regions, seen = [], {}
    for order, i in enumerate(rank):
        layer, _group, _cy, _cx, label, method = specs[i]
        mask = full == i
        if not mask.any():
            continue
        if layer != 1:  # number backgrounds and details in drawing order
            seen[layer] = seen.get(layer, 0) + 1
            many = sum(s[0] == layer for s in specs) > 1
            label = label.replace("background", f"background {seen[layer]}" if many else "background")
            label = label.replace("detail", f"detail {seen[layer]}")
        twins = sum(r.label == label or r.label.startswith(label + " #") for r in regions)
        regions.append(Region(id=i, label=f"{label} #{twins + 1}" if twins else label, layer=layer,
                              order=order, method=method, mask=mask))
    if not subjects:
        notes_subject = "no distinct subject found"
    else:
        notes_subject = f"foreground {fg.mean():.0%} of the image in {len(subjects)} subject(s)"
    notes = [f"planner: {notes_subject}; "
             f"{n_bg} background, {sum(s[0] == 1 for s in specs)} subject, "
             f"{sum(s[0] == 2 for s in specs)} detail region(s)"]
    return Plan(height=height, width=width, regions=regions, notes=notes,
                meta={"planner": "classical", "work_size": [h, w]})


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
