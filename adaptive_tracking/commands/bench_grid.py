"""Robot x controller x scenario comparison: the table a reviewer asks for.

Scenarios (each on a 10 cm-radius circle at 1 rad/s placed by `adaptive_tracking.scenario`,
default gains of `adaptive_tracking.controllers.default_gains`, torques saturated at the URDF's limits):

    nominal        the controller knows the URDF exactly: no payload, no tool, no error
    payload_tool   an unknown 1 kg payload on an unknown 0.1 m tool (along the task frame's
                   outward axis) - kinematics and dynamics both wrong
    param_error    30 % error on every inertial parameter, 10 % on lengths, no payload
    disturbance    payload_tool + param_error + the paper's eq. 57 disturbance (on arms rescaled
                   by each joint's effective inertia, so every joint suffers the accelerations
                   the paper's robot suffered)
    sampled_1khz   payload_tool + param_error with the controller run as a 1 kHz sampled-data
                   loop (zero-order hold) instead of inside the RK4 step

The bench is a small built-in study (`adaptive_tracking.study`): robots (registered names or
URDF paths with their frames) x controllers x scenarios x seeds, each case a StudyCase (its
full ScenarioConfig and content hash; the scenario is its one factor, a grid; draw = seed) run
by the study engine's `run_case`, so a bench row and a study row are one computation and
`--study-report` writes the study's results.parquet, study.json and report beside the table.
The table itself (bench.md, .csv, .json) is as it always was, medians over seeds per cell.

Each run gives ISE, settle times (1 cm, 1 mm), RMS and max error over the second half (after
the transient), max torque and its ratio to the effort limit, divergence and wall time. Runs go
in parallel over bench's own forked process pool, not the Dask executor: its guarantees (Ctrl-C
or SIGTERM stop every worker within a second, workers die with the parent, no shared queue to
deadlock on, workers forked in milliseconds with numpy already imported) are what the
interrupt and resume tests hold it to, and a few dozen short cases on one machine gain
nothing from a cluster. Each worker builds and caches its models (the engine's cache); a text
progress bar goes to stderr. Outputs: DIR/cases/<case>.json as each case finishes, then
bench.md (Markdown table), bench.csv, bench.json; see "the store" below for --resume,
--overwrite and interrupts.

This module is long because a bench that survives interrupts holds four parts that
change together: the grid and its case keys, the store of finished cases, its own forked
worker pool (signals, parent-death, no shared queue), and the reports built from the store.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import os
import re
import signal
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

# the registry's names (bench's parent process does not import the controllers)
from adaptive_tracking.io.choices import ARM_DEFAULTS, CONTROLLER_NAMES
from adaptive_tracking.exceptions import AdaptiveTrackingError, ParameterError
from adaptive_tracking.io.jsonsafe import json_safe
from adaptive_tracking.io.progress import ProgressBar
from adaptive_tracking.io.outputs import CaseFileStore

SCENARIOS: dict[str, dict] = {
    "nominal": {},
    "payload_tool": {"payload": 1.0, "tool_length": 0.1},
    "param_error": {"param_error": 0.3},
    "disturbance": {"payload": 1.0, "tool_length": 0.1, "param_error": 0.3,
                    "disturbance": "paper"},
    "sampled_1khz": {"payload": 1.0, "tool_length": 0.1, "param_error": 0.3, "rate": 1000.0},
    # issue 10's physics: 1 N m Coulomb friction, 0.5 N m s/rad damping, 0.1 kg m^2 armature on
    # every joint (MuJoCo's soft Coulomb model, which the Pinocchio plant solves exactly)
    "friction": {"payload": 1.0, "tool_length": 0.1, "param_error": 0.3, "rate": 1000.0,
                 "friction": "1,0.5", "armature": "0.1"},
}
# The physics every case runs in unless the scenario says otherwise: `run`'s defaults for arms
# (the URDF's <dynamics> in the truth, the model's joint terms, the projection).
DEFAULT_PHYSICS: tuple[tuple[str, object], ...] = tuple(ARM_DEFAULTS.items())
COLUMNS = (
    "robot", "controller", "scenario", "seed", "ise", "settle_time_1cm", "settle_time_1mm",
    "rms_error_tail", "max_error_tail", "max_torque", "max_torque_ratio", "diverged",
    "diverged_at", "divergence_reason", "wall_time_s", "error",
)


@dataclass(frozen=True)
class BenchCase:
    """One run of the grid. `robot` is a registered name or a URDF path; a URDF path comes
    with its task `frame`."""

    robot: str
    controller: str
    scenario: str
    seed: int
    duration: float
    # ScenarioConfig fields of the physics (plant, friction, ...) as sorted (name, value) pairs
    physics: tuple[tuple[str, object], ...] = DEFAULT_PHYSICS
    frame: str | None = None

    @property
    def label(self) -> str:
        """The robot as the table names it: the name, or 'path:frame' for a URDF."""
        return self.robot if self.frame is None else f"{self.robot}:{self.frame}"


def scenario_config(case: BenchCase, loaded=None):
    """The ScenarioConfig of a bench case: the tool along the task frame's outward axis of
    `loaded` (the LoadedRobot; None: no tool yet)."""
    from adaptive_tracking.scenario import ScenarioConfig, default_tool_direction

    settings = {**dict(case.physics), **SCENARIOS[case.scenario]}  # the scenario's own win
    tool_length = settings.pop("tool_length", 0.0)
    tool = (0.0, 0.0, 0.0) if loaded is None else tuple(
        float(v) for v in tool_length * default_tool_direction(loaded))
    return ScenarioConfig(robot=case.robot, frame=case.frame, controller=case.controller,
                          duration=case.duration, seed=case.seed, tool_offset=tool, **settings)


# The bench as a study: each case is a StudyCase of this study, its scenario the one factor
# (a grid: every scenario at every seed), draw = seed, so ABTTC and AJAC pair on (robot,
# scenario, seed) as in any study.
STUDY_NAME = "bench"


def study_case(case: BenchCase):
    """The study engine's StudyCase of a bench case (its full ScenarioConfig and content hash).
    The robot's models come from the engine's per-process cache, which `run_case` reuses."""
    from adaptive_tracking.study.cases import StudyCase, case_id
    from adaptive_tracking.study.execution import models_for

    loaded, _ = models_for(scenario_config(case))  # the cache key does not involve the tool
    config = scenario_config(case, loaded)
    return StudyCase(case_id(config), STUDY_NAME, case.robot, case.frame, case.controller,
                     draw=case.seed, sample=case.seed, seed=case.seed,
                     factors=(("scenario", case.scenario),), config=config)


def run_case(case: BenchCase) -> dict:
    """Run one case through the study engine (`adaptive_tracking.study.execution.run_case`);
    returns its study row (every metric; `bench_row` makes the table's row of it). A user error
    (unreachable path, bad gains) is a row with status "error" instead of stopping the bench."""
    from adaptive_tracking.study.execution import IDENTITY_COLUMNS
    from adaptive_tracking.study.execution import run_case as run_study_case

    try:
        return run_study_case(study_case(case))
    except AdaptiveTrackingError as error:  # the robot itself could not be loaded
        row = dict.fromkeys(IDENTITY_COLUMNS)
        row.update(study=STUDY_NAME, robot=case.robot, frame=case.frame,
                   controller=case.controller, draw=case.seed, sample=case.seed,
                   seed=case.seed, status="error", error=f"{type(error).__name__}: {error}",
                   **{"factor.scenario": case.scenario})
        return row


def bench_row(case: BenchCase, study_row: dict) -> dict:
    """The table's row (COLUMNS) of a case's study row."""
    row = {key: study_row.get(key) for key in COLUMNS}
    row.update(robot=case.label, controller=case.controller, scenario=case.scenario,
               seed=case.seed, error=study_row.get("error"))
    if study_row.get("error") is not None:
        row["wall_time_s"] = None  # refused, or diverged before any log: no run to time
    return row


def grid(robots, controllers, scenarios, seeds: int, duration: float,
         physics: dict | None = None) -> list[BenchCase]:
    """All cases, validated (ParameterError naming an unknown controller or scenario);
    `robots`: registered names or (URDF path, frame) pairs; `physics`: ScenarioConfig physics
    fields for every case (default DEFAULT_PHYSICS)."""
    for name in controllers:
        if name not in CONTROLLER_NAMES:
            raise ParameterError(f"unknown controller {name!r}: use {', '.join(CONTROLLER_NAMES)}")
    for name in scenarios:
        if name not in SCENARIOS:
            raise ParameterError(f"unknown scenario {name!r}: use {', '.join(SCENARIOS)}")
    if seeds < 1:
        raise ParameterError(f"--seeds must be >= 1, got {seeds}")
    if not np.isfinite(duration) or duration <= 0:
        raise ParameterError(f"--duration must be > 0 s, got {duration}")
    from adaptive_tracking.study.cases import MAX_CASES

    count = len(robots) * len(scenarios) * len(controllers) * seeds
    if count > MAX_CASES:
        raise ParameterError(f"the bench has {count:,} cases, more than the limit of "
                             f"{MAX_CASES:,} (a study's): lower --seeds")
    settings = DEFAULT_PHYSICS if physics is None else tuple(sorted(physics.items()))
    pairs = [(r, None) if isinstance(r, str) else (str(r[0]), r[1]) for r in robots]
    return [BenchCase(r, c, s, seed, duration, settings, frame)
            for r, frame in pairs for s in scenarios for c in controllers
            for seed in range(seeds)]


def run_bench(cases: list[BenchCase], jobs: int | None = None, stream=None,
              on_result=None) -> list[dict]:
    """Run `cases` over `jobs` processes (default: the machine's cores); the table's rows in
    grid order.

    `on_result(case, study_row)` is called in this process as each case finishes (the bench
    store writes the case's file there), so an interrupt loses only the cases still running.
    On any exit (an interrupt included) the workers are stopped before this returns or
    raises."""
    jobs = jobs or os.cpu_count() or 1
    rows: list[dict | None] = [None] * len(cases)
    bar = ProgressBar(len(cases), stream)
    try:
        if jobs == 1 or len(cases) <= 1:
            results = ((i, run_case(case)) for i, case in enumerate(cases))
            for i, study_row in results:
                rows[i] = bench_row(cases[i], study_row)
                if on_result is not None:
                    on_result(cases[i], study_row)
                bar.advance(_label(cases[i]))
            return rows  # type: ignore[return-value]
        with WorkerPool(min(jobs, len(cases)), run_case) as pool:
            for i, study_row in pool.map_unordered(cases):
                rows[i] = bench_row(cases[i], study_row)
                if on_result is not None:
                    on_result(cases[i], study_row)
                bar.advance(_label(cases[i]))
    finally:
        bar.close()
    return rows  # type: ignore[return-value]


def _label(case: BenchCase) -> str:
    return f"{case.label} {case.controller} {case.scenario}"


# --------------------------------------------------------------------------- worker pool


class BenchWorkerError(AdaptiveTrackingError):
    """A bench worker died or raised an unexpected error; the finished cases are kept."""


# Why a small pool of our own rather than concurrent.futures or multiprocessing.Pool: both share
# one call queue guarded by a lock between the workers, and a worker interrupted or killed
# while holding it leaves the others (and the parent's shutdown) waiting forever - the hang
# a Ctrl-C into `bench` met about one time in three. Here each worker has its own pipe, the
# parent alone decides when to stop, and stopping is SIGKILL + join: nothing to wait for.
#
# Start method: fork. The parent has numpy (and often the robot registry) imported already, so
# a forked worker starts at once, while spawn or forkserver would re-import numpy, scipy and
# pinocchio in every worker (about 1 s each here, more on a loaded machine). The parent is
# single-threaded apart from OpenBLAS's pool, which handles fork itself (pthread_atfork).
# Elsewhere than Linux (macOS: fork is unsafe with system frameworks) spawn is used.
_START_METHOD = "fork" if sys.platform.startswith("linux") else "spawn"
_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


def _die_with_parent(parent_pid: int) -> None:
    """Make the kernel SIGKILL this worker when its parent dies, whatever kills the parent
    (SIGKILL included); elsewhere a watchdog thread polls the parent."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        if libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl")
    except (OSError, AttributeError):
        import threading

        def watch():
            while os.getppid() == parent_pid:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, daemon=True).start()
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def _worker_main(connection, parent_pid: int, function) -> None:
    # The parent blocked SIGINT/SIGTERM around the fork, so nothing can interrupt this set-up.
    # Ctrl-C reaches the whole process group: the parent decides, a worker ignores it. A forked
    # worker also inherits the parent's Python SIGTERM handler; the default (die) is wanted.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with_parent(parent_pid)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
    while True:
        try:
            message = connection.recv()
        except (EOFError, OSError):
            return  # the parent is gone
        if message is None:
            return
        index, item = message
        try:
            reply = ("row", index, function(item))
        except BaseException:  # noqa: BLE001 - reported to the parent, which stops the bench
            import traceback

            reply = ("crash", index, traceback.format_exc())
        try:
            connection.send(reply)
        except OSError:
            return


class WorkerPool:
    """`count` forked worker processes, each with its own pipe, applying `function` to items.

    `map_unordered(items)` yields (index, result) as results arrive. Leaving the `with` block
    (normally or by an exception, e.g. KeyboardInterrupt) ends every worker: politely when all
    work is done, by SIGKILL otherwise, and joins them, so no worker outlives the pool. A
    worker also dies with its parent (PR_SET_PDEATHSIG) if the parent is killed outright."""

    def __init__(self, count: int, function) -> None:
        import multiprocessing

        self._context = multiprocessing.get_context(_START_METHOD)
        self._function = function
        self._count = count
        self._workers: list[tuple] = []  # (process, connection)
        self._finished = False

    def __enter__(self) -> WorkerPool:  # noqa: PYI034 - typing.Self needs Python 3.11
        try:
            for _ in range(self._count):
                self._start_worker()
        except BaseException:
            self._stop()
            raise
        return self

    def _start_worker(self) -> None:
        parent_end, child_end = self._context.Pipe(duplex=True)
        # Blocked across the fork and the bookkeeping: an interrupt landing between "child
        # forked" and "child recorded" would leave a worker nobody stops. Pending signals are
        # delivered right after the unblock, with the worker already in the list.
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
        try:
            process = self._context.Process(target=_worker_main, daemon=True,
                                            args=(child_end, os.getpid(), self._function))
            try:
                process.start()
                self._workers.append((process, parent_end))
            finally:
                child_end.close()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)

    def map_unordered(self, items):
        from collections import deque
        from multiprocessing.connection import wait

        pending = deque(enumerate(items))
        idle = [connection for _, connection in self._workers]
        process_of = {connection: process for process, connection in self._workers}
        busy: dict = {}
        while pending or busy:
            while idle and pending:
                connection = idle.pop()
                index, item = pending.popleft()
                try:
                    connection.send((index, item))
                except OSError:
                    raise self._died(process_of[connection], items[index]) from None
                busy[connection] = index
            # A timeout, so the main thread runs Python's signal handlers at least this often
            # even when the kernel handed the signal to another thread (OpenBLAS's) and left
            # this one asleep in poll().
            for connection in wait(list(busy), timeout=0.25):
                index = busy.pop(connection)
                try:
                    kind, _, payload = connection.recv()
                except (EOFError, OSError):
                    raise self._died(process_of[connection], items[index]) from None
                if kind == "crash":
                    sys.stderr.write("\n" + payload)
                    raise BenchWorkerError(f"a bench worker raised an unexpected error running "
                                           f"{items[index]} (traceback above)")
                idle.append(connection)
                yield index, payload
        self._finished = True

    def _died(self, process, item) -> BenchWorkerError:
        process.join(timeout=1.0)
        return BenchWorkerError(f"a bench worker died (exit code {process.exitcode}) running "
                                f"{item}")

    def _stop(self) -> None:
        if self._finished:
            for _, connection in self._workers:
                with contextlib.suppress(OSError):
                    connection.send(None)
            for process, _ in self._workers:
                process.join(timeout=1.0)
        # Whatever is still alive (interrupted, or slow to leave) is killed: a worker holds
        # nothing that must be saved, the parent writes every finished case itself.
        for process, _ in self._workers:
            if process.is_alive():
                process.kill()
        for process, connection in self._workers:
            process.join(timeout=5.0)
            connection.close()
        self._workers.clear()

    def __exit__(self, *exc) -> None:
        from adaptive_tracking.io.outputs import deferred_signals

        # A second Ctrl-C must not cut the stop short and leave a worker running.
        with deferred_signals():
            self._stop()


