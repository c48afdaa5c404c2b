"""Sand particles and their domain (``particles.npz``, format ``sandwarp.particles/1``; README, Files).

The file's arrays are ``positions``, ``velocities``, ``volumes``, ``stroke``, ``gaussian``, ``color``
(the extinction κ, read into ``Particles.extinction``: the key keeps its name, so the format is
unchanged), ``background``, and the JSON strings ``domain``, ``material`` and ``meta``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sandwarp import safe_json
from sandwarp.atomic import atomic_path
from sandwarp.errors import SandwarpError
from sandwarp.safe_npz import NpzArrays, int32_range
from sandwarp.kernels.mpm import BOUNDARY
from sandwarp.physics.material import SandMaterial

PARTICLES_FORMAT = "sandwarp.particles/1"
BOUNDARY_CELLS = int(BOUNDARY)  # padding cells where the boundary conditions act
MAX_NODES = 2**31 - 1  # grid nodes addressable with 32-bit indices
MAX_PARTICLES = 200_000_000  # lift's largest --budget
MAX_IMAGE_SIDE = 8192  # px (as strokes.npz)
MAX_SPEED = 100.0  # m/s: faster sand is a broken file (the CFL step would shrink to nothing)
MAX_VOLUME_CELLS = 8.0  # a particle's volume is at most this many grid cells dx³
MAX_EXTINCTION = 1e12  # 1/m
MAX_JSON_CHARS = 64 * 1024  # domain and material JSON strings
MAX_META_CHARS = 4 * 1024 * 1024


@dataclass(frozen=True)
class Domain:
    """The simulation grid: ``resolution`` nodes spaced ``dx`` (m) from ``origin`` (m).

    The light table is z = 0, the walls are the grid's x and y bounds.  x, y are image
    coordinates scaled by ``world_per_pixel`` (m/px): pixel (i, j) has its centre at
    ((j + 0.5)·w, (i + 0.5)·w).  ``image_size`` is (H, W) px of the picture the sand renders to.
    """

    origin: tuple[float, float, float]
    dx: float
    resolution: tuple[int, int, int]
    world_per_pixel: float
    image_size: tuple[int, int]

    @classmethod
    def around_canvas(cls, image_size: tuple[int, int], world_per_pixel: float, dx: float,
                      height: float) -> "Domain":
        """Grid covering the canvas (H·w × W·w m) and ``height`` m above the table, plus the
        boundary padding on every side; node ``BOUNDARY_CELLS`` along z lies on the table."""
        h, w = image_size
        pad = BOUNDARY_CELLS * dx
        size = (w * world_per_pixel, h * world_per_pixel, height)
        res = tuple(int(math.ceil(s / dx)) + 2 * BOUNDARY_CELLS + 1 for s in size)
        return cls(origin=(-pad, -pad, -pad), dx=float(dx), resolution=res,
                   world_per_pixel=float(world_per_pixel), image_size=(int(h), int(w)))

    @property
    def n_nodes(self) -> int:
        return int(np.prod(np.asarray(self.resolution, dtype=np.int64)))

    @property
    def upper(self) -> np.ndarray:
        """(3,) far corner of the grid, m."""
        return np.asarray(self.origin) + self.dx * np.asarray(self.resolution, dtype=np.float64)

    @property
    def floor_index(self) -> int:
        """Index along z of the node row on the light table (z = 0)."""
        return int(round(-self.origin[2] / self.dx))

    @property
    def canvas(self) -> tuple[float, float]:
        """(width, height) of the picture on the table, m."""
        return (self.image_size[1] * self.world_per_pixel, self.image_size[0] * self.world_per_pixel)

    def interior(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) corners (m) the solver keeps particles within: one cell inside the grid, z ≥ 0."""
        lo = np.asarray(self.origin, dtype=np.float64) + self.dx
        hi = np.asarray(self.origin, dtype=np.float64) + self.dx * (np.asarray(self.resolution) - 2)
        lo[2] = max(lo[2], 0.0)
        return lo, hi

    def validate(self) -> None:
        vals = list(self.origin) + [self.dx, self.world_per_pixel]
        if not all(math.isfinite(v) for v in vals):
            raise SandwarpError("particles: domain contains NaN or infinity")
        if self.dx <= 0 or self.world_per_pixel <= 0:
            raise SandwarpError("particles: domain dx and world_per_pixel must be positive")
        if len(self.resolution) != 3 or min(self.resolution) < 2 * BOUNDARY_CELLS + 3:
            raise SandwarpError(f"particles: domain resolution {list(self.resolution)} needs at least "
                                f"{2 * BOUNDARY_CELLS + 3} nodes per axis")
        if self.n_nodes > MAX_NODES:
            raise SandwarpError(f"particles: domain of {self.n_nodes:.3g} grid nodes is too large for memory "
                                f"(limit {MAX_NODES:.3g})")
        if len(self.image_size) != 2 or min(self.image_size) < 1 or max(self.image_size) > MAX_IMAGE_SIDE:
            raise SandwarpError(f"particles: bad domain image_size {list(self.image_size)} (each side in "
                                f"[1, {MAX_IMAGE_SIDE}] px)")
        if self.origin[2] > 0 or self.upper[2] <= 0:
            raise SandwarpError("particles: the domain must contain the light table (z = 0)")

    def to_json(self) -> str:
        return json.dumps({"origin": list(self.origin), "dx": self.dx, "resolution": list(self.resolution),
                           "world_per_pixel": self.world_per_pixel, "image_size": list(self.image_size)})

    @classmethod
    def from_json(cls, text: str) -> "Domain":
        try:
            d = safe_json.loads(text, max_depth=4, max_bytes=MAX_JSON_CHARS)
            ints = [v for key in ("resolution", "image_size") for v in d[key]]
            if any(isinstance(v, bool) or not isinstance(v, (int, float)) or v != int(v) for v in ints):
                raise ValueError("resolution and image_size must be integers")
            floats = [*d["origin"], d["dx"], d["world_per_pixel"]]
            if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in floats):
                raise ValueError("origin, dx and world_per_pixel must be numbers")
            dom = cls(origin=tuple(float(v) for v in d["origin"]), dx=float(d["dx"]),
                      resolution=tuple(int(v) for v in d["resolution"]),
                      world_per_pixel=float(d["world_per_pixel"]),
                      image_size=tuple(int(v) for v in d["image_size"]))
        except (KeyError, TypeError, ValueError, OverflowError) as exc:  # JSONLimitError is a ValueError
            reason = str(exc) if isinstance(exc, ValueError) else f"{type(exc).__name__}: {exc}"
            raise SandwarpError(f"particles: bad domain JSON ({reason[:200]})") from None
        if len(dom.origin) != 3:
            raise SandwarpError("particles: domain origin must have 3 numbers")
        dom.validate()
        return dom


