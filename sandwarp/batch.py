"""``run_batch``: ``sandwarp run`` over many images, on local worker processes or on a Ray cluster.

Every image runs the ``run`` command itself (``sandwarp.cli.run.run``, its callback invoked with
the batch's options), so ``OUT_DIR/<name>/`` holds exactly the files ``sandwarp run IMAGE -o
OUT_DIR/<name>`` makes, with the same strokes for the same seed. ``OUT_DIR`` holds

    manifest.json     ``sandwarp.batch/1``: the ``run`` options, and per image (by name) its
                      ``source``, ``status`` (pending, running, done, failed), ``attempts`` in the
                      latest batch run, ``completions`` (times it was done), ``error`` (one line),
                      ``started_at``/``finished_at`` (UTC, ISO 8601), ``seconds`` (wall time of the
                      attempt, s), ``fit_seconds``, ``metrics`` (``psnr`` dB, ``ssim``), ``strokes``
                      and ``worker`` (host, pid, CUDA_VISIBLE_DEVICES, torch device)
    <name>/           one image's outputs; ``name`` is the file's stem (``-2``, ``-3`` … on repeats)
    logs/<name>.log   the console output of every attempt, each after a ``==`` header line
    .work/            images in progress, each published into ``<name>/`` by a rename when done

The manifest is written atomically after every change and only by the driver (the process
calling ``run_batch``), which holds ``OUT_DIR/.batch.lock``. Running the same batch again skips
what is done and runs again what failed or was in flight when a batch was killed.

Engines:

- ``local``: at most one image per worker slot at a time, each in a fresh process forked from a
  server that imported sandwarp once (multiprocessing's forkserver), so no state passes from one
  image to the next. Slots: one per visible GPU (the process sees only that GPU), or CPU
  workers with torch and OpenCV on one thread each.
- ``ray``: one Ray task per image (``num_gpus`` = ``gpus_per_task``), on a local Ray or the
  cluster at ``address``; the images and ``OUT_DIR`` must be on storage every node sees.

A worker that dies (killed by a signal, out of memory) is retried up to ``retries`` times, then
its image is recorded as failed; an image that fails (bad file, ``Error: …``) is recorded as
failed at once, and the others go on.
"""

from __future__ import annotations

import contextlib
import datetime
import fcntl
import glob
import json
import logging
import multiprocessing
import multiprocessing.connection
import os
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
import traceback
import uuid
from collections import Counter, deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import click

from sandwarp.atomic import write_text
from sandwarp.errors import SandwarpError
from sandwarp.progress import progress_bar

MANIFEST = "manifest.json"
MANIFEST_FORMAT = "sandwarp.batch/1"
LOGS, WORK, LOCK = "logs", ".work", ".batch.lock"
RESERVED_NAMES = frozenset({LOGS, WORK})
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
ENGINES = ("local", "ray")
DEFAULT_RETRIES = 2
MAX_DEFAULT_CPU_WORKERS = 4
RUN_OWN_PARAMS = ("image", "out_dir")  # the ``run`` parameters the batch sets per image
RAY_MISSING = 'the ray engine needs Ray, which is not installed: pip install "sandwarp[ray]"'


# ------------------------------------------------------------------------------------------ inputs

def expand_inputs(inputs: Iterable[str | os.PathLike]) -> list[Path]:
    """The image files named by ``inputs``, as absolute paths, each once in order of first mention.

    A file is taken as it is (a bad one fails in the batch), a folder gives the files directly
    in it with an image suffix (``IMAGE_SUFFIXES``, sorted), anything else is a glob pattern
    (``**`` recursive; its matching files, sorted).

    Raises:
        SandwarpError: an input that names no file or folder and matches no file, a folder without
            images, or no inputs.
    """
    found: dict[Path, Path] = {}
    for item in inputs:
        for path in _expand_one(str(item)):
            found.setdefault(path.resolve(), path.absolute())
    if not found:
        raise SandwarpError("no input images")
    return list(found.values())


