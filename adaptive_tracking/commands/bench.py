"""`adaptive-tracking bench`: robot x controller x scenario comparison table.

    adaptive-tracking bench [--robots R ...] [--robot PATH.urdf --frame F ...]
                            [--controllers abttc ajac] [--scenarios S ...]
                            [--seeds N] [--duration S] [--jobs N] [--resume | --overwrite]
                            --out DIR

Robots are registered names or URDF paths (as for `run`); a URDF path needs its task frame:
the i-th --frame goes with the i-th URDF path (one --frame serves them all); both flags repeat
or take comma lists (`--robot a.urdf,b.urdf --frame tool0,ee`).

DIR is an incremental store: each finished case is written at once as DIR/cases/<case>.json,
then DIR/bench.md (Markdown table), DIR/bench.csv and DIR/bench.json are written from the case
files; a progress bar goes to stderr and the table to stdout. With --study-report the bench
is also written as the study it is: DIR/results.parquet (every metric of every case),
DIR/study.json and the study report (study.md with success rates and paired ABTTC - AJAC
differences per robot and scenario, plots). A non-empty DIR is refused unless
--resume (run only the cases whose file is missing) or --overwrite (replace DIR whole). Ctrl-C
or SIGTERM stops the bench within a second (exit 130 / 143), workers included, keeps the
finished cases, writes the reports from them and says so. Scenarios, metrics and the store:
`adaptive_tracking.commands.bench_grid`.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
from pathlib import Path

from adaptive_tracking.commands import physics
from adaptive_tracking.commands.arguments import integer_at_least, positive
from adaptive_tracking.commands.paper import add_backend_argument


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robots", "--robot", nargs="+", action="extend", default=None,
                        metavar="ROBOT", help="registered robots or URDF paths (repeatable, "
                                              "comma lists too; default: all registered)")
    parser.add_argument("--frame", action="append", default=None, metavar="FRAME",
                        help="task frame of each URDF path, in order (repeatable, comma "
                             "lists too; one frame serves every URDF path)")
    parser.add_argument("--controllers", nargs="+", default=["abttc", "ajac"],
                        metavar="CONTROLLER", help="abttc and/or ajac (default both)")
    parser.add_argument("--scenarios", nargs="+", default=None, metavar="SCENARIO",
                        help="nominal payload_tool param_error disturbance sampled_1khz friction "
                             "(default all)")
    parser.add_argument("--seeds", type=integer_at_least("--seeds", 1), default=1,
                        help="seeds per case (parameter errors, lengths; default 1)")
    parser.add_argument("--duration", type=positive("--duration"), default=10.0,
                        help="simulated time per run, s (default 10)")
    parser.add_argument("--jobs", type=integer_at_least("--jobs", 1), default=None,
                        help=f"parallel processes (default: the {os.cpu_count()} cores)")
    physics.add_physics_arguments(parser)  # for every case; a scenario's own settings win
    add_backend_argument(parser)
    parser.add_argument("--out", type=Path, required=True,
                        help="output directory: cases/ (one file per finished case), bench.md, "
                             "bench.csv, bench.json")
    parser.add_argument("--study-report", action="store_true",
                        help="also write the outputs of a study: results.parquet (every metric "
                             "of every case), study.json, study.md with success rates and "
                             "paired ABTTC - AJAC differences, and its plots")
    again = parser.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="continue the bench in --out: run only the cases it lacks")
    again.add_argument("--overwrite", action="store_true",
                       help="replace a non-empty --out whole")


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    from adaptive_tracking.io.outputs import (
        forget_caught_interrupt,
        interrupt_exit_code,
        interrupt_name,
        sigterm_as_interrupt,
    )

    # SIGTERM becomes an exception for the whole command, so the workers are stopped and the
    # finished cases reported exactly as for Ctrl-C.
    # What an interrupt outside the store's own handler (while starting, or after the end)
    # leaves behind; _bench updates it.
    state = {"kept": "before any case ran; nothing was written"}
    with sigterm_as_interrupt():
        try:
            return _bench(args, state)
        except KeyboardInterrupt as interrupt:
            _stderr(f"adaptive-tracking bench: interrupted ({interrupt_name(interrupt)}); "
                    f"{state['kept']}")
            forget_caught_interrupt()
            return interrupt_exit_code(interrupt)


def _bench(args: argparse.Namespace, state: dict) -> int:
    from adaptive_tracking.commands import bench_grid as bench
    from adaptive_tracking.io.outputs import (
        deferred_signals,
        forget_caught_interrupt,
        interrupt_exit_code,
        interrupt_name,
    )
    out: Path = args.out
    if args.study_report and importlib.util.find_spec("pyarrow") is None:
        from adaptive_tracking.exceptions import ParameterError

        raise ParameterError("--study-report writes results.parquet with pyarrow: pip install "
                             "'adaptive_tracking[dask]'")
    robots = robots_and_frames(args.robots, args.frame)
    scenarios = args.scenarios or list(bench.SCENARIOS)
    # a backend given rides with the physics fields into every case's ScenarioConfig (and its
    # key: a compiled bench does not resume a Python one's store); without --backend the cases
    # take the default backend (auto) and keep the keys they had before there was a choice
    fields = physics.physics_fields(args)
    if args.backend is not None:
        fields["backend"] = args.backend
    cases = bench.grid(robots, args.controllers, scenarios, args.seeds, args.duration, fields)
    # Every refusal of --out comes before any case runs, and creates nothing.
    bench.check_bench_target(out, resume=args.resume, overwrite=args.overwrite)
    jobs = min(args.jobs or os.cpu_count() or 1, len(cases))
    settings = {"robots": [r if isinstance(r, str) else f"{r[0]}:{r[1]}" for r in robots],
                "controllers": args.controllers, "scenarios": scenarios,
                "seeds": args.seeds, "duration": args.duration, "jobs": jobs,
                "physics": dict(cases[0].physics) if cases else {}}

    with bench.open_store(out, resume=args.resume, overwrite=args.overwrite) as store:
        try:
            stored, unreadable = store.load()
            todo = store.missing(cases)
            done = len(cases) - len(todo)
            others = len(stored) - done
            for path in unreadable:
                _stderr(f"warning: {path} is not a whole case file; its case runs again")
            print(f"bench: {len(cases)} runs of {args.duration:g} s on "
                  f"{min(jobs, max(len(todo), 1))} process(es)"
                  + (f"; {done} already in {out}, {len(todo)} to run" if done else "")
                  + (f" ({others} stored case(s) of other settings left out of the reports)"
                     if others else "") + " ...", flush=True)
            if todo:
                bench.run_bench(todo, jobs=jobs, on_result=store.save)
            rows = store.finished(cases)
            paths = bench.write_outputs(store.root, rows, args.duration, settings,
                                        missing=len(cases) - len(rows))
            if args.study_report:
                study_paths = bench.write_study_outputs(store.root, cases,
                                                        store.study_rows(cases), settings)
            state["kept"] = (f"the bench had finished: its {len(rows)} case(s) and reports are "
                             f"in {out}")
        except KeyboardInterrupt as interrupt:
            # The workers are stopped already (run_bench's pool); a second signal must not cut
            # short writing the reports of what was kept.
            with deferred_signals(reraise=False):
                state["kept"] = _report_partial(bench, store, out, cases, settings)
            _stderr(f"adaptive-tracking bench: interrupted ({interrupt_name(interrupt)}); "
                    f"{state['kept']}")
            forget_caught_interrupt()
            return interrupt_exit_code(interrupt)
        except bench.BenchWorkerError as error:
            kept = _report_partial(bench, store, out, cases, settings)
            raise bench.BenchWorkerError(f"{error}; {kept}") from None
    print(paths["md"].read_text())
    print(f"outputs: {', '.join(str(out / p.name) for p in paths.values())} "
          f"and {len(rows)} case file(s) in {out / bench.CASES_DIRNAME}")
    if args.study_report:
        print(f"as a study: {', '.join(str(out / p.name) for p in study_paths)}")
    return 0


def _split(values) -> list[str]:
    return [part.strip() for value in values or () for part in str(value).split(",")
            if part.strip()]


def robots_and_frames(robots, frames) -> list:
    """The bench's robots: registered names, and (URDF path, frame) pairs with the i-th frame
    for the i-th path (or one frame for all). Unknown names, missing files, frames that do
    not match the paths in number, or that a URDF does not have, fail here, before any case
    runs (the URDF is loaded once to check its frame)."""
    from adaptive_tracking.commands import bench_grid as bench
    from adaptive_tracking.model import robots as registry
    from adaptive_tracking.exceptions import FrameNotFoundError, ParameterError

    names = _split(robots) or bench.default_robots()
    frames = _split(frames)
    registered = set(registry.registered_robots())
    paths = [name for name in names if name not in registered]
    if frames and not paths:
        raise ParameterError("--frame is for URDF paths given with --robot/--robots; "
                             "the registered robots have their frames")
    if len(frames) > 1 and len(frames) != len(paths):
        raise ParameterError(f"{len(frames)} --frame value(s) for {len(paths)} URDF path(s): "
                             f"give one frame per URDF path, in order, or one for all")
    if paths and not frames:
        registry.resolve_robot(paths[0])  # an unknown name, a missing file: the usual message
        raise FrameNotFoundError(f"{paths[0]}: a URDF given by path needs --frame (the task "
                                 f"frame)")
    frame_of = dict(zip(paths, frames if len(frames) > 1 else frames * len(paths)))
    chosen = []
    for name in names:
        if name in registered:
            chosen.append(name)
            continue
        registry.resolve_robot(name, frame=frame_of[name])  # the file exists
        registry.load(name, frame=frame_of[name])  # and has that frame
        chosen.append((name, frame_of[name]))
    return chosen


def _report_partial(bench, store, out: Path, cases, settings: dict) -> str:
    """Write the reports of the kept cases (if any); the sentence that says what was kept."""
    rows = store.finished(cases)
    missing = len(cases) - len(rows)
    if not rows and store.fresh:
        return "no case had finished, so nothing was kept"
    bench.write_outputs(store.root, rows, settings["duration"], settings, missing=missing)
    return (f"kept {len(rows)} of {len(cases)} finished case(s) in "
            f"{out / bench.CASES_DIRNAME} (bench.md, bench.csv, bench.json cover them); "
            f"run it again with --resume to run the other {missing}")