# --------------------------------------------------------------------------- reports


def _median(values):
    numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
    return float(np.median(numbers)) if numbers else None


def summarize(rows: list[dict]) -> list[dict]:
    """One entry per (robot, controller, scenario): medians over seeds, divergence count."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault((row["robot"], row["controller"], row["scenario"]), []).append(row)
    summary = []
    for (robot, controller, scenario), members in groups.items():
        entry = {"robot": robot, "controller": controller, "scenario": scenario,
                 "runs": len(members),
                 "diverged": sum(bool(m["diverged"]) for m in members),
                 "errors": sorted({m["error"] for m in members if m["error"]})}
        for key in ("ise", "settle_time_1cm", "settle_time_1mm", "rms_error_tail",
                    "max_error_tail", "max_torque", "max_torque_ratio", "wall_time_s"):
            entry[key] = _median([m[key] for m in members])
        for threshold in ("1cm", "1mm"):
            entry[f"unsettled_{threshold}"] = sum(
                1 for m in members if m[f"settle_time_{threshold}"] is None and not m["error"])
        summary.append(entry)
    return summary


def _fmt(value, spec: str, scale: float = 1.0) -> str:
    if value is None:
        return "-"
    return format(value * scale, spec)


def markdown_table(summary: list[dict], duration: float) -> str:
    """The Markdown table of `summarize` (errors in mm, medians over seeds)."""
    header = ("| robot | controller | scenario | ISE (mm^2 s) | settle 1 cm (s) | settle 1 mm (s) "
              "| RMS 2nd half (mm) | max 2nd half (mm) | max torque (N m) | torque / limit "
              "| diverged | wall (s) |")
    lines = [header, "|" + "---|" * 12]
    for e in summary:
        settle = {}
        for threshold in ("1cm", "1mm"):
            settle[threshold] = _fmt(e[f"settle_time_{threshold}"], ".2f")
            if e[f"unsettled_{threshold}"]:
                settle[threshold] = f"not settled ({e[f'unsettled_{threshold}']}/{e['runs']})"
        diverged = f"{e['diverged']}/{e['runs']}"
        if e["errors"]:
            # the message without its exception's name: the table cell is narrow
            reasons = "; ".join(error.split(": ", 1)[-1] for error in e["errors"])
            diverged += " (refused: " + reasons[:110] + ")"
        lines.append(
            f"| {e['robot']} | {e['controller'].upper()} | {e['scenario']} "
            f"| {_fmt(e['ise'], '.4g', 1e6)} | {settle['1cm']} | {settle['1mm']} "
            f"| {_fmt(e['rms_error_tail'], '.3f', 1e3)} | {_fmt(e['max_error_tail'], '.3f', 1e3)} "
            f"| {_fmt(e['max_torque'], '.1f')} | {_fmt(e['max_torque_ratio'], '.0%')} "
            f"| {diverged} | {_fmt(e['wall_time_s'], '.1f')} |"
        )
    lines.append("")
    lines.append(f"{duration:g} s runs; error columns over the second half; medians over seeds. "
                 "Settle: last time |x - x_d| exceeded the threshold (0 = never).")
    return "\n".join(lines)


def write_outputs(out: Path, rows: list[dict], duration: float, settings: dict,
                  missing: int = 0) -> dict[str, Path]:
    """bench.md, bench.csv (one row per run), bench.json (settings, completeness, rows,
    summary), each written atomically. `missing` > 0 (an interrupted bench) makes the reports
    say that they cover only the finished runs."""
    from adaptive_tracking.io.outputs import atomic_write_text

    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(rows)
    paths = {"md": out / "bench.md", "csv": out / "bench.csv", "json": out / "bench.json"}
    table = markdown_table(summary, duration)
    if missing:
        table += (f"\n\nIncomplete: {len(rows)} of {len(rows) + missing} runs finished; "
                  f"`adaptive-tracking bench --resume` with the same settings runs the other "
                  f"{missing}.")
    buffer = io.StringIO(newline="")
    writer = csv.DictWriter(buffer, fieldnames=list(COLUMNS))
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else row[k]) for k in COLUMNS})
    document = {"settings": settings, "complete": missing == 0, "finished": len(rows),
                "missing": missing, "rows": rows, "summary": summary}
    # Written last-to-first: bench.json (the machine-readable record) goes in last, so a reader
    # that sees it sees the table and CSV of the same rows.
    atomic_write_text(paths["md"], table + "\n")
    atomic_write_text(paths["csv"], buffer.getvalue())
    atomic_write_text(paths["json"], json.dumps(json_safe(document), indent=2) + "\n")
    return paths


def write_study_outputs(out: Path, cases: list[BenchCase], study_rows: list[dict],
                        settings: dict) -> list[Path]:
    """The bench's outputs as a study's (`bench --study-report`): DIR/results.parquet (one row
    per finished case, every metric, the scenario as factor.scenario), DIR/study.json, and
    the study report (study.md, analysis.json, plots; `adaptive_tracking.study.report`), in
    which the scenario is a grid factor."""
    import pyarrow.parquet as pq

    from adaptive_tracking import __version__
    from adaptive_tracking.io.outputs import atomic_path, atomic_write_text
    from adaptive_tracking.study.report import report
    from adaptive_tracking.study.store import META_NAME, RESULTS_NAME, results_table

    table = results_table(study_rows, ["factor.scenario"])
    with atomic_path(out / RESULTS_NAME) as temporary:
        pq.write_table(table, temporary)
    statuses = [row.get("status") for row in study_rows]
    meta = {"study": STUDY_NAME, "library_version": __version__, "executor": "bench",
            "duration": settings["duration"], "samples": settings["seeds"],
            "robots": settings["robots"], "controllers": settings["controllers"],
            "factors": {"scenario": {"kind": "grid", "values": settings["scenarios"]}},
            "cases": len(cases), "finished_cases": len(study_rows),
            "counts": {s: statuses.count(s) for s in ("ok", "diverged", "error")}}
    atomic_write_text(out / META_NAME, json.dumps(json_safe(meta), indent=2) + "\n")
    return [out / RESULTS_NAME, out / META_NAME, report(out)]


# --------------------------------------------------------------------------- the store
#
# A bench's --out is an incremental store, not a one-shot output:
#
#     DIR/cases/<key>.json   one per finished case ({"key", "case", "row", "study_row": the
#                            engine's row with every metric}), written atomically
#                            by the parent process the moment the case finishes
#     DIR/bench.md, .csv, .json   derived from the case files of the requested grid, rewritten
#                            atomically at the end, and on an interrupt from what was kept
#
# so every file in DIR is whole at every moment, an interrupted bench keeps what it finished,
# and `--resume` runs only the cases whose file is missing. The key is a digest of everything
# that defines a case (robot, controller, scenario and its settings, seed, duration, package
# version), so a resume with other settings reruns what differs and never mixes it in.
# A non-empty DIR is refused unless --resume (continue that store) or --overwrite (replace it
# whole when the bench starts). A lock beside DIR refuses a second bench writing it at once.

CASES_DIRNAME = "cases"


def _file_digest(path: str) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def case_definition(case: BenchCase) -> dict:
    """Everything that determines a case's result, as JSON-able values: for a URDF path also
    its frame and a digest of the file's content (an edited URDF is another robot)."""
    from adaptive_tracking import __version__

    definition = {"robot": case.robot, "controller": case.controller, "scenario": case.scenario,
                  "scenario_settings": SCENARIOS[case.scenario], "seed": case.seed,
                  "physics": {name: value for name, value in case.physics},
                  "duration": float(case.duration), "version": __version__}
    if case.frame is not None:  # registered robots keep the keys they always had
        definition.update(frame=case.frame, urdf_sha256=_file_digest(case.robot))
    return definition


