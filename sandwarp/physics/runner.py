"""The control loop of a simulation: one ``EditRunner`` drives an ``MPMSolver`` through a ``Control``.

Between two *host stops* the solver steps on its own (``MPMSolver.advance``); at a stop the control
acts on it: an ``EditSchedule`` (``physics.schedule``) emits the sand its pours released since the
last stop and sets the contacts and the freeze for what follows; ``Releases`` lets go the waiting
sand of the drawing process.  The stops of a run to t are the control's own stop times before t
(edit starts and ends, control times) and t itself, each rounded to 1 ns.  ``simulate`` runs to
every frame time, the studio to every tick boundary, and its ticks are simulate's frames: a
recorded session takes the very stops of its replay, wherever a tick paused between solver
batches.  Stop k (k = 0 at the start) emits with seed ``seed + k``.
"""

from __future__ import annotations

import itertools
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from sandwarp.errors import SandwarpError
from sandwarp.physics.solver import MPMSolver
from sandwarp.physics.state import SolverState

STOP_DIGITS = 9  # host stops are rounded to 1 ns


class Control(ABC):
    """What an ``EditRunner`` does to its solver at the host stops."""

    @abstractmethod
    def stop_times(self, lo: float, hi: float) -> list[float]:
        """The control's own stop times in [lo, hi] (s, unrounded; any outside are dropped by the runner)."""

    @abstractmethod
    def apply(self, solver: MPMSolver, t0: float, t1: float, seed: int) -> None:
        """Act at stop ``t1``, the solver having stepped from stop ``t0`` (t0 = t1: set up what acts from t1)."""

    def state(self) -> object:
        """What the control remembers between stops (None: nothing), for ``EditRunner.checkpoint``."""
        return None

    def set_state(self, state: object) -> None:
        """Go back to a ``state()``."""

    def stops(self, frame_times: Iterable[float], seconds: float) -> Iterator[float]:
        """The host stops after t = 0 of a run through ``frame_times`` (s, increasing) to ``seconds``, as an
        ``EditRunner`` takes them (what ``simulate`` does), lazily."""
        last = 0.0
        for target in itertools.chain((t for t in frame_times if t <= seconds), [seconds]):
            stops = stops_between(self, last, target)
            yield from stops
            last = stops[-1] if stops else last


def stops_between(control: Control, lo: float, t: float) -> list[float]:
    """The host stops after stop ``lo`` up to ``t`` (s): the control's stop times there and t, rounded to
    1 ns, sorted, each once; [] when t rounds to lo or before."""
    hi = round(t, STOP_DIGITS)
    if hi <= lo:
        return []
    own = {r for r in (round(s, STOP_DIGITS) for s in control.stop_times(lo, hi)) if lo < r < hi}
    return sorted(own) + [hi]


@dataclass(frozen=True)
class RunnerState:
    """Where a run stands (``EditRunner.checkpoint``): the solver's state, the control's, the last stop
    (s) and its number."""

    solver: SolverState
    control: object
    time: float
    stop: int


class EditRunner:
    """Drives ``solver`` through ``control`` from the solver's present time on.

    Args:
        solver: the sand; its clock reads the start (0 for a fresh solver).
        control: what acts at the stops (it acts once at the start, stop 0).
        seed: base of the seeds the stops emit poured sand with.
    """

    def __init__(self, solver: MPMSolver, control: Control, seed: int = 0):
        self.solver = solver
        self.control = control
        self.seed = int(seed)
        self.time = round(solver.time, STOP_DIGITS)  # the last stop, s
        self.stop = 0
        self.refresh()

    def refresh(self) -> None:
        """Set up again what acts from the last stop on: call after changing the control there (the
        studio appends the hand's action at every tick boundary)."""
        self.control.apply(self.solver, self.time, self.time, self.seed + self.stop)

    def run_to(self, t: float, should_pause: Callable[[], bool] | None = None,
               progress: Callable[[float], None] | None = None, static: bool = False) -> bool:
        """Run to ``t`` (s, rounded to 1 ns) through every stop before it; True once there.

        ``progress(clock)`` is called after every solver batch; when ``should_pause()`` is then true
        it returns False between two batches, and a later call goes on from there to the same result.
        ``static``: the caller knows the sand is a fixed point of the steps (all of it held still by a
        freeze nothing wakes, as the drawing process's once the wipes begin): the stops are taken and
        the control acts at each, but the solver's clock moves on without stepping
        (``MPMSolver.skip_to``).
        """
        for s in stops_between(self.control, self.time, t):
            if static:
                self.solver.skip_to(s)
                if progress is not None:
                    progress(s)
            elif not self.solver.advance(s, progress, should_pause):
                return False
            self.stop += 1
            self.control.apply(self.solver, self.time, s, self.seed + self.stop)
            self.time = s
        return True

    def checkpoint(self) -> RunnerState:
        """Where the run stands, in host memory, taken at a stop."""
        return RunnerState(self.solver.snapshot(), self.control.state(), self.time, self.stop)

    def restore(self, state: RunnerState) -> None:
        """Go back to a ``checkpoint`` (the solver, the control and the stop count)."""
        self.solver.restore(state.solver)
        self.control.set_state(state.control)
        self.time, self.stop = state.time, state.stop


class Releases(Control):
    """Sand waiting in the solver's inactive slots, each particle let go at its release time.

    Args:
        times: (M,) release times, s, non-decreasing, of the solver's slots 0 … M − 1: at every stop
            the slots released by then are active.
        control_dt: s between the stops this control asks for …
        until: … from t = 0 up to this time, s (the releases are that fine in time).
    """

    def __init__(self, times: np.ndarray, control_dt: float, until: float):
        self.times = np.asarray(times, dtype=np.float64)
        if self.times.size and np.any(np.diff(self.times) < 0):
            raise SandwarpError("releases: the release times must not decrease")
        if not (control_dt > 0 and math.isfinite(until)):
            raise SandwarpError("releases: control_dt must be positive and until finite")
        self.control_dt = float(control_dt)
        self.count = max(0, math.ceil(until / self.control_dt))  # stops k·control_dt < until

    def stop_times(self, lo: float, hi: float) -> list[float]:
        dt = self.control_dt
        k0 = max(0, math.floor(lo / dt) - 1)
        k1 = min(self.count, math.ceil(hi / dt) + 2)
        return [k * dt for k in range(k0, k1)]

    def apply(self, solver: MPMSolver, t0: float, t1: float, seed: int) -> None:
        solver.set_active(int(np.searchsorted(self.times, t1, side="right")))


class Controls(Control):
    """Several controls acting together: their stop times merged, each applied at every stop in the
    given order (e.g. the drawing process's ``Releases`` and the ``EditSchedule`` of its wipes)."""

    def __init__(self, *controls: Control):
        self.controls = controls

    def stop_times(self, lo: float, hi: float) -> list[float]:
        return [t for c in self.controls for t in c.stop_times(lo, hi)]

    def apply(self, solver: MPMSolver, t0: float, t1: float, seed: int) -> None:
        for c in self.controls:
            c.apply(solver, t0, t1, seed)

    def state(self) -> object:
        return tuple(c.state() for c in self.controls)

    def set_state(self, state: object) -> None:
        for c, s in zip(self.controls, state, strict=True):
            c.set_state(s)
