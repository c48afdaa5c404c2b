"""The live studio session: the sand, a background stepping loop, the user's actions and their record.

Time is discrete, as in ``sandwarp simulate``: the session moves in *ticks* of 1/fps simulated
seconds, and tick k starts at s_k = round(k/fps, 9) s — exactly simulate's frame stops.  At the
start of a tick the hand's motion since the last tick becomes one ``Smear`` or ``Pour`` lasting
the tick (start s_k, duration s_{k+1} − s_k), a freeze switched on becomes a ``Freeze`` from s_k;
they are validated by ``physics.edits.parse_edits`` and appended to the session's list.  The
solver then runs the tick through the very stops ``simulate`` takes (frame times, action
breakpoints, control times) with simulate's own edit schedule setting the contacts, the freeze
and the pour emission at each stop.  So the recorded list, written as ``edits.json`` beside the
starting sand ``start.npz``, replays with

    sandwarp simulate start.npz --edits edits.json --seconds T

to the same final state (bit for bit on the CPU; on a GPU up to the order of atomic additions).

Undo restores a snapshot taken before the last gesture (the clock goes back with the sand and the
record); reset goes back to the start.  Frames are rendered between solver batches (at most
``max_fps`` a second) and at every tick; the tick frames also make the session video.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import queue
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from sandwarp.atomic import write_text
from sandwarp.errors import SandwarpError
from sandwarp.physics.config import SimConfig
from sandwarp.physics.edits import EDITS_FORMAT, MAX_ACTIONS, Action, Pour, parse_edits
from sandwarp.physics.particles import Particles, save_particles
from sandwarp.physics.render import footprint_sigma
from sandwarp.physics.simulate import EditSchedule, unit_volume
from sandwarp.physics.solver import SimulationError
from sandwarp.resources import check_disk
from sandwarp.strokes import Strokes
from sandwarp.studio.frames import FrameRenderer, decode, encode
from sandwarp.studio.live_solver import LiveSolver, SolverSnapshot
from sandwarp.studio.protocol import Command, FreezeToggle, Limits, Pointer, Simple, ToolSettings, ViewMode
from sandwarp.studio.scene import pour_height_px, sand_depth_px

STUDIO_FORMAT = "sandwarp.studio/1"
OPEN_FREEZE = 1.0e6  # s: duration of a freeze still switched on (cut to its real length when recorded)
MAX_VIDEO_FRAMES = 30 * 60 * 10  # tick frames kept for the session video (10 min at 30 fps) …
MAX_VIDEO_BYTES = 512 * 2**20  # … and at most this many bytes of them
MAX_PENDING_POINTS = 2048  # pointer samples waiting to be played; beyond, they are thinned (coalesced)
MAX_SAVED_STATES = 100  # save_state files one session writes
SAVE_INTERVAL = 1.0  # s of wall time between two save_state, export_edits or export_video
UNDO_BYTES = 1 * 2**30  # host memory the undo snapshots may take together
STUDIO_BYTES_PER_PARTICLE = 360 + 2 * 160  # a simulate's worth (SimConfig.host_particle_bytes) + two snapshots
SESSION_FILES = ("start.npz", "edits.json", "studio.json", "session.mp4")  # a session's own files (+ state_*.npz, fit/)
log = logging.getLogger("sandwarp.studio")


class LiveEdits(EditSchedule):
    """simulate's edit schedule over a list that grows while the session runs (and shrinks on undo)."""

    def __init__(self, particles: Particles, unit_volume: float):
        super().__init__([], particles, unit_volume)

    def append(self, action: Action) -> int:
        self.actions.append(action)
        self._carry.append(0.0)
        self._sweep.appended()
        return len(self.actions) - 1

    def replace(self, index: int, action: Action) -> None:
        self.actions[index] = action
        self.changed()

    def state(self) -> tuple[list[Action], list[float]]:
        return list(self.actions), list(self._carry)

    def set_state(self, state: tuple[list[Action], list[float]]) -> None:
        self.actions[:] = state[0]
        self._carry[:] = state[1]
        self.changed()

    def remove_last(self) -> None:
        self.actions.pop()
        self._carry.pop()
        self.changed()


