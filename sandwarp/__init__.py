"""sandwarp: a sand-painting process from one image (SandSim on NVIDIA Warp).

``splat_density`` (``sandwarp.splat``) and ``composite`` (``sandwarp.colour``) load on first use, so
``import sandwarp`` is instant and the command line can answer Ctrl-C during those seconds.
"""

__all__ = ["composite", "splat_density"]


def __getattr__(name: str):
    if name == "composite":
        from sandwarp.colour import composite

        return composite
    if name == "splat_density":
        from sandwarp.splat import splat_density

        return splat_density
    raise AttributeError(f"module 'sandwarp' has no attribute {name!r}")
