"""Timed actions on the simulated sand (``edits.json``, format ``sandwarp.edits/1``; DESIGN.md, Files).

The file is ``{"format": "sandwarp.edits/1", "actions": [...]}``; every action has ``type``,
``start`` (s) and ``duration`` (s).  Lengths are in image pixels (the picture's pixels, turned
into metres with the domain's ``world_per_pixel``):

- ``smear``: a hand/finger moving along ``path`` ([[x, y], ...] px, at constant speed over the
  duration) with ``radius`` (px) and ``strength`` (0–1, how firmly it imposes its motion at its
  centre; the paraboloid p(r) = max(1 − (r/R)², 0) weakens it toward the rim); ``depth`` (px) is
  how thick a layer it sweeps, measured up from the light table (the finger presses on the glass).
- ``pour``: sand falling from ``height`` (px above the table) out of a disc of ``radius`` (px)
  whose centre moves along ``path`` over the duration, at ``rate`` grams per second; optional
  ``extinction`` [r, g, b] (1/m, the sand's darkness; default: that of the sand already there).
- ``freeze``: while it lasts, particles farther than ``safe_radius`` (px) from every active smear
  or pour and slower than ``speed_threshold`` (m/s) are held still.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sandwarp.errors import SandwarpError

EDITS_FORMAT = "sandwarp.edits/1"


@dataclass(frozen=True)
class Smear:
    start: float
    duration: float
    path: np.ndarray  # (K, 2) px
    radius: float  # px
    depth: float  # px
    strength: float


@dataclass(frozen=True)
class Pour:
    start: float
    duration: float
    path: np.ndarray  # (K, 2) px
    rate: float  # g/s
    radius: float  # px
    height: float  # px
    extinction: tuple[float, float, float] | None = None  # 1/m


@dataclass(frozen=True)
class Freeze:
    start: float
    duration: float
    safe_radius: float  # px
    speed_threshold: float  # m/s


Action = Smear | Pour | Freeze

_FIELDS = {
    "smear": ({"path", "radius", "depth", "strength"}, set()),
    "pour": ({"path", "rate", "radius", "height"}, {"extinction"}),
    "freeze": ({"safe_radius", "speed_threshold"}, set()),
}


def path_position(path: np.ndarray, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Point at ``fraction`` ∈ [0, 1] of a polyline's length and the unit tangent there ((2,), (2,))."""
    seg = np.diff(path, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    total = float(lengths.sum())
    if total <= 0.0:
        return path[0].astype(np.float64), np.zeros(2)
    s = min(max(fraction, 0.0), 1.0) * total
    ends = np.cumsum(lengths)
    i = int(min(np.searchsorted(ends, s), len(lengths) - 1))
    while lengths[i] == 0.0 and i > 0:
        i -= 1
    local = (s - (ends[i] - lengths[i])) / lengths[i] if lengths[i] > 0 else 0.0
    return path[i] + local * seg[i], seg[i] / lengths[i] if lengths[i] > 0 else np.zeros(2)


def path_length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def _number(action: dict, key: str, where: str, low: float | None = None, low_open: bool = False,
            high: float | None = None) -> float:
    value = action[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SandwarpError(f"{where}: {key} must be a finite number, got {value!r}")
    value = float(value)
    if low is not None and (value < low or (low_open and value == low)):
        raise SandwarpError(f"{where}: {key} must be {'>' if low_open else '≥'} {low:g}, got {value:g}")
    if high is not None and value > high:
        raise SandwarpError(f"{where}: {key} must be ≤ {high:g}, got {value:g}")
    return value


def _path(action: dict, where: str, width: int, height: int) -> np.ndarray:
    try:
        path = np.asarray(action["path"], dtype=np.float64)
    except (TypeError, ValueError):
        raise SandwarpError(f"{where}: path must be a list of [x, y] pixel points") from None
    if path.ndim != 2 or path.shape[1] != 2 or path.shape[0] < 1:
        raise SandwarpError(f"{where}: path must be a list of [x, y] pixel points")
    if not np.all(np.isfinite(path)):
        raise SandwarpError(f"{where}: path contains NaN or infinity")
    if np.any(path < 0) or np.any(path[:, 0] > width) or np.any(path[:, 1] > height):
        raise SandwarpError(f"{where}: path leaves the {width}x{height} px canvas")
    return path


def parse_edits(data, image_size: tuple[int, int]) -> list[Action]:
    """Validate a parsed ``edits.json`` against a canvas of ``image_size`` (H, W) px."""
    if not isinstance(data, dict):
        raise SandwarpError("edits: the file must be a JSON object with format and actions")
    fmt = data.get("format")
    if fmt != EDITS_FORMAT:
        raise SandwarpError(f"edits: format is {fmt!r}; this sandwarp reads {EDITS_FORMAT!r}")
    actions = data.get("actions")
    if not isinstance(actions, list):
        raise SandwarpError("edits: actions must be a list")
    h, w = image_size
    out: list[Action] = []
    for n, act in enumerate(actions):
        where = f"edits: action {n}"
        if not isinstance(act, dict):
            raise SandwarpError(f"{where} is not an object")
        kind = act.get("type")
        if kind not in _FIELDS:
            raise SandwarpError(f"{where}: unknown type {kind!r} (use smear, pour or freeze)")
        where = f"edits: action {n} ({kind})"
        required, optional = _FIELDS[kind]
        required = required | {"start", "duration"}
        missing = sorted(required - act.keys())
        if missing:
            raise SandwarpError(f"{where} lacks {', '.join(missing)}")
        unknown = sorted(act.keys() - required - optional - {"type"})
        if unknown:
            raise SandwarpError(f"{where}: unknown field {', '.join(unknown)}")
        start = _number(act, "start", where, low=0.0)
        duration = _number(act, "duration", where, low=0.0, low_open=True)
        if kind == "smear":
            out.append(Smear(start, duration, _path(act, where, w, h), _number(act, "radius", where, 0.0, True),
                             _number(act, "depth", where, 0.0, True), _number(act, "strength", where, 0.0, False, 1.0)))
        elif kind == "pour":
            ext = None
            if "extinction" in act:
                try:
                    ext = tuple(float(v) for v in act["extinction"])
                except (TypeError, ValueError):
                    raise SandwarpError(f"{where}: extinction must be [r, g, b] numbers") from None
                if len(ext) != 3 or not all(math.isfinite(v) and v >= 0 for v in ext):
                    raise SandwarpError(f"{where}: extinction must be three finite numbers ≥ 0")
            out.append(Pour(start, duration, _path(act, where, w, h), _number(act, "rate", where, 0.0, True),
                            _number(act, "radius", where, 0.0, True), _number(act, "height", where, 0.0, True), ext))
        else:
            out.append(Freeze(start, duration, _number(act, "safe_radius", where, 0.0),
                              _number(act, "speed_threshold", where, 0.0)))
    return out


def load_edits(path: str | os.PathLike, image_size: tuple[int, int]) -> list[Action]:
    """Read and validate ``edits.json`` for a canvas of ``image_size`` (H, W) px."""
    path = Path(path)
    if not path.is_file():
        raise SandwarpError(f"edits file not found: {path}")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SandwarpError(f"cannot read edits file {path}: {exc}") from None
    return parse_edits(data, image_size)
