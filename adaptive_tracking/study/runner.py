"""`run_study(spec, out, ...)`: a whole study, from its spec to DIR/results.parquet.

It expands the spec into cases, opens DIR as a store (refusing a non-empty DIR without
--resume / --overwrite), runs the missing cases in this process (`workers=0`) or on Dask (a
LocalCluster of `workers` processes, or `scheduler`), stores each case the moment it finishes,
rebuilds results.parquet as results come in (at most every `REBUILD_EVERY` s) and at the end,
writes study.json, and calls `adaptive_tracking.study.report.report(out)` when that module
exists. On Ctrl-C (or SIGTERM under the command) it stops the executor, keeps every finished
case, writes results.parquet and study.json from them, says how to resume and re-raises.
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


def _say(message: str, stream=None) -> None:
    print(message, file=stream if stream is not None else sys.stdout, flush=True)


def run_study(spec, out, workers: int | None = None, scheduler: str | None = None,
              resume: bool = False, overwrite: bool = False, progress: bool = True,
              dashboard_address: str | None = None, retries: int | None = None,
              stream=None) -> Path:
    """Run `spec` (a StudySpec or a spec file's path) into `out`; returns DIR.

    workers: 0 runs in this process; N > 0 a LocalCluster of N processes; None the machine's
    cores. scheduler: an existing Dask scheduler's address (then `workers` is not used).
    progress: the progress bar on stderr. Raises StudyError when cases failed (bugs, or
    workers that kept dying): the finished ones are kept and --resume runs the others."""
    from adaptive_tracking import __version__
    from adaptive_tracking.outputs import deferred_signals
    from adaptive_tracking.study.cases import expand
    from adaptive_tracking.study.dask_executor import DEFAULT_DASHBOARD, DEFAULT_RETRIES
    from adaptive_tracking.study.progress import StudyProgress
    from adaptive_tracking.study.spec import StudySpec, load_spec
    from adaptive_tracking.study.store import open_store

    if importlib.util.find_spec("pyarrow") is None:
        raise StudyError("a study writes results.parquet with pyarrow: pip install "
                         "'adaptive_tracking[dask]'")
    if not isinstance(spec, StudySpec):
        spec = load_spec(spec)
    if workers is not None and workers < 0:
        raise StudyError(f"--workers must be >= 0, got {workers}")
    cases = expand(spec)
    out = Path(out)
    with open_store(out, resume=resume, overwrite=overwrite) as store:
        store.write_spec(spec.text)
        stored, unreadable = store.load()
        for path in unreadable:
            print(f"warning: {path} is not a whole case file; its case runs again",
                  file=sys.stderr, flush=True)
        ids = {case.case_id for case in cases}
        rows = {key: row for key, row in stored.items() if key in ids}
        todo = [case for case in cases if case.case_id not in rows]
        others = len(stored) - len(rows)
        in_process = workers == 0 and scheduler is None
        if scheduler is None and workers is None:
            workers = os.cpu_count() or 1
        where = ("in this process" if in_process else f"on the Dask scheduler {scheduler}"
                 if scheduler else f"on a Dask LocalCluster of {workers} worker(s)")
        _say(f"study {spec.name}: {len(cases)} cases of {spec.duration:g} s "
             f"({len(spec.robots)} robot(s) x {len(spec.controllers)} controller(s) x "
             f"{len(cases) // max(len(spec.robots) * len(spec.controllers), 1)} draws)"
             + (f"; {len(rows)} already in {out}" if rows else "")
             + (f" ({others} stored case(s) of other specs left out of results.parquet)"
                if others else "")
             + (f"; running {len(todo)} {where}" if todo else "; nothing to run"), stream)
        meta = {"study": spec.name, "spec_sha256": spec.digest, "library_version": __version__,
                "seed": spec.seed, "duration": spec.duration, "samples": spec.samples,
                "robots": [r.label for r in spec.robots], "controllers": list(spec.controllers),
                "factors": {f.name: f.describe() for f in spec.factors},
                "executor": "serial" if in_process else "dask",
                "workers": None if in_process or scheduler else workers, "scheduler": scheduler,
                "started": datetime.now(timezone.utc).isoformat(timespec="seconds")}
        failures: list[tuple] = []
        bar = StudyProgress(len(todo), already=len(rows), stream=sys.stderr,
                            enabled=progress and bool(todo))
        start = time.perf_counter()
        last_rebuild = [time.perf_counter()]
        ran = [0]

        def on_result(case, row):
            rows[case.case_id] = store.save(case, row)
            ran[0] += 1
            bar.update(done=ran[0], label=case.label, force=True)
            if time.perf_counter() - last_rebuild[0] > REBUILD_EVERY:
                store.write_results(cases, rows)
                last_rebuild[0] = time.perf_counter()

        def on_failure(case, error):
            failures.append((case, error))
            bar.update(failed=len(failures), label=f"FAILED {case.label}", force=True)

        def finish(complete: bool) -> Path:
            elapsed = time.perf_counter() - start
            path = store.write_results(cases, rows)
            statuses = [row["status"] for row in rows.values()]
            meta.update(
                finished=datetime.now(timezone.utc).isoformat(timespec="seconds"),
                complete=complete, cases=len(cases), finished_cases=len(rows),
                ran_now=ran[0], missing=len(cases) - len(rows), failed=len(failures),
                counts={s: statuses.count(s) for s in ("ok", "diverged", "error")},
                elapsed_s=elapsed,
                cases_per_minute=60 * ran[0] / elapsed if ran[0] and elapsed > 0 else None,
                failures=[{"case_id": c.case_id, "case": c.label, "error": repr(e)[:500],
                           "traceback": "".join(traceback.format_exception(e))[-4000:]}
                          for c, e in failures])
            store.write_meta(meta)
            return path

        try:
            if todo and in_process:
                from adaptive_tracking.study.execution import run_serial

                run_serial(todo, on_result, on_failure, on_start=lambda case: bar.update(
                    running=1, label=case.label, force=True))
            elif todo:
                from adaptive_tracking.study.dask_executor import (
                    dashboard_link,
                    dask_client,
                    run_on_client,
                )

                with dask_client(workers, scheduler,
                                 dashboard_address or DEFAULT_DASHBOARD) as client:
                    link = dashboard_link(client)
                    _say(f"Dask dashboard: {link}" if link else
                         "Dask dashboard: not served (pip install bokeh to see it)", stream)
                    meta["dashboard"] = link
                    run_on_client(client, todo, on_result, on_failure, bar.update,
                                  retries=DEFAULT_RETRIES if retries is None else retries)
            bar.update(running=0, force=True)
            bar.close()
        except KeyboardInterrupt:
            bar.close()
            with deferred_signals(reraise=False):
                if rows:
                    finish(complete=False)
            missing = len(cases) - len(rows)
            _say(f"study {spec.name} interrupted: kept {len(rows)} of {len(cases)} finished "
                 f"case(s) in {out}; run the same command with --resume to run the other "
                 f"{missing}", sys.stderr)
            raise
        path = finish(complete=not failures and len(rows) == len(cases))
        statuses = [row["status"] for row in rows.values()]
        _say(f"results: {path} ({len(rows)} rows: {statuses.count('ok')} ok, "
             f"{statuses.count('diverged')} diverged, {statuses.count('error')} refused)"
             + (f"; {ran[0]} ran in {time.perf_counter() - start:.0f} s" if ran[0] else ""),
             stream)
        if failures:
            case, error = failures[0]
            raise StudyError(f"{len(failures)} case(s) failed (first: {case.label}: "
                             f"{type(error).__name__}: {error}; tracebacks in "
                             f"{out / 'study.json'}); the {len(rows)} finished are kept in "
                             f"{out}: --resume runs the failed ones again")
    _run_report_hook(out)
    return out


def _run_report_hook(out: Path) -> None:
    """adaptive_tracking.study.report.report(out), when that module exists."""
    if importlib.util.find_spec("adaptive_tracking.study.report") is None:
        return
    report = importlib.import_module("adaptive_tracking.study.report")
    hook = getattr(report, "report", None)
    if callable(hook):
        hook(out)