def _expand_one(item: str) -> list[Path]:
    path = Path(item)
    if path.is_dir():
        images = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        if not images:
            raise SandwarpError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in the folder {item}")
        return images
    if path.exists():
        return [path]
    matches = sorted(p for p in map(Path, glob.glob(item, recursive=True)) if p.is_file())
    if not matches:
        raise SandwarpError(f"no such file or folder, and no file matches the pattern: {item}")
    return matches


def image_names(sources: list[Path], known: Mapping[str, str]) -> dict[str, Path]:
    """name → source for ``sources``: a source in ``known`` (source → name, from the manifest) keeps
    its name; a new one gets its stem, or ``stem-2``, ``stem-3`` … if that is taken."""
    taken = set(known.values()) | RESERVED_NAMES
    names: dict[str, Path] = {}
    for source in sources:
        name = known.get(str(source))
        if name is None:
            name = source.stem
            k = 2
            while name in taken:
                name, k = f"{source.stem}-{k}", k + 1
            taken.add(name)
        names[name] = source
    return names


# ----------------------------------------------------------------------------------------- options

def run_options(config: Mapping | None) -> dict:
    """``sandwarp run``'s options for every image: ``config`` (keyword names of the ``run`` command,
    e.g. ``size``, ``iterations``, ``seed``, ``device``, ``no_plan``, ``fps``, ``seconds``,
    ``physics``) over the command's defaults.

    Raises:
        SandwarpError: a name that is no option of ``sandwarp run``.
    """
    from sandwarp.cli.run import run

    ctx = click.Context(run)
    options = {p.name: p.get_default(ctx) for p in run.params if p.name not in RUN_OWN_PARAMS}
    unknown = sorted(set(config or {}) - set(options))
    if unknown:
        raise SandwarpError(f"not options of `sandwarp run`: {', '.join(unknown)}")
    options.update(config or {})
    return options


def _check_device(device: str) -> None:
    if not (device in ("auto", "cpu", "cuda") or (device.startswith("cuda:") and device[5:].isdigit())):
        raise SandwarpError(f"unknown device {device!r} (use auto, cpu or cuda[:N])")


# ---------------------------------------------------------------------------------------- manifest

def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds")


class Manifest:
    """``OUT_DIR/manifest.json`` (see the module docstring); ``update`` writes it atomically."""

    def __init__(self, path: Path, options: dict, images: dict[str, dict]):
        self.path, self.options, self.images = path, options, images

    @classmethod
    def open(cls, out_dir: Path, options: dict) -> Manifest:
        """The folder's manifest (its ``running`` images ``pending`` again), or a new one.

        Raises:
            SandwarpError: a manifest of another format, or made with other ``run`` options.
        """
        path = out_dir / MANIFEST
        if not path.exists():
            return cls(path, options, {})
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise SandwarpError(f"cannot read {path}: {exc}") from None
        if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
            raise SandwarpError(f"{path} is not a {MANIFEST_FORMAT} manifest")
        made_with = {**run_options(None), **data.get("options", {})}  # an option added to `run` since: its default
        changed = {k: (made_with.get(k), v) for k, v in options.items() if made_with.get(k) != v}
        if changed:
            what = ", ".join(f"{k} {old!r} → {new!r}" for k, (old, new) in changed.items())
            raise SandwarpError(f"{path} was made with other `sandwarp run` options ({what}): "
                                f"rerun with the same options, or choose another -o")
        manifest = cls(path, options, data["images"])
        manifest.requeue_running()
        return manifest

    def add(self, sources: list[Path]) -> dict[str, Path]:
        """Enter the sources not yet in the manifest (``pending``); name → source of all of them."""
        names = image_names(sources, {e["source"]: name for name, e in self.images.items()})
        for name, source in names.items():
            self.images.setdefault(name, {"source": str(source), "status": "pending", "attempts": 0,
                                          "completions": 0, "error": None})
        self.save()
        return names

    def requeue_running(self) -> None:
        """Images left ``running`` by a batch that ended (or was killed) with them in flight are ``pending``."""
        for entry in self.images.values():
            if entry["status"] == "running":
                entry["status"] = "pending"

    def update(self, name: str, **fields) -> None:
        self.images[name].update(fields)
        self.save()

    def save(self) -> None:
        write_text(self.path, json.dumps({"format": MANIFEST_FORMAT, "options": self.options,
                                          "images": self.images}, indent=2))