@dataclass
class Particles:
    """M sand particles.

    Attributes:
        positions: (M, 3) float32, m.
        velocities: (M, 3) float32, m/s.
        volumes: (M,) float32 rest volume of each particle, m³ (mass = density · volume).
        stroke: (M,) int32 stroke the particle came from, −1 for none (e.g. poured sand).
        gaussian: (M,) int32 kernel (global point index of strokes.npz) it came from, −1 for none.
        extinction: (M, 3) float32 optical extinction of the sand per metre of column thickness,
            per RGB channel (Beer–Lambert κ, 1/m): the rendered colour is b · exp(−Σ κ · thickness).
            Stored under the key ``color`` in particles.npz (``sandwarp.particles/1``).
        domain: the grid.
        material: the sand.
        background: (3,) light-table colour b of the render (stored as an extra array; white when
            a file lacks it).
        meta: free JSON-able dict (how the particles were made).
    """

    positions: np.ndarray
    velocities: np.ndarray
    volumes: np.ndarray
    stroke: np.ndarray
    gaussian: np.ndarray
    extinction: np.ndarray
    domain: Domain
    material: SandMaterial = field(default_factory=SandMaterial)
    background: np.ndarray = field(default_factory=lambda: np.ones(3, dtype=np.float32))
    meta: dict = field(default_factory=dict)

    @property
    def count(self) -> int:
        return int(self.positions.shape[0])

    @property
    def masses(self) -> np.ndarray:
        """(M,) kg."""
        return self.material.density * self.volumes.astype(np.float64)

    def validate(self) -> None:
        """Raise SandwarpError unless shapes agree, values are finite and particles lie in the domain."""
        self.domain.validate()
        m = self.count
        expected = {"positions": (m, 3), "velocities": (m, 3), "volumes": (m,), "stroke": (m,),
                    "gaussian": (m,), "extinction": (m, 3), "background": (3,)}
        for name, shape in expected.items():
            got = getattr(self, name).shape
            if got != shape:
                raise SandwarpError(f"particles: {name} has shape {got}, expected {shape}")
        for name in ("positions", "velocities", "volumes", "extinction", "background"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise SandwarpError(f"particles: {name} contains NaN or infinity")
        if m > MAX_PARTICLES:
            raise SandwarpError(f"particles: {m:,} particles (at most {MAX_PARTICLES:,})")
        if m and np.any(self.volumes <= 0):
            raise SandwarpError("particles: volumes must be positive")
        if m and float(self.volumes.max()) > MAX_VOLUME_CELLS * self.domain.dx ** 3:
            raise SandwarpError(f"particles: a volume of {float(self.volumes.max()):.3g} m³ is more than "
                                f"{MAX_VOLUME_CELLS:g} grid cells (dx = {self.domain.dx:.3g} m)")
        if m and np.any(self.extinction < 0):
            raise SandwarpError("particles: extinction (file key color) must be ≥ 0")
        if m and float(self.extinction.max()) > MAX_EXTINCTION:
            raise SandwarpError(f"particles: extinction (file key color) must be ≤ {MAX_EXTINCTION:g} 1/m")
        if np.any(self.background < 0) or np.any(self.background > 1):
            raise SandwarpError("particles: background must lie in [0, 1]")
        if m and float(np.abs(self.velocities).max()) > MAX_SPEED:
            raise SandwarpError(f"particles: velocities must be within ±{MAX_SPEED:g} m/s")
        for name in ("stroke", "gaussian"):
            if m and int(getattr(self, name).min()) < -1:
                raise SandwarpError(f"particles: {name} must be ≥ −1")
        lo, hi = self.domain.interior()
        if m and (np.any(self.positions < lo - 1e-6) or np.any(self.positions > hi + 1e-6)):
            raise SandwarpError("particles: some positions lie outside the domain (or below the table)")


def save_particles(path: str | os.PathLike, particles: Particles) -> None:
    """Write ``particles.npz`` atomically (validated first)."""
    particles.validate()
    arrays = dict(
        format=np.array(PARTICLES_FORMAT),
        positions=particles.positions.astype(np.float32), velocities=particles.velocities.astype(np.float32),
        volumes=particles.volumes.astype(np.float32), stroke=particles.stroke.astype(np.int32),
        gaussian=particles.gaussian.astype(np.int32), color=particles.extinction.astype(np.float32),
        domain=np.array(particles.domain.to_json()), material=np.array(particles.material.to_json()),
        background=particles.background.astype(np.float32), meta=np.array(json.dumps(particles.meta)),
    )
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)


