"""The fitted strokes (``strokes.npz``, format ``sandwarp.strokes/2``; see README, Files).

A stroke is a deposit (``kind`` 0) or a wipe (``kind`` 1). The sand density at pixel centre x is

    D(x) = Σ_{i: kind 0} α_i Σ_k G(q_ik(x)),   W(x) = Σ_{i: kind 1} α_i Σ_k G(q_ik(x)),
    S(x) = max(D(x) − W(x), 0),   C(x) = max(b − c·S(x), 0)

(every wipe acts after every deposit it overlaps). Version 1 files have no ``kind`` and are
read as all deposits; files of other versions are refused. The strokes' geometry (point →
stroke map, centres, ends, lengths) is ``sandwarp.stroke_geometry.StrokeGeometry``.

A file names the kernel profile its density was fitted with (key ``profile``); this sandwarp
writes and renders ``gaussian-3sigma``, the Gaussian with compact support at 3σ,
G(q) = (e^{−q/2} − e^{−4.5}) / (1 − e^{−4.5}) for q < 9, else 0. A file without the key has
that profile.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from sandwarp.atomic import atomic_path
from sandwarp.colour import ABSORPTION
from sandwarp.errors import SandwarpError
from sandwarp.safe_npz import NpzArrays, int32_range
from sandwarp.stroke_geometry import DEPOSIT, WIPE, StrokeGeometry, offsets_from_counts

STROKES_FORMAT = "sandwarp.strokes/2"
READ_FORMATS = ("sandwarp.strokes/1", STROKES_FORMAT)  # version 1: no kind, all deposits
KERNEL_PROFILE = "gaussian-3sigma"  # the profile of kernels/splat.py
MAX_SIDE = 8192  # px: the largest image a fit makes (``--size`` ≤ 8192)
MAX_STROKES = 2_000_000
MAX_KERNELS = 20_000_000
MIN_SCALE = 1e-3  # px: σ below this is no sand (and 1/σ² overflows float32 far below it)
MAX_SCALE_FACTOR = 100.0  # σ and |mean| at most this many times the image's long side
MAX_ANGLE = 1e6  # rad
MAX_META_CHARS = 4 * 1024 * 1024


@dataclass
class Strokes(StrokeGeometry):
    """N strokes with P Gaussian kernels in all, in image pixels (measures: ``StrokeGeometry``).

    Attributes:
        height, width: image size, px.
        background: (3,) light-table colour b.
        absorption: (3,) sand absorption colour c (C = max(b − c·S, 0)).
        offsets: (N+1,) int32; points of stroke i are offsets[i]:offsets[i+1].
        means: (P, 2) float32 kernel centres, px.
        angles: (P,) float32 per-kernel angles, rad.
        scales: (N, 2) float32 per-stroke σ (x, y), px.
        opacity: (N,) float32 per-stroke α in [0, 1].
        region: (N,) int32 plan region id, −1 = none.
        layer: (N,) int32 layer (0 = background).
        order: (N,) int32 drawing rank, 0 first.
        meta: free JSON-able dict (config, source, metrics).
        kind: (N,) int8, 0 deposit, 1 wipe (default: all deposits).
    """

    height: int
    width: int
    background: np.ndarray
    absorption: np.ndarray
    offsets: np.ndarray
    means: np.ndarray
    angles: np.ndarray
    scales: np.ndarray
    opacity: np.ndarray
    region: np.ndarray
    layer: np.ndarray
    order: np.ndarray
    meta: dict = field(default_factory=dict)
    kind: np.ndarray | None = None

    # per-stroke arrays (``select``, ``concat``); a selection's ``order`` keeps the ranks it had
    STROKE_FIELDS = ("scales", "opacity", "region", "layer", "order", "kind")

    @classmethod
    def from_curves(cls, curves, scales, opacity, height: int, width: int, *, angles=None, kind=None,
                    region=None, layer=None, order=None, background=None, absorption=None,
                    meta: dict | None = None) -> "Strokes":
        """N strokes on a ``height`` × ``width`` px image from their kernel centres (not validated).

        Args:
            curves: the N strokes' kernel centres (x, y), px: a sequence of (K_i, 2) arrays, K_i ≥ 1,
                or one (N, K, 2) array of N strokes of K points; stroke i's points come i-th.
            scales: (N, 2) per-stroke σ (x, y), px, or one (2,) σ for every stroke.
            opacity: (N,) per-stroke α in [0, 1], or one α for every stroke.
            angles: (P,) per-kernel angles, rad, or one for every kernel (default 0).
            kind: (N,) 0 deposit / 1 wipe, or one for every stroke (default: all deposits).
            region, layer: (N,) or one for every stroke (defaults −1 = no region, and 0).
            order: (N,) drawing ranks (default ``arange(N)``, the strokes as given).
            background, absorption: (3,) colours b and c (defaults white ``ones(3)`` and
                ``sandwarp.colour.ABSORPTION``).
            meta: free JSON-able dict (default empty).

        Every array is a new one, float32 (colours, means, angles, scales, opacity), int32
        (offsets, region, layer, order) or int8 (kind).
        """
        if isinstance(curves, np.ndarray) and curves.ndim == 3:
            counts = np.full(curves.shape[0], curves.shape[1])
            means = curves.reshape(-1, 2).astype(np.float32)
        else:
            points = [np.asarray(c, np.float32).reshape(-1, 2) for c in curves]
            counts = np.array([len(c) for c in points], np.int64)
            means = np.concatenate(points) if points else np.zeros((0, 2), np.float32)
        n, p = len(counts), len(means)

        def full(values, shape, dtype, default=None):
            values = default if values is None else values
            return np.broadcast_to(np.asarray(values, dtype), shape).copy()

        return cls(height=int(height), width=int(width), background=full(background, (3,), np.float32, 1.0),
                   absorption=full(absorption, (3,), np.float32, ABSORPTION),
                   offsets=offsets_from_counts(counts), means=means, angles=full(angles, (p,), np.float32, 0.0),
                   scales=full(scales, (n, 2), np.float32), opacity=full(opacity, (n,), np.float32),
                   region=full(region, (n,), np.int32, -1), layer=full(layer, (n,), np.int32, 0),
                   order=full(order, (n,), np.int32, np.arange(n)), meta={} if meta is None else meta,
                   kind=full(kind, (n,), np.int8, 0))

    def with_order(self, order: np.ndarray) -> "Strokes":
        return replace(self, order=np.asarray(order, dtype=np.int32))

    def validate(self) -> None:
        """Raise SandwarpError unless sizes are within the limits, shapes and offsets consistent,
        and every value finite and in range (see ``MAX_SIDE`` … ``MAX_ANGLE``)."""
        check_sizes(self.height, self.width, self.n_strokes + 1, self.n_kernels)
        n, p = self.n_strokes, self.n_kernels
        if self.offsets.ndim != 1 or n < 0 or self.offsets[0] != 0 or self.offsets[-1] != p \
                or np.any(self.counts < 1):
            raise SandwarpError("strokes: offsets must start at 0, end at the kernel count and grow by ≥ 1")
        expected = {"means": (p, 2), "angles": (p,), "scales": (n, 2), "opacity": (n,),
                    "region": (n,), "layer": (n,), "order": (n,), "kind": (n,), "background": (3,),
                    "absorption": (3,)}
        for name, shape in expected.items():
            got = getattr(self, name).shape
            if got != shape:
                raise SandwarpError(f"strokes: {name} has shape {got}, expected {shape}")
        for name in ("means", "angles", "scales", "opacity", "background", "absorption"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise SandwarpError(f"strokes: {name} contains NaN or infinity")
        if self.kind.dtype.kind not in "iu" or not np.all((self.kind == DEPOSIT) | (self.kind == WIPE)):
            raise SandwarpError(f"strokes: kind must hold 0 (deposit) or 1 (wipe), found {_bad_kind(self.kind)}")
        side = max(self.height, self.width)
        ranges = {"opacity": (0.0, 1.0), "background": (0.0, 1.0), "absorption": (0.0, 1.0),
                  "scales": (MIN_SCALE, MAX_SCALE_FACTOR * side),
                  "means": (-MAX_SCALE_FACTOR * side, MAX_SCALE_FACTOR * side), "angles": (-MAX_ANGLE, MAX_ANGLE)}
        for name, (lo, hi) in ranges.items():
            values = getattr(self, name)
            if values.size and (values.min() < lo or values.max() > hi):
                bad = values.min() if values.min() < lo else values.max()
                raise SandwarpError(f"strokes: {name} must lie in [{lo:g}, {hi:g}], found {float(bad):g}")


def _bad_kind(kind: np.ndarray) -> str:
    if kind.dtype.kind not in "iu":
        return f"dtype {kind.dtype}"
    return repr(int(kind[(kind != DEPOSIT) & (kind != WIPE)][0]))


def check_sizes(height: int, width: int, n_offsets: int, n_kernels: int) -> None:
    """Refuse an image size, stroke count (``n_offsets`` = N + 1) or kernel count beyond the limits."""
    if not (1 <= height <= MAX_SIDE and 1 <= width <= MAX_SIDE):
        raise SandwarpError(f"strokes: image size {height}x{width} px; each side must be in [1, {MAX_SIDE}]")
    if not 1 <= n_offsets <= MAX_STROKES + 1:
        raise SandwarpError(f"strokes: offsets of length {n_offsets} (at most {MAX_STROKES:,} strokes, offsets "
                            f"has N + 1 entries)")
    if n_kernels > MAX_KERNELS:
        raise SandwarpError(f"strokes: means holds {n_kernels:,} kernels (at most {MAX_KERNELS:,})")


def save_strokes(path: str | os.PathLike, strokes: Strokes) -> None:
    """Write ``strokes.npz`` atomically (validated first)."""
    strokes.validate()
    arrays = dict(
        format=np.array(STROKES_FORMAT),
        height=np.int32(strokes.height), width=np.int32(strokes.width),
        background=strokes.background.astype(np.float32), absorption=strokes.absorption.astype(np.float32),
        offsets=strokes.offsets.astype(np.int32), means=strokes.means.astype(np.float32),
        angles=strokes.angles.astype(np.float32), scales=strokes.scales.astype(np.float32),
        opacity=strokes.opacity.astype(np.float32), region=strokes.region.astype(np.int32),
        layer=strokes.layer.astype(np.int32), order=strokes.order.astype(np.int32),
        kind=strokes.kind.astype(np.int8), profile=np.array(KERNEL_PROFILE),
        meta=np.array(json.dumps(strokes.meta)),
    )
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)


def load_strokes(path: str | os.PathLike, require_order: bool = False) -> Strokes:
    """Read and validate ``strokes.npz`` (version 2, or version 1 as all deposits); refuse other
    format versions with a clear message.

    Every member's shape and dtype is checked from its header before it is read (sizes within
    ``MAX_SIDE``, ``MAX_STROKES``, ``MAX_KERNELS``), then the values (``Strokes.validate``).
    Raises SandwarpError (one line naming the file) for anything else.
    """
    path = Path(path)
    with NpzArrays(path, "strokes") as z:
        fmt = z.check_format(READ_FORMATS)
        z.require(["height", "width", "background", "absorption", "offsets", "means", "angles", "scales",
                   "opacity", "region", "layer"])
        if fmt == STROKES_FORMAT and "kind" not in z:
            raise SandwarpError(f"{path}: a {STROKES_FORMAT} file must hold kind (0 deposit, 1 wipe per stroke)")
        if "order" not in z and require_order:
            raise SandwarpError(f"{path} has no drawing order (run `sandwarp fit` to make one)")
        profile = z.string("profile", max_chars=200) if "profile" in z else KERNEL_PROFILE
        if profile != KERNEL_PROFILE:
            raise SandwarpError(f"{path} has kernel profile {profile[:40]!r}; this sandwarp renders {KERNEL_PROFILE!r}")
        # sizes from the headers, before any array is read
        n1 = z.numeric("offsets", (None,), integer=True).shape[0]
        p = z.numeric("means", (None, 2)).shape[0]
        try:
            check_sizes(1, 1, n1, p)
        except SandwarpError as exc:
            raise SandwarpError(f"{path}: {exc}") from None
        n = n1 - 1
        z.numeric_where_present((("angles", (p,), False), ("scales", (n, 2), False), ("opacity", (n,), False),
                                 ("region", (n,), True), ("layer", (n,), True), ("order", (n,), True),
                                 ("kind", (n,), True), ("background", (3,), False), ("absorption", (3,), False)))
        height = z.scalar_int("height", 1, MAX_SIDE)
        width = z.scalar_int("width", 1, MAX_SIDE)
        meta = z.json_meta("meta", MAX_META_CHARS)
        arrays = {}
        for key in ("offsets", "region", "layer", "order", "kind"):
            if key in z and (key != "kind" or fmt == STROKES_FORMAT):
                arrays[key] = z.read(key)
                if not int32_range(arrays[key]):
                    raise SandwarpError(f"{path}: {key} holds integers beyond 32 bits")
        with np.errstate(over="ignore", invalid="ignore"):  # float64 beyond float32 becomes inf: refused below
            floats = {key: z.read(key).astype(np.float32) for key in
                      ("background", "absorption", "means", "angles", "scales", "opacity")}
    strokes = Strokes(
        height=height, width=width, background=floats["background"], absorption=floats["absorption"],
        offsets=arrays["offsets"].astype(np.int32), means=floats["means"], angles=floats["angles"],
        scales=floats["scales"], opacity=floats["opacity"], region=arrays["region"].astype(np.int32),
        layer=arrays["layer"].astype(np.int32),
        order=arrays["order"].astype(np.int32) if "order" in arrays else np.arange(n, dtype=np.int32),
        meta=meta if isinstance(meta, dict) else {},
        kind=arrays["kind"] if "kind" in arrays else np.zeros(n, dtype=np.int8),
    )
    try:
        strokes.validate()
    except SandwarpError as exc:
        raise SandwarpError(f"{path}: {exc}") from None
    strokes.kind = strokes.kind.astype(np.int8)  # 0 or 1, checked above
    if require_order and not np.array_equal(np.sort(strokes.order), np.arange(n)):
        raise SandwarpError(f"{path}: order is not a permutation of the strokes")
    return strokes


def coherent_fraction(strokes: Strokes, factor: float = 2.0, groups: np.ndarray | None = None) -> float:
    """Fraction of curves whose every pair of neighbouring points is closer than ``factor`` × σ_long.

    A curve is a stroke, or with ``groups`` ((N,) ids) the points of all strokes sharing an id,
    in stroke order (e.g. the one-point strokes grown from one initial curve in the CG ablation),
    with σ_long the larger of the two neighbours' long-axis σ. One-point curves count as coherent.
    This is the "strokes stay strokes" figure of fit.json.
    """
    if strokes.n_strokes == 0:
        return 1.0
    groups = np.arange(strokes.n_strokes) if groups is None else np.asarray(groups)
    point_stroke = strokes.point_stroke
    point_group = groups[point_stroke]
    seq = np.argsort(point_group, kind="stable")
    g, pts, sigma = point_group[seq], strokes.means[seq], strokes.scales.max(axis=1)[point_stroke[seq]]
    same = g[:-1] == g[1:]
    gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    limit = factor * np.maximum(sigma[:-1], sigma[1:])
    ids, g_index = np.unique(g, return_inverse=True)
    broken = np.zeros(len(ids), dtype=bool)
    np.logical_or.at(broken, g_index[:-1][same], gaps[same] >= limit[same])
    return float(1.0 - broken.mean())
