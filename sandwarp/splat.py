"""Differentiable subtractive splatting: torch autograd over the Warp kernels in ``kernels/splat.py``.

    D(x) = Σ_{i deposit} Σ_k α_i G(q_ik(x))  (sand laid; G is the 3σ compact-support Gaussian)
    W(x) = Σ_{i wipe} Σ_k α_i G(q_ik(x))     (sand wiped away, every wipe after every deposit)
    S(x) = max(D(x) − W(x), 0)               (sand density; S = D without wipes)

``splat_density`` is the public entry point; the colour of S, C = max(b − c·S, 0), is
``sandwarp.colour.composite`` (re-exported here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
import warp as wp

from sandwarp.colour import composite  # noqa: F401  (re-exported)
from sandwarp.kernels import splat as K
from sandwarp.warp_bridge import launch_scope, warp_view

TILE = int(K.TILE)
CUTOFF_SIGMA = math.sqrt(float(K.CUTOFF_Q))


@dataclass
class PairCapacity:
    """Host-side size of the (tile, kernel) pair list, grown from the counts the kernels report.

    On the CPU the needed count is read after every binning (reading is free there), so every
    splat is exact.  On CUDA it is read every ``check_every`` calls, and on request
    (``check_now``, e.g. after a topology change), to keep host synchronisation out of the
    iterations; ``late_growths`` counts periodic checks that found the list too small (the
    calls since the previous check may have dropped pairs; the checked call itself is redone).
    While ``capturing`` (a CUDA graph), nothing is read: the owner ``poll``s between replays.
    ``last_total`` is the device count of the latest binning.
    """

    capacity: int = 1 << 16
    headroom: float = 1.5
    check_every: int = 16
    calls: int = 0
    late_growths: int = 0
    force_check: bool = field(default=False, repr=False)
    capturing: bool = field(default=False, repr=False)
    last_total: torch.Tensor | None = field(default=None, repr=False)

    def check_now(self) -> None:
        self.force_check = True

    def wants_check(self, device: torch.device) -> bool:
        if self.capturing:
            return False
        return device.type == "cpu" or self.force_check or self.calls % self.check_every == 0

    def poll(self, device: torch.device) -> bool:
        """Read the latest binning's count (a host sync); grow and return True if it overflowed."""
        return self.grow_for(int(self.last_total.item()), device)

    def grow_for(self, needed: int, device: torch.device) -> bool:
        """Record ``needed`` pairs; return True if the list was too small (and grow it)."""
        forced, self.force_check = self.force_check, False
        if needed <= self.capacity:
            return False
        if device.type != "cpu" and not forced:
            self.late_growths += 1
        self.capacity = int(needed * self.headroom) + 1024
        return True


_default_capacities: dict[tuple, PairCapacity] = {}


def _capacity_for(device: torch.device, height: int, width: int) -> PairCapacity:
    key = (str(device), height, width)
    if key not in _default_capacities:
        _default_capacities[key] = PairCapacity()
    return _default_capacities[key]


@dataclass
class Binning:
    """The (tile, kernel) pairs of one splat; tensors on the splat's device."""

    tiles_x: int
    tile_starts: torch.Tensor  # (T,) int32
    tile_counts: torch.Tensor  # (T,) int32 pairs counted per tile
    tile_cursor: torch.Tensor  # (T,) int32 pairs emitted per tile (the written part is the smaller)
    conics: torch.Tensor  # (P, 3) float32 inverse covariances (a, b, c)
    alphas: torch.Tensor  # (P,) float32 opacity of every kernel (0 = skipped)
    pair_kernel: torch.Tensor  # (capacity,) int32
    pair_tile: torch.Tensor  # (capacity,) int32
    total: torch.Tensor  # (1,) int32, pairs needed (may exceed capacity)

    def tile_views(self) -> list:
        """Launch views of (tile_starts, tile_counts, tile_cursor), the kernels' tile arguments."""
        return [warp_view(self.tile_starts), warp_view(self.tile_counts), warp_view(self.tile_cursor)]


