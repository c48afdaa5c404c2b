"""Process baselines: other drawing orders of the same fitted strokes, as schedules.

A schedule is an (N, 2) float64 array: stroke i is laid from time ``schedule[i, 0]`` to
``schedule[i, 1]``, 0 ≤ start < end ≤ 1 (the fraction of the process). Strokes whose intervals
overlap are laid at the same time. Rendering the baselines with the same renderer as our own
order makes their DDC comparable (README, Evaluation).

* ``grid_parallel_schedule``: Paint Transformer's order (Liu et al. 2021): coarse-to-fine levels,
  level k splits the canvas into a 2^k × 2^k grid and every cell lays its strokes at once.
* ``raster_schedule``: one stroke at a time, rows top to bottom, left to right in a row.
* ``random_schedule``: one stroke at a time in a seeded random order.

The sequential baselines time their strokes exactly as our own order is timed
(``sandwarp.video.schedule_from_order``: each stroke takes time ∝ its drawing length), so only
the order differs; ``hold`` keeps the finished picture for the last share of the time, as there.
"""

from __future__ import annotations

import numpy as np

from sandwarp.errors import SandwarpError
from sandwarp.strokes import Strokes
from sandwarp.video import schedule_from_order

PT_STROKES_PER_CELL = 8   # Paint Transformer predicts 8 strokes per patch and level
MAX_LEVELS = 6


def pt_levels(n_strokes: int, strokes_per_cell: int = PT_STROKES_PER_CELL) -> int:
    """Number of Paint Transformer levels: the most whose cells (1 + 4 + … + 4^(K−1)) can each get
    ``strokes_per_cell`` strokes, at least 1 and at most 6."""
    levels = 1
    while levels < MAX_LEVELS and strokes_per_cell * sum(4 ** j for j in range(levels + 1)) <= n_strokes:
        levels += 1
    return levels


def grid_parallel_schedule(strokes: Strokes, levels: int | None = None, hold: float = 0.0) -> np.ndarray:
    """Paint Transformer's grid-parallel, coarse-to-fine schedule of the strokes.

    1. Strokes are sorted by footprint (``StrokeGeometry.extents``), largest first, and dealt to
       K levels (default ``pt_levels``) in proportion to their cell counts 4^k, as Paint
       Transformer's fixed number of strokes per patch gives: level 0 gets the broadest
       N·1/Σ4^j, the last the finest.
    2. Level k is the time slot [k/K, (k+1)/K]; it splits the canvas into 2^k × 2^k cells and
       puts each stroke in the cell of its centre.
    3. Within the slot all cells work at once: the j-th stroke of every cell (largest first) is
       laid in the same sub-slot j of the n_max equal sub-slots, n_max the fullest cell's count.
    4. All times are scaled by 1 − ``hold`` (the picture is held for the rest).
    """
    n = strokes.n_strokes
    if n == 0:
        return np.zeros((0, 2))
    k_levels = pt_levels(n) if levels is None else int(levels)
    if not 1 <= k_levels <= MAX_LEVELS:
        raise SandwarpError(f"levels must be between 1 and {MAX_LEVELS}, got {k_levels}")
    if not 0.0 <= hold < 1.0:
        raise SandwarpError(f"hold must be in [0, 1), got {hold}")
    by_size = np.argsort(-strokes.extents, kind="stable")
    share = np.cumsum([4.0 ** k for k in range(k_levels)])
    bounds = np.round(n * share / share[-1]).astype(np.int64)  # sorted position < bounds[k] → level ≤ k
    level = np.empty(n, np.int64)
    level[by_size] = np.searchsorted(bounds, np.arange(n), side="right")
    centres = strokes.centres
    schedule = np.zeros((n, 2))
    for k in range(k_levels):
        grid = 2 ** k
        members = by_size[level[by_size] == k]  # largest first
        if len(members) == 0:
            continue
        col = np.clip((centres[members, 0] * grid / strokes.width).astype(np.int64), 0, grid - 1)
        row = np.clip((centres[members, 1] * grid / strokes.height).astype(np.int64), 0, grid - 1)
        cell = row * grid + col
        slot_in_cell = np.zeros(len(members), np.int64)
        for c in np.unique(cell):
            where = np.flatnonzero(cell == c)
            slot_in_cell[where] = np.arange(len(where))
        n_max = slot_in_cell.max() + 1
        schedule[members, 0] = (k + slot_in_cell / n_max) / k_levels
        schedule[members, 1] = (k + (slot_in_cell + 1) / n_max) / k_levels
    return schedule * (1.0 - hold)


def raster_ranks(strokes: Strokes, rows: int | None = None) -> np.ndarray:
    """(N,) raster drawing rank: rows of height H/rows top to bottom (by stroke centre), left to
    right within a row; ``rows`` defaults to round(√(N·H/W)), cells about square."""
    n = strokes.n_strokes
    rows = max(1, int(round(np.sqrt(n * strokes.height / strokes.width)))) if rows is None else int(rows)
    if rows < 1:
        raise SandwarpError(f"rows must be at least 1, got {rows}")
    centres = strokes.centres
    row = np.clip((centres[:, 1] * rows / strokes.height).astype(np.int64), 0, rows - 1)
    sequence = np.lexsort((np.arange(n), centres[:, 0], row))
    ranks = np.empty(n, np.int64)
    ranks[sequence] = np.arange(n)
    return ranks


def raster_schedule(strokes: Strokes, rows: int | None = None, hold: float = 0.0) -> np.ndarray:
    """(N, 2) sequential schedule in raster order (``raster_ranks``), timed as our own order."""
    return schedule_from_order(strokes.with_order(raster_ranks(strokes, rows)), hold=hold)


def random_ranks(n_strokes: int, seed: int = 0) -> np.ndarray:
    """(N,) random drawing rank: ``numpy.random.default_rng(seed).permutation(N)``."""
    return np.random.default_rng(seed).permutation(n_strokes)


def random_schedule(strokes: Strokes, seed: int = 0, hold: float = 0.0) -> np.ndarray:
    """(N, 2) sequential schedule in a seeded random order (``random_ranks``), timed as our own order."""
    return schedule_from_order(strokes.with_order(random_ranks(strokes.n_strokes, seed)), hold=hold)
