"""The drawing-process video (METHOD §6): sand laid along each curve, frame by frame.

A *schedule* is an (N, 2) float array giving every stroke a (start, end) time in [0, 1].
Inside its window a stroke's kernels appear one after another in curve order, the current
kernel fading in with the fraction of its time slot that has passed; at time t the sand
density is the sum over every laid kernel (order-free), so

    frame(t) = light table − absorption · (density of the kernels laid by t).

``process_frames`` renders incrementally: a density accumulator receives only the kernels
completed since the previous frame (splatted over their bounding box), and the fractional
kernels of the strokes in progress are splatted separately into the displayed frame, so the
accumulator stays exact and the cost grows with the kernels, not with frames × kernels.
``write_video`` encodes frames as H.264 ``.mp4`` (yuv420p, even size, faststart: plays in
browsers) or ``.gif``, and optionally PNGs, atomically.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
import torch

from sandwarp.atomic import atomic_dir, atomic_path, sigterm_as_exit
from sandwarp.errors import SandwarpError
from sandwarp.images import to_uint8
from sandwarp.progress import progress_bar
from sandwarp.splat import CUTOFF_SIGMA, TILE, PairCapacity, composite, splat_density
from sandwarp.strokes import Strokes

VIDEO_SUFFIXES = (".mp4", ".gif")
MARKER_COLOUR = (0.92, 0.45, 0.12)   # the falling-sand marker, RGB, …
MARKER_RING = (0.15, 0.1, 0.05)      # … with a dark rim
MAX_MARKERS = 64


# ----------------------------------------------------------------------------------- schedules

def stroke_lengths(strokes: Strokes) -> np.ndarray:
    """(N,) drawing length of every stroke, px: its polyline length plus its breadth 2√(σ_x σ_y).

    (K − 1) kernels' spacing is the curve; the breadth keeps one-kernel dots from taking no time.
    """
    if strokes.n_strokes == 0:
        return np.zeros(0)
    step = np.linalg.norm(np.diff(strokes.means.astype(np.float64), axis=0), axis=1)
    point_stroke = np.repeat(np.arange(strokes.n_strokes), strokes.lengths)
    same = point_stroke[:-1] == point_stroke[1:]
    polyline = np.bincount(point_stroke[:-1][same], step[same], minlength=strokes.n_strokes)
    s = np.maximum(strokes.scales.astype(np.float64), 0)
    return polyline + 2.0 * np.sqrt(s[:, 0] * s[:, 1])


def check_order(strokes: Strokes) -> np.ndarray:
    """The strokes' ``order`` as int64, or SandwarpError unless it is a permutation of 0..N−1."""
    order = np.asarray(strokes.order)
    n = strokes.n_strokes
    if order.shape != (n,) or not np.array_equal(np.sort(order), np.arange(n)):
        raise SandwarpError("strokes have no valid drawing order (order must rank every stroke "
                            "0..N−1 once; run `sandwarp fit`, or sandwarp.order.drawing_order)")
    return order.astype(np.int64)


def schedule_from_order(strokes: Strokes, hold: float = 0.0, region_pause: float = 0.0) -> np.ndarray:
    """One stroke after another in drawing order, each taking time ∝ its ``stroke_lengths``.

    Args:
        hold: share of the time [1 − hold, 1] the finished picture is held at the end.
        region_pause: share of the time spent pausing where the drawing moves to another
            region or layer, split evenly between those moves.

    Returns:
        (N, 2) float64 (start, end) per stroke, in [0, 1 − hold], consecutive in ``order``.

    Raises:
        SandwarpError: the strokes' order is not a permutation.
    """
    order = check_order(strokes)
    if not (0.0 <= hold < 1.0 and 0.0 <= region_pause < 1.0 and hold + region_pause < 1.0):
        raise SandwarpError(f"hold ({hold}) and region_pause ({region_pause}) must be in [0, 1) and sum below 1")
    n = strokes.n_strokes
    out = np.zeros((n, 2))
    if n == 0:
        return out
    seq = np.argsort(order)
    length = stroke_lengths(strokes)[seq]
    group = np.stack([strokes.region[seq], strokes.layer[seq]], axis=1)
    moves = np.zeros(n)
    moves[1:] = np.any(group[1:] != group[:-1], axis=1)
    pause = region_pause / moves.sum() * moves if moves.sum() else moves
    drawing = 1.0 - hold - (region_pause if moves.sum() else 0.0)
    duration = drawing * length / length.sum() if length.sum() > 0 else np.full(n, drawing / n)
    end = np.cumsum(duration + pause)
    start = end - duration
    out[seq, 0] = start
    out[seq, 1] = np.minimum(end, 1.0 - hold)
    return out