def _bin(means, angles, point_stroke, scales, opacity, height, width, capacity: PairCapacity,
         kind: torch.Tensor | None = None) -> Binning:
    device = means.device
    tiles_x = (width + TILE - 1) // TILE
    tiles_y = (height + TILE - 1) // TILE
    n_tiles = tiles_x * tiles_y
    n_points = means.shape[0]
    conics = torch.empty(n_points, 3, dtype=torch.float32, device=device)
    alphas = torch.empty(n_points, dtype=torch.float32, device=device)
    geometry = [warp_view(means, wp.vec2), warp_view(angles), warp_view(point_stroke), warp_view(scales, wp.vec2)]
    grid = [width, height, tiles_x, tiles_y]
    kinds = warp_view(_no_kinds(device) if kind is None else kind)
    binning = geometry + [warp_view(opacity), kinds] + grid
    while True:
        counts = torch.zeros(n_tiles, dtype=torch.int32, device=device)
        cursor = torch.zeros_like(counts)
        pair_kernel = torch.empty(capacity.capacity, dtype=torch.int32, device=device)
        pair_tile = torch.empty_like(pair_kernel)
        tiles = [warp_view(conics, wp.vec3), warp_view(alphas), warp_view(counts)]
        pairs = [warp_view(cursor), warp_view(pair_kernel), warp_view(pair_tile)]
        if n_points:
            # the count pass does not read tile_starts: the counts stand in for them
            wp.launch(K.bin_tiles, dim=n_points, inputs=binning + [0], outputs=tiles + [warp_view(counts)] + pairs)
        # exclusive scan in torch: no allocation outside torch's pool, so the splat stays capturable
        starts = torch.cumsum(counts, 0, dtype=torch.int32) - counts
        total = starts[-1:] + counts[-1:]
        if n_points:
            wp.launch(K.bin_tiles, dim=n_points, inputs=binning + [1], outputs=tiles + [warp_view(starts)] + pairs)
        capacity.last_total = total
        check = capacity.wants_check(device)
        capacity.calls += 1
        if not check or not capacity.grow_for(int(total.item()), device):
            return Binning(tiles_x, starts, counts, cursor, conics, alphas, pair_kernel, pair_tile, total)


def _no_kinds(device: torch.device) -> torch.Tensor:
    """The empty kind array: every stroke a deposit."""
    return torch.empty(0, dtype=torch.int32, device=device)


class _SplatDensity(torch.autograd.Function):
    @staticmethod
    def forward(ctx, means, angles, scales, opacity, point_stroke, kind, height, width, capacity):
        means, angles, scales, opacity, point_stroke = (
            t.detach().contiguous() for t in (means, angles, scales, opacity, point_stroke))
        device = means.device
        wipes = kind is not None
        kind = kind.detach().to(torch.int32).contiguous() if wipes else _no_kinds(device)
        density = torch.empty(height, width, dtype=torch.float32, device=device)
        wiped = torch.empty((height, width) if wipes else (0, 0), dtype=torch.float32, device=device)
        with launch_scope(device):
            binning = _bin(means, angles, point_stroke, scales, opacity, height, width, capacity, kind)
            wp.launch(K.splat_forward, dim=(height, width),
                      inputs=[warp_view(means, wp.vec2), warp_view(binning.conics, wp.vec3),
                              warp_view(binning.alphas), binning.tiles_x,
                              *binning.tile_views(), warp_view(binning.pair_kernel)],
                      outputs=[warp_view(density), warp_view(wiped)])
        ctx.save_for_backward(means, angles, scales, opacity, point_stroke, kind, binning.tile_starts,
                              binning.tile_counts, binning.tile_cursor, binning.pair_kernel,
                              binning.pair_tile, binning.total, density if wipes else wiped, wiped)
        ctx.tiles_x = binning.tiles_x
        ctx.wipes = wipes
        return density

    @staticmethod
    def backward(ctx, grad_density):
        (means, angles, scales, opacity, point_stroke, kind, tile_starts, tile_counts, tile_cursor,
         pair_kernel, pair_tile, total, density, wiped) = ctx.saved_tensors
        grad_density = grad_density.detach().contiguous().float()
        g_means = torch.zeros_like(means)
        g_angles = torch.zeros_like(angles)
        g_scales = torch.zeros_like(scales)
        g_opacity = torch.zeros_like(opacity)
        with launch_scope(means.device):
            if ctx.wipes:  # ∂L/∂(D − W): the clamp's adjoint
                signed = torch.empty_like(grad_density)
                wp.launch(K.wipe_clamp_adjoint, dim=tuple(grad_density.shape),
                          inputs=[warp_view(density), warp_view(wiped), warp_view(grad_density)],
                          outputs=[warp_view(signed)])
                grad_density = signed
            wp.launch(K.splat_backward, dim=pair_kernel.shape[0],
                      inputs=[warp_view(means, wp.vec2), warp_view(angles), warp_view(point_stroke),
                              warp_view(scales, wp.vec2), warp_view(opacity), warp_view(kind), ctx.tiles_x,
                              warp_view(total), warp_view(tile_starts), warp_view(tile_counts),
                              warp_view(tile_cursor), warp_view(pair_kernel), warp_view(pair_tile),
                              warp_view(grad_density)],
                      outputs=[warp_view(g_means, wp.vec2), warp_view(g_angles),
                               warp_view(g_scales, wp.vec2), warp_view(g_opacity)])
        return g_means, g_angles, g_scales, g_opacity, None, None, None, None, None


