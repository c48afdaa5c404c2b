"""``sandwarp batch`` and ``sandwarp.batch.run_batch`` on the CPU: the local engine and a local Ray.

Tiny settings (48 px, 20 strokes × 4 points, 30 iterations, a 2-frame video) keep an image at
about a second; the tests that kill workers fit 300 iterations so that an image runs long enough
to be killed.
"""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from contextlib import suppress
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cli_helpers import run_cli
from sandwarp.batch import expand_inputs, image_names, run_batch
from sandwarp.errors import SandwarpError

TINY = {"size": 48, "strokes": 20, "points": 4, "iterations": 30, "device": "cpu", "fps": 1.0, "seconds": 0.5}
SLOW = {**TINY, "iterations": 300}
PHOTOS = ("rocket", "astronaut", "coffee")


def cli_args(options: dict) -> list[str]:
    return [a for k, v in options.items() for a in (f"--{k.replace('_', '-')}", str(v))]


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    """A folder of three small photographs and a file that is no image."""
    import skimage.data

    folder = tmp_path_factory.mktemp("photos")
    for name in PHOTOS:
        image = Image.fromarray(getattr(skimage.data, name)())
        image.thumbnail((96, 96))
        image.save(folder / f"{name}.png")
    (folder / "bad.png").write_text("not an image")
    return folder


def manifest(out: Path) -> dict:
    return json.loads((out / "manifest.json").read_text())["images"]


def files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def assert_same_strokes(a: Path, b: Path) -> None:
    with np.load(a) as x, np.load(b) as y:
        assert x.files == y.files
        for key in x.files:
            if key != "meta":
                assert np.array_equal(x[key], y[key]), key


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


class Killer(threading.Thread):
    """Kills (SIGKILL) the first ``plan[name]`` attempts at each image, by the pid in its log's headers."""

    def __init__(self, out: Path, plan: dict[str, int]):
        super().__init__(daemon=True)
        self.out, self.plan, self.killed, self.stop = out, plan, Counter(), threading.Event()

    def run(self):
        while not self.stop.is_set():
            for name, times in self.plan.items():
                log = self.out / "logs" / f"{name}.log"
                headers = [line for line in log.read_text().splitlines() if line.startswith("== ")] \
                    if log.exists() else []
                if self.killed[name] < min(times, len(headers)):
                    pid = int(headers[self.killed[name]].split(" pid ")[1].split()[0])
                    with suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGKILL)
                    self.killed[name] += 1
            time.sleep(0.02)

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.join()


# ------------------------------------------------------------------------------------------ inputs

def test_inputs_are_files_folders_and_patterns(tmp_path, photos):
    (tmp_path / "more").mkdir()
    Image.new("RGB", (32, 32)).save(tmp_path / "more" / "rocket.png")
    (tmp_path / "more" / "notes.txt").write_text("skipped in a folder")
    found = expand_inputs([photos / "rocket.png", photos, str(tmp_path / "**" / "*.png")])
    assert found[0] == photos / "rocket.png" and len(found) == len(set(found)) == 5  # each file once
    assert tmp_path / "more" / "rocket.png" in found and all(p.is_absolute() for p in found)
    names = image_names(found, {})
    assert {"rocket", "rocket-2", "bad"} <= set(names) and names["rocket"] == photos / "rocket.png"
    assert image_names(found, {str(tmp_path / "more" / "rocket.png"): "rocket"})["rocket"] == \
        tmp_path / "more" / "rocket.png"  # a source the manifest knows keeps its name
    for missing in ([tmp_path / "nothing.png"], [str(tmp_path / "*.jpg")], [tmp_path / "more" / "empty"]):
        with pytest.raises(SandwarpError):
            expand_inputs(missing)


# ---------------------------------------------------------------------------------- local engine

def test_batch_equals_run_and_a_bad_image_fails_alone(tmp_path, photos, capsys):
    out = tmp_path / "batch"
    args = ["batch", str(photos), "-o", str(out), "--workers", "2", *cli_args(TINY)]
    code, stdout, stderr = run_cli(args, capsys)
    assert code == 1 and stderr.strip().splitlines()[-1].startswith("Error: 1 of 4 images failed")
    images = manifest(out)
    assert {n: e["status"] for n, e in images.items()} == {"bad": "failed", **{n: "done" for n in PHOTOS}}
    assert "cannot read image" in images["bad"]["error"] and not (out / "bad").exists()
    assert all(images[n]["completions"] == 1 and images[n]["metrics"]["psnr"] > 0 for n in PHOTOS)
    assert "3 done, 1 failed of 4 images" in stdout and "rocket" in stdout
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == \
        sorted(["logs", "manifest.json", *PHOTOS]) and not (out / ".work").exists()

    for name in ("rocket", "coffee"):  # the same files and strokes as `sandwarp run` on the image
        single = tmp_path / f"run-{name}"
        assert run_cli(["run", str(photos / f"{name}.png"), "-o", str(single), *cli_args(TINY)], capsys)[0] == 0
        assert files(out / name) == files(single)
        assert_same_strokes(out / name / "strokes.npz", single / "strokes.npz")

    code, stdout, _ = run_cli(args, capsys)  # again: what is done is skipped, what failed runs again
    again = manifest(out)
    assert code == 1 and again["bad"]["status"] == "failed" and again["bad"]["attempts"] == 1
    assert again["bad"]["finished_at"] > images["bad"]["finished_at"]
    assert all(again[n] == images[n] for n in PHOTOS) and "this run: 0 done in" in stdout

    code, _, stderr = run_cli([*args, "--iterations", "31"], capsys)
    assert code == 1 and "other `sandwarp run` options" in stderr


