"""sandwarp: a sand-painting process from one image (SandSim on NVIDIA Warp)."""

from sandwarp import warp_bridge as _warp_bridge  # noqa: F401  (quiets Warp before any kernel module loads)
from sandwarp.splat import composite, splat_density

__all__ = ["composite", "splat_density"]
