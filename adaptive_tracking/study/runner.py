"""`run_study(spec, out, ...)`: a whole study, from its spec to DIR/results.parquet.

It expands the spec into cases, opens DIR as a store (refusing a non-empty DIR without
--resume / --overwrite), runs the missing cases in this process (`workers=0`) or on Dask (a
LocalCluster of `workers` processes, or `scheduler`), stores each case the moment it finishes,
rebuilds results.parquet as results come in (at most every `REBUILD_EVERY` s) and at the end,
writes study.json, and calls `adaptive_tracking.study.report.report(out)` when that module
exists. On Ctrl-C (or SIGTERM under the command) it stops the executor, keeps every finished
case, writes results.parquet and study.json from them, says how to resume and re-raises.
`StudyRun` holds one execution's state (the rows kept, the failures, the progress bar).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path

from adaptive_tracking.exceptions import StudyError

REBUILD_EVERY = 10.0  # s between rebuilds of results.parquet while cases come in


def run_study(spec, out, workers: int | None = None, scheduler: str | None = None,
              resume: bool = False, overwrite: bool = False, progress: bool = True,
              dashboard_address: str | None = None, retries: int | None = None,
              stream=None) -> Path:
    """Run `spec` (a StudySpec or a spec file's path) into `out`; returns DIR.

    workers: 0 runs in this process; N > 0 a LocalCluster of N processes; None the machine's
    cores. scheduler: an existing Dask scheduler's address (then `workers` is not used).
    progress: the progress bar on stderr; stream: where the one-line messages go (stdout).
    Raises StudyError when cases failed (bugs, or workers that kept dying): the finished ones
    are kept and --resume runs the others."""
    from adaptive_tracking.study.cases import expand
    from adaptive_tracking.study.spec import StudySpec, load_spec
    from adaptive_tracking.study.store import open_store

    if importlib.util.find_spec("pyarrow") is None:
        raise StudyError("a study writes results.parquet with pyarrow: pip install "
                         "'adaptive_tracking[dask]'")
    if not isinstance(spec, StudySpec):
        spec = load_spec(spec)
    if workers is not None and workers < 0:
        raise StudyError(f"--workers must be >= 0, got {workers}")
    if scheduler is None and workers is None:
        workers = os.cpu_count() or 1
    cases = expand(spec)
    out = Path(out)
    with open_store(out, resume=resume, overwrite=overwrite) as store:
        run = StudyRun(spec, cases, store, out, workers, scheduler, stream)
        run.execute(progress, dashboard_address, retries)
    _run_report_hook(out)
    return out


class StudyRun:
    """One execution of a study into an open store: the cases still to run, the rows kept,
    the failures, the progress bar and study.json's record."""

    def __init__(self, spec, cases, store, out: Path, workers: int | None,
                 scheduler: str | None, stream=None) -> None:
        from adaptive_tracking import __version__

        self.spec, self.cases, self.store, self.out = spec, cases, store, out
        self.workers, self.scheduler, self.stream = workers, scheduler, stream
        self.in_process = workers == 0 and scheduler is None
        store.write_spec(spec.text)
        stored, unreadable = store.load()
        for path in unreadable:
            print(f"warning: {path} is not a whole case file; its case runs again",
                  file=sys.stderr, flush=True)
        ids = {case.case_id for case in cases}
        self.rows = {key: row for key, row in stored.items() if key in ids}
        self.others = len(stored) - len(self.rows)  # case files of other specs
        self.todo = [case for case in cases if case.case_id not in self.rows]
        self.failures: list[tuple] = []
        self.ran = 0
        self.meta = {
            "study": spec.name, "spec_sha256": spec.digest, "library_version": __version__,
            "seed": spec.seed, "duration": spec.duration, "samples": spec.samples,
            "robots": [r.label for r in spec.robots], "controllers": list(spec.controllers),
            "factors": {f.name: f.describe() for f in spec.factors},
            "executor": "serial" if self.in_process else "dask",
            "workers": None if self.in_process or scheduler else workers,
            "scheduler": scheduler,
            "started": datetime.now(timezone.utc).isoformat(timespec="seconds")}
        self.start = self.last_rebuild = time.perf_counter()
        self.bar = None

    def say(self, message: str, stream=None) -> None:
        print(message, file=stream or self.stream or sys.stdout, flush=True)

    def announce(self) -> None:
        spec, cases = self.spec, self.cases
        where = ("in this process" if self.in_process
                 else f"on the Dask scheduler {self.scheduler}" if self.scheduler
                 else f"on a Dask LocalCluster of {self.workers} worker(s)")
        cells = max(len(spec.robots) * len(spec.controllers), 1)
        self.say(f"study {spec.name}: {len(cases)} cases of {spec.duration:g} s "
                 f"({len(spec.robots)} robot(s) x {len(spec.controllers)} controller(s) x "
                 f"{len(cases) // cells} draws)"
                 + (f"; {len(self.rows)} already in {self.out}" if self.rows else "")
                 + (f" ({self.others} stored case(s) of other specs left out of "
                    f"results.parquet)" if self.others else "")
                 + (f"; running {len(self.todo)} {where}" if self.todo else "; nothing to run"))

    # ------------------------------------------------------------------ callbacks

    def on_result(self, case, row: dict) -> None:
        self.rows[case.case_id] = self.store.save(case, row)
        self.ran += 1
        self.bar.update(done=self.ran, label=case.label, force=True)
        if time.perf_counter() - self.last_rebuild > REBUILD_EVERY:
            self.store.write_results(self.cases, self.rows)
            self.last_rebuild = time.perf_counter()

    def on_failure(self, case, error: BaseException) -> None:
        self.failures.append((case, error))
        self.bar.update(failed=len(self.failures), label=f"FAILED {case.label}", force=True)

    # ------------------------------------------------------------------ the run

    def execute(self, progress: bool, dashboard_address: str | None,
                retries: int | None) -> None:
        from adaptive_tracking.io.outputs import deferred_signals
        from adaptive_tracking.study.dask_executor import (
            DEFAULT_DASHBOARD,
            DEFAULT_RETRIES,
        )
        from adaptive_tracking.study.progress import StudyProgress

        self.announce()
        self.bar = StudyProgress(len(self.todo), already=len(self.rows), stream=sys.stderr,
                                 enabled=progress and bool(self.todo))
        try:
            if self.todo and self.in_process:
                from adaptive_tracking.study.execution import run_serial

                run_serial(self.todo, self.on_result, self.on_failure,
                           on_start=lambda case: self.bar.update(running=1, label=case.label,
                                                                 force=True))
            elif self.todo:
                self._on_dask(dashboard_address or DEFAULT_DASHBOARD,
                              DEFAULT_RETRIES if retries is None else retries)
            self.bar.update(running=0, force=True)
            self.bar.close()
        except KeyboardInterrupt:
            self.bar.close()
            with deferred_signals(reraise=False):  # a second Ctrl-C must not cut this short
                if self.rows:
                    self.finish(complete=False)
            self.say(f"study {self.spec.name} interrupted: kept {len(self.rows)} of "
                     f"{len(self.cases)} finished case(s) in {self.out}; run the same command "
                     f"with --resume to run the other {len(self.cases) - len(self.rows)}",
                     sys.stderr)
            raise
        path = self.finish(complete=not self.failures and len(self.rows) == len(self.cases))
        statuses = [row["status"] for row in self.rows.values()]
        self.say(f"results: {path} ({len(self.rows)} rows: {statuses.count('ok')} ok, "
                 f"{statuses.count('diverged')} diverged, {statuses.count('error')} refused)"
                 + (f"; {self.ran} ran in {time.perf_counter() - self.start:.0f} s"
                    if self.ran else ""))
        if self.failures:
            case, error = self.failures[0]
            raise StudyError(f"{len(self.failures)} case(s) failed (first: {case.label}: "
                             f"{type(error).__name__}: {error}; tracebacks in "
                             f"{self.out / 'study.json'}); the {len(self.rows)} finished are "
                             f"kept in {self.out}: --resume runs the failed ones again")

    def _on_dask(self, dashboard_address: str, retries: int) -> None:
        from adaptive_tracking.study.dask_executor import (
            dashboard_link,
            dask_client,
            run_on_client,
        )

        with dask_client(self.workers, self.scheduler, dashboard_address) as client:
            link = dashboard_link(client)
            self.say(f"Dask dashboard: {link}" if link else
                     "Dask dashboard: not served (pip install bokeh to see it)")
            self.meta["dashboard"] = link
            run_on_client(client, self.todo, self.on_result, self.on_failure, self.bar.update,
                          retries=retries)

    def finish(self, complete: bool) -> Path:
        """results.parquet and study.json of the rows kept; returns the table's path.
        cases_per_minute counts the cases run now over the time since the start, the
        cluster's start included."""
        elapsed = time.perf_counter() - self.start
        path = self.store.write_results(self.cases, self.rows)
        statuses = [row["status"] for row in self.rows.values()]
        self.meta.update(
            finished=datetime.now(timezone.utc).isoformat(timespec="seconds"),
            complete=complete, cases=len(self.cases), finished_cases=len(self.rows),
            ran_now=self.ran, missing=len(self.cases) - len(self.rows),
            failed=len(self.failures),
            counts={s: statuses.count(s) for s in ("ok", "diverged", "error")},
            elapsed_s=elapsed,
            cases_per_minute=60 * self.ran / elapsed if self.ran and elapsed > 0 else None,
            failures=[{"case_id": c.case_id, "case": c.label, "error": repr(e)[:500],
                       "traceback": "".join(traceback.format_exception(e))[-4000:]}
                      for c, e in self.failures])
        self.store.write_meta(self.meta)
        return path


def _run_report_hook(out: Path) -> None:
    """adaptive_tracking.study.report.report(out), when that module exists."""
    if importlib.util.find_spec("adaptive_tracking.study.report") is None:
        return
    report = importlib.import_module("adaptive_tracking.study.report")
    hook = getattr(report, "report", None)
    if callable(hook):
        hook(out)
