"""When each stroke is drawn: schedules of (start, end) times in [0, 1] and the kernels laid by a time t.

A *schedule* is an (N, 2) float array giving every stroke a (start, end) time in [0, 1].
Inside its window a stroke's kernels appear one after another in curve order, the current
kernel fading in with the fraction of its time slot that has passed.
"""

from __future__ import annotations

import numpy as np

from sandwarp.errors import SandwarpError
from sandwarp.strokes import Strokes


def stroke_lengths(strokes: Strokes) -> np.ndarray:
    """(N,) drawing length of every stroke, px (``StrokeGeometry.path_lengths``)."""
    return strokes.path_lengths


def check_order(strokes: Strokes) -> np.ndarray:
    """The strokes' ``order`` as int64, or SandwarpError unless it is a permutation of 0..N−1."""
    order = np.asarray(strokes.order)
    n = strokes.n_strokes
    if order.shape != (n,) or not np.array_equal(np.sort(order), np.arange(n)):
        raise SandwarpError("strokes have no valid drawing order (order must rank every stroke "
                            "0..N−1 once; run `sandwarp fit`, or sandwarp.order.drawing_order)")
    return order.astype(np.int64)


def schedule_from_order(strokes: Strokes, hold: float = 0.0, region_pause: float = 0.0) -> np.ndarray:
    """One stroke after another in drawing order, each taking time ∝ its drawing length
    (``path_lengths``: its polyline plus its breadth).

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
    length = strokes.path_lengths[seq]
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
