"""sandwarp: a sand-painting process from one image (SandSim on NVIDIA Warp).

``splat_density`` and ``composite`` (``sandwarp.splat``) load torch and Warp on first use, so
``import sandwarp`` is instant and the command line can answer Ctrl-C during those seconds.
"""

__all__ = ["composite", "splat_density"]


def __getattr__(name: str):
    if name in __all__:
        from sandwarp import splat

        return getattr(splat, name)
    raise AttributeError(f"module 'sandwarp' has no attribute {name!r}")