def test_killed_worker_is_retried_then_recorded_failed(tmp_path, photos):
    out = tmp_path / "batch"
    with Killer(out, {"rocket": 1, "coffee": 2}) as killer:
        result = run_batch([photos / f"{n}.png" for n in PHOTOS], out, SLOW, workers=2, retries=1, progress=False)
    assert killer.killed == {"rocket": 1, "coffee": 2}
    images = manifest(out)
    assert images["rocket"]["status"] == "done" and images["rocket"]["attempts"] == 2
    assert images["coffee"]["status"] == "failed" and images["coffee"]["attempts"] == 2
    assert images["coffee"]["error"] == "worker died: killed by SIGKILL" and not (out / "coffee").exists()
    assert images["astronaut"]["status"] == "done" and images["astronaut"]["attempts"] == 1
    assert result.failed == ["coffee"] and sorted(result.done) == ["astronaut", "rocket"]
    assert not (out / ".work").exists()


DRIVER = ("import json, sys; from sandwarp.batch import run_batch; "
          "run_batch(sys.argv[3:], sys.argv[1], progress=False, **json.loads(sys.argv[2]))")


def kill_driver_after_first_done(out: Path, inputs: list[Path], **kwargs) -> dict:
    """Run ``run_batch(inputs, out, TINY, **kwargs)`` in a child process, SIGKILL it once an image is
    done, and return the manifest's entries then."""
    args = [sys.executable, "-c", DRIVER, str(out), json.dumps({"config": TINY, **kwargs}), *map(str, inputs)]
    driver = subprocess.Popen(args, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while not ((out / "manifest.json").exists()
                   and any(e["status"] == "done" for e in manifest(out).values())):
            assert driver.poll() is None and time.monotonic() < deadline, "the batch ended before it was killed"
            time.sleep(0.05)
        driver.send_signal(signal.SIGKILL)
    finally:
        driver.kill()
        driver.wait()
    return manifest(out)


def assert_rerun_finishes_once(out: Path, before: dict, rerun) -> None:
    """``rerun()`` completes the batch; every image is done once, and those done before were not redone."""
    first = {n for n, e in before.items() if e["status"] == "done"}
    assert first and len(first) < len(before)
    rerun()
    after = manifest(out)
    assert all(e["status"] == "done" and e["completions"] == 1 for e in after.values())
    assert all(after[n]["finished_at"] == before[n]["finished_at"] for n in first)
    assert all((out / n / "strokes.npz").is_file() for n in after) and not (out / ".work").exists()


def test_killed_batch_reruns_to_every_image_done_once(tmp_path, photos, capsys):
    out = tmp_path / "batch"
    inputs = [photos / f"{n}.png" for n in PHOTOS]
    before = kill_driver_after_first_done(out, inputs, engine="local", workers=1)
    in_flight = [e["worker"]["pid"] for e in before.values() if e["status"] == "running"]
    time.sleep(2.0)
    assert not any(alive(pid) for pid in in_flight)  # a killed batch leaves no image running
    assert_rerun_finishes_once(out, before, lambda: run_cli(["batch", *map(str, inputs), "-o", str(out),
                                                             *cli_args(TINY)], capsys))


def test_ray_engine_missing_says_how_to_install(tmp_path, photos, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails as without the package
    code, _, stderr = run_cli(["batch", str(photos / "rocket.png"), "-o", str(tmp_path / "out"),
                               "--engine", "ray"], capsys)
    assert code == 1 and 'pip install "sandwarp[ray]"' in stderr.strip().splitlines()[-1]
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------- Ray engine

@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False)
    yield ray
    ray.shutdown()


def test_ray_batch_retries_a_killed_worker_and_fails_a_bad_image(tmp_path, photos, ray_cluster, capsys):
    out = tmp_path / "batch"
    inputs = [photos / "rocket.png", photos / "coffee.png", photos / "bad.png"]
    with Killer(out, {"rocket": 1}) as killer:
        result = run_batch(inputs, out, SLOW, engine="ray", retries=1, progress=False)
    assert killer.killed == {"rocket": 1}
    images = manifest(out)
    assert {n: e["status"] for n, e in images.items()} == {"rocket": "done", "coffee": "done", "bad": "failed"}
    assert images["rocket"]["attempts"] == 2 and images["coffee"]["attempts"] == 1
    assert "cannot read image" in images["bad"]["error"] and result.failed == ["bad"]

    single = tmp_path / "run-coffee"
    assert run_cli(["run", str(photos / "coffee.png"), "-o", str(single), *cli_args(SLOW)], capsys)[0] == 0
    assert files(out / "coffee") == files(single)
    assert_same_strokes(out / "coffee" / "strokes.npz", single / "strokes.npz")

    again = run_batch(inputs, out, SLOW, engine="ray", progress=False)  # done skipped, failed run again
    assert again.completed == 0 and manifest(out)["rocket"] == images["rocket"]
    assert manifest(out)["bad"]["status"] == "failed"


def test_killed_ray_batch_reruns_to_every_image_done_once(tmp_path, photos, ray_cluster):
    out = tmp_path / "batch"
    inputs = [photos / f"{n}.png" for n in PHOTOS]
    address = ray_cluster.get_runtime_context().gcs_address  # the driver joins the tests' Ray, which outlives it
    before = kill_driver_after_first_done(out, inputs, engine="ray", address=address)
    assert_rerun_finishes_once(out, before, lambda: run_batch(inputs, out, TINY, engine="ray", progress=False))
