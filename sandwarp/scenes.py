"""Synthetic compositions with known subject masks, to judge a drawing order against .

``scene_suite(size, seed)`` draws the same list of square scenes every time: subjects drawn
in code (animals, figures, a bird, fishes, houses, trees, a letter, a star, a vase, a bottle)
with their own shading and grain, small (~5 % of the frame) to large (~30 %), lighter or
darker than what is behind them, either standing on a textured ground under a gradient sky
(feet in the ground band, top above the horizon) or in front of a wall that fills the frame.
Ground and wall textures are scikit-image's grass, gravel and brick photographs and
procedural noise, ripples, wood grain and plaster.

All placements are fractions of the frame, so a suite at another size is the same picture.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np
import skimage.data
from scipy import ndimage
from skimage import draw

RGB = tuple[float, float, float]


@dataclass
class Scene:
    """One composition.

    Attributes:
        name: a short unique name ("dog-meadow").
        image: (H, W, 3) float32 in [0, 1].
        subject: (H, W) bool, the union of the subjects' pixels.
        ground: (H, W) bool, the visible ground band (rows from ``horizon`` down, less the
            subjects); empty for a wall scene.
        horizon: first row of the ground band, or None for a wall filling the frame.
        texture: the ground's (or the wall's) texture: grass, gravel, brick, noise, ripples,
            wood or plaster.
    """

    name: str
    image: np.ndarray
    subject: np.ndarray
    ground: np.ndarray
    horizon: int | None
    texture: str


@dataclass(frozen=True)
class Backdrop:
    """What is behind the subjects: a ``texture`` coloured from ``dark`` to ``light`` filling the
    rows from ``horizon`` (fraction of the height; 0 = a wall filling the frame) down, under a
    sky graded from ``sky_top`` to ``sky_bottom``. ``zoom``: share of the texture photograph's
    width shown across the frame."""

    texture: str
    dark: RGB
    light: RGB
    horizon: float = 0.0
    sky_top: RGB = (0.0, 0.0, 0.0)
    sky_bottom: RGB = (0.0, 0.0, 0.0)
    zoom: float = 1.0


@dataclass(frozen=True)
class Placement:
    """A subject: ``shape`` (a key of SHAPES) centred at ``x`` with its base at ``base`` and
    ``height`` tall (fractions of the frame), coloured ``rgb``, facing left when ``mirror``."""

    shape: str
    x: float
    base: float
    height: float
    rgb: RGB
    mirror: bool = False


# ----------------------------------------------------------------------------- textures

def _normalise(a: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(a, [1, 99])
    return np.clip((a - lo) / max(hi - lo, 1e-6), 0, 1).astype(np.float32)


def _resize(a: np.ndarray, h: int, w: int) -> np.ndarray:
    interp = cv2.INTER_AREA if a.shape[0] > h else cv2.INTER_CUBIC
    return cv2.resize(a.astype(np.float32), (w, h), interpolation=interp)


def _noise(h: int, w: int, rng: np.random.Generator, coarse: int = 4, octaves: int = 4) -> np.ndarray:
    """(h, w) fractal value noise in [0, 1]: octaves of random grids from ``coarse`` cells across."""
    out = np.zeros((h, w), np.float32)
    for o in range(octaves):
        cells = coarse * 2 ** o
        out += 0.55 ** o * _resize(rng.random((max(2, cells * h // w), cells)), h, w)
    return _normalise(out)


@cache
def _photo_texture(name: str) -> np.ndarray:
    image = getattr(skimage.data, name)().astype(np.float32) / 255.0
    image.setflags(write=False)
    return image


def texture(kind: str, h: int, w: int, rng: np.random.Generator, zoom: float = 1.0) -> np.ndarray:
    """(h, w) float32 grey texture in [0, 1] of the given ``kind`` (see Scene.texture)."""
    if kind in ("grass", "gravel", "brick"):
        src = _photo_texture(kind)
        cw = int(src.shape[1] * zoom)
        ch = min(src.shape[0], max(8, round(cw * h / w)))
        y0, x0 = rng.integers(0, src.shape[0] - ch + 1), rng.integers(0, src.shape[1] - cw + 1)
        return _normalise(_resize(src[y0:y0 + ch, x0:x0 + cw], h, w))
    yy = np.arange(h, dtype=np.float32)[:, None] / w
    if kind == "noise":
        return _noise(h, w, rng, coarse=6, octaves=5)
    if kind == "ripples":  # wind ripples in sand: wavy crests across the frame
        crests = np.sin(2 * np.pi * (14 * yy + 1.2 * _noise(h, w, rng, coarse=2, octaves=2)))
        return _normalise(crests + 0.6 * _noise(h, w, rng, coarse=16, octaves=2))
    if kind == "wood":  # grain along x: stripes in y bent by stretched noise
        bend = _resize(rng.random((max(2, h // 6), 3)), h, w)
        return _normalise(np.sin(2 * np.pi * (20 * yy + 2.0 * bend)) + 0.4 * _noise(h, w, rng, coarse=24, octaves=1))
    if kind == "plaster":
        return _normalise(_noise(h, w, rng, coarse=3, octaves=3) + 0.35 * _noise(h, w, rng, coarse=32, octaves=2))
    raise ValueError(f"unknown texture {kind!r}")


def _colourise(t: np.ndarray, dark: RGB, light: RGB) -> np.ndarray:
    dark, light = np.asarray(dark, np.float32), np.asarray(light, np.float32)
    return dark + (light - dark) * t[..., None]


def backdrop_image(b: Backdrop, size: int, rng: np.random.Generator) -> tuple[np.ndarray, int | None]:
    """(size, size, 3) sky over ground (or a wall), and the horizon row (None for a wall)."""
    row = round(b.horizon * size)
    image = np.empty((size, size, 3), np.float32)
    if row > 0:
        t = (np.arange(row, dtype=np.float32) / max(row - 1, 1))[:, None]
        sky = _colourise(np.broadcast_to(t, (row, size)), b.sky_top, b.sky_bottom)
        image[:row] = sky * (0.97 + 0.06 * _noise(row, size, rng, coarse=3, octaves=2)[..., None])
    ground = _colourise(texture(b.texture, size - row, size, rng, b.zoom), b.dark, b.light)
    if row > 0:  # aerial perspective: the far ground takes some of the sky's colour
        haze = 0.35 * (1 - np.linspace(0, 1, size - row, dtype=np.float32)[:, None, None]) ** 2
        ground = ground * (1 - haze) + np.asarray(b.sky_bottom, np.float32) * haze
    image[row:] = ground
    return image, (row if row > 0 else None)


# ----------------------------------------------------------------------------- silhouettes

class Pen:
    """Draws a silhouette in its own units: u across (0 = the centre line, + = facing side),
    v up (0 = the base, 1 = the top), both in units of the subject's height; masks are
    (H, W) bool at pixel positions."""

    def __init__(self, shape: tuple[int, int], x: float, base: float, height: float, mirror: bool):
        self.shape, self.x, self.base, self.h = shape, x, base, height
        self.flip = -1.0 if mirror else 1.0

    def xy(self, u, v):
        return self.x + self.flip * np.asarray(u, float) * self.h, self.base - np.asarray(v, float) * self.h

    def poly(self, *uv) -> np.ndarray:
        x, y = self.xy(*zip(*uv))
        m = np.zeros(self.shape, bool)
        m[draw.polygon(y, x, self.shape)] = True
        return m

    def rect(self, u0, v0, u1, v1) -> np.ndarray:
        return self.poly((u0, v0), (u1, v0), (u1, v1), (u0, v1))

    def ellipse(self, u, v, ru, rv, angle: float = 0.0) -> np.ndarray:
        x, y = self.xy(u, v)
        m = np.zeros(self.shape, bool)
        m[draw.ellipse(y, x, max(rv * self.h, 0.5), max(ru * self.h, 0.5), self.shape,
                       rotation=self.flip * angle)] = True
        return m


Parts = list[tuple[np.ndarray, float]]  # (mask, tone) painted in order, later parts on top


def quadruped(p: Pen, leg: float = 0.5, neck: float = 0.3) -> Parts:
    """A four-legged animal standing, facing +u; ``leg`` and ``neck`` as shares of its height."""
    body_v = leg + 0.12
    legs = p.rect(-0.55, 0, -0.45, body_v) | p.rect(-0.38, 0, -0.29, body_v) \
        | p.rect(0.3, 0, 0.39, body_v) | p.rect(0.47, 0, 0.56, body_v)
    head_v = min(body_v + neck + 0.12, 0.9)
    tail = p.poly((-0.62, body_v + 0.05), (-0.86, body_v + 0.28), (-0.81, body_v + 0.31), (-0.6, body_v + 0.14))
    neck_part = p.poly((0.38, body_v), (0.68, head_v), (0.82, head_v - 0.06), (0.62, body_v - 0.05))
    head = p.ellipse(0.78, head_v, 0.14, 0.09, 0.3) | p.ellipse(0.92, head_v - 0.05, 0.1, 0.055)
    ear = p.poly((0.7, head_v + 0.05), (0.74, 1.0), (0.8, head_v + 0.06))
    return [(legs, 0.8), (p.ellipse(0, body_v, 0.66, 0.17), 1.0), (tail, 0.85), (neck_part, 0.95),
            (head, 1.08), (ear, 0.8), (p.ellipse(0.82, head_v + 0.01, 0.025, 0.025), 0.3)]


def figure(p: Pen) -> Parts:
    """A standing human figure, arms a little out."""
    return [(p.poly((-0.09, 0.5), (0.0, 0.5), (-0.035, 0), (-0.105, 0)) |
             p.poly((0.0, 0.5), (0.09, 0.5), (0.105, 0), (0.035, 0)), 0.7),
            (p.poly((-0.13, 0.8), (-0.17, 0.78), (-0.24, 0.5), (-0.2, 0.49)) |
             p.poly((0.13, 0.8), (0.17, 0.78), (0.24, 0.5), (0.2, 0.49)), 0.9),
            (p.poly((-0.15, 0.82), (0.15, 0.82), (0.12, 0.47), (-0.12, 0.47)), 1.0),
            (p.rect(-0.03, 0.8, 0.03, 0.86), 1.05),
            (p.ellipse(0, 0.925, 0.06, 0.075), 1.15)]


def bird(p: Pen) -> Parts:
    """A bird in flight, wings up and down."""
    return [(p.poly((-0.1, 0.52), (0.2, 0.55), (0.05, 0.78), (-0.3, 1.0), (-0.2, 0.72)), 0.85),
            (p.poly((-0.32, 0.5), (-0.58, 0.6), (-0.5, 0.5), (-0.58, 0.4)), 0.75),
            (p.ellipse(0, 0.5, 0.36, 0.11), 1.0),
            (p.ellipse(0.35, 0.57, 0.11, 0.1), 1.05),
            (p.poly((0.44, 0.6), (0.58, 0.55), (0.44, 0.52)), 0.5),
            (p.poly((-0.1, 0.46), (0.18, 0.46), (0.0, 0.25), (-0.38, 0.0), (-0.22, 0.3)), 0.7)]


def fish(p: Pen) -> Parts:
    """A fish swimming, with tail, fins and stripes."""
    body = p.ellipse(0, 0.5, 0.6, 0.3)
    stripes = body & (p.rect(-0.2, 0, -0.08, 1) | p.rect(0.12, 0, 0.22, 1))
    return [(p.poly((-0.5, 0.5), (-0.95, 0.9), (-0.85, 0.5), (-0.95, 0.1)), 0.8),
            (p.poly((-0.25, 0.7), (0.1, 0.78), (0.2, 0.72), (-0.1, 1.0)), 0.75),
            (body, 1.0), (stripes, 0.7),
            (p.ellipse(0.38, 0.56, 0.05, 0.05), 0.2)]


def house(p: Pen) -> Parts:
    """A house: walls, roof, chimney, door and windows."""
    windows = p.rect(-0.36, 0.3, -0.16, 0.48) | p.rect(0.16, 0.3, 0.36, 0.48)
    return [(p.rect(0.22, 0.7, 0.34, 0.98), 0.55),
            (p.rect(-0.45, 0, 0.45, 0.6), 1.0),
            (p.poly((-0.58, 0.58), (0.58, 0.58), (0.0, 0.92)), 0.55),
            (p.rect(-0.08, 0, 0.08, 0.34), 0.45), (windows, 0.35)]


def tree(p: Pen) -> Parts:
    """A broad-leaved tree: trunk and a crown of overlapping masses."""
    return [(p.poly((-0.08, 0), (0.08, 0), (0.04, 0.5), (-0.04, 0.5)), 0.45),
            (p.ellipse(0, 0.68, 0.3, 0.22) | p.ellipse(-0.2, 0.6, 0.18, 0.14), 0.9),
            (p.ellipse(0.16, 0.78, 0.2, 0.17), 1.05),
            (p.ellipse(-0.08, 0.86, 0.18, 0.13), 1.15)]


def letter_a(p: Pen) -> Parts:
    """The capital letter A (with its counter cut out)."""
    outer = p.poly((-0.45, 0), (-0.27, 0), (-0.19, 0.26), (0.19, 0.26), (0.27, 0),
                   (0.45, 0), (0.09, 1), (-0.09, 1))
    return [(outer & ~p.poly((-0.12, 0.42), (0.12, 0.42), (0, 0.76)), 1.0)]


def star(p: Pen) -> Parts:
    """A five-pointed star glyph, a lighter inner star on it."""
    k = np.arange(10)
    r = np.where(k % 2 == 0, 0.5, 0.2)

    def outline(scale: float) -> list[tuple[float, float]]:
        return [(scale * ri * np.sin(a), 0.5 + scale * ri * np.cos(a)) for ri, a in zip(r, k * np.pi / 5)]

    return [(p.poly(*outline(1.0)), 0.9), (p.poly(*outline(0.55)), 1.15)]


def vessel(p: Pen, profile: list[tuple[float, float]]) -> Parts:
    """A lathe-turned object from its (v, half-width) profile, with a highlight band."""
    right = [(w, v) for v, w in profile]
    body = p.poly(*right, *[(-w, v) for w, v in reversed(right)])
    return [(body, 1.0), (body & p.rect(-0.2, 0, -0.12, 1), 1.25)]


SHAPES = {
    "dog": lambda p: quadruped(p, leg=0.42, neck=0.22),
    "horse": lambda p: quadruped(p, leg=0.5, neck=0.28),
    "figure": figure,
    "bird": bird,
    "fish": fish,
    "house": house,
    "tree": tree,
    "letter": letter_a,
    "star": star,
    "vase": lambda p: vessel(p, [(0, 0.16), (0.12, 0.3), (0.38, 0.36), (0.66, 0.2), (0.82, 0.1),
                                 (0.93, 0.11), (1.0, 0.18)]),
    "bottle": lambda p: vessel(p, [(0, 0.17), (0.55, 0.17), (0.68, 0.1), (0.72, 0.06), (0.95, 0.06),
                                   (1.0, 0.075)]),
}


def paint_subject(image: np.ndarray, s: Placement, rng: np.random.Generator) -> np.ndarray:
    """Paint ``s`` onto ``image`` in place, shaded and grained; return its (H, W) bool mask.

    Value = part tone × a rounded rim (darker within ~5 % of the height of the outline) × light
    from the upper left (±18 %) × grain (±6 %), times the subject's colour.
    """
    size = image.shape[0]
    p = Pen(image.shape[:2], s.x * size, s.base * size, s.height * size, s.mirror)
    tone = np.zeros(image.shape[:2], np.float32)
    for mask, t in SHAPES[s.shape](p):
        tone[mask] = t
    mask = tone > 0
    rim = 1 - np.exp(-ndimage.distance_transform_edt(mask) / max(0.05 * p.h, 1.0))
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    light = np.clip(((p.x - xx) + (p.base - 0.5 * p.h - yy)) / (2 * p.h), -0.5, 0.5)
    grain = _noise(size, size, rng, coarse=max(4, size // 8), octaves=2) - 0.5
    value = tone * (0.65 + 0.35 * rim) * (1 + 0.36 * light) * (1 + 0.12 * grain)
    image[mask] = np.clip(np.asarray(s.rgb, np.float32) * value[mask, None], 0, 1)
    return mask


# ----------------------------------------------------------------------------- the suite

SKY_BLUE = ((0.42, 0.6, 0.88), (0.85, 0.9, 0.97))
SUNSET = ((0.25, 0.15, 0.35), (0.98, 0.7, 0.4))
DUSK = ((0.1, 0.12, 0.3), (0.85, 0.55, 0.6))
STORM = ((0.85, 0.87, 0.9), (0.4, 0.45, 0.55))
NIGHT = ((0.02, 0.03, 0.1), (0.12, 0.25, 0.3))
HAZE = ((0.95, 0.92, 0.7), (0.6, 0.75, 0.9))
VIOLET = ((0.55, 0.45, 0.7), (0.95, 0.9, 0.92))
WATER = ((0.75, 0.9, 0.95), (0.2, 0.45, 0.6))
ROOM = ((0.45, 0.4, 0.38), (0.85, 0.8, 0.72))

GRASS = ((0.1, 0.28, 0.06), (0.5, 0.72, 0.3))
BRICK = ((0.35, 0.12, 0.08), (0.75, 0.42, 0.3))

SPECS: list[tuple[str, Backdrop, list[Placement]]] = [
    ("dog-meadow", Backdrop("grass", *GRASS, 0.55, *SKY_BLUE, zoom=0.6),
     [Placement("dog", 0.5, 0.86, 0.4, (0.35, 0.22, 0.12))]),
    ("figure-beach", Backdrop("ripples", (0.7, 0.58, 0.4), (0.97, 0.9, 0.75), 0.6, *SUNSET),
     [Placement("figure", 0.4, 0.92, 0.6, (0.15, 0.17, 0.3))]),
    ("gull-dusk", Backdrop("gravel", (0.1, 0.1, 0.12), (0.45, 0.42, 0.4), 0.82, *DUSK, zoom=0.5),
     [Placement("bird", 0.5, 0.6, 0.34, (0.97, 0.97, 0.95))]),
    ("fish-wall", Backdrop("plaster", (0.05, 0.22, 0.28), (0.2, 0.42, 0.48)),
     [Placement("fish", 0.5, 0.74, 0.45, (1.0, 0.6, 0.2))]),
    ("house-hill", Backdrop("noise", (0.25, 0.3, 0.12), (0.55, 0.55, 0.3), 0.5, *STORM),
     [Placement("house", 0.45, 0.8, 0.55, (0.97, 0.93, 0.85))]),
    ("tree-field", Backdrop("grass", (0.4, 0.5, 0.15), (0.8, 0.85, 0.45), 0.62, *HAZE, zoom=0.8),
     [Placement("tree", 0.55, 0.94, 0.92, (0.08, 0.32, 0.1))]),
    ("letter-brick", Backdrop("brick", *BRICK, zoom=0.7),
     [Placement("letter", 0.5, 0.88, 0.74, (0.98, 0.92, 0.75))]),
    ("vase-table", Backdrop("wood", (0.35, 0.2, 0.1), (0.65, 0.45, 0.25), 0.68, *ROOM),
     [Placement("vase", 0.5, 0.93, 0.66, (0.12, 0.2, 0.55))]),
    ("bottle-brick", Backdrop("brick", (0.25, 0.25, 0.27), (0.55, 0.52, 0.5), zoom=0.5),
     [Placement("bottle", 0.64, 0.84, 0.5, (0.7, 0.95, 0.65))]),
    ("horse-night", Backdrop("gravel", (0.08, 0.08, 0.1), (0.32, 0.3, 0.3), 0.5, *NIGHT, zoom=0.8),
     [Placement("horse", 0.54, 0.96, 0.5, (0.95, 0.93, 0.9), mirror=True)]),
    ("two-figures", Backdrop("grass", *GRASS, 0.5, *SKY_BLUE),
     [Placement("figure", 0.3, 0.92, 0.66, (0.55, 0.1, 0.1)),
      Placement("figure", 0.7, 0.8, 0.44, (0.98, 0.97, 0.92))]),
    ("dog-under-tree", Backdrop("noise", (0.45, 0.32, 0.12), (0.78, 0.62, 0.35), 0.58, *STORM),
     [Placement("tree", 0.3, 0.84, 0.7, (0.1, 0.22, 0.1)),
      Placement("dog", 0.7, 0.9, 0.28, (0.96, 0.9, 0.78), mirror=True)]),
    ("cottage-far", Backdrop("grass", *GRASS, 0.4, *VIOLET, zoom=0.4),
     [Placement("house", 0.7, 0.52, 0.26, (0.92, 0.85, 0.7))]),
    ("star-wall", Backdrop("plaster", (0.08, 0.06, 0.2), (0.2, 0.16, 0.38)),
     [Placement("star", 0.5, 0.84, 0.68, (0.95, 0.8, 0.3))]),
    ("figure-brick", Backdrop("brick", *BRICK),
     [Placement("figure", 0.5, 0.97, 0.92, (0.12, 0.1, 0.1))]),
    ("fish-aquarium", Backdrop("gravel", (0.3, 0.28, 0.22), (0.8, 0.75, 0.6), 0.78, *WATER, zoom=0.35),
     [Placement("fish", 0.42, 0.55, 0.3, (0.18, 0.1, 0.25), mirror=True)]),
]


def scene_suite(size: int = 128, seed: int = 0) -> list[Scene]:
    """The suite's scenes at ``size`` × ``size`` px; the same ``(size, seed)`` gives the same arrays.

    ``seed`` varies the texture crops, noise and grain, never the composition.
    """
    scenes = []
    for index, (name, backdrop, placements) in enumerate(SPECS):
        rng = np.random.default_rng([seed, index])
        image, horizon = backdrop_image(backdrop, size, rng)
        subject = np.zeros((size, size), bool)
        for s in placements:
            subject |= paint_subject(image, s, rng)
        ground = np.zeros_like(subject)
        if horizon is not None:
            ground[horizon:] = True
        scenes.append(Scene(name, np.clip(image, 0, 1).astype(np.float32), subject, ground & ~subject,
                            horizon, backdrop.texture))
    return scenes