# ------------------------------------------------------------------------------------- one image

@dataclass(frozen=True)
class ImageTask:
    """One image of a batch: ``sandwarp run SOURCE`` with ``options``, published as ``OUT_DIR/NAME``."""

    name: str
    source: str
    out_dir: str
    options: dict


def run_image(task: ImageTask) -> dict:
    """Run ``sandwarp run`` on one image in this process (a worker's); a failure is returned, not raised.

    The console output goes to ``logs/<name>.log``, after a header line naming the host, pid and
    CUDA_VISIBLE_DEVICES; the outputs are made in ``.work/`` and published as ``<name>/`` by rename.

    Returns:
        the attempt's manifest fields: ``status`` (done, failed), ``error`` (one line or None),
        ``seconds`` (wall time, s), ``worker``, and when done ``metrics``, ``strokes``, ``fit_seconds``.
    """
    out_dir = Path(task.out_dir)
    worker = {"host": socket.gethostname(), "pid": os.getpid(),
              "cuda_visible_devices": os.environ.get("CUDA_VISIBLE_DEVICES")}
    start = time.perf_counter()
    with _console_to(out_dir / LOGS / f"{task.name}.log"):
        print(f"== {_now()} {task.source} on {worker['host']} pid {worker['pid']} "
              f"CUDA_VISIBLE_DEVICES={worker['cuda_visible_devices']}", flush=True)
        try:
            summary = _run_into(task, out_dir)
        except Exception as exc:  # whatever stops one image is its failure; the batch goes on
            traceback.print_exc()
            return {"status": "failed", "error": error_line(exc), "seconds": time.perf_counter() - start,
                    "worker": worker}
    return {"status": "done", "error": None, "seconds": time.perf_counter() - start,
            "fit_seconds": summary["timings"]["fit_s"], "metrics": summary["metrics"],
            "strokes": summary["strokes"], "worker": {**worker, "device": summary["device"]}}


def _run_into(task: ImageTask, out_dir: Path) -> dict:
    """``sandwarp run`` into a fresh folder under ``.work/``, then publish it; fit.json's summary."""
    from sandwarp.cli.run import run

    work = out_dir / WORK
    work.mkdir(parents=True, exist_ok=True)
    folder = work / f"{task.name}.{uuid.uuid4().hex[:12]}"
    folder.mkdir()  # as `sandwarp run` makes its folder (mkdtemp's would be private)
    try:
        with click.Context(run) as ctx:
            ctx.invoke(run, image=Path(task.source), out_dir=folder, **task.options)
        summary = json.loads((folder / "fit.json").read_text())
        _publish(folder, out_dir / task.name)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return summary


def _publish(folder: Path, final: Path) -> None:
    """Put ``folder`` at ``final`` by rename; an older ``final`` is first renamed aside, then removed."""
    aside = Path(tempfile.mkdtemp(prefix=f"{final.name}.old.", dir=folder.parent))
    try:
        if final.exists():
            os.replace(final, aside / final.name)
        os.replace(folder, final)
    finally:
        shutil.rmtree(aside, ignore_errors=True)


@contextlib.contextmanager
def _console_to(path: Path):
    """Inside the block, this process's stdout and stderr (file descriptors 1 and 2, so native
    code's output too) are appended to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with open(path, "a") as log:
        os.dup2(log.fileno(), 1)
        os.dup2(log.fileno(), 2)
        try:
            yield
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            for fd, original in zip((1, 2), saved):
                os.dup2(original, fd)
                os.close(original)


def error_line(exc: BaseException) -> str:
    """One line saying why an image failed: what ``sandwarp run`` prints after ``Error:``, else the
    exception's type and message."""
    if isinstance(exc, click.ClickException):
        text = exc.format_message()
    elif isinstance(exc, SandwarpError):
        text = str(exc)
    elif isinstance(exc, OSError) and exc.strerror:
        text = exc.strerror + (f": {exc.filename}" if exc.filename else "")
    elif isinstance(exc, MemoryError):
        text = "out of memory"
    else:
        text = f"{type(exc).__name__}: {exc}"
    return " ".join(text.split()) or type(exc).__name__


