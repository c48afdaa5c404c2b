"""Warp kernels of sandwarp: no torch, no file I/O (see DESIGN.md, Layers)."""
