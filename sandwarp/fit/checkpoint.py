"""Fit checkpoints: everything needed to continue a fit exactly where it stopped.

A checkpoint holds only tensors, numbers, strings, lists and dicts and is read with
``torch.load(weights_only=True)``: a crafted file cannot run code when ``--resume`` reads it.
Format 2: the raw scale parameters are those of ``ScaleBounds`` (format 1 stored free log σ
and numpy arrays; it is refused, not misread).
"""

from __future__ import annotations

import hashlib
import pickle
import re
from pathlib import Path

import numpy as np
import torch

from sandwarp.atomic import atomic_path
from sandwarp.errors import SandwarpError

CHECKPOINT_NAME = "checkpoint.pt"
CHECKPOINT_FORMAT = "sandwarp.checkpoint/2"


def target_digest(target: np.ndarray) -> str:
    """Short hash of the target image, to refuse resuming a fit of another image."""
    return hashlib.sha256(np.ascontiguousarray(target, dtype=np.float32).tobytes()).hexdigest()[:16]


def save_checkpoint(out_dir: Path, state: dict, digest: str) -> Path:
    path = Path(out_dir) / CHECKPOINT_NAME
    with atomic_path(path) as tmp:
        torch.save({"format": CHECKPOINT_FORMAT, "target": digest, **state}, tmp)
    return path


def load_checkpoint(out_dir: Path, digest: str) -> dict:
    path = Path(out_dir) / CHECKPOINT_NAME
    if not path.is_file():
        raise SandwarpError(f"--resume: no checkpoint at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:  # objects beyond tensors and plain values: never run them
        found = re.search(r"GLOBAL ([\w.]+)", str(exc))
        what = f" ({found.group(1)})" if found else ""
        raise SandwarpError(f"refusing checkpoint {path}: it holds objects other than tensors, numbers and "
                            f"strings{what}: an older sandwarp's checkpoint or a foreign file; "
                            "remove it or drop --resume") from None
    except Exception as exc:  # a truncated or foreign file
        raise SandwarpError(f"cannot read checkpoint {path}: {exc}") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        found = state.get("format") if isinstance(state, dict) else None
        raise SandwarpError(f"{path} is not a {CHECKPOINT_FORMAT} checkpoint (found {found!r}; "
                            "written by another sandwarp version); remove it or drop --resume")
    if state.get("target") != digest:
        raise SandwarpError(f"{path} belongs to a fit of another image or size; remove it or drop --resume")
    return state