def case_key(case: BenchCase) -> str:
    """A stable file name for a case: readable prefix + digest of `case_definition`."""
    definition = json.dumps(case_definition(case), sort_keys=True)
    digest = hashlib.sha256(definition.encode()).hexdigest()[:12]
    robot = case.robot if case.frame is None else f"{Path(case.robot).stem}-{case.frame}"
    readable = re.sub(r"[^A-Za-z0-9_.-]+", "_",
                      f"{robot}-{case.controller}-{case.scenario}-seed{case.seed}")
    return f"{readable[:80]}-{digest}"


class BenchStore(CaseFileStore):
    """The case files of one bench directory (see above)."""

    cases_dirname = CASES_DIRNAME

    @staticmethod
    def is_store(path) -> bool:
        return (Path(path) / CASES_DIRNAME).is_dir()

    def case_path(self, case: BenchCase) -> Path:
        return self.cases_dir / f"{case_key(case)}.json"

    def save(self, case: BenchCase, study_row: dict) -> Path:
        """The case file of a finished case: the table's row and the study row it came from."""
        from adaptive_tracking.io.outputs import atomic_write_text

        record = {"key": case_key(case), "case": case_definition(case),
                  "row": bench_row(case, study_row), "study_row": study_row}
        return atomic_write_text(self.case_path(case), json.dumps(json_safe(record), indent=2) + "\n")

    def _row_of(self, record: dict, stem: str) -> dict:
        row = record["row"]
        if record["key"] != stem or not isinstance(row, dict) or set(COLUMNS) - set(row):
            raise ValueError("not a bench case")
        return row

    def finished(self, cases: list[BenchCase]) -> list[dict]:
        """The rows of `cases` that have a case file, in grid order."""
        rows, _ = self.load()
        return [rows[case_key(case)] for case in cases if case_key(case) in rows]

    def study_rows(self, cases: list[BenchCase]) -> list[dict]:
        """The study rows of `cases` that have a case file holding one, in grid order (a case
        file of an older bench holds the table's row only)."""
        wanted = {case_key(case) for case in cases}
        rows = {}
        for path in sorted(self.cases_dir.glob("*.json")) if self.cases_dir.is_dir() else ():
            if path.stem not in wanted:
                continue
            try:
                row = json.loads(path.read_text()).get("study_row")
            except (OSError, ValueError, AttributeError):
                continue
            if isinstance(row, dict):
                rows[path.stem] = row
        return [rows[case_key(case)] for case in cases if case_key(case) in rows]

    def missing(self, cases: list[BenchCase]) -> list[BenchCase]:
        rows, _ = self.load()
        return [case for case in cases if case_key(case) not in rows]


def check_bench_target(out, resume: bool = False, overwrite: bool = False,
                       lock_held: bool = False) -> None:
    """Refuse an --out a bench cannot use, before any case runs and creating nothing (one
    line, OutputError; `outputs.check_case_store_target`)."""
    from adaptive_tracking.io.outputs import check_case_store_target

    check_case_store_target(out, resume, overwrite, lock_held, "bench", BenchStore,
                            f"no {CASES_DIRNAME}/ folder")


def open_store(out, resume: bool = False, overwrite: bool = False):
    """The bench store of `out`, a context manager yielding the BenchStore
    (`outputs.open_case_store`: refusals first, the lock, DIR and DIR/cases prepared, an
    --overwrite replacing the old directory whole; a store this call created that kept no
    case is removed again)."""
    from adaptive_tracking.io.outputs import open_case_store

    return open_case_store(out, check_bench_target, BenchStore, resume, overwrite, CASES_DIRNAME)


def default_robots() -> list[str]:
    from adaptive_tracking.model.robots import registered_robots

    return list(registered_robots())


def with_duration(case: BenchCase, duration: float) -> BenchCase:
    return replace(case, duration=duration)