def _death(exitcode: int | None) -> str:
    """The error line of a worker that ended without a result (``exitcode`` −N: killed by signal N)."""
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"worker died: killed by {name}"
    return f"worker died: exit code {exitcode}"


# ------------------------------------------------------------------------------------ progress

class _Events:
    """What the engines report, kept in the manifest and shown on stderr as a progress bar over images."""

    def __init__(self, manifest: Manifest, names: list[str], progress: bool):
        self.manifest = manifest
        done = sum(manifest.images[n]["status"] == "done" for n in names)
        self.bar = progress_bar(total=len(names), initial=done, desc="batch", unit="image", enabled=progress)
        self.enabled = progress
        self.counts = Counter(manifest.images[n]["status"] for n in names)

    def started(self, task: ImageTask, attempt: int, pid: int | None) -> None:
        self.manifest.update(task.name, status="running", attempts=attempt, started_at=_now(), seconds=None,
                             worker={"pid": pid} if pid is not None else None)

    def retried(self, task: ImageTask, attempt: int, error: str, retries: int) -> None:
        """Attempt ``attempt`` at ``task`` ended with its worker's death (``error``); it runs again."""
        self.manifest.update(task.name, status="pending", error=error)
        self.note(f"{task.name}: {error}; retry {attempt} of {retries}")

    def finished(self, task: ImageTask, result: dict) -> None:
        entry = self.manifest.images[task.name]
        status = result["status"]
        self.counts[entry["status"]] -= 1
        self.counts[status] += 1
        completions = entry.get("completions", 0) + (status == "done")
        self.manifest.update(task.name, **result, completions=completions, finished_at=_now())
        if status == "failed":
            self.note(f"{task.name}: failed: {result['error']}")
        self.bar.set_postfix(done=self.counts["done"], failed=self.counts["failed"])
        self.bar.update(1)

    def note(self, line: str) -> None:
        if self.enabled:
            write = getattr(self.bar, "write", None)  # tqdm's, which keeps the bar below the line
            write(line, file=sys.stderr) if write else print(line, file=sys.stderr, flush=True)

    def close(self) -> None:
        self.bar.close()


# ------------------------------------------------------------------------------------ local engine

@dataclass(frozen=True)
class Slot:
    """A local worker slot: ``gpu`` is its processes' CUDA_VISIBLE_DEVICES (None: as it is), ``threads``
    the CPU threads of torch and OpenCV in them (None: their defaults)."""

    gpu: str | None
    threads: int | None


def visible_gpus() -> list[str]:
    """The CUDA_VISIBLE_DEVICES entries of the GPUs torch sees here (no CUDA context is made)."""
    import torch

    count = torch.cuda.device_count()
    listed = os.environ.get("CUDA_VISIBLE_DEVICES")
    ids = [s.strip() for s in listed.split(",")] if listed else [str(i) for i in range(count)]
    return ids[:count]


def local_slots(device: str, workers: int | None, n_images: int) -> list[Slot]:
    """The local engine's slots, at most ``n_images`` of them.

    ``device`` auto or cuda with GPUs visible: ``workers`` slots (default one per GPU) dealt round the
    GPUs, each seeing only its GPU; ``cuda:N``: ``workers`` slots (default 1) sharing that GPU;
    else CPU slots, ``workers`` (default min(CPUs, 4), at most one per CPU), one thread each.

    Raises:
        SandwarpError: a CUDA device asked for where torch sees none.
    """
    cpus = os.cpu_count() or 1
    gpus = visible_gpus() if device != "cpu" else []
    if device.startswith("cuda") and not gpus:
        raise SandwarpError(f"device {device!r} was asked for, but torch sees no CUDA GPU")
    if device.startswith("cuda:"):
        slots = [Slot(None, None)] * (workers or 1)
    elif gpus:
        slots = [Slot(gpus[i % len(gpus)], None) for i in range(workers or len(gpus))]
    else:
        slots = [Slot(None, 1)] * min(workers or MAX_DEFAULT_CPU_WORKERS, cpus)
    return slots[:max(1, n_images)]


