"""Progress on stderr: tqdm's live bar on a terminal, a few plain lines in a log file.

``progress_bar(...)`` takes tqdm's arguments and returns an object with tqdm's ``update``,
``set_postfix``, ``close``, ``n`` and iteration. When stderr is not a terminal (a log file, a
pipe, a batch system) a bar's carriage-return refreshes would fill the log, so a
``LogProgress`` writes one plain line with the same figures each time another tenth of the work
is done, but no more often than every ``min_interval_s`` (10 s), plus a line if a minute passes
without one, and a last line on close: at most a dozen lines however long the work.
"""

from __future__ import annotations

import math
import sys
import time
from typing import IO, Iterable, Iterator

from tqdm import tqdm

MIN_INTERVAL_S = 10.0  # no two log lines closer than this (except the last)
HEARTBEAT_S = 60.0  # a line at least this often while the work goes on
STEPS = 10  # a line per tenth of the work


def _number(x: float) -> str:
    return f"{x:.3f}" if isinstance(x, float) and not float(x).is_integer() else f"{int(x)}"


def _duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    return f"{seconds:.1f} s" if seconds < 120 else f"{int(seconds // 60)} min {int(seconds % 60):02d} s"


class LogProgress:
    """tqdm's progress interface written as occasional plain lines (see the module docstring).

    Args:
        iterable: optional iterable to wrap (iteration counts one unit per item).
        total: the amount of work (units), or None if unknown.
        desc: what is being done (the line's prefix).
        unit: the unit of ``total``.
        initial: work already done (e.g. a resumed fit).
        file: where lines go (default stderr).
    """

    def __init__(self, iterable: Iterable | None = None, total: float | None = None, desc: str = "",
                 unit: str = "it", initial: float = 0, file: IO[str] | None = None, **_ignored):
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)
        self.iterable = iterable
        self.total = total
        self.desc = desc
        self.unit = unit
        self.n = initial
        self.file = file if file is not None else sys.stderr
        self.postfix = ""
        self._start = time.monotonic()
        self._last_line = self._start
        self._last_step = self._step()
        self._written_n: float | None = initial
        self._closed = False

    def _step(self) -> int:
        if not self.total:
            return 0
        return int(math.floor(STEPS * min(self.n / self.total, 1.0) + 1e-9))

    def update(self, n: float = 1) -> None:
        self.n += n
        now = time.monotonic()
        step = self._step()
        finished = bool(self.total) and self.n >= self.total
        due = (step > self._last_step and now - self._last_line >= MIN_INTERVAL_S) or \
            now - self._last_line >= HEARTBEAT_S
        if due or (finished and self._written_n != self.n):
            self._write(now)
            self._last_step = step

    def set_postfix(self, refresh: bool = False, **values) -> None:
        self.postfix = " ".join(f"{k}={v}" for k, v in values.items())

    def _write(self, now: float) -> None:
        elapsed = now - self._start
        head = f"{self.desc}: " if self.desc else ""
        if self.total:
            done = min(self.n / self.total, 1.0)
            line = f"{head}{100 * done:3.0f}% {_number(self.n)}/{_number(self.total)} {self.unit}, {_duration(elapsed)}"
            if 0 < done < 1:
                line += f", ~{_duration(elapsed * (1 - done) / done)} left"
        else:
            line = f"{head}{_number(self.n)} {self.unit}, {_duration(elapsed)}"
        if self.postfix:
            line += f" ({self.postfix})"
        print(line, file=self.file, flush=True)
        self._last_line = now
        self._written_n = self.n

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self._written_n != self.n:
                self._write(time.monotonic())

    def __iter__(self) -> Iterator:
        try:
            for item in self.iterable:
                yield item
                self.update(1)
        finally:
            self.close()


def progress_bar(iterable: Iterable | None = None, *, enabled: bool = True, **kwargs):
    """A tqdm bar on stderr when it is a terminal, a ``LogProgress`` otherwise, nothing if not ``enabled``.

    ``kwargs`` are tqdm's (total, desc, unit, initial, leave, bar_format, ...); the log form
    uses total, desc, unit and initial.
    """
    kwargs.setdefault("file", sys.stderr)
    if not enabled:
        return tqdm(iterable, disable=True, **kwargs)
    stream = kwargs["file"]
    if hasattr(stream, "isatty") and stream.isatty():
        kwargs.setdefault("dynamic_ncols", True)
        return tqdm(iterable, **kwargs)
    return LogProgress(iterable, **kwargs)
