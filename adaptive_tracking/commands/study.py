"""`adaptive-tracking study`: a Monte-Carlo study of the controllers, from a TOML spec.

    adaptive-tracking study SPEC.toml --out DIR [--workers N | --scheduler tcp://HOST:8786]
                            [--resume | --overwrite] [--dry-run]

The spec (robots, controllers, factors with distributions or grids, samples, seed; see
`adaptive_tracking.study.spec`) expands into cases with deterministic seeds; each case runs
`run`'s machinery and is stored at once as DIR/cases/<case_id>.json; DIR/results.parquet holds
one row per case (robot, controller, draw, seed, factor values, every metric). Cases run on a
Dask LocalCluster of N worker processes on 127.0.0.1 (default: one per core; --workers 0 runs
them in this process) or on an existing cluster (--scheduler). A non-empty DIR is refused
unless --resume (run only the missing cases) or --overwrite. Ctrl-C or SIGTERM stops the study,
keeps the finished cases and says how to resume (exit 130 / 143).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from adaptive_tracking.commands.arguments import integer_at_least


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", type=Path, metavar="SPEC.toml", help="the study spec (TOML)")
    parser.add_argument("--out", type=Path, required=True,
                        help="output directory: results.parquet, cases/, spec.toml, study.json")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=integer_at_least("--workers", 0), default=None,
                       help=f"Dask LocalCluster worker processes (default: the {os.cpu_count()} "
                            f"cores); 0 runs the cases in this process")
    where.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                       help="run on an existing Dask cluster (dask scheduler + dask worker)")
    parser.add_argument("--dashboard", default=None, metavar="HOST:PORT",
                        help="the LocalCluster's dashboard address (default 127.0.0.1:8787)")
    again = parser.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="continue the study in --out: run only the cases it lacks")
    again.add_argument("--overwrite", action="store_true", help="replace a non-empty --out whole")
    parser.add_argument("--dry-run", action="store_true",
                        help="print the cases (and how many --out already holds), run nothing")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args: argparse.Namespace) -> int:
    from adaptive_tracking.io.outputs import (
        forget_caught_interrupt,
        interrupt_exit_code,
        sigterm_as_interrupt,
    )
    from adaptive_tracking.study import load_spec, run_study

    spec = load_spec(args.spec)
    if args.dry_run:
        return _dry_run(spec, args.out)
    # SIGTERM becomes an exception, so the cluster is closed and the finished cases are kept
    # exactly as for Ctrl-C (run_study says what was kept).
    with sigterm_as_interrupt():
        try:
            run_study(spec, args.out, workers=args.workers, scheduler=args.scheduler,
                      resume=args.resume, overwrite=args.overwrite,
                      progress=not args.no_progress, dashboard_address=args.dashboard)
        except KeyboardInterrupt as interrupt:
            forget_caught_interrupt()
            return interrupt_exit_code(interrupt)
    return 0


def _dry_run(spec, out: Path) -> int:
    from adaptive_tracking.study import expand
    from adaptive_tracking.study.store import StudyStore

    cases = expand(spec)
    stored = StudyStore(out).load()[0] if StudyStore.is_store(out) else {}
    for case in cases:
        values = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                           for k, v in case.factor_columns().items())
        mark = "done" if case.case_id in stored else "todo"
        print(f"{mark} {case.case_id[:12]} {case.robot} {case.controller} draw {case.draw} "
              f"seed {case.seed}: {values}")
    done = sum(case.case_id in stored for case in cases)
    print(f"study {spec.name}: {len(cases)} cases, {done} already in {out}, "
          f"{len(cases) - done} to run")
    return 0