def describe_slots(slots: list[Slot], device: str) -> str:
    """One line: how many local workers, and where."""
    gpus = list(dict.fromkeys(s.gpu for s in slots if s.gpu is not None))
    where = f"GPUs {','.join(gpus)}" if gpus else device if device.startswith("cuda") else "the CPU, 1 thread each"
    return f"engine local: {len(slots)} worker{'s' * (len(slots) > 1)} on {where}"


def _local_child(task: ImageTask, slot: Slot, conn) -> None:
    """A local worker process: one image, its result sent back through ``conn``."""
    _exit_with_parent()
    if slot.gpu is not None:
        os.environ["CUDA_VISIBLE_DEVICES"] = slot.gpu  # before anything starts CUDA in this process
    if slot.threads is not None:
        import cv2
        import torch

        torch.set_num_threads(slot.threads)
        cv2.setNumThreads(slot.threads)
    conn.send(run_image(task))


def _exit_with_parent(poll_s: float = 0.5) -> None:
    """End this process soon after its parent (the forkserver, which ends with the batch's driver)."""
    parent = os.getppid()

    def watch():
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


@dataclass
class _Job:
    task: ImageTask
    slot: Slot
    process: multiprocessing.process.BaseProcess
    conn: multiprocessing.connection.Connection  # the receiving end


def run_local(tasks: list[ImageTask], slots: list[Slot], retries: int, events: _Events) -> None:
    """Run ``tasks`` on the slots, each image in a fresh process; a worker's death is retried."""
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["sandwarp.cli.run"])  # imported once (torch, Warp …), then forked
    queue, free, attempts = deque(tasks), list(slots), Counter()
    jobs: list[_Job] = []
    try:
        while queue or jobs:
            while queue and free:
                task, slot = queue.popleft(), free.pop(0)
                attempts[task.name] += 1
                jobs.append(_start_job(ctx, task, slot))
                events.started(task, attempts[task.name], jobs[-1].process.pid)
            ready = multiprocessing.connection.wait([j.conn for j in jobs] + [j.process.sentinel for j in jobs])
            for job in [j for j in jobs if j.conn in ready or j.process.sentinel in ready]:
                jobs.remove(job)
                free.append(job.slot)
                result = _job_result(job)
                if result is not None:
                    events.finished(job.task, result)
                elif attempts[job.task.name] <= retries:
                    events.retried(job.task, attempts[job.task.name], _death(job.process.exitcode), retries)
                    queue.appendleft(job.task)
                else:
                    events.finished(job.task, {"status": "failed", "error": _death(job.process.exitcode)})
    finally:
        for job in jobs:
            job.process.kill()
            job.process.join()


def _start_job(ctx, task: ImageTask, slot: Slot) -> _Job:
    receive, send = ctx.Pipe(duplex=False)
    process = ctx.Process(target=_local_child, args=(task, slot, send), name=f"sandwarp-batch {task.name}")
    process.start()
    send.close()  # the child holds the only sending end: its death reads as EOF
    return _Job(task, slot, process, receive)


def _job_result(job: _Job) -> dict | None:
    """The result a finished (or finishing) job sent, or None if its process died without one."""
    try:
        result = job.conn.recv() if job.conn.poll() else None
    except EOFError:
        result = None
    job.process.join()
    job.conn.close()
    return result


# -------------------------------------------------------------------------------------- Ray engine

def import_ray():
    """The ``ray`` module, or SandwarpError naming the install command."""
    try:
        import ray
    except ImportError:
        raise SandwarpError(RAY_MISSING) from None
    return ray


