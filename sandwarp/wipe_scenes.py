"""Images with light marks inside dark areas, where wipe strokes matter (the suite of
``examples/benchmarks/wipe_gain.py``).

Sand artists draw light lines, stars, highlights and text into a covered area with a finger or
a brush. These pictures are made of exactly that: a dark field and light marks in it, built at
run time with numpy and OpenCV (nothing is downloaded), plus skimage photographs of the same
kind. Each synthetic scene is a function ``(size, rng) → (H, W, 3) float32 RGB in [0, 1]`` with
``size`` the long side in pixels; all lengths scale with it.

- ``starfield``: a night sky (vertical gradient, a faint milky band) with stars of several sizes
  and brightnesses, a few with a halo;
- ``light_text``: lines of light text in several fonts on a dark board;
- ``light_lines``: light curves (Bézier, several widths) on a dark ground, as drawn with a finger;
- ``whiskers``: a dark cat silhouette on a light ground, with light whiskers and eyes;
- ``night_city``: dark buildings under a night sky, lit windows, a moon and street lamps.

``PHOTOGRAPHS`` names skimage.data photographs with light marks on dark (galaxies on black, a
night launch, coins on a dark cloth); ``ORDINARY`` names ordinary ones, the control set.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

PHOTOGRAPHS = ("hubble_deep_field", "rocket", "coins")
ORDINARY = ("astronaut", "chelsea", "coffee")


def _canvas(size: int, aspect: float) -> tuple[int, int]:
    """(H, W) px of a picture of long side ``size`` and width/height ``aspect``."""
    if aspect >= 1:
        return max(8, round(size / aspect)), size
    return size, max(8, round(size * aspect))


def _vertical_gradient(h: int, w: int, top, bottom) -> np.ndarray:
    t = np.linspace(0.0, 1.0, h, dtype=np.float32)[:, None, None]
    return np.broadcast_to((1 - t) * np.asarray(top, np.float32) + t * np.asarray(bottom, np.float32),
                           (h, w, 3)).copy()


def _blend(image: np.ndarray, mask: np.ndarray, colour) -> None:
    """image ← image·(1 − mask) + colour·mask in place; ``mask`` (H, W) in [0, 1]."""
    m = np.clip(mask, 0.0, 1.0)[..., None]
    image *= 1.0 - m
    image += m * np.asarray(colour, np.float32)


def _soft(mask_u8: np.ndarray, sigma: float) -> np.ndarray:
    """A drawn 0/255 mask as float in [0, 1], lightly anti-aliased (Gaussian σ px)."""
    m = mask_u8.astype(np.float32) / 255.0
    return cv2.GaussianBlur(m, (0, 0), sigma) if sigma > 0 else m


def starfield(size: int = 256, rng: np.random.Generator | None = None) -> np.ndarray:
    rng = rng or np.random.default_rng(0)
    h, w = _canvas(size, 1.5)
    img = _vertical_gradient(h, w, (0.02, 0.03, 0.09), (0.07, 0.07, 0.16))
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    band = np.exp(-0.5 * ((yy - (0.25 * h + 0.4 * xx * h / w)) / (0.08 * h)) ** 2)  # a faint milky band
    _blend(img, 0.12 * band, (0.55, 0.55, 0.7))
    n = int(0.0022 * h * w / (size / 256) ** 2)  # as many stars at every size
    xs, ys = rng.uniform(0, w, n), rng.uniform(0, h, n)
    radius = size / 256 * rng.choice([0.7, 1.0, 1.4, 2.2], size=n, p=[0.45, 0.3, 0.17, 0.08])
    bright = rng.uniform(0.55, 1.0, n)
    for x, y, r, b in zip(xs, ys, radius, bright):
        d2 = (xx - x) ** 2 + (yy - y) ** 2
        core = np.exp(-0.5 * d2 / r ** 2)
        _blend(img, b * core, (1.0, 0.97, 0.9))
        if r > 2.0 * size / 256:  # the brightest have a halo
            _blend(img, 0.25 * np.exp(-0.5 * d2 / (3 * r) ** 2), (0.8, 0.85, 1.0))
    return np.clip(img, 0, 1)


def light_text(size: int = 256, rng: np.random.Generator | None = None) -> np.ndarray:
    rng = rng or np.random.default_rng(0)
    h, w = _canvas(size, 1.4)
    img = _vertical_gradient(h, w, (0.08, 0.1, 0.09), (0.05, 0.06, 0.06))  # a dark board
    mask = np.zeros((h, w), np.uint8)
    lines = ["SAND ART", "wipe & draw", "light 2026", "Night Sky"]
    fonts = [cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_COMPLEX, cv2.FONT_HERSHEY_TRIPLEX]
    for k, (text, font) in enumerate(zip(lines, fonts)):
        scale = size / 256 * rng.uniform(0.8, 1.1)
        thick = max(1, round(size / 256 * rng.choice([1, 2, 2, 3])))
        (tw, _), _ = cv2.getTextSize(text, font, scale, thick)
        x = int(rng.uniform(0.03 * w, max(0.03 * w + 1, w - tw - 0.03 * w)))
        y = int((k + 0.8) * h / (len(lines) + 0.2))
        cv2.putText(mask, text, (x, y), font, scale, 255, thick, cv2.LINE_AA)
    _blend(img, _soft(mask, 0.4 * size / 256), (0.95, 0.93, 0.85))
    return np.clip(img, 0, 1)


def _bezier(p0, p1, p2, p3, n: int = 64) -> np.ndarray:
    t = np.linspace(0, 1, n)[:, None]
    return ((1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t ** 2 * p2 + t ** 3 * p3)


def light_lines(size: int = 256, rng: np.random.Generator | None = None) -> np.ndarray:
    rng = rng or np.random.default_rng(0)
    h, w = _canvas(size, 1.25)
    img = _vertical_gradient(h, w, (0.12, 0.08, 0.05), (0.06, 0.04, 0.03))
    mask = np.zeros((h, w), np.uint8)
    for _ in range(9):
        pts = rng.uniform([0, 0], [w, h], size=(4, 2))
        curve = _bezier(*pts).astype(np.int32).reshape(-1, 1, 2)
        thick = max(1, round(size / 256 * rng.choice([1, 2, 3, 5])))
        cv2.polylines(mask, [curve], False, 255, thick, cv2.LINE_AA)
    for _ in range(3):  # a few small spirals, as a fingertip draws them
        c = rng.uniform([0.15 * w, 0.15 * h], [0.85 * w, 0.85 * h])
        t = np.linspace(0, 4 * np.pi, 120)
        r = (0.012 + 0.004 * t) * size
        spiral = (c + np.stack([r * np.cos(t), r * np.sin(t)], 1)).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(mask, [spiral], False, 255, max(1, round(2 * size / 256)), cv2.LINE_AA)
    _blend(img, _soft(mask, 0.4 * size / 256), (0.93, 0.88, 0.75))
    return np.clip(img, 0, 1)


def whiskers(size: int = 256, rng: np.random.Generator | None = None) -> np.ndarray:
    rng = rng or np.random.default_rng(0)
    h, w = _canvas(size, 1.3)
    img = _vertical_gradient(h, w, (0.85, 0.8, 0.7), (0.7, 0.65, 0.55))
    s = size / 256
    body = np.zeros((h, w), np.uint8)
    cx, cy = int(0.42 * w + rng.uniform(-0.03, 0.03) * w), int(0.45 * h)
    hr = int(45 * s)  # head radius
    cv2.circle(body, (cx, cy), hr, 255, -1, cv2.LINE_AA)
    for side in (-1, 1):  # ears
        ear = np.array([[cx + side * 0.85 * hr, cy - 0.35 * hr], [cx + side * 0.85 * hr, cy - 1.45 * hr],
                        [cx + side * 0.2 * hr, cy - 0.85 * hr]], np.int32)
        cv2.fillPoly(body, [ear], 255, cv2.LINE_AA)
    cv2.ellipse(body, (int(cx + 1.6 * hr), int(cy + 1.6 * hr)), (int(1.9 * hr), int(1.1 * hr)), -15, 0, 360, 255, -1,
                cv2.LINE_AA)
    tail = _bezier(*np.array([[cx + 3.3 * hr, cy + 2.0 * hr], [cx + 4.3 * hr, cy + 1.5 * hr],
                              [cx + 3.9 * hr, cy + 0.2 * hr], [cx + 4.4 * hr, cy - 0.3 * hr]]))
    cv2.polylines(body, [tail.astype(np.int32).reshape(-1, 1, 2)], False, 255, max(2, int(11 * s)), cv2.LINE_AA)
    _blend(img, _soft(body, 0.6 * s), (0.1, 0.08, 0.07))
    light = np.zeros((h, w), np.uint8)
    for side in (-1, 1):
        for k in range(4):  # whiskers fan out from the muzzle, beyond the face
            a = np.deg2rad(-14 + 10 * k + rng.uniform(-3, 3))
            start = np.array([cx + side * 0.22 * hr, cy + 0.35 * hr])
            end = start + 1.5 * hr * np.array([side * np.cos(a), np.sin(a)])
            mid = 0.5 * (start + end) + np.array([0, -0.12 * hr])
            curve = _bezier(start, mid, mid, end, 32).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(light, [curve], False, 255, max(1, round(1.3 * s)), cv2.LINE_AA)
        cv2.ellipse(light, (int(cx + side * 0.42 * hr), int(cy - 0.15 * hr)), (int(0.16 * hr), int(0.1 * hr)),
                    0, 0, 360, 255, -1, cv2.LINE_AA)  # eyes
    # whiskers are light on the dark face and nearly vanish against the light ground
    _blend(img, _soft(light, 0.4 * s), (0.95, 0.92, 0.82))
    return np.clip(img, 0, 1)


def night_city(size: int = 256, rng: np.random.Generator | None = None) -> np.ndarray:
    rng = rng or np.random.default_rng(0)
    h, w = _canvas(size, 1.5)
    s = size / 256
    img = _vertical_gradient(h, w, (0.03, 0.04, 0.12), (0.12, 0.1, 0.2))
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    mx, my, mr = 0.8 * w, 0.2 * h, 11 * s
    _blend(img, np.clip(mr + 0.5 - np.hypot(xx - mx, yy - my), 0, 1), (0.95, 0.93, 0.8))  # moon
    for x, y in rng.uniform([0, 0], [w, 0.4 * h], size=(25, 2)):
        _blend(img, 0.8 * np.exp(-0.5 * ((xx - x) ** 2 + (yy - y) ** 2) / (0.8 * s) ** 2), (1, 1, 0.95))
    towers = np.zeros((h, w), np.uint8)
    windows = np.zeros((h, w), np.uint8)
    x = 0
    while x < w:
        bw = int(rng.uniform(22, 48) * s)
        top = int(rng.uniform(0.3, 0.62) * h)
        cv2.rectangle(towers, (x, top), (x + bw - 2, h), 255, -1)
        wx, wy, gap = max(2, int(3 * s)), max(2, int(4 * s)), max(2, int(4 * s))
        for yw in range(top + gap, h - gap, wy + gap):
            for xw in range(x + gap, x + bw - gap - wx, wx + gap):
                if rng.random() < 0.4:  # lit
                    cv2.rectangle(windows, (xw, yw), (xw + wx - 1, yw + wy - 1), 255, -1)
        x += bw
    _blend(img, _soft(towers, 0.5 * s), (0.05, 0.05, 0.07))
    _blend(img, _soft(windows, 0.4 * s), (0.98, 0.85, 0.5))
    lamps = np.zeros((h, w), np.float32)
    for lx in np.linspace(0.08 * w, 0.92 * w, 6):  # street lamps with a glow
        lamps += np.exp(-0.5 * ((xx - lx) ** 2 + (yy - 0.9 * h) ** 2) / (2.0 * s) ** 2)
    _blend(img, np.clip(lamps, 0, 1), (1.0, 0.9, 0.6))
    return np.clip(img, 0, 1)


SCENES: dict[str, Callable[..., np.ndarray]] = {
    "starfield": starfield, "light_text": light_text, "light_lines": light_lines,
    "whiskers": whiskers, "night_city": night_city,
}


def scene(name: str, size: int = 256, seed: int = 0) -> np.ndarray:
    """The synthetic scene ``name`` (a key of ``SCENES``): (H, W, 3) float32 RGB in [0, 1]."""
    if name not in SCENES:
        raise KeyError(f"no scene {name!r}; scenes: {', '.join(SCENES)}")
    return SCENES[name](size, np.random.default_rng(seed)).astype(np.float32)


def photograph(name: str) -> np.ndarray:
    """skimage.data.<name>() as (H, W, 3) float32 RGB in [0, 1] (grey images repeated)."""
    import skimage.data

    image = np.asarray(getattr(skimage.data, name)())
    if image.ndim == 2:
        image = np.stack([image] * 3, axis=-1)
    return image[..., :3].astype(np.float32) / 255.0


def suite_image(name: str, size: int = 256, seed: int = 0) -> np.ndarray:
    """A scene, or a photograph of ``PHOTOGRAPHS`` / ``ORDINARY`` (any skimage.data name), by name."""
    return scene(name, size, seed) if name in SCENES else photograph(name)
