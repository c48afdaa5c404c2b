"""Frames of the drawing process: sand laid (and wiped) along each curve, frame by frame.

At time t the sand density is max(D − W, 0), D the sum of the deposit kernels laid by t and W
that of the wipe kernels (order-free sums; ``strokes.py``), so

    frame(t) = max(light table − absorption · max(D − W, 0), 0).

``process_frames`` renders incrementally: the density accumulators receive only the kernels
completed since the previous frame (splatted over their bounding box), and the fractional
kernels of the strokes in progress are splatted separately into the displayed frame, so the
accumulators stay exact and the cost grows with the kernels, not with frames × kernels.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

import numpy as np
import torch

from sandwarp.errors import SandwarpError
from sandwarp.splat import CUTOFF_SIGMA, TILE, PairCapacity, composite, splat_density
from sandwarp.stroke_geometry import concat_ranges
from sandwarp.strokes import DEPOSIT, Strokes
from sandwarp.video.schedule import check_schedule, progress_at

MARKER_COLOUR = (0.92, 0.45, 0.12)   # the falling-sand marker, RGB, …
MARKER_RING = (0.15, 0.1, 0.05)      # … with a dark rim
MAX_MARKERS = 64


def output_size(strokes: Strokes, size: int | None) -> tuple[int, int]:
    """(height, width) of frames whose longer side is ``size`` px (the strokes' own size if None)."""
    if size is None:
        return strokes.height, strokes.width
    if size < 16:
        raise SandwarpError(f"video size {size} px is too small (at least 16)")
    f = size / max(strokes.height, strokes.width)
    width = max(1, round(strokes.width * f))
    return max(1, round(strokes.height * width / strokes.width)), width


class _KernelSet:
    """Every kernel of the strokes as its own one-kernel 'stroke', scaled to the frame size, on ``device``."""

    def __init__(self, strokes: Strokes, height: int, width: int, device: str):
        self.scale = width / strokes.width
        self.height, self.width = height, width
        self.device = torch.device(device)
        kstroke = strokes.point_stroke
        self.means_host = strokes.means.astype(np.float64) * self.scale
        kscales = strokes.scales[kstroke].astype(np.float64) * self.scale
        self.radius_host = CUTOFF_SIGMA * kscales.max(axis=1, initial=0.0) + 1.0
        self.tiles_host = (np.floor(2 * self.radius_host / TILE) + 2) ** 2  # (tile, kernel) pairs bound
        t = lambda a, dt=torch.float32: torch.as_tensor(np.ascontiguousarray(a), dtype=dt, device=self.device)  # noqa: E731
        self.means = t(self.means_host)
        self.angles = t(strokes.angles)
        self.scales = t(kscales)
        self.opacity = t(strokes.opacity[kstroke])
        self.ids = torch.arange(max(strokes.n_kernels, 1) + 1, dtype=torch.int32, device=self.device)
        self.capacity = PairCapacity()

    def splat(self, idx: np.ndarray, opacity_factor: np.ndarray | None = None):
        """Density of kernels ``idx`` over their bounding box: ((h, w) tensor, y0, x0), or None if off-canvas."""
        m = self.means_host[idx]
        r = self.radius_host[idx]
        x0 = max(0, int(math.floor((m[:, 0] - r).min())))
        y0 = max(0, int(math.floor((m[:, 1] - r).min())))
        x1 = min(self.width, int(math.ceil((m[:, 0] + r).max())) + 1)
        y1 = min(self.height, int(math.ceil((m[:, 1] + r).max())) + 1)
        if x1 <= x0 or y1 <= y0:
            return None
        sel = torch.as_tensor(idx, dtype=torch.long, device=self.device)
        means = self.means.index_select(0, sel) - torch.tensor([x0, y0], dtype=torch.float32, device=self.device)
        opacity = self.opacity.index_select(0, sel)
        if opacity_factor is not None:
            opacity = opacity * torch.as_tensor(opacity_factor, dtype=torch.float32, device=self.device)
        k = len(idx)
        self.capacity.capacity = max(self.capacity.capacity, int(self.tiles_host[idx].sum()) + 1024)
        density = splat_density(means, self.angles.index_select(0, sel), self.scales.index_select(0, sel),
                                opacity, self.ids[:k + 1], y1 - y0, x1 - x0,
                                point_stroke=self.ids[:k], capacity=self.capacity)
        return density, y0, x0


def _new_kernels(offsets: np.ndarray, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """Global indices of kernels [offsets[i] + before[i], offsets[i] + after[i]) over all strokes i."""
    grow = np.flatnonzero(after > before)
    return concat_ranges(offsets[grow] + before[grow], after[grow] - before[grow])


def _draw_markers(rgb: torch.Tensor, points: np.ndarray, radius: float) -> None:
    """Blend an anti-aliased dot (MARKER_COLOUR, MARKER_RING rim) at every (x, y) of ``points`` into (H, W, 3) ``rgb``."""
    h, w = rgb.shape[:2]
    colour = torch.tensor(MARKER_COLOUR, dtype=rgb.dtype, device=rgb.device)
    ring = torch.tensor(MARKER_RING, dtype=rgb.dtype, device=rgb.device)
    rim = max(1.0, 0.25 * radius)
    for x, y in points[:MAX_MARKERS]:
        x0, x1 = max(0, int(x - radius - 2)), min(w, int(x + radius + 3))
        y0, y1 = max(0, int(y - radius - 2)), min(h, int(y + radius + 3))
        if x1 <= x0 or y1 <= y0:
            continue
        ys = torch.arange(y0, y1, device=rgb.device, dtype=rgb.dtype) + 0.5
        xs = torch.arange(x0, x1, device=rgb.device, dtype=rgb.dtype) + 0.5
        d = torch.sqrt((ys[:, None] - y) ** 2 + (xs[None, :] - x) ** 2)
        outer = torch.clamp(radius + 0.5 - d, 0.0, 1.0)[..., None]
        inner = torch.clamp(radius - rim + 0.5 - d, 0.0, 1.0)[..., None]
        fill = ring * (1 - inner) + colour * inner
        rgb[y0:y1, x0:x1] = rgb[y0:y1, x0:x1] * (1 - outer) + fill * outer


@contextlib.contextmanager
def _one_cpu_thread(device: torch.device):
    """On the CPU, run torch single-threaded: the per-frame tensors are small, and on a busy
    machine torch's thread pool waits for cores far longer than the work takes."""
    if device.type != "cpu":
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


class _ProcessCanvas:
    """The sand on the table so far, advanced frame by frame: the density laid by deposits D and
    the density wiped away W (accumulators), and the picture C = max(b − c·max(D − W, 0), 0)."""

    def __init__(self, strokes: Strokes, schedule: np.ndarray, height: int, width: int, device: str):
        self.kernels = _KernelSet(strokes, height, width, device)
        self.schedule = schedule
        self.lengths = strokes.counts.astype(np.int64)
        self.offsets = strokes.offsets[:-1].astype(np.int64)
        self.kernel_wipes = (strokes.kind != DEPOSIT)[strokes.point_stroke]
        dev = self.kernels.device
        self.background = torch.as_tensor(strokes.background, dtype=torch.float32, device=dev)
        self.absorption = torch.as_tensor(strokes.absorption, dtype=torch.float32, device=dev)
        self.laid_density = torch.zeros(height, width, dtype=torch.float32, device=dev)
        self.wiped_density = torch.zeros(height, width, dtype=torch.float32, device=dev)
        self.picture = composite(self.laid_density, self.background, self.absorption)  # kept in step
        self.laid = np.zeros(strokes.n_strokes, np.int64)
        self.marker_radius = max(2.5, 0.011 * max(height, width))

    def _colour(self, box, laid: torch.Tensor, wiped: torch.Tensor) -> torch.Tensor:
        return composite(torch.clamp(laid[box] - wiped[box], min=0.0), self.background, self.absorption)

    def _add(self, kernels: np.ndarray, fraction: np.ndarray | None, laid: torch.Tensor, wiped: torch.Tensor):
        """Splat ``kernels`` (opacity × ``fraction``) into ``laid`` or ``wiped`` by their stroke's kind;
        the boxes they touched."""
        boxes = []
        for wipe in (False, True):
            sel = self.kernel_wipes[kernels] == wipe
            if not sel.any():
                continue
            piece = self.kernels.splat(kernels[sel], None if fraction is None else fraction[sel])
            if piece is None:
                continue
            d, y0, x0 = piece
            box = (slice(y0, y0 + d.shape[0]), slice(x0, x0 + d.shape[1]))
            (wiped if wipe else laid)[box] += d
            boxes.append(box)
        return boxes

    def frame(self, t: float, marker: bool) -> torch.Tensor:
        """(H, W, 3) colour at time ``t`` (≥ the previous call's): adds the newly completed kernels
        to the accumulators, and shows the fractional kernels on a copy."""
        laid, frac = progress_at(self.schedule, self.lengths, t)
        new = _new_kernels(self.offsets, self.laid, laid)
        self.laid = laid
        if len(new):
            for box in self._add(new, None, self.laid_density, self.wiped_density):
                self.picture[box] = self._colour(box, self.laid_density, self.wiped_density)
        shown = self.picture.clone()
        partial = np.flatnonzero(frac > 0)
        if len(partial):
            laid_now, wiped_now = self.laid_density.clone(), self.wiped_density.clone()
            for box in self._add(self.offsets[partial] + laid[partial], frac[partial], laid_now, wiped_now):
                shown[box] = self._colour(box, laid_now, wiped_now)
        if marker:
            active = np.flatnonzero((laid < self.lengths) & ((laid > 0) | (frac > 0)))
            if len(active):
                at = self.offsets[active] + np.where(frac[active] > 0, laid[active], laid[active] - 1)
                _draw_markers(shown, self.kernels.means_host[at], self.marker_radius)
        return shown


@torch.no_grad()
def process_frames(strokes: Strokes, schedule: np.ndarray, n_frames: int, size: int | None = None,
                   device: str = "cpu", marker: bool = False, as_uint8: bool = False) -> Iterator[np.ndarray]:
    """Frames of the drawing process at times t_f = f / (n_frames − 1), f = 0 … n_frames − 1.

    Args:
        strokes: the strokes (their ``order`` is not used: the schedule says when each is drawn).
        schedule: (N, 2) (start, end) times in [0, 1], e.g. ``schedule_from_order(strokes)``.
        n_frames: number of frames, ≥ 2; frame 0 is the empty light table, the last the full picture.
        size: longer side of the frames in px (the strokes' own size if None).
        device: torch device string for the splats.
        marker: draw a small dot where sand is falling (on each stroke in progress).
        as_uint8: yield uint8 frames (converted on the device) instead of float32.

    Yields:
        (H, W, 3) float32 RGB in [0, 1] (or uint8) frames.

    Raises:
        SandwarpError: bad schedule, fewer than 2 frames, bad size.
    """
    schedule = check_schedule(schedule, strokes.n_strokes)
    if n_frames < 2:
        raise SandwarpError(f"a process video needs at least 2 frames, got {n_frames}")
    height, width = output_size(strokes, size)
    canvas = _ProcessCanvas(strokes, schedule, height, width, device)
    for f in range(n_frames):
        t = 1.0 if f == n_frames - 1 else f / (n_frames - 1)
        with _one_cpu_thread(canvas.kernels.device):
            shown = canvas.frame(t, marker)
            if as_uint8:
                shown = shown.clamp_(0.0, 1.0).mul_(255.0).add_(0.5).to(torch.uint8)
            out = shown.cpu().numpy()
        yield out