@contextlib.contextmanager
def _ray_session(address: str | None):
    """The ``ray`` module, initialised: the Ray this process already joined, else one joined (or started)
    here for the block and shut down after it (``address``: a cluster; None: ``$RAY_ADDRESS`` or a new local Ray)."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    ray.init(address=address, include_dashboard=False, logging_level=logging.WARNING)
    try:
        yield ray
    finally:
        ray.shutdown()


def run_ray(tasks: list[ImageTask], retries: int, events: _Events, address: str | None,
            gpus_per_task: float | None) -> None:
    """One Ray task per image (see ``_ray_session`` for which Ray); a task whose worker dies is
    submitted again, up to ``retries`` times.

    ``gpus_per_task`` is each task's ``num_gpus`` (None: 1 where the cluster has GPUs and the device
    is not the CPU, else 0).

    Raises:
        SandwarpError: more GPUs a task than the cluster has (its tasks would wait for ever).
    """
    with _ray_session(address) as ray:
        cpus, gpus = ray.cluster_resources().get("CPU", 0), ray.cluster_resources().get("GPU", 0)
        if gpus_per_task is None:
            gpus_per_task = 1.0 if tasks[0].options["device"] != "cpu" and gpus > 0 else 0.0
        if gpus_per_task > gpus:
            raise SandwarpError(f"--gpus-per-task {gpus_per_task:g}: the Ray cluster has {gpus:g} GPUs")
        events.note(f"engine ray: {cpus:g} CPUs, {gpus:g} GPUs; {gpus_per_task:g} GPU per image")
        remote = ray.remote(num_gpus=gpus_per_task, max_retries=0)(run_image)
        _ray_tasks(ray, remote, tasks, retries, events)


def _ray_tasks(ray, remote, tasks: list[ImageTask], retries: int, events: _Events) -> None:
    """Submit every task, record results as they come, and resubmit those whose worker died."""
    deaths = tuple(getattr(ray.exceptions, n) for n in ("WorkerCrashedError", "OutOfMemoryError", "NodeDiedError"))
    attempts, pending = Counter(), {}

    def submit(task: ImageTask) -> None:
        attempts[task.name] += 1
        pending[remote.remote(task)] = task
        events.started(task, attempts[task.name], None)

    try:
        for task in tasks:
            submit(task)
        while pending:
            [ref], _ = ray.wait(list(pending), num_returns=1)
            task = pending.pop(ref)
            try:
                events.finished(task, ray.get(ref))
            except deaths as exc:
                error = f"worker died: {_first_line(exc)}"
                if attempts[task.name] <= retries:
                    events.retried(task, attempts[task.name], error, retries)
                    submit(task)
                else:
                    events.finished(task, {"status": "failed", "error": error})
            except ray.exceptions.RayError as exc:
                events.finished(task, {"status": "failed", "error": _first_line(exc)})
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)


def _first_line(exc: BaseException) -> str:
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return lines[0] if lines else type(exc).__name__


# --------------------------------------------------------------------------------------- the batch

@dataclass
class BatchResult:
    """What ``run_batch`` did.

    Attributes:
        out_dir: the batch's output folder.
        images: name → manifest entry, for the batch's inputs (all of them, not only those run now).
        seconds: wall time of this call, s.
        completed: images done by this call (not skipped as done before).
    """

    out_dir: Path
    images: dict[str, dict]
    seconds: float
    completed: int

    @property
    def done(self) -> list[str]:
        return [n for n, e in self.images.items() if e["status"] == "done"]

    @property
    def failed(self) -> list[str]:
        return [n for n, e in self.images.items() if e["status"] == "failed"]

    @property
    def images_per_hour(self) -> float:
        """Images done by this call per hour of its wall time."""
        return 3600.0 * self.completed / self.seconds if self.seconds > 0 else 0.0

    def table(self) -> str:
        """The summary: images done and failed, total time, images per hour, and a row per image
        (status, attempts, seconds, PSNR dB, error)."""
        took = f"{self.seconds:.1f} s" if self.seconds < 120 else f"{self.seconds / 60:.1f} min"
        head = (f"{len(self.done)} done, {len(self.failed)} failed of {len(self.images)} images; this run: "
                f"{self.completed} done in {took} ({self.images_per_hour:.0f} images/hour)")
        rows = [("image", "status", "attempts", "seconds", "PSNR dB", "error")]
        for name, e in self.images.items():
            psnr = (e.get("metrics") or {}).get("psnr")
            rows.append((name, e["status"], str(e.get("attempts", 0)),
                         f"{e['seconds']:.1f}" if e.get("seconds") is not None else "-",
                         f"{psnr:.2f}" if psnr is not None else "-", e.get("error") or ""))
        widths = [max(len(r[i]) for r in rows) for i in range(5)]
        lines = ["  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
                 + (f"  {r[5]}" if r[5] else "") for r in rows]
        return "\n".join([head, *(line.rstrip() for line in lines)])


@contextlib.contextmanager
def _exclusive(out_dir: Path):
    """Hold ``OUT_DIR/.batch.lock`` inside the block: one batch at a time writes a folder."""
    with open(out_dir / LOCK, "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SandwarpError(f"another batch is running on {out_dir}") from None
        yield


def _check_engine(engine: str, device: str, workers: int | None, address: str | None,
                  gpus_per_task: float | None) -> None:
    """Refuse an unknown engine or device, the other engine's options, Ray missing, and ``cuda:N`` on Ray."""
    if engine not in ENGINES:
        raise SandwarpError(f"unknown engine {engine!r} (use {' or '.join(ENGINES)})")
    _check_device(device)
    if engine == "local" and (address is not None or gpus_per_task is not None):
        raise SandwarpError("address and gpus_per_task are options of the ray engine")
    if engine == "ray":
        if workers is not None:
            raise SandwarpError("workers is an option of the local engine (Ray places tasks by their GPUs and CPUs)")
        if device.startswith("cuda:"):
            raise SandwarpError("with the ray engine, use --device auto, cuda or cpu: Ray gives each task its GPUs")
        import_ray()