def point_strokes(offsets: torch.Tensor, n_points: int) -> torch.Tensor:
    """(P,) int32 stroke index of every point, from (N+1,) offsets (no host sync)."""
    counts = (offsets[1:] - offsets[:-1]).long()
    ids = torch.arange(counts.shape[0], device=offsets.device, dtype=torch.int32)
    return torch.repeat_interleave(ids, counts, output_size=n_points)


def splat_density(means: torch.Tensor, angles: torch.Tensor, scales: torch.Tensor,
                  opacity: torch.Tensor, offsets: torch.Tensor, height: int, width: int,
                  point_stroke: torch.Tensor | None = None,
                  capacity: PairCapacity | None = None,
                  kind: torch.Tensor | None = None) -> torch.Tensor:
    """Differentiable sand density S = max(D − W, 0) of curve-guided Gaussian strokes (module docstring).

    Args:
        means: (P, 2) float32 kernel centres, pixels (x right, y down; pixel (i, j) centre (j+.5, i+.5)).
        angles: (P,) float32 per-kernel rotation, radians (the σ_x axis is at angle θ from +x).
        scales: (N, 2) float32 per-stroke standard deviations (σ_x, σ_y), pixels.
        opacity: (N,) float32 per-stroke opacity α.
        offsets: (N+1,) int32; the points of stroke i are offsets[i]:offsets[i+1].
        height, width: output size in pixels.
        point_stroke: optional (P,) int32 stroke of every point (derived from offsets if absent).
        capacity: optional pair-list sizing state to reuse across calls (one per image size and device).
        kind: optional (N,) integer stroke kinds, 0 deposit, 1 wipe (any nonzero value is a wipe);
            None: all deposits, S = D (the cheaper path: no clamp, no wipe density kept).

    Returns:
        (height, width) float32 density S; differentiable w.r.t. means, angles, scales, opacity
        (at D = W > 0 the clamp's adjoint is 0). Kernels with α ≤ 0 or a non-positive scale are skipped.
    """
    if point_stroke is None:
        point_stroke = point_strokes(offsets.to(means.device), means.shape[0])
    if capacity is None:
        capacity = _capacity_for(means.device, height, width)
    if kind is not None:
        kind = torch.as_tensor(kind, device=means.device)
        if kind.shape != opacity.shape[:1]:
            raise ValueError(f"kind has shape {tuple(kind.shape)}, expected ({opacity.shape[0]},)")
    return _SplatDensity.apply(means.float(), angles.float(), scales.float(), opacity.float(),
                               point_stroke.to(torch.int32), kind, int(height), int(width), capacity)