@dataclass
class _Gesture:
    """The hand on the canvas: its tool, where the last tick left it, the samples still to play."""

    settings: ToolSettings
    last: tuple[float, float]
    pending: deque
    released: bool = False
    acted: bool = False  # has made an action (a tap still makes one)


@dataclass(frozen=True)
class _Checkpoint:
    solver: SolverSnapshot
    edits: tuple[list[Action], list[float]]
    open_freeze: int | None
    tick: int
    stop_index: int
    video_frames: int


def previous_session(out_dir: str | Path) -> list[str]:
    """The files and folders of an earlier studio session in ``out_dir`` (empty: none, or no folder)."""
    folder = Path(out_dir)
    if not folder.is_dir():
        return []
    found = [name for name in SESSION_FILES if (folder / name).exists()]
    found += sorted(p.name for p in folder.glob("state_*.npz"))
    if (folder / "fit").is_dir():
        found.append("fit/")
    return found


def action_to_json(action: Action) -> dict:
    """The ``edits.json`` object of an action (numbers as Python floats: they read back exactly)."""
    d = {"type": type(action).__name__.lower()}
    for f in dataclasses.fields(action):
        v = getattr(action, f.name)
        if isinstance(v, np.ndarray):
            v = v.tolist()
        elif isinstance(v, tuple):
            v = list(v)
        if v is not None:
            d[f.name] = v
    return d


