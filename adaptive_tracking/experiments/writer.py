"""One writer for the files of a run directory, shared by `run` and `paper`.

A run directory holds, per controller, `log_<controller>.npz` and an entry of `metrics.json`
({"<controller>": {...}}), then the figures and `replay.html` of all its runs. The writer keeps
the primary outputs first and whole: each log and the metrics file are written as soon as a run
ends (so a later failure keeps what was computed), and a failing secondary output (figures,
replay, true_robot.urdf) prints one warning line and loses nothing else.

Divergence follows one rule for every command: each diverged run prints the same warning, and
the command exits 1 when any run diverged that the experiment did not expect to (the paper's
case 2 expects AJAC to diverge: the paper reports it; nothing else is expected to).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Callable

from adaptive_tracking.simulation.log import json_safe

DIVERGED_EXIT_CODE = 1


def warn(message: str) -> None:
    """One warning line on stderr."""
    print(f"warning: {message}", file=sys.stderr)


class RunWriter:
    """Writes one run directory. directory: where (created if missing); echo: where progress
    and summaries go (print by default)."""

    def __init__(self, directory, echo: Callable[[str], None] = print,
                 figure_process=None) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.echo = echo
        # a viz.figure_process.FigureProcess: figures drawn there while this process goes on
        self.figure_process = figure_process
        self._pending: list[tuple[str, Callable[[], object]]] = []
        self.metrics: dict = {}
        self.results: dict = {}
        self.unexpected_divergence = False

    @property
    def metrics_path(self) -> Path:
        return self.directory / "metrics.json"

    def add(self, name: str, result, entry: dict, divergence_expected: bool = False) -> None:
        """Keep one controller's run: its log, its metrics entry (metrics.json rewritten), and
        the divergence warning when it diverged."""
        result.save_npz(self.directory / f"log_{name}.npz")
        self.metrics[name] = entry
        self.results[name] = result
        self.metrics_path.write_text(json.dumps(json_safe(self.metrics), indent=2) + "\n")
        if result.diverged:
            self.report_divergence(name, result, divergence_expected)

    def report_divergence(self, name: str, result, expected: bool) -> None:
        """The one divergence warning every command prints."""
        note = " (expected: the experiment reports it)" if expected else ""
        # a run stopped by the state check ends there; one judged on its log runs to the end
        kept = ("the run up to there" if result.simulated_until <= result.diverged_at + 1e-9
                else "the whole run")
        warn(f"{name.upper()} diverged at {result.diverged_at:.3f} s "
             f"({result.divergence_reason}){note}; its log and metrics hold {kept}")
        if not expected:
            self.unexpected_divergence = True

    def secondary(self, what: str, write: Callable[[], object], consequence: str = ""):
        """Run a writer of a secondary output; a failure warns once (saying the `consequence`)
        and returns None."""
        try:
            return write()
        except Exception as error:  # noqa: BLE001 - secondary outputs never lose the run
            warn(f"{what} not written ({type(error).__name__}: {error})"
                 + (f"; {consequence}" if consequence else ""))
            return None

    def figures(self, **kwargs) -> None:
        """The PNG figures of every run kept so far (`figures.write_figures` keywords): drawn
        here, or sent to the writer's figure process (then `finish` waits for them)."""
        if self.figure_process is not None:
            future = self.secondary(
                "figures", lambda: self.figure_process.draw(self.directory, self.results,
                                                            **kwargs))
            if future is not None:
                process = self.figure_process
                self._pending.append(("figures", lambda: process.result(future)))
            return
        from adaptive_tracking.viz.figures import write_figures

        self.secondary("figures", lambda: write_figures(self.directory, self.results, **kwargs))

    def finish(self) -> None:
        """Wait for the outputs drawn in another process; an error in drawing warns as any
        secondary output does and loses nothing else (the worker's death: the figures are
        drawn here, `FigureProcess.result`)."""
        pending, self._pending = self._pending, []
        for what, wait_for in pending:
            self.secondary(what, wait_for)

    def replay(self, runs) -> Path | None:
        """replay.html of a list of `viz.replay.ReplayRun` (arranged by the caller, e.g.
        `side_by_side`)."""
        from adaptive_tracking.viz.replay import write_replay

        path = self.directory / "replay.html"
        return self.secondary("replay.html", lambda: write_replay(path, list(runs)))

    def exit_code(self) -> int:
        """0, or DIVERGED_EXIT_CODE when a run diverged unexpectedly."""
        return DIVERGED_EXIT_CODE if self.unexpected_divergence else 0
