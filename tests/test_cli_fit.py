"""``sandwarp fit`` from the shell: outputs, one-line errors with exit 1 and no partial output."""

import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image


def sandwarp(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "sandwarp", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


@pytest.fixture
def photo(tmp_path):
    import skimage.data

    path = tmp_path / "rocket.png"
    Image.fromarray(skimage.data.rocket()).save(path)
    return path


def test_fit_writes_its_outputs(tmp_path, photo):
    out = tmp_path / "out"
    r = sandwarp("fit", photo, "-o", out, "--size", 48, "--strokes", 30, "--points", 6, "--iterations", 40,
                 "--device", "cpu", "--cuda-graph")
    assert r.returncode == 0, r.stderr
    assert "preset: preview" in r.stderr
    for name in ("strokes.npz", "target.png", "reconstruction.png", "fit.json", "checkpoint.pt"):
        assert (out / name).is_file()
    summary = json.loads((out / "fit.json").read_text())
    assert summary["device"] == "cpu" and summary["config"]["iterations"] == 40
    assert summary["config"]["cuda_graph"] is True and summary["cuda_graph"]["enabled"] is False  # CPU: ignored
    assert {"psnr", "ssim"} <= set(summary["metrics"]) and summary["kernels"] > 0
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporaries left


def error_line(r):
    lines = [line for line in r.stderr.strip().splitlines() if line.strip()]
    return lines[-1] if lines else ""


@pytest.mark.parametrize("case", ["missing", "empty", "text", "truncated", "tiny"])
def test_bad_images_get_one_error_line(tmp_path, photo, case):
    path = tmp_path / f"{case}.png"
    if case == "empty":
        path.write_bytes(b"")
    elif case == "text":
        path.write_text("hello")
    elif case == "truncated":
        path.write_bytes(photo.read_bytes()[:300])
    elif case == "tiny":
        Image.fromarray(np.zeros((10, 10, 3), np.uint8)).save(path)
    out = tmp_path / "out"
    r = sandwarp("fit", path, "-o", out, "--iterations", 2, "--device", "cpu")
    assert r.returncode == 1
    assert error_line(r).startswith("Error: ") and "Traceback" not in r.stderr
    assert not out.exists() or not any(out.iterdir())


def test_unwritable_output_and_bad_device(tmp_path, photo):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = sandwarp("fit", photo, "-o", blocker, "--iterations", 2, "--device", "cpu")
    assert r.returncode == 1 and error_line(r).startswith("Error: ")
    r = sandwarp("fit", photo, "-o", tmp_path / "o", "--iterations", 2, "--device", "tpu")
    assert r.returncode == 1 and error_line(r).startswith("Error: ")
    r = sandwarp("fit", photo, "-o", tmp_path / "o", "--iterations", 0)
    assert r.returncode == 2  # usage error (click)


class _Payload:
    """Pickles to a shell command: what a crafted checkpoint.pt would run if it were unpickled freely."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.marker}",))


def test_resume_refuses_a_crafted_checkpoint_without_running_it(tmp_path, photo):
    import torch

    out = tmp_path / "out"
    out.mkdir()
    marker = tmp_path / "ran"
    torch.save({"format": "sandwarp.checkpoint/2", "leaves": _Payload(marker)}, out / "checkpoint.pt")
    r = sandwarp("fit", photo, "-o", out, "--size", 48, "--iterations", 4, "--device", "cpu", "--resume")
    assert r.returncode == 1 and error_line(r).startswith("Error: refusing checkpoint"), r.stderr
    assert "Traceback" not in r.stderr and not marker.exists()
