"""A one-line progress bar for a study on stderr: done, running and failed cases, redrawn in
place (at most a few times a second, and at every finished case)."""

from __future__ import annotations

import sys
import time


class StudyProgress:
    """`update(done=..., running=..., failed=..., label=...)` redraws; `close()` ends the line.
    `total`: the cases this run executes; `already`: those found finished in the store."""

    def __init__(self, total: int, already: int = 0, stream=None, width: int = 24,
                 enabled: bool = True) -> None:
        self.total = max(total, 1)
        self.already = already
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.enabled = enabled
        self.done = self.running = self.failed = 0
        self.start = time.perf_counter()
        self._last_draw = 0.0
        self._closed = False  # nothing drawn until the first update
        self._dirty = False

    def update(self, done: int | None = None, running: int | None = None,
               failed: int | None = None, label: str = "", force: bool = False) -> None:
        changed = False
        for name, value in (("done", done), ("running", running), ("failed", failed)):
            if value is not None and value != getattr(self, name):
                setattr(self, name, value)
                changed = True
        now = time.perf_counter()
        self._dirty = self._dirty or changed
        if force or now - self._last_draw > 0.25:
            self._draw(label)

    def _draw(self, label: str) -> None:
        if not self.enabled or self._closed:
            return
        self._last_draw = time.perf_counter()
        self._dirty = False
        filled = int(self.width * (self.done + self.failed) / self.total)
        elapsed = self._last_draw - self.start
        rate = f"{60 * self.done / elapsed:5.1f}/min" if elapsed > 1 and self.done else "  -  /min"
        bar = "#" * filled + "-" * (self.width - filled)
        before = f" (+{self.already} before)" if self.already else ""
        self.stream.write(f"\r[{bar}] {self.done}/{self.total} done{before}, {self.running} "
                          f"running, {self.failed} failed, {elapsed:5.0f} s, {rate} "
                          f"{label[:36]:<36}")
        self.stream.flush()

    def close(self) -> None:
        """End the bar's line (once), e.g. before an interrupt's message."""
        if self.enabled and not self._closed:
            if self._dirty:
                self._draw("")
            self._closed = True
            self.stream.write("\n")
            self.stream.flush()
