"""Figures drawn in a second process while this one simulates and writes the replay.

The PNG figures are the largest part of what `run` and `paper` do after simulating (matplotlib's
import, its font and mathtext set-up, then laying out and rasterizing every panel: ~1.5 s of
CPU per set of 7 PNGs), and they need nothing but the logged results. `FigureProcess()` starts
one worker process (spawned: forking a process that holds CasADi, Pinocchio and their threads
is unsafe) that imports matplotlib and warms those caches at once, so that cost overlaps the
caller's compile and simulation on the machine's other core; `draw(out_dir, runs, **keywords)`
sends one `figures.write_figures` call and returns a `concurrent.futures.Future` of the written
paths. The caller waits on every Future before its output directory is put in place (the
process ends when every file is written).

A failure stays visible: an exception raised while drawing comes back through the Future as
that exception, which the caller (the `experiments.writer.RunWriter`) reports as its one-line
warning, keeping every other output. A worker that dies (killed) loses no figure:
`result(future)` then draws that call's figures in this process, after one line saying so.
Where no process can be started (none here, or a main module a spawned process cannot
re-import: a script read from stdin), `draw` draws in this process (same files, same
errors). `close()` waits for what was sent; `stop()` (on an interrupt) ends the worker at once.
"""

from __future__ import annotations

import os
import signal
import sys
from concurrent.futures import Future, wait
from pathlib import Path
from types import SimpleNamespace


def _warm_up(panels: int) -> None:
    """The worker's start: ignore Ctrl-C (the parent handles it and stops this process, which
    would otherwise print its own traceback), then import matplotlib and draw throw-away
    figures of `panels` panels (`figures.warm_up`), which builds the font cache entries, the
    mathtext parses and the tick objects every later figure uses."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from adaptive_tracking.viz import figures

    figures.warm_up(panels)


# What write_figures reads of a run and of the truth: sent as plain namespaces, so the worker
# needs no import of the simulation package (~0.3 s of CPU that a single process pays once)
_RUN_FIELDS = ("t", "x", "x_d", "tau", "theta_k_hat", "theta_d_hat", "lyapunov", "diverged",
               "diverged_at")
_TRUTH_FIELDS = ("theta_k", "theta_d")


def _plain_run(result) -> SimpleNamespace:
    return SimpleNamespace(
        **{name: getattr(result, name) for name in _RUN_FIELDS}, error=result.error,
        extras={key: result.extras[key] for key in ("orientation_error",)
                if key in result.extras})


def _plain_keywords(keywords: dict) -> dict:
    truth = keywords.get("truth")
    if truth is None:
        return keywords
    return {**keywords, "truth": SimpleNamespace(
        **{name: getattr(truth, name) for name in _TRUTH_FIELDS})}


def _draw(out_dir: str, runs: dict, keywords: dict) -> list[Path]:
    from adaptive_tracking.viz.figures import write_figures

    return write_figures(out_dir, runs, **keywords)


def _main_module_reimportable() -> bool:
    """Can a spawned process re-import this one's main module, as multiprocessing's spawn does
    first? Not when it was read from stdin or a file since removed: its `__file__` names no
    file (and the worker would die at start, printing a traceback)."""
    main = sys.modules.get("__main__")
    if getattr(getattr(main, "__spec__", None), "name", None):
        return True  # `python -m module`: re-imported by name
    path = getattr(main, "__file__", None)
    return path is None or os.path.isfile(path)


class FigureProcess:
    """One worker process drawing `write_figures` calls in the order they are sent. Use as a
    context manager (`close` on success, `stop` on an error or interrupt)."""

    def __init__(self, panels: int = 2) -> None:
        """Start the worker now (its imports overlap the caller's work); `panels`: how many
        runs the figures will show side by side (the figure it warms up)."""
        self._pool = None
        self._workers: list = []
        self._sent: list[Future] = []
        self._requests: dict[int, tuple] = {}  # id(future) -> its call, for `result`
        self._broken = False  # the worker died: draw in this process from then on
        if not _main_module_reimportable():
            return  # a spawned worker could not start: draw inline
        try:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            before = set(multiprocessing.active_children())
            self._pool = ProcessPoolExecutor(
                max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                initializer=_warm_up, initargs=(panels,))
            self._pool.submit(os.getpid)  # the first task starts the worker process
            self._workers = list(set(multiprocessing.active_children()) - before)
        except (OSError, ImportError, NotImplementedError):  # no processes here: draw inline
            self._pool = None

    @property
    def parallel(self) -> bool:
        """Whether figures are drawn in the worker (else in this process)."""
        return self._pool is not None

    def draw(self, out_dir, runs: dict, **keywords) -> Future:
        """A Future of `write_figures(out_dir, runs, **keywords)`'s paths."""
        from concurrent.futures.process import BrokenProcessPool

        if self._pool is not None and not self._broken:
            try:
                future = self._pool.submit(
                    _draw, str(out_dir), {name: _plain_run(run) for name, run in runs.items()},
                    _plain_keywords(keywords))
            except BrokenProcessPool as error:
                self._note_broken(error)
            else:
                self._sent.append(future)
                self._requests[id(future)] = (str(out_dir), dict(runs), keywords)
                return future
        done: Future = Future()
        try:
            done.set_result(_draw(str(out_dir), runs, keywords))
        except Exception as error:  # noqa: BLE001 - handed to the caller through the Future
            done.set_exception(error)
        return done

    def result(self, future: Future) -> list[Path]:
        """The paths of a `draw` call: its Future's result, or, where the worker died before
        drawing them (BrokenProcessPool), the same figures drawn in this process. An error
        while drawing is raised as it is."""
        from concurrent.futures.process import BrokenProcessPool

        try:
            return future.result()
        except BrokenProcessPool as error:
            request = self._requests.get(id(future))
            if request is None:
                raise
            self._note_broken(error)
            return _draw(*request)

    def _note_broken(self, error: BaseException) -> None:
        """Say once that the worker is gone; every later call draws in this process."""
        if not self._broken:
            print(f"note: the figure process ended ({type(error).__name__}); drawing the "
                  "figures in this process", file=sys.stderr)
        self._broken = True

    def close(self) -> None:
        """Wait for every figure sent, then end the worker (at once: its files are written and
        closed by then, and an interpreter's orderly exit with matplotlib loaded costs ~0.4 s)."""
        if self._pool is not None:
            wait(self._sent)
            self.stop()

    def stop(self) -> None:
        """End the worker now, dropping what it has not drawn (an interrupt or an error: the
        caller keeps its outputs as they are)."""
        if self._pool is None:
            return
        pool, self._pool = self._pool, None
        pool.shutdown(wait=False, cancel_futures=True)
        for worker in self._workers:
            worker.terminate()
            worker.join(timeout=2.0)
            if worker.is_alive():  # SIGTERM not acted on yet (a loaded machine): no waiting
                worker.kill()
                worker.join(timeout=5.0)

    def __enter__(self) -> FigureProcess:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.stop()
