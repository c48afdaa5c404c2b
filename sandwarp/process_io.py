"""Reading a PROCESS: a video file (decoded by imageio-ffmpeg's ffmpeg) or a folder of frame PNGs."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from sandwarp.errors import SandwarpError
from sandwarp.images import image_header, load_image, to_uint8
from sandwarp.resources import MEMORY_SHARE, available_memory, check_memory


def natural_key(name: str) -> list:
    """Sort key comparing digit runs as numbers: frame2.png < frame10.png."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def read_process(path: str | os.PathLike) -> np.ndarray:
    """All frames of a process as a (T, H, W, 3) uint8 array, in time order.

    A folder is read as its ``*.png`` files (any case) in natural name order (digit runs compared
    as numbers, so zero-padded and unpadded numbering both work); anything else is decoded as a
    video (mp4, gif, webm, … whatever ffmpeg reads).

    Raises:
        SandwarpError: missing path, a folder without PNGs, an undecodable or empty video, frames
            of different sizes.
    """
    path = Path(path)
    if path.is_dir():
        return _read_png_folder(path)
    if path.is_file():
        return _read_video(path)
    raise SandwarpError(f"process not found: {path}")


def _read_png_folder(folder: Path) -> np.ndarray:
    files = sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() == ".png"),
                   key=lambda p: natural_key(p.name))
    if not files:
        raise SandwarpError(f"no PNG frames in folder {folder}")
    width, height = image_header(files[0])
    check_memory(len(files) * width * height * 3 * 2, f"reading {len(files):,} frames of {width}x{height}",
                 "use fewer or smaller frames")
    frames = []
    for f in files:
        frame = to_uint8(load_image(f))
        if frames and frame.shape != frames[0].shape:
            raise SandwarpError(f"frame {f.name} is {frame.shape[1]}x{frame.shape[0]}, but "
                                f"{files[0].name} is {frames[0].shape[1]}x{frames[0].shape[0]}")
        frames.append(frame)
    return np.stack(frames)


def _read_video(path: Path) -> np.ndarray:
    import imageio_ffmpeg

    if path.stat().st_size == 0:
        raise SandwarpError(f"video file is empty: {path}")
    frames = []
    reader = imageio_ffmpeg.read_frames(str(path), pix_fmt="rgb24")
    try:
        meta = next(reader)
        width, height = meta["size"]
        fps, duration = float(meta.get("fps") or 0.0), float(meta.get("duration") or 0.0)
        expected = int(fps * duration * 1.05) + 2 if fps > 0 and duration > 0 else 0
        check_memory(expected * width * height * 3 * 2, f"decoding about {expected:,} frames of {width}x{height}",
                     "use a shorter or smaller video")
        most = max(2, int(MEMORY_SHARE * available_memory() // max(1, width * height * 3 * 2)))
        for chunk in reader:
            if len(frames) >= most:  # the header's duration was wrong or missing
                raise SandwarpError(f"video {path}: more than {most:,} frames of {width}x{height} do not fit the "
                                    f"available memory (use a shorter or smaller video)")
            if len(chunk) != width * height * 3:
                raise SandwarpError(f"video {path}: frame {len(frames)} is not {width}x{height} RGB")
            frames.append(np.frombuffer(chunk, np.uint8).reshape(height, width, 3))
    except SandwarpError:
        raise
    except Exception as exc:  # ffmpeg failures surface as RuntimeError, OSError, StopIteration, KeyError …
        message = [line for line in str(exc).strip().splitlines() if line.strip()]
        raise SandwarpError(f"cannot decode video {path}: {message[-1] if message else type(exc).__name__}") from None
    finally:
        reader.close()
    if not frames:
        raise SandwarpError(f"video {path} has no frames")
    return np.stack(frames)
