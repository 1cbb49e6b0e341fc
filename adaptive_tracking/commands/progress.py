"""The progress line of `run` and `paper`: simulated time over the run's duration, redrawn in
place on stderr by bench's `ProgressBar`, fed by the simulator's observer hook (called about 30
times per simulated second; redrawn at most 4 times per wall-clock second).

Only on a terminal: `simulation_progress` gives None (no line, no cost) when stderr is not a
TTY (a log file, a pipe, CI) or with --no-progress, so logs keep their plain lines.
"""

from __future__ import annotations

import sys
import time

REDRAW_SECONDS = 0.25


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
        from adaptive_tracking.bench import ProgressBar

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