def check_schedule(schedule: np.ndarray, n_strokes: int) -> np.ndarray:
    """The schedule as (N, 2) float64, or SandwarpError unless finite with 0 ≤ start ≤ end ≤ 1."""
    s = np.asarray(schedule, dtype=np.float64)
    if s.shape != (n_strokes, 2):
        raise SandwarpError(f"schedule has shape {s.shape}, expected ({n_strokes}, 2)")
    if not np.all(np.isfinite(s)) or np.any(s[:, 0] < 0) or np.any(s[:, 1] > 1) or np.any(s[:, 1] < s[:, 0]):
        raise SandwarpError("schedule times must be finite with 0 ≤ start ≤ end ≤ 1")
    return s


def progress_at(schedule: np.ndarray, lengths: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Kernels laid by time ``t``: (N,) int fully laid count per stroke, (N,) fraction of the next.

    Stroke i's K_i kernels share its window evenly, kernel k over [s + k/K (e−s), s + (k+1)/K (e−s)].
    Nothing is laid at t ≤ 0 (the first frame is the empty light table).
    """
    start, end = schedule[:, 0], schedule[:, 1]
    if t <= 0.0:
        return np.zeros(len(lengths), np.int64), np.zeros(len(lengths))
    span = end - start
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(span > 0, (t - start) / np.where(span > 0, span, 1.0), (t >= end).astype(np.float64))
    u = np.clip(u, 0.0, 1.0)
    pos = u * lengths
    laid = np.minimum(np.floor(pos).astype(np.int64), lengths)
    frac = np.where(laid < lengths, pos - laid, 0.0)
    return laid, frac


# ------------------------------------------------------------------------------------ rendering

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
        kstroke = np.repeat(np.arange(strokes.n_strokes), strokes.lengths)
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
    count = after - before
    grow = np.flatnonzero(count > 0)
    if len(grow) == 0:
        return np.zeros(0, np.int64)
    c = count[grow]
    base = np.repeat(offsets[grow] + before[grow] - np.concatenate([[0], np.cumsum(c)[:-1]]), c)
    return base + np.arange(c.sum())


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
    """The sand laid so far: a density accumulator and its colour, advanced frame by frame."""

    def __init__(self, strokes: Strokes, schedule: np.ndarray, height: int, width: int, device: str):
        self.kernels = _KernelSet(strokes, height, width, device)
        self.schedule = schedule
        self.lengths = strokes.lengths.astype(np.int64)
        self.offsets = strokes.offsets[:-1].astype(np.int64)
        dev = self.kernels.device
        self.background = torch.as_tensor(strokes.background, dtype=torch.float32, device=dev)
        self.absorption = torch.as_tensor(strokes.absorption, dtype=torch.float32, device=dev)
        self.accumulated = torch.zeros(height, width, dtype=torch.float32, device=dev)
        self.picture = composite(self.accumulated, self.background, self.absorption)  # kept in step
        self.laid = np.zeros(strokes.n_strokes, np.int64)
        self.marker_radius = max(2.5, 0.011 * max(height, width))

    def frame(self, t: float, marker: bool) -> torch.Tensor:
        """(H, W, 3) colour at time ``t`` (≥ the previous call's): adds the newly completed kernels
        to the accumulator, and shows the fractional kernels on a copy."""
        laid, frac = progress_at(self.schedule, self.lengths, t)
        new = _new_kernels(self.offsets, self.laid, laid)
        self.laid = laid
        if len(new):
            piece = self.kernels.splat(new)
            if piece is not None:
                d, y0, x0 = piece
                box = (slice(y0, y0 + d.shape[0]), slice(x0, x0 + d.shape[1]))
                self.accumulated[box] += d
                self.picture[box] = composite(self.accumulated[box], self.background, self.absorption)
        shown = self.picture.clone()
        partial = np.flatnonzero(frac > 0)
        if len(partial):
            piece = self.kernels.splat(self.offsets[partial] + laid[partial], frac[partial])
            if piece is not None:
                d, y0, x0 = piece
                box = (slice(y0, y0 + d.shape[0]), slice(x0, x0 + d.shape[1]))
                shown[box] = composite(self.accumulated[box] + d, self.background, self.absorption)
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


# ------------------------------------------------------------------------------------- encoding

def check_video_path(path: str | os.PathLike) -> Path:
    """The output path, or SandwarpError unless its suffix is .mp4/.gif and its folder is writable.

    Tried by creating (and removing) a temporary file beside it, so nothing is rendered for an
    output that cannot be written.
    """
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise SandwarpError(f"video output must end in {' or '.join(VIDEO_SUFFIXES)}: {path}")
    if path.is_dir():
        raise SandwarpError(f"video output {path} is a directory")
    _check_writable_dir(path.parent, what=f"video output {path}")
    return path


def check_frames_dir(path: str | os.PathLike) -> Path:
    """The frames folder, or SandwarpError if it is a file or cannot be created and written."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise SandwarpError(f"frames output {path} exists and is not a directory")
    _check_writable_dir(path.parent, what=f"frames output {path}")
    return path


def _check_writable_dir(folder: Path, what: str) -> None:
    existing = folder
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise SandwarpError(f"{what}: {existing} is not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=".sandwarp-probe-", dir=existing)
    except OSError as exc:
        raise SandwarpError(f"{what} is not writable: {exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(probe)


def _even(frame: np.ndarray) -> np.ndarray:
    """Pad (H, W, 3) uint8 by edge replication to even height and width (H.264 4:2:0 needs it)."""
    h, w = frame.shape[:2]
    if h % 2 == 0 and w % 2 == 0:
        return frame
    return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


class _Mp4Sink:
    def __init__(self, path: Path, fps: float, crf: int):
        self.path, self.fps, self.crf = path, fps, crf
        self.writer = None

    def add(self, frame: np.ndarray) -> None:
        import imageio_ffmpeg

        frame = _even(frame)
        if self.writer is None:
            self.shape = frame.shape
            self.writer = imageio_ffmpeg.write_frames(
                str(self.path), size=(frame.shape[1], frame.shape[0]), fps=self.fps, codec="libx264",
                pix_fmt_in="rgb24", pix_fmt_out="yuv420p", quality=None, macro_block_size=1,
                ffmpeg_log_level="error",
                output_params=["-crf", str(self.crf), "-preset", "medium", "-movflags", "+faststart"])
            self.writer.send(None)
        elif frame.shape != self.shape:
            raise SandwarpError(f"frame of size {frame.shape[1]}x{frame.shape[0]} in a "
                                f"{self.shape[1]}x{self.shape[0]} video")
        self.writer.send(np.ascontiguousarray(frame))

    def finish(self) -> None:
        if self.writer is None:
            raise SandwarpError("no frames to write")
        self.writer.close()
        self.writer = None

    def abort(self) -> None:
        if self.writer is not None:
            with contextlib.suppress(Exception):
                self.writer.close()


class _GifSink:
    """GIF frames are kept as 8-bit palette images (one byte a pixel) until written."""

    def __init__(self, path: Path, fps: float):
        self.path, self.duration = path, max(20, int(round(1000.0 / fps)))
        self.frames = []

    def add(self, frame: np.ndarray) -> None:
        from PIL import Image

        if self.frames and (frame.shape[1], frame.shape[0]) != self.frames[0].size:
            raise SandwarpError("frames of different sizes in one GIF")
        self.frames.append(Image.fromarray(frame).quantize(colors=255, method=Image.Quantize.MEDIANCUT,
                                                           dither=Image.Dither.NONE))

    def finish(self) -> None:
        if not self.frames:
            raise SandwarpError("no frames to write")
        self.frames[0].save(self.path, format="GIF", save_all=True, append_images=self.frames[1:],
                            duration=self.duration, loop=0, optimize=False, disposal=1)

    def abort(self) -> None:
        self.frames = []


def write_video(frames: Iterable[np.ndarray], path: str | os.PathLike, fps: float = 30.0,
                total: int | None = None, frames_dir: str | os.PathLike | None = None,
                crf: int = 18, progress: bool = True) -> Path:
    """Encode (H, W, 3) float [0, 1] or uint8 frames into ``path`` (.mp4 or .gif), atomically.

    ``.mp4`` is H.264 (libx264 from imageio-ffmpeg's ffmpeg, yuv420p, +faststart; odd sizes are
    padded by one pixel), which browsers play; ``.gif`` loops (its frame time is rounded to
    10 ms, at least 20 ms).  With ``frames_dir`` every frame is also written as
    ``frame_00000.png`` … there (older ``frame_*.png`` beyond the new count are removed).  Nothing appears at the outputs unless all frames were written
    (temporary file/folder, then rename; Ctrl-C and SIGTERM remove them); a progress bar goes to
    stderr.

    Raises:
        SandwarpError: bad or unwritable output path (checked before the first frame is drawn),
            no frames, frames of changing size, fps not positive.
    """
    path = check_video_path(path)
    if not fps > 0:
        raise SandwarpError(f"fps must be positive, got {fps}")
    if frames_dir is not None:
        frames_dir = check_frames_dir(frames_dir)
    with contextlib.ExitStack() as stack:
        stack.enter_context(sigterm_as_exit())
        tmp = stack.enter_context(atomic_path(path))
        png_dir = stack.enter_context(atomic_dir(frames_dir)) if frames_dir is not None else None
        sink = _Mp4Sink(tmp, fps, crf) if path.suffix.lower() == ".mp4" else _GifSink(tmp, fps)
        try:
            bar = progress_bar(frames, total=total, desc=f"video {path.name}", unit="frame",
                               enabled=progress, leave=False)
            for i, frame in enumerate(bar):
                frame = frame if frame.dtype == np.uint8 else to_uint8(frame)
                sink.add(frame)
                if png_dir is not None:
                    from PIL import Image

                    Image.fromarray(frame).save(png_dir / f"frame_{i:05d}.png", format="PNG")
                count = i + 1
            sink.finish()
        except BaseException:
            sink.abort()
            raise
    if frames_dir is not None:  # frames left from an earlier, longer video would not belong to this one
        for old in frames_dir.glob("frame_*.png"):
            if old.stem[6:].isdigit() and int(old.stem[6:]) >= count:
                old.unlink()
    return path


def render_process_video(strokes: Strokes, path: str | os.PathLike, fps: float = 30.0, seconds: float = 10.0,
                         hold: float = 1.0, size: int | None = None, device: str = "cpu", marker: bool = False,
                         frames_dir: str | os.PathLike | None = None, progress: bool = True) -> Path:
    """The drawing-process video of ordered strokes in one call (what ``render-video`` and ``run`` do).

    ``seconds`` long at ``fps``, strokes one after another in ``order`` (``schedule_from_order``)
    with the finished picture held for the last ``hold`` seconds (at most half the video).

    Raises:
        SandwarpError: unwritable or bad output paths (before any rendering), strokes without a
            valid order, bad sizes.
    """
    check_video_path(path)
    if frames_dir is not None:
        check_frames_dir(frames_dir)
    if not (fps > 0 and seconds > 0 and hold >= 0):
        raise SandwarpError(f"fps ({fps}) and seconds ({seconds}) must be positive and hold ({hold}) ≥ 0")
    n_frames = max(2, round(fps * seconds))
    schedule = schedule_from_order(strokes, hold=min(hold / seconds, 0.5))
    frames = process_frames(strokes, schedule, n_frames, size=size, device=device, marker=marker, as_uint8=True)
    return write_video(frames, path, fps=fps, total=n_frames, frames_dir=frames_dir, progress=progress)

