"""Frames of the live sand: the Beer–Lambert top-down view (or the shaded oblique view), encoded for the
page, and the spool of tick frames that makes the session video.

The top-down view splats the solver's own device arrays with ``kernels.sand_render`` (no copy of
the particles to the host), at a view of (h, w) px over the picture: a view pixel is
``world_per_pixel · W / w`` metres and the footprint σ is scaled with it.
"""

from __future__ import annotations

import tempfile
import threading
from pathlib import Path

import cv2
import numpy as np

from sandwarp.images import to_uint8
from sandwarp.physics.render import TopView, render_oblique
from sandwarp.physics.solver import MPMSolver

VIEWS = ("top", "oblique")


class FrameRenderer:
    """Renders a solver's active particles at ``view_size`` (h, w) px: a ``physics.render.TopView``
    over the solver's own arrays, at view pixels of ``world_per_pixel · W / w`` m.

    Args:
        solver: the running solver (its arrays are read in place).
        view_size: (h, w) px of the frame; the picture's aspect is kept by the caller.
        sigma: footprint σ in picture pixels (``physics.render.footprint_sigma``), fixed for a session.
    """

    def __init__(self, solver: MPMSolver, view_size: tuple[int, int], sigma: float):
        self.solver = solver
        h, w = view_size
        dom = solver.domain
        self.view_size = (int(h), int(w))
        self.pixel = dom.world_per_pixel * dom.image_size[1] / w  # m per view pixel
        self.sigma = max(0.45, sigma * w / dom.image_size[1])
        self.view = TopView(solver.extinction, self.view_size, self.pixel, solver.background, solver.device,
                            self.sigma)

    def render(self, view: str = "top") -> np.ndarray:
        """(h, w, 3) float32 top-down colour, or (h', w, 3) oblique view, in [0, 1]."""
        s = self.solver
        self.view.set_extinction(s.extinction)  # poured sand fills new slots
        top = self.view.render(s.x, s.vol, s.n_active)
        if view == "oblique":
            return render_oblique(self.view.thickness_map(), top, self.pixel, s.device)
        return top


def encode(rgb: np.ndarray, fmt: str = ".jpg", quality: int = 90) -> bytes:
    """JPEG (or PNG with ``fmt='.png'``) bytes of an (h, w, 3) float [0, 1] image."""
    bgr = cv2.cvtColor(to_uint8(rgb), cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if fmt == ".jpg" else [cv2.IMWRITE_PNG_COMPRESSION, 1]
    ok, buf = cv2.imencode(fmt, bgr, params)
    if not ok:
        raise RuntimeError(f"cannot encode a frame as {fmt}")
    return buf.tobytes()


def decode(data: bytes) -> np.ndarray:
    """(h, w, 3) uint8 RGB of encoded frame bytes."""
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


class FrameSpool:
    """Encoded frames (bytes) in an unnamed temporary file in ``folder``, not in memory: only their
    offsets are held, so a long session's memory stays flat.  Safe to read from another thread."""

    def __init__(self, folder: Path):
        self._file = tempfile.TemporaryFile(dir=folder, prefix=".session-frames-")
        self._ends: list[int] = []
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._ends)

    @property
    def nbytes(self) -> int:
        return self._ends[-1] if self._ends else 0

    def append(self, data: bytes) -> None:
        with self._lock:
            self._file.seek(self.nbytes)
            self._file.write(data)
            self._ends.append(self.nbytes + len(data))

    def truncate(self, n: int) -> None:
        """Keep the first ``n`` frames."""
        with self._lock:
            del self._ends[n:]
            self._file.truncate(self.nbytes)

    def frames(self):
        """The frames' bytes, first to last (those present when called)."""
        with self._lock:
            ends = list(self._ends)
        start = 0
        for end in ends:
            with self._lock:
                self._file.seek(start)
                data = self._file.read(end - start)
            yield data
            start = end
