"""The fitted strokes (``strokes.npz``, format ``sandwarp.strokes/1``; see README, Files).

A file names the kernel profile its density was fitted with (key ``profile``); this sandwarp
writes and renders ``gaussian-3sigma``, the Gaussian with compact support at 3σ,
G(q) = (e^{−q/2} − e^{−4.5}) / (1 − e^{−4.5}) for q < 9, else 0. A file without the key was
written before the key existed, all with that profile.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from sandwarp.atomic import atomic_path
from sandwarp.errors import SandwarpError

STROKES_FORMAT = "sandwarp.strokes/1"
KERNEL_PROFILE = "gaussian-3sigma"  # the profile of kernels/splat.py


@dataclass
class Strokes:
    """N strokes with P Gaussian kernels in all, in image pixels.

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

    @property
    def n_strokes(self) -> int:
        return int(self.offsets.shape[0] - 1)

    @property
    def n_kernels(self) -> int:
        return int(self.means.shape[0])

    @property
    def lengths(self) -> np.ndarray:
        """(N,) number of kernels of each stroke."""
        return np.diff(self.offsets)

    def stroke_points(self, i: int) -> slice:
        return slice(int(self.offsets[i]), int(self.offsets[i + 1]))

    def with_order(self, order: np.ndarray) -> "Strokes":
        return replace(self, order=np.asarray(order, dtype=np.int32))

    def validate(self) -> None:
        """Raise SandwarpError unless shapes, offsets and values are consistent and finite."""
        n, p = self.n_strokes, self.n_kernels
        if self.height < 1 or self.width < 1:
            raise SandwarpError(f"strokes: bad image size {self.height}x{self.width}")
        if self.offsets.ndim != 1 or n < 0 or self.offsets[0] != 0 or self.offsets[-1] != p \
                or np.any(np.diff(self.offsets) < 1):
            raise SandwarpError("strokes: offsets must start at 0, end at the kernel count and grow by ≥ 1")
        expected = {"means": (p, 2), "angles": (p,), "scales": (n, 2), "opacity": (n,),
                    "region": (n,), "layer": (n,), "order": (n,), "background": (3,), "absorption": (3,)}
        for name, shape in expected.items():
            got = getattr(self, name).shape
            if got != shape:
                raise SandwarpError(f"strokes: {name} has shape {got}, expected {shape}")
        for name in ("means", "angles", "scales", "opacity", "background", "absorption"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise SandwarpError(f"strokes: {name} contains NaN or infinity")
        if n and np.any(self.scales <= 0):
            raise SandwarpError("strokes: scales must be positive")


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
        profile=np.array(KERNEL_PROFILE), meta=np.array(json.dumps(strokes.meta)),
    )
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)


def load_strokes(path: str | os.PathLike, require_order: bool = False) -> Strokes:
    """Read and validate ``strokes.npz``; refuse other format versions with a clear message."""
    path = Path(path)
    if not path.is_file():
        raise SandwarpError(f"strokes file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise SandwarpError(f"cannot read strokes file {path}: {exc}") from None
    fmt = str(data.get("format", ""))
    if fmt != STROKES_FORMAT:
        raise SandwarpError(f"{path} has format {fmt!r}; this sandwarp reads {STROKES_FORMAT!r}")
    required = ["height", "width", "background", "absorption", "offsets", "means", "angles",
                "scales", "opacity", "region", "layer"]
    missing = [k for k in required if k not in data]
    if missing:
        raise SandwarpError(f"{path} lacks {', '.join(missing)}")
    if "order" not in data and require_order:
        raise SandwarpError(f"{path} has no drawing order (run `sandwarp fit` to make one)")
    profile = str(data.get("profile", KERNEL_PROFILE))
    if profile != KERNEL_PROFILE:
        raise SandwarpError(f"{path} has kernel profile {profile[:40]!r}; this sandwarp renders {KERNEL_PROFILE!r}")
    n = int(data["offsets"].shape[0]) - 1
    try:
        meta = json.loads(str(data["meta"])) if "meta" in data else {}
    except json.JSONDecodeError:
        raise SandwarpError(f"{path}: meta is not valid JSON") from None
    strokes = Strokes(
        height=int(data["height"]), width=int(data["width"]),
        background=data["background"].astype(np.float32), absorption=data["absorption"].astype(np.float32),
        offsets=data["offsets"].astype(np.int32), means=data["means"].astype(np.float32),
        angles=data["angles"].astype(np.float32), scales=data["scales"].astype(np.float32),
        opacity=data["opacity"].astype(np.float32), region=data["region"].astype(np.int32),
        layer=data["layer"].astype(np.int32),
        order=data["order"].astype(np.int32) if "order" in data else np.arange(n, dtype=np.int32),
        meta=meta,
    )
    strokes.validate()
    if require_order and sorted(strokes.order.tolist()) != list(range(n)):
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
    point_stroke = np.repeat(np.arange(strokes.n_strokes), strokes.lengths)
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
