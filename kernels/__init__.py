"""Warp kernels of sandwarp: no torch, no file I/O (README, Layout)."""
