"""Fit checkpoints: everything needed to continue a fit exactly where it stopped."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import torch

from sandwarp.atomic import atomic_path
from sandwarp.errors import SandwarpError

CHECKPOINT_NAME = "checkpoint.pt"
CHECKPOINT_FORMAT = "sandwarp.checkpoint/1"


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
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # a truncated or foreign file
        raise SandwarpError(f"cannot read checkpoint {path}: {exc}") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise SandwarpError(f"{path} is not a {CHECKPOINT_FORMAT} checkpoint")
    if state.get("target") != digest:
        raise SandwarpError(f"{path} belongs to a fit of another image or size; remove it or drop --resume")
    return state
