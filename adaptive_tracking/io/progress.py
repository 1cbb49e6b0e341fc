"""Progress lines on a terminal: `ProgressBar` (bench's and study's cases, redrawn in place) and
the progress line of `run` and `paper`: simulated time over the run's duration, redrawn in
place on stderr by a `ProgressBar`, fed by the simulator's observer hook (called about 30
times per simulated second; redrawn at most 4 times per wall-clock second).

Only on a terminal: `simulation_progress` gives None (no line, no cost) when stderr is not a
TTY (a log file, a pipe, CI) or with --no-progress, so logs keep their plain lines.
"""

from __future__ import annotations

import sys
import time

REDRAW_SECONDS = 0.25


class ProgressBar:
    """A one-line text progress bar on a stream (stderr), redrawn in place."""

    def __init__(self, total: int, stream=None, width: int = 30) -> None:
        self.total = max(total, 1)
        self.done = 0
        self.stream = stream if stream is not None else sys.stderr  # looked up now: redirectable
        self.width = width
        self.start = time.perf_counter()
        self._closed = False
        self._draw("")

    def _draw(self, label: str) -> None:
        filled = int(self.width * self.done / self.total)
        elapsed = time.perf_counter() - self.start
        bar = "#" * filled + "-" * (self.width - filled)
        self.stream.write(f"\r[{bar}] {self.done}/{self.total} {elapsed:5.0f} s {label[:40]:<40}")
        self.stream.flush()

    def advance(self, label: str = "") -> None:
        self.done += 1
        self._draw(label)
        if self.done >= self.total:
            self.close()

    def show(self, done: int, label: str = "") -> None:
        """Redraw at `done` of the total (a caller that counts in its own units: `run`'s and
        `paper`'s simulated time, `io.progress`); nothing once closed."""
        if self._closed:
            return
        self.done = min(max(int(done), 0), self.total)
        self._draw(label)
        if self.done >= self.total:
            self.close()

    def close(self) -> None:
        """End the bar's line (once), e.g. before an interrupt's message."""
        if not self._closed:
            self._closed = True
            self.stream.write("\n")
            self.stream.flush()


def wanted(no_progress: bool = False, stream=None) -> bool:
    """A progress line is drawn: not disabled, and `stream` (stderr) is a terminal."""
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return not no_progress and bool(isatty and isatty())


class SimulationProgress:
    """`observer(t, q, x, x_d)` for `simulate`, drawing `label` and t over `duration`;
    `close()` ends the line (also before an error or interrupt message). `chain(other)` is an
    observer calling this one, then `other` (the live view's)."""

    def __init__(self, duration: float, label: str, stream=None) -> None:

        self.duration = float(duration)
        self.label = label
        self._last = 0.0
        self.bar = ProgressBar(100, sys.stderr if stream is None else stream)

    def observer(self, t, q=None, x=None, x_d=None) -> None:
        now = time.perf_counter()
        if now - self._last < REDRAW_SECONDS:
            return
        self._last = now
        fraction = min(max(t / self.duration, 0.0), 1.0) if self.duration > 0 else 1.0
        self.bar.show(int(100 * fraction) if fraction < 1.0 else 99,
                      f"{self.label}: {t:.1f} of {self.duration:g} s simulated")

    def chain(self, other):
        if other is None:
            return self.observer

        def both(t, q, x, x_d):
            self.observer(t, q, x, x_d)
            other(t, q, x, x_d)

        return both

    def close(self) -> None:
        self.bar.close()


def simulation_progress(duration: float, label: str, enabled: bool) -> SimulationProgress | None:
    """A SimulationProgress on stderr when `enabled` and stderr is a terminal, else None."""
    return SimulationProgress(duration, label) if enabled and wanted() else None