def read_header(z: NpzArrays) -> tuple[int, Domain]:
    """(particle count, domain) of an open particles.npz, from the headers and the domain JSON alone."""
    z.check_format((PARTICLES_FORMAT,))
    z.require(["positions", "velocities", "volumes", "stroke", "gaussian", "color", "domain", "material"])
    m = z.numeric("positions", (None, 3)).shape[0]
    if m > MAX_PARTICLES:
        raise z.error(f"{m:,} particles (at most {MAX_PARTICLES:,})")
    z.numeric_where_present((("velocities", (m, 3), False), ("volumes", (m,), False), ("stroke", (m,), True),
                             ("gaussian", (m,), True), ("color", (m, 3), False), ("background", (3,), False)))
    text = z.string("domain", MAX_JSON_CHARS)
    try:
        domain = Domain.from_json(text)
    except SandwarpError as exc:
        raise z.error(str(exc)) from None
    return m, domain


def particles_header(path: str | os.PathLike) -> tuple[int, Domain]:
    """(particle count, domain) of ``particles.npz`` without reading its arrays (for memory estimates)."""
    with NpzArrays(path, "particles") as z:
        return read_header(z)


def load_particles(path: str | os.PathLike) -> Particles:
    """Read and validate ``particles.npz``; refuse other format versions with a clear message.

    Every member's shape and dtype is checked from its header before it is read (at most
    ``MAX_PARTICLES``), then the values (``Particles.validate``); SandwarpError otherwise.
    """
    path = Path(path)
    with NpzArrays(path, "particles") as z:
        _count, domain = read_header(z)
        text = z.string("material", MAX_JSON_CHARS)
        try:
            material = SandMaterial.from_json(text)
        except SandwarpError as exc:
            raise SandwarpError(f"{path}: {exc}") from None
        meta = z.json_meta("meta", MAX_META_CHARS)
        ints = {}
        for key in ("stroke", "gaussian"):
            ints[key] = z.read(key)
            if not int32_range(ints[key]):
                raise SandwarpError(f"{path}: {key} holds integers beyond 32 bits")
        with np.errstate(over="ignore", invalid="ignore"):  # float64 beyond float32 becomes inf: refused below
            floats = {key: z.read(key).astype(np.float32) for key in
                      ("positions", "velocities", "volumes", "color") + (("background",) if "background" in z else ())}
    particles = Particles(
        positions=floats["positions"], velocities=floats["velocities"], volumes=floats["volumes"],
        stroke=ints["stroke"].astype(np.int32), gaussian=ints["gaussian"].astype(np.int32),
        extinction=floats["color"],
        domain=domain, material=material, background=floats.get("background", np.ones(3, np.float32)),
        meta=meta if isinstance(meta, dict) else {},
    )
    try:
        particles.validate()
    except SandwarpError as exc:
        raise SandwarpError(f"{path}: {exc}") from None
    return particles
