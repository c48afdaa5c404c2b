"""Rendering the sand: Beer–Lambert top-down view C = b·exp(−κD) and a shaded oblique view.

D is the column of sand above a pixel (thickness in m, as if packed at rest density: the sum
of particle volumes per pixel area) and κ the particles' extinction per metre
(``Particles.extinction``, key ``color`` of particles.npz), so the optical depth is
τ = Σ κ_p V_p / w² over the particles of a pixel.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from sandwarp.kernels import sand_render
from sandwarp.physics.particles import Particles
from sandwarp.warp_bridge import init_warp

SATURATION = 1.0 / 512.0  # the top view's darkest colour, as a share of b: where the 2D render is black, half an 8-bit level


def optical_depth_of(rgb: np.ndarray, background) -> np.ndarray:
    """(H, W, 3) optical depth τ = −ln(max(C, ε·b)/b) of an (H, W, 3) picture on the table colour b
    (ε = ``SATURATION``: where the picture is black the top view is half an 8-bit level above)."""
    b = np.asarray(background, np.float64).reshape(1, 1, 3)
    return -np.log(np.maximum(np.asarray(rgb, np.float64), SATURATION * b) / np.maximum(b, 1e-12))


FOOTPRINT_SCALE = 1.2  # footprint σ (px) at one particle per covered pixel; σ falls as the spacing, n^(−1/2)
FOOTPRINT_RANGE = (0.3, 4.0)  # px


def footprint_sigma(positions: np.ndarray, image_size: tuple[int, int], world_per_pixel: float) -> float:
    """Splat footprint σ (px) for a particle set: ``FOOTPRINT_SCALE`` · n^(−1/2), the mean horizontal
    spacing of the particles, with n the mean number of particles per pixel that holds sand, clamped
    to ``FOOTPRINT_RANGE``.  Wide enough to close the gaps between particles, narrow enough to keep
    detail once the colours are fitted to the picture (``lift``): fitted to the best σ of the lifted
    sand of 128-px preview fits of four photographs and two scenes with light marks in dark sand, at
    1.7, 5 and 25 particles per pixel (best 0.7–0.9, 0.45–0.55 and ≤ 0.35 px; smooth pictures take a
    wider one, line art a narrower one).  Fix it once per video, or frames flicker."""
    h, w = image_size
    if positions.shape[0] == 0:
        return 1.0
    j = np.clip((positions[:, 0] / world_per_pixel).astype(np.int64), 0, w - 1)
    i = np.clip((positions[:, 1] / world_per_pixel).astype(np.int64), 0, h - 1)
    covered = np.count_nonzero(np.bincount(i * w + j, minlength=h * w))
    return float(np.clip(FOOTPRINT_SCALE * (positions.shape[0] / covered) ** -0.5, *FOOTPRINT_RANGE))


def _splat(x: wp.array, volume: wp.array, extinction: wp.array, n: int, world_per_pixel: float, sigma: float,
           thickness: wp.array, depth: wp.array, device: str) -> None:
    """Zero ``thickness`` (H, W) and ``depth`` (H, W) vec3, then splat the first ``n`` particles into them."""
    thickness.zero_()
    depth.zero_()
    if n:
        wp.launch(sand_render.splat_columns, dim=n, device=device,
                  inputs=[x, volume, extinction, n, float(world_per_pixel), float(sigma), thickness, depth])


def column_maps(positions: np.ndarray, volumes: np.ndarray, extinction: np.ndarray, image_size: tuple[int, int],
                world_per_pixel: float, device: str = "cpu", sigma: float | None = None):
    """Column thickness (H, W) m and optical depth (H, W, 3) of M particles ((M,3) m, (M,) m³, (M,3) 1/m)."""
    init_warp()
    h, w = image_size
    if sigma is None:
        sigma = footprint_sigma(positions, image_size, world_per_pixel)
    n = int(positions.shape[0])
    thickness = wp.empty((h, w), dtype=float, device=device)
    depth = wp.empty((h, w), dtype=wp.vec3, device=device)
    _splat(wp.array(np.ascontiguousarray(positions, np.float32), dtype=wp.vec3, device=device),
           wp.array(np.ascontiguousarray(volumes, np.float32), dtype=float, device=device),
           wp.array(np.ascontiguousarray(extinction, np.float32), dtype=wp.vec3, device=device),
           n, world_per_pixel, sigma, thickness, depth, device)
    return thickness.numpy(), depth.numpy()


def gather_at_particles(positions: np.ndarray, image: np.ndarray, world_per_pixel: float, sigma: float,
                        device: str = "cpu") -> np.ndarray:
    """(M,) float32 mean of an (H, W) image over each particle's footprint (σ px), weighted as the splat
    spreads the particle (its adjoint); particles at (M, 3) m."""
    init_warp()
    n = int(positions.shape[0])
    out = wp.zeros(n, dtype=float, device=device)
    if n:
        wp.launch(sand_render.gather_footprint, dim=n, device=device,
                  inputs=[wp.array(np.ascontiguousarray(positions, np.float32), dtype=wp.vec3, device=device), n,
                          float(world_per_pixel), float(sigma),
                          wp.array(np.ascontiguousarray(image, np.float32), dtype=float, device=device), out])
    return out.numpy()


class Footprints:
    """The linear map from particle extinctions to the top view's optical depth, for fixed particles.

    τ(x) = Σ_p κ_p V_p Ŵ_p(x) / w², Ŵ_p the particle's footprint (σ px) normalised over the pixels it
    reaches (``kernels.sand_render``).  The positions (M, 3) m and volumes (M,) m³ are uploaded once;
    ``splat`` applies the map into the device array ``optical_depth`` and ``gather`` the footprint
    means of an image into ``gathered`` (V/w² · ``gathered`` is the transpose, ``column_scale`` V/w²);
    ``depth`` and ``adjoint`` are the same on host arrays.  For fits of the colours.
    """

    def __init__(self, positions: np.ndarray, volumes: np.ndarray, image_size: tuple[int, int],
                 world_per_pixel: float, sigma: float, device: str = "cpu"):
        init_warp()
        h, w = image_size
        self.device, self.world_per_pixel, self.sigma = device, float(world_per_pixel), float(sigma)
        self.n = int(positions.shape[0])
        self.x = wp.array(np.ascontiguousarray(positions, np.float32), dtype=wp.vec3, device=device)
        self.volume = wp.array(np.ascontiguousarray(volumes, np.float32), dtype=float, device=device)
        scale = np.asarray(volumes, np.float64) / self.world_per_pixel**2
        self.column_scale = wp.array(scale.astype(np.float32), dtype=float, device=device)  # (M,) V_p / w², m
        self.thickness = wp.empty((h, w), dtype=float, device=device)
        self.optical_depth = wp.empty((h, w), dtype=wp.vec3, device=device)
        self.gathered = wp.zeros(max(self.n, 1), dtype=wp.vec3, device=device)

    def splat(self, extinction: wp.array) -> None:
        """``optical_depth`` ← τ of the particles with the device extinctions κ (M,) vec3, 1/m."""
        _splat(self.x, self.volume, extinction, self.n, self.world_per_pixel, self.sigma, self.thickness,
               self.optical_depth, self.device)

    def gather(self, image: wp.array) -> None:
        """``gathered`` ← the footprint mean of the device (H, W) vec3 ``image`` at every particle."""
        if self.n:
            wp.launch(sand_render.gather_footprint, dim=self.n, device=self.device,
                      inputs=[self.x, self.n, self.world_per_pixel, self.sigma, image, self.gathered])

    def depth(self, extinction: np.ndarray) -> np.ndarray:
        """(H, W, 3) float64 optical depth τ of the particles with extinction κ (M, 3) 1/m."""
        self.splat(wp.array(np.ascontiguousarray(extinction, np.float32), dtype=wp.vec3, device=self.device))
        return self.optical_depth.numpy().astype(np.float64)

    def adjoint(self, image: np.ndarray) -> np.ndarray:
        """(M, 3) float64 Σ_x ∂τ_c(x)/∂κ_pc · g_c(x) of an (H, W, 3) image g: the gradient over κ of
        Σ_x g·τ."""
        self.gather(wp.array(np.ascontiguousarray(image, np.float32), dtype=wp.vec3, device=self.device))
        scale = self.column_scale.numpy()[: self.n].astype(np.float64)
        return self.gathered.numpy()[: self.n].astype(np.float64) * scale[:, None]


class TopView:
    """Top-down Beer–Lambert frames of particles that live on the device (a solver's arrays).

    The extinction κ (M, 3) 1/m of the particle slots is uploaded once; each ``render`` splats the
    device positions and volumes and applies b·exp(−τ) on the device, so only the (H, W, 3) frame
    comes back to the host.

    Args:
        extinction: (M, 3) κ of the slots, 1/m.
        image_size: (H, W) px of the frames.
        world_per_pixel: m a frame pixel.
        background: (3,) light-table colour b.
        device: where the particle arrays live.
        sigma: footprint σ px (``footprint_sigma``; fix it for a whole video).
    """

    def __init__(self, extinction: np.ndarray, image_size: tuple[int, int], world_per_pixel: float, background,
                 device: str, sigma: float):
        init_warp()
        h, w = image_size
        self.device, self.world_per_pixel, self.sigma = device, float(world_per_pixel), float(sigma)
        self.background = wp.vec3(*[float(c) for c in np.asarray(background, np.float32).reshape(3)])
        self.extinction = wp.array(np.ascontiguousarray(extinction, np.float32), dtype=wp.vec3, device=device)
        self.thickness = wp.empty((h, w), dtype=float, device=device)
        self.depth = wp.empty((h, w), dtype=wp.vec3, device=device)
        self.rgb = wp.empty((h, w), dtype=wp.vec3, device=device)

    def set_extinction(self, extinction: np.ndarray) -> None:
        """Upload a new (M, 3) κ of the slots (1/m), e.g. after sand was poured into new ones."""
        extinction = np.ascontiguousarray(extinction, np.float32).reshape(-1, 3)
        if extinction.shape[0] != self.extinction.shape[0]:
            self.extinction = wp.array(extinction, dtype=wp.vec3, device=self.device)
        else:
            self.extinction.assign(extinction)

    def thickness_map(self) -> np.ndarray:
        """(H, W) float32 column thickness (m) of the last ``render``."""
        return self.thickness.numpy().copy()

    def render(self, x: wp.array, volume: wp.array, n: int) -> np.ndarray:
        """(H, W, 3) float32 frame of the first ``n`` slots of device arrays x (vec3, m) and volume (m³)."""
        if n > self.extinction.shape[0]:
            raise ValueError(f"top view: {n} particles, extinction for {self.extinction.shape[0]}")
        _splat(x, volume, self.extinction, int(n), self.world_per_pixel, self.sigma, self.thickness, self.depth,
               self.device)
        wp.launch(sand_render.beer_lambert, dim=self.rgb.shape, device=self.device,
                  inputs=[self.depth, self.background, self.rgb])
        return np.array(self.rgb.numpy(), dtype=np.float32, copy=True)  # a CPU array's view would be overwritten


def beer_lambert(optical_depth: np.ndarray, background) -> np.ndarray:
    """(H, W, 3) colour b · exp(−τ) of an (H, W, 3) optical depth."""
    return (np.asarray(background, np.float32).reshape(1, 1, 3) * np.exp(-optical_depth)).astype(np.float32)


def render_top(particles: Particles, device: str = "cpu", sigma: float | None = None) -> np.ndarray:
    """(H, W, 3) float32 top-down Beer–Lambert render of the particles on the light table."""
    _, depth = column_maps(particles.positions, particles.volumes, particles.extinction, particles.domain.image_size,
                           particles.domain.world_per_pixel, device, sigma)
    return beer_lambert(depth, particles.background)


def render_oblique(thickness: np.ndarray, top_rgb: np.ndarray, world_per_pixel: float, device: str = "cpu",
                   elevation_deg: float = 35.0, relief: float = 0.08, light=(-0.5, -0.6, 0.62),
                   ambient: float = 0.35, sky=(0.08, 0.08, 0.1)) -> np.ndarray:
    """(H', W, 3) shaded oblique view of the sand surface, seen from the picture's bottom edge.

    The surface is the column thickness (m).  Sand on a light table is millimetres thick on a
    canvas of decimetres, so heights are exaggerated to make the tallest heap ``relief`` times
    the canvas width (the exaggeration is the same in every frame of a given maximum height).
    The colour is the top-down colour times Lambert shading from ``light`` (x right, y down the
    image, z up), with ``ambient`` light.
    """
    init_warp()
    h, w = thickness.shape
    peak = float(thickness.max()) if thickness.size else 0.0
    scale = relief * w * world_per_pixel / peak if peak > 0 else 1.0
    height_px = np.ascontiguousarray(thickness * scale / world_per_pixel, np.float32)
    light = np.asarray(light, np.float64)
    light = light / np.linalg.norm(light)
    h_arr = wp.array(height_px, dtype=float, device=device)
    shade = wp.zeros((h, w), dtype=float, device=device)
    wp.launch(sand_render.shade_height, dim=(h, w), device=device,
              inputs=[h_arr, 1.0, wp.vec3(*light.astype(np.float32)), float(ambient), shade])
    lit = np.ascontiguousarray(top_rgb * shade.numpy()[..., None], np.float32)
    es, ec = math.sin(math.radians(elevation_deg)), math.cos(math.radians(elevation_deg))
    out_h = int(math.ceil((h - 1) * es + float(height_px.max(initial=0.0)) * ec)) + 2
    out = wp.zeros((out_h, w), dtype=wp.vec3, device=device)
    wp.launch(sand_render.oblique_columns, dim=w, device=device,
              inputs=[h_arr, wp.array(lit, dtype=wp.vec3, device=device), float(es), float(ec), 0.0,
                      wp.vec3(*[float(c) for c in sky]), out])
    return np.clip(out.numpy(), 0.0, 1.0)


def render_views(particles: Particles, device: str = "cpu", sigma: float | None = None):
    """(top-down (H, W, 3), oblique (H', W, 3)) renders of the particles (footprint σ px, default per set)."""
    dom = particles.domain
    thickness, depth = column_maps(particles.positions, particles.volumes, particles.extinction, dom.image_size,
                                   dom.world_per_pixel, device, sigma)
    top = beer_lambert(depth, particles.background)
    return top, render_oblique(thickness, top, dom.world_per_pixel, device)
