"""A blank light table for the studio: an even layer of sand to draw into with the fingers."""

from __future__ import annotations

import numpy as np

from sandwarp.colour import composite
from sandwarp.errors import SandwarpError
from sandwarp.physics.material import SandMaterial
from sandwarp.physics.particles import Domain, Particles
from sandwarp.stylize import ABSORPTION, LIGHT_TABLE


def sand_layer(image_size: tuple[int, int] = (128, 128), budget: int = 20_000, canvas_width: float = 0.3,
               thickness: float = 2.0e-3, darkness: float = 0.6, seed: int = 0,
               material: SandMaterial | None = None) -> Particles:
    """About ``budget`` particles spread evenly over the whole canvas, at rest on the table.

    Args:
        image_size: (H, W) px of the picture the sand renders to.
        budget: particle count to aim for (the lattice rounds it).
        canvas_width: width of the picture on the table, m.
        thickness: height of the layer, m.
        darkness: the 2D density S the layer stands for: its render is max(b − c·S, 0) as in
            ``stylize`` (b the light table, c the sand's absorption), reached by Beer–Lambert.
        seed: jitter of the lattice (same seed, same sand).
        material: the sand (default dry sand).

    The grid cell is twice the particle spacing (8 particles per filled cell, as ``lift`` does).
    """
    h, w = image_size
    if min(h, w) < 4 or budget < 8 or not (canvas_width > 0 and thickness > 0 and 0 < darkness < 1):
        raise SandwarpError("sand layer: need a canvas of ≥ 4 px, ≥ 8 particles, positive sizes, 0 < darkness < 1")
    wpp = canvas_width / w
    size = np.array([w * wpp, h * wpp, thickness])
    spacing = (float(np.prod(size)) / budget) ** (1.0 / 3.0)
    counts = np.maximum(1, np.floor(size / spacing + 0.5)).astype(int)
    step = size / counts
    axes = [(np.arange(n) + 0.5) * s for n, s in zip(counts, step, strict=True)]
    x = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    x[:, :2] += rng.uniform(-0.25, 0.25, (len(x), 2)) * step[:2]
    m = len(x)
    cell = float(np.prod(step))
    dx = 2.0 * float(step.max())
    domain = Domain.around_canvas((h, w), wpp, dx, max(0.02, 6.0 * thickness))
    b = LIGHT_TABLE.astype(np.float64)
    tau = -np.log(np.maximum(composite(np.float64(darkness), b, ABSORPTION).astype(np.float64), b / 512.0) / b)
    particles = Particles(
        positions=x.astype(np.float32), velocities=np.zeros((m, 3), np.float32), volumes=np.full(m, cell, np.float32),
        stroke=np.full(m, -1, np.int32), gaussian=np.full(m, -1, np.int32),
        extinction=np.tile((tau / thickness).astype(np.float32), (m, 1)), domain=domain,
        material=material or SandMaterial(), background=LIGHT_TABLE.copy(),
        meta={"source": "studio sand layer", "thickness_m": thickness, "particle_spacing_m": float(step.max()),
              "seed": seed})
    particles.validate()
    return particles