class Session:
    """One studio: the sand, its solver, the record, and the loop that steps it.

    Args:
        particles: the sand at t = 0 (written to ``out_dir/start.npz``).
        out_dir: folder for start.npz, saved states, edits.json, studio.json, session.mp4.
        device: ``"cpu"`` or ``"cuda:N"``.
        view_size: (h, w) px of the streamed frames (default: the picture's size).
        fps: ticks per simulated second (= simulate's ``--fps`` for the replay; default 30, simulate's default).
        strokes: the fitted strokes, if any (for playing the drawing process).
        finger_speed: fastest the hand moves, m/s (faster drags are played out over more ticks).
        max_fps: most frames streamed per wall second.
        undo_depth: snapshots kept for undo (fewer when they would take more than ``UNDO_BYTES``).
        config: solver settings (the batch size only sets how often the loop can look up).
        overwrite: replace the files of an earlier session in ``out_dir`` (edits.json, studio.json and
            session.mp4 are removed, start.npz rewritten; saved states are kept and numbered on).
            Without it a folder holding an earlier session is refused (SandwarpError): nothing of the
            user's is ever deleted unasked.
    """

    def __init__(self, particles: Particles, out_dir: str | Path, device: str = "cpu",
                 view_size: tuple[int, int] | None = None, fps: float = 30.0, strokes: Strokes | None = None,
                 finger_speed: float = 1.0, max_fps: float = 30.0, undo_depth: int = 20,
                 config: SimConfig | None = None, overwrite: bool = False):
        particles.validate()
        earlier = [name for name in previous_session(out_dir) if name != "fit/"]
        if earlier and not overwrite:
            raise SandwarpError(f"{out_dir} holds an earlier studio session ({', '.join(earlier[:4])}"
                                f"{', …' if len(earlier) > 4 else ''}); choose another --out, or pass --overwrite")
        if not (math.isfinite(fps) and fps > 0 and finger_speed > 0 and max_fps > 0 and undo_depth >= 1):
            raise SandwarpError("studio: fps, finger speed and max fps must be positive, undo depth ≥ 1")
        self.start_particles = particles
        self.out_dir = Path(out_dir)
        self.device = device
        self.fps = float(fps)
        self.strokes = strokes
        self.max_fps = float(max_fps)
        self.undo_depth = int(undo_depth)
        dom = particles.domain
        self.image_size = dom.image_size
        h, w = self.image_size
        self.view_size = tuple(view_size) if view_size is not None else (h, w)
        self.finger_step = finger_speed / dom.world_per_pixel / self.fps  # px per tick
        self.pour_height = pour_height_px(particles)
        self.smear_depth = sand_depth_px(particles)
        self.wipe_depth = float(dom.interior()[1][2] / dom.world_per_pixel)
        self.limits = Limits(self.image_size)
        if config is None:
            config = SimConfig(substeps_per_launch=1 if device == "cpu" else SimConfig().substeps_per_launch)
        self.config = config
        self.unit_volume = unit_volume(particles)
        self.solver = LiveSolver(particles, config, device, capacity=particles.count + 1024)
        self.schedule = LiveEdits(particles, self.unit_volume)
        sigma = footprint_sigma(particles.positions, dom.image_size, dom.world_per_pixel) if particles.count else 1.0
        self.renderer = FrameRenderer(self.solver, self.view_size, sigma)
        self.files: dict[str, Path] = {}
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if overwrite:  # asked for: an earlier session's record, of another start.npz, would not replay
            for stale in ("edits.json", "studio.json", "session.mp4"):
                (self.out_dir / stale).unlink(missing_ok=True)
        save_particles(self.out_dir / "start.npz", particles)
        self.files["start.npz"] = self.out_dir / "start.npz"
        self.listeners: list[tuple[Callable[[bytes], None], Callable[[dict], None]]] = []
        self._commands: queue.Queue = queue.Queue()
        self._abort = threading.Event()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self.playing = True
        self.view = "top"
        self._frame_times: deque = deque(maxlen=64)
        self._last_frame = 0.0
        self._process = None
        self._saved = max((int(p.stem[6:]) for p in self.out_dir.glob("state_*.npz") if p.stem[6:].isdigit()),
                          default=0)
        self._saved_now = 0  # states this session wrote
        self._last_write: dict[str, float] = {}  # op → wall time of its last file
        self._busy_noticed = False
        self._init_clock()
        self._initial = self._checkpoint()
        per_snapshot = max(1, self._initial.solver.nbytes)
        self.undo_depth = max(1, min(self.undo_depth, UNDO_BYTES // per_snapshot))

    # -- state ---------------------------------------------------------------------------

    def _init_clock(self) -> None:
        self.tick = 0
        self.stop_index = 1  # simulate's stop 0 is t = 0, where nothing moves yet
        self._stops: list[float] = []
        self._prev = 0.0
        self._in_tick = False
        self._gesture: _Gesture | None = None
        self._open_freeze: int | None = None
        self._undo: list[_Checkpoint] = []
        if getattr(self, "_video", None) is None:
            self._video = _FrameSpool(self.out_dir)
        self._video.truncate(0)
        self._video_frame()

    def tick_time(self, k: int) -> float:
        """s_k = round(k / fps, 9): simulate's frame stop k, where tick k starts."""
        return round(k / self.fps, 9)

    @property
    def time(self) -> float:
        """The boundary the session stands at or last passed, s."""
        return self.tick_time(self.tick)

    @property
    def actions(self) -> list[Action]:
        return list(self.schedule.actions)

    def _checkpoint(self) -> _Checkpoint:
        return _Checkpoint(self.solver.snapshot(), self.schedule.state(), self._open_freeze, self.tick,
                           self.stop_index, len(self._video))

    def _rewind(self, cp: _Checkpoint) -> None:
        self.solver.restore(cp.solver)
        self.schedule.set_state(cp.edits)
        self._open_freeze = cp.open_freeze
        self.tick, self.stop_index = cp.tick, cp.stop_index
        self._video.truncate(cp.video_frames)
        self._stops, self._in_tick, self._gesture = [], False, None
        self._prev = self.tick_time(self.tick)

    def _push_undo(self) -> None:
        self._undo.append(self._checkpoint())
        del self._undo[:-self.undo_depth]

    # -- commands (the loop thread applies them at tick boundaries) -----------------------

    def submit(self, command: Command) -> None:
        """Queue a validated command (any thread).  Undo and reset interrupt a running tick."""
        if isinstance(command, Simple) and (command.op == "reset" or (command.op == "undo" and self._undo)):
            self._abort.set()
        self._commands.put(command)

    def pending_commands(self) -> int:
        return self._commands.qsize()

    def apply(self, command: Command) -> None:
        """Apply one command now (the session must stand at a tick boundary)."""
        if self._process is not None and not (isinstance(command, Simple) and command.op in ("pause", "process")) \
                and not isinstance(command, ViewMode):
            self._end_process()
        if isinstance(command, Pointer):
            self._pointer(command)
        elif isinstance(command, FreezeToggle):
            self._freeze(command)
        elif isinstance(command, ViewMode):
            self.view = command.mode
            self._publish_frame(force=True)
        else:
            getattr(self, f"_op_{command.op}")()

    def _pointer(self, p: Pointer) -> None:
        if p.phase == "down":
            if len(self.schedule.actions) >= MAX_ACTIONS:
                raise SandwarpError(f"this session has recorded {MAX_ACTIONS:,} actions, the most an edits.json "
                                    f"holds: export it, then start a new session")
            if not self.playing:
                self.playing = True
                self._notice("playing")
            self._push_undo()
            self._gesture = _Gesture(p.settings, p.points[0], deque(p.points[1:]))
            self._busy_noticed = False
            self._bound_pending(self._gesture)
            return
        g = self._gesture
        if g is None:
            return  # a move or release after an undo or reset: nothing to continue
        g.pending.extend(p.points)
        self._bound_pending(g)
        if p.phase == "up":
            g.released = True

    def _bound_pending(self, g: _Gesture) -> None:
        """Keep at most MAX_PENDING_POINTS samples waiting: when the hand runs ahead of the sand, every
        other sample is dropped (the last kept), and the page is told once a gesture that it is busy."""
        if len(g.pending) <= MAX_PENDING_POINTS:
            return
        while len(g.pending) > MAX_PENDING_POINTS // 2:
            pts = list(g.pending)
            g.pending = deque(pts[1::2] if len(pts) % 2 == 0 else pts[1::2] + [pts[-1]])
        if not self._busy_noticed:
            self._busy_noticed = True
            self._notice("busy: the hand is far ahead of the sand; its path is thinned")

    def pending_points(self) -> int:
        """Pointer samples waiting to be played (read from any thread; approximate)."""
        g = self._gesture
        return len(g.pending) if g is not None else 0

    def _freeze(self, f: FreezeToggle) -> None:
        self._push_undo()
        self._close_freeze()
        if f.on:
            action = parse_edits({"format": EDITS_FORMAT, "actions": [
                {"type": "freeze", "start": self.time, "duration": OPEN_FREEZE, "safe_radius": f.safe_radius,
                 "speed_threshold": f.speed_threshold}]}, self.image_size)[0]
            self._open_freeze = self.schedule.append(action)

    def _close_freeze(self) -> None:
        if self._open_freeze is None:
            return
        i, a = self._open_freeze, self.schedule.actions[self._open_freeze]
        if a.start >= self.time:  # switched off where it began (no tick since, so it is the last action)
            self.schedule.remove_last()
        else:
            self.schedule.replace(i, dataclasses.replace(a, duration=self.time - a.start))
        self._open_freeze = None

    def _op_play(self) -> None:
        self.playing = True
        self._status()

    def _op_pause(self) -> None:
        if self._process is not None:
            self._end_process()
        self.playing = False
        self._gesture = None
        self._status()

    def _op_undo(self) -> None:
        if not self._undo:
            self._notice("nothing to undo")
            return
        self._rewind(self._undo.pop())
        self._notice(f"undone: back at t = {self.time:.3f} s")
        self._publish_frame(force=True)

    def _op_reset(self) -> None:
        self._rewind(self._initial)
        self._undo.clear()
        self._notice("reset to the starting sand")
        self._publish_frame(force=True)

    def _may_write(self, op: str) -> None:
        """Refuse a file-writing op asked for again within SAVE_INTERVAL s of wall time."""
        now = time.monotonic()
        last = self._last_write.get(op)
        if last is not None and now - last < SAVE_INTERVAL:
            raise SandwarpError(f"{op}: at most one every {SAVE_INTERVAL:g} s; try again in a moment")
        self._last_write[op] = now

    def _op_save_state(self) -> None:
        if self._saved_now >= MAX_SAVED_STATES:
            raise SandwarpError(f"save_state: this session has saved {MAX_SAVED_STATES} states, the most it may; "
                                f"start a new session to save more")
        self._may_write("save_state")
        n = self.solver.n_active
        check_disk(self.out_dir, 64 * n + 4096, "save_state", "free some disk")
        self._saved_now += 1
        self._saved += 1
        name = f"state_{self._saved:03d}.npz"
        save_particles(self.out_dir / name, self.solver.to_particles(
            meta={**self.start_particles.meta, "studio_time_s": self.time}))
        self._offer(name, "state")

    def _op_export_edits(self) -> None:
        self._may_write("export_edits")
        seconds, data = self.record()
        write_text(self.out_dir / "edits.json", json.dumps(data, indent=1))
        command = f"sandwarp simulate start.npz --edits edits.json --seconds {seconds!r} --fps {self.fps:g} -o replay"
        write_text(self.out_dir / "studio.json", json.dumps(
            {"format": STUDIO_FORMAT, "start": "start.npz", "edits": "edits.json", "seconds": seconds,
             "fps": self.fps, "particles": self.solver.n_active, "replay": command}, indent=2))
        self._offer("edits.json", "edits", replay=command)

    def _op_export_video(self) -> None:
        from sandwarp.video import write_video

        if len(self._video) < 2:
            self._notice("the session is too short for a video yet")
            return
        self._may_write("export_video")
        h, w = self.view_size
        check_disk(self.out_dir, len(self._video) * h * w // 4 + 2**20, "export_video", "free some disk")
        frames = (decode(f) for f in self._video.frames())
        write_video(frames, self.out_dir / "session.mp4", fps=self.fps, total=len(self._video), progress=False)
        self._offer("session.mp4", "video")

    def _op_process(self) -> None:
        if self._process is not None:
            self._end_process()
            return
        if self.strokes is None:
            self._notice("no strokes: start the studio from an image or strokes.npz to play the drawing process")
            return
        from sandwarp.physics.pour_process import physical_process_frames

        self.playing = False
        self._gesture = None
        self._process = physical_process_frames(self.strokes, frames=90, device=self.device,
                                                budget=max(self.start_particles.count, 1), progress=False)
        self._notice("playing the drawing process (the session is paused)")
        self._status()

    def _end_process(self, finished: bool = False) -> None:
        self._process.close()
        self._process = None
        self._notice("drawing process finished" if finished else "drawing process stopped")
        self._publish_frame(force=True)

    # -- the record -----------------------------------------------------------------------

    def record(self) -> tuple[float, dict]:
        """(seconds T, edits.json data) that ``simulate`` replays to the sand at the current boundary."""
        t = self.time
        out = []
        for i, a in enumerate(self.schedule.actions):
            if i == self._open_freeze:
                if a.start >= t:
                    continue
                a = dataclasses.replace(a, duration=t - a.start)
            out.append(action_to_json(a))
        return t, {"format": EDITS_FORMAT, "actions": out}

    # -- stepping ---------------------------------------------------------------------------

    def _gesture_action(self, start: float, duration: float) -> Action | None:
        """The hand's motion for the tick starting at ``start`` as an edit action (None: the hand is gone)."""
        g = self._gesture
        if g is None:
            return None
        path = [g.last]
        room = self.finger_step
        while g.pending and room > 0:
            nxt = g.pending[0]
            seg = math.dist(path[-1], nxt)
            if seg <= room:
                path.append(g.pending.popleft())
                room -= seg
            else:
                f = room / seg
                path.append((path[-1][0] + f * (nxt[0] - path[-1][0]), path[-1][1] + f * (nxt[1] - path[-1][1])))
                room = 0.0
        if len(path) == 1 and g.released and g.acted:
            self._gesture = None
            return None
        g.last, g.acted = path[-1], True
        s = g.settings
        common = {"start": start, "duration": duration, "path": [list(p) for p in path], "radius": s.radius}
        if s.tool == "pour":
            d = {"type": "pour", **common, "rate": s.rate, "height": self.pour_height}
        else:
            wipe = s.tool == "wipe"
            d = {"type": "smear", **common, "depth": self.wipe_depth if wipe else self.smear_depth,
                 "strength": 1.0 if wipe else s.strength}
        return parse_edits({"format": EDITS_FORMAT, "actions": [d]}, self.image_size)[0]

    def _begin_tick(self) -> None:
        t0, t1 = self.tick_time(self.tick), self.tick_time(self.tick + 1)
        action = self._gesture_action(t0, t1 - t0)
        if action is not None:
            self.schedule.append(action)
            if isinstance(action, Pour):
                self.solver.reserve(self.start_particles.count + self.schedule.pour_particles())
        self.solver.set_contacts(self.schedule.contacts(t0))
        self.solver.set_freeze(*self.schedule.freeze(t0))
        lo, hi = t0 - 1e-9, t1 + 1e-9  # _between keeps those in (t0, t1] once rounded
        candidates = (self.schedule.breakpoints(lo, hi) + self.schedule.control_times(t0, t1)
                      + [(self.tick + 1) / self.fps])
        self._stops = sorted(set(_between(candidates, t0, t1)))
        self._prev = t0
        self._in_tick = True

    def run_tick(self) -> bool:
        """Run (the rest of) the current tick; False when undo or reset interrupted it."""
        if not self._in_tick:
            self._begin_tick()
        while self._stops:
            t = self._stops[0]
            if not self.solver.advance(t, self._between_batches, self._abort.is_set):
                return False
            self.schedule.emit(self.solver, self._prev, t, self.stop_index)
            self._prev = t
            self.stop_index += 1
            self.solver.set_contacts(self.schedule.contacts(t))
            self.solver.set_freeze(*self.schedule.freeze(t))
            self._stops.pop(0)
        self.tick += 1
        self._in_tick = False
        self._video_frame()
        return True

    def _between_batches(self, clock: float) -> None:
        self._publish_frame()

    # -- frames and messages ------------------------------------------------------------------

    def _video_frame(self) -> None:
        rgb = self.renderer.render("top")
        if len(self._video) < MAX_VIDEO_FRAMES and self._video.nbytes < MAX_VIDEO_BYTES:
            self._video.append(encode(rgb, ".png"))
        self._publish_frame(rgb if self.view == "top" else None)

    def _publish_frame(self, top: np.ndarray | None = None, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self._last_frame < 1.0 / self.max_fps:
            return
        self._last_frame = now
        rgb = top if top is not None else self.renderer.render(self.view)
        self._send_frame(encode(rgb))
        self._status()

    def _send_frame(self, jpeg: bytes) -> None:
        self._frame_times.append(time.perf_counter())
        for on_frame, _ in list(self.listeners):
            _quietly(on_frame, jpeg)

    def _emit(self, message: dict) -> None:
        for _, on_message in list(self.listeners):
            _quietly(on_message, message)

    def _notice(self, text: str) -> None:
        self._emit({"type": "notice", "message": text})

    def _offer(self, name: str, kind: str, **extra) -> None:
        self.files[name] = self.out_dir / name
        self._emit({"type": "file", "kind": kind, "name": name, "url": f"/files/{name}", **extra})

    def frames_per_second(self) -> float:
        """Frames streamed per wall second, over the last 64 frames."""
        ts = self._frame_times
        return (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 1 and ts[-1] > ts[0] else 0.0

    def _status(self) -> None:
        self._emit({"type": "status", "time": self.time, "playing": self.playing, "particles": self.solver.n_active,
                    "actions": len(self.schedule.actions), "undo": len(self._undo),
                    "freeze": self._open_freeze is not None, "fps": round(self.frames_per_second(), 2),
                    "process": self._process is not None, "view": self.view})

    def hello(self) -> dict:
        """The first message to a page: canvas and view sizes, tool defaults."""
        return {"type": "hello", "image_size": list(self.image_size), "view_size": list(self.view_size),
                "fps": self.fps, "can_process": self.strokes is not None, "device": self.device,
                "defaults": {"radius": max(2.0, round(0.04 * max(self.image_size), 1)), "strength": 0.8,
                             "rate": 5.0, "safe_radius": round(0.1 * max(self.image_size), 1),
                             "speed_threshold": 0.05, "max_radius": self.limits.max_radius,
                             "max_rate": self.limits.max_rate}}

    # -- the loop -----------------------------------------------------------------------------

    def _drain(self, block: bool) -> None:
        """Apply the queued commands (waiting up to 0.1 s for one when ``block``)."""
        try:
            cmd = self._commands.get(timeout=0.1) if block else self._commands.get_nowait()
        except queue.Empty:
            return
        while True:
            self._safely(self.apply, cmd)
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                return

    def _interrupted(self) -> None:
        """Undo or reset stopped a tick midway: drop what came before them, rewind, apply what follows."""
        self._abort.clear()
        pending = []
        while True:
            try:
                pending.append(self._commands.get_nowait())
            except queue.Empty:
                break
        rewinds = [i for i, c in enumerate(pending) if isinstance(c, Simple) and c.op in ("undo", "reset")]
        for cmd in pending[rewinds[-1]:] if rewinds else pending:
            self._safely(self.apply, cmd)

    def _safely(self, fn, *args) -> None:
        """Run ``fn``; a bad request or an unstable simulation is reported to the page, never raised."""
        try:
            fn(*args)
        except SimulationError as exc:
            self._rewind(self._undo.pop() if self._undo else self._initial)
            self._emit({"type": "error", "message": f"{exc}; went back to t = {self.time:.3f} s"})
            self._publish_frame(force=True)
        except SandwarpError as exc:
            self._emit({"type": "error", "message": str(exc)})

    def step(self) -> None:
        """One turn of the loop: at a boundary the queued commands, then (the rest of) a tick, or a
        frame of the drawing process."""
        if not self._in_tick:
            self._drain(block=not self.playing and self._process is None)
            if self._process is not None:
                frame = next(self._process, None)
                if frame is None:
                    self._end_process(finished=True)
                else:
                    self._send_frame(encode(frame))
                return
            if not self.playing or self._stopping.is_set():
                return
        self._safely(self.run_tick)
        if self._abort.is_set() and not self._stopping.is_set():
            self._interrupted()

    def start(self) -> None:
        """Run the loop in a background thread."""
        self._thread = threading.Thread(target=self._loop, name="sandwarp-studio", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stopping.is_set():
            try:
                self.step()
            except Exception as exc:  # a bug must not end the studio: report, pause, go on
                log.exception("studio: session step failed")
                self.playing = False
                if self._process is not None:
                    self._process = None
                self._emit({"type": "error", "message": f"internal error ({type(exc).__name__}: {exc}); paused"})

    def stop(self) -> None:
        self._stopping.set()
        self._abort.set()
        if self._thread is not None:
            self._thread.join(timeout=30)
        if self._process is not None:
            self._process.close()


class _FrameSpool:
    """The session video's tick frames (PNG bytes), kept in an unnamed temporary file on the session folder's
    disk, not in memory: only their offsets are held (so a long session's memory stays flat)."""

    def __init__(self, folder: Path):
        import tempfile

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

    def close(self) -> None:
        self._file.close()


def _quietly(fn, *args) -> None:
    """Call a listener; its failure (e.g. a server shutting down) never stops the session."""
    try:
        fn(*args)
    except Exception:
        log.exception("studio: listener failed")


def _between(times: list[float], lo: float, hi: float) -> list[float]:
    """The rounded ``times`` in (lo, hi]."""
    return [r for r in (round(t, 9) for t in times) if lo < r <= hi]