def run_batch(inputs: Iterable[str | os.PathLike], out_dir: str | os.PathLike, config: Mapping | None = None,
              engine: str = "local", *, workers: int | None = None, address: str | None = None,
              gpus_per_task: float | None = None, retries: int = DEFAULT_RETRIES,
              progress: bool = True) -> BatchResult:
    """``sandwarp run`` on every image of ``inputs``, into ``out_dir/<name>/`` (see the module docstring).

    Args:
        inputs: image files, folders (their images) and glob patterns (``expand_inputs``).
        out_dir: the batch's folder; the manifest there makes the batch resumable.
        config: ``sandwarp run``'s options by keyword name (``run_options``), e.g.
            ``{"size": 256, "iterations": 1200, "seed": 0, "device": "cpu"}``; the rest are run's defaults.
        engine: ``local`` (worker processes here) or ``ray`` (tasks on a Ray cluster).
        workers: local engine: worker slots (``local_slots`` gives the default).
        address: ray engine: the cluster to join.
        gpus_per_task: ray engine: ``num_gpus`` of every image's task.
        retries: times an image runs again after its worker died, before it is recorded as failed.
        progress: a progress bar over images (plain lines when stderr is no terminal) on stderr.

    Returns:
        BatchResult; a failed image is in it, not raised.

    Raises:
        SandwarpError: bad inputs, options or output folder, Ray missing for ``engine="ray"``, an
            option of the other engine, another batch running on ``out_dir``.
    """
    from sandwarp.cli.options import writable_dir

    options = run_options(config)
    _check_engine(engine, options["device"], workers, address, gpus_per_task)
    sources = expand_inputs(inputs)
    out_dir = Path(out_dir).absolute()
    writable_dir(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with _exclusive(out_dir):
        shutil.rmtree(out_dir / WORK, ignore_errors=True)  # what a killed batch left in progress
        manifest = Manifest.open(out_dir, options)
        names = manifest.add(sources)
        tasks = [ImageTask(n, str(s), str(out_dir), options) for n, s in names.items()
                 if manifest.images[n]["status"] != "done"]
        for task in tasks:
            manifest.images[task.name].update(status="pending", attempts=0, error=None)
        manifest.save()
        events = _Events(manifest, list(names), progress)
        try:
            if tasks and engine == "local":
                slots = local_slots(options["device"], workers, len(tasks))
                events.note(describe_slots(slots, options["device"]))
                run_local(tasks, slots, retries, events)
            elif tasks:
                run_ray(tasks, retries, events, address, gpus_per_task)
        finally:
            events.close()
            manifest.requeue_running()
            manifest.save()
            shutil.rmtree(out_dir / WORK, ignore_errors=True)  # what killed workers left
    images = {n: manifest.images[n] for n in names}
    completed = sum(manifest.images[t.name]["status"] == "done" for t in tasks)
    return BatchResult(out_dir, images, time.perf_counter() - start, completed)
