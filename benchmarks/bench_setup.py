"""Set-up cost (issue 18, item 3): what a run or a study case pays before and around its
simulation. Prints medians of

  process   wall time (and CPU time, user + system, steadier under load) of
            `adaptive-tracking run panda --duration 2` as a whole process, with a
            cold cache (a fresh ADAPTIVE_TRACKING_CACHE_DIR per run) and a warm one (filled by
            a first run), with all outputs and with --no-figures --no-replay
  imports   which heavy modules such a run loads (yourdfpy, trimesh, scipy.linalg,
            matplotlib), and each one's import time in a fresh process
  case      per-case set-up in a study worker (`study.execution`: models built once per
            process, then `build_scenario` per case), over cases of
            benchmarks/studies/panda-ur5-400.toml: as specified (a random tool offset per draw:
            every case's true arm differs) and with the tool offset fixed (payload and
            parameter error vary: the true arm's kinematics repeat, the placement cache hits)
  model     the control-model build of the panda (`PinocchioControlModel`, 20 builds with one
            core kept busy by another process, broken down into the two regressors and their
            QR; the former content of this script): cold (structure cache off) and warm

    python benchmarks/bench_setup.py [--only process,imports,case,model] [--repeats 3]
                                     [--source DIR] [--robot panda] [--builds 20] [--no-load]
                                     [--joint-terms]

`--source DIR` measures another checkout of the package (e.g. `git archive COMMIT | tar -x -C
DIR` of an older commit, for before/after figures): every part runs with DIR first on sys.path
(default: this checkout, whatever `pip install -e` points at). Every cache
used lives in a temporary directory removed at the end (the user's cache is never touched).
Run it with `nice` on a shared machine; figures vary with the load (uptime is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parent.parent
HEAVY_MODULES = ("yourdfpy", "trimesh", "scipy.linalg", "matplotlib", "casadi", "mujoco")


def _environment(source: Path, cache: str | None, extra: dict | None = None) -> dict:
    environment = dict(os.environ)
    environment["PYTHONPATH"] = os.pathsep.join(
        [str(source)] + [p for p in environment.get("PYTHONPATH", "").split(os.pathsep) if p])
    if cache is not None:
        environment["ADAPTIVE_TRACKING_CACHE_DIR"] = cache
    environment.update(extra or {})
    return environment


# --------------------------------------------------------------------------- process


_RUN_AND_REPORT = """
import json, sys, time
start = time.perf_counter()
from adaptive_tracking.cli import main
code = main(sys.argv[1:])
heavy = {name: name in sys.modules for name in %r}
print("BENCH " + json.dumps({"code": code, "heavy": heavy}), flush=True)
"""


def run_process(source: Path, cache: str, out: str, outputs: bool) -> tuple[float, dict]:
    """(wall seconds, what the run reported) of one `run panda --duration 2` process."""
    argv = ["run", "panda", "--duration", "2", "--out", out, "--overwrite"]
    if not outputs:
        argv += ["--no-figures", "--no-replay"]
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    completed = subprocess.run(
        [sys.executable, "-c", _RUN_AND_REPORT % (HEAVY_MODULES,), *argv], cwd=str(source),
        env=_environment(source, cache), capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    report = next((json.loads(line[6:]) for line in completed.stdout.splitlines()
                   if line.startswith("BENCH ")), None)
    if report is None or report["code"] != 0:
        raise RuntimeError(f"run failed: {completed.stderr[-800:]}")
    # CPU seconds (user + system) of the process: less sensitive than wall time to other load
    report["cpu"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return seconds, report


def process_medians(source: Path, repeats: int) -> dict:
    """Median process seconds per (outputs, cache state), and the heavy modules loaded."""
    results: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench_setup_") as scratch:
        out = os.path.join(scratch, "out")
        for outputs in (True, False):
            label = "all outputs" if outputs else "--no-figures --no-replay"
            cold, cold_cpu = [], []
            for k in range(repeats):
                seconds, report = run_process(source, os.path.join(scratch, f"cold{outputs}{k}"),
                                              out, outputs)
                cold.append(seconds)
                cold_cpu.append(report["cpu"])
            warm_cache = os.path.join(scratch, f"warm{outputs}")
            run_process(source, warm_cache, out, outputs)  # fills the cache
            warm, warm_cpu, heavy = [], [], {}
            for _ in range(repeats):
                seconds, report = run_process(source, warm_cache, out, outputs)
                warm.append(seconds)
                warm_cpu.append(report["cpu"])
                heavy = report["heavy"]
            results[label] = {"cold": statistics.median(cold), "warm": statistics.median(warm),
                              "cold_cpu": statistics.median(cold_cpu),
                              "warm_cpu": statistics.median(warm_cpu), "heavy": heavy}
    return results


# --------------------------------------------------------------------------- imports


def import_seconds(source: Path, module: str, repeats: int) -> float | None:
    """Median seconds to import `module` in a fresh process (numpy already imported, as in
    any run), None when it is not installed."""
    snippet = ("import time, numpy; start = time.perf_counter(); import %s; "
               "print(time.perf_counter() - start)" % module)
    values = []
    for _ in range(repeats):
        completed = subprocess.run([sys.executable, "-c", snippet], cwd=str(source),
                                   env=_environment(source, None), capture_output=True,
                                   text=True, check=False)
        if completed.returncode != 0:
            return None
        values.append(float(completed.stdout.strip().splitlines()[-1]))
    return statistics.median(values)


# --------------------------------------------------------------------------- study cases


_CASES = """
import dataclasses, json, statistics, sys, time
from collections import defaultdict
from adaptive_tracking.study.spec import load_spec
from adaptive_tracking.study.cases import expand
from adaptive_tracking.study.execution import models_for
from adaptive_tracking.scenario import build_scenario

per_group = int(sys.argv[2])
fixed_tool = sys.argv[3] == "fixed"
groups = defaultdict(list)
for case in expand(load_spec(sys.argv[1])):
    config = case.config
    if fixed_tool:
        config = dataclasses.replace(config, tool_offset=(0.0, 0.0, 0.1))
    groups[(case.robot, case.controller)].append(config)
first_model, seconds = {}, {}
for (robot, controller), configs in groups.items():
    start = time.perf_counter()
    models_for(configs[0])
    first_model[f"{robot}/{controller}"] = time.perf_counter() - start
    build_scenario(configs[0], *models_for(configs[0]))  # the worker's first case: warm-up
    values = []
    for config in configs[1:1 + per_group]:
        start = time.perf_counter()
        loaded, control_model = models_for(config)
        build_scenario(config, loaded, control_model)
        values.append(time.perf_counter() - start)
    seconds[f"{robot}/{controller}"] = statistics.median(values)
print("BENCH " + json.dumps({"first_model": first_model, "case": seconds}))
"""


def case_medians(source: Path, per_group: int, fixed_tool: bool, cache: str) -> dict:
    spec = REPOSITORY / "benchmarks" / "studies" / "panda-ur5-400.toml"
    completed = subprocess.run(
        [sys.executable, "-c", _CASES, str(spec), str(per_group),
         "fixed" if fixed_tool else "drawn"], cwd=str(source), env=_environment(source, cache),
        capture_output=True, text=True, check=False)
    report = next((json.loads(line[6:]) for line in completed.stdout.splitlines()
                   if line.startswith("BENCH ")), None)
    if report is None:
        raise RuntimeError(f"study cases failed: {completed.stderr[-800:]}")
    return report


# --------------------------------------------------------------------------- control model


def busy_core():
    """A child process spinning on one core (the caller stops it)."""
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def instrumented_builds(loaded, builds: int, joint_terms) -> dict[str, list[float]]:
    """Build `builds` control models; per build the seconds of each part: the dynamic and
    kinematic regressors' constructors and their pivoted QR (thin timing wrappers around the
    names pinocchio_model.py and the regressors call)."""
    from adaptive_tracking.model import dynamics, kinematics, pinocchio_model

    times: dict[str, list[float]] = defaultdict(list)
    originals = {
        "dynamic": pinocchio_model.DynamicRegressor,
        "kinematic": pinocchio_model.KinematicRegressor,
        "dynamic QR": dynamics.pivoted_qr_base_columns,
        "kinematic QR": kinematics.pivoted_qr_base_columns,
    }

    def timed(label, function):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                times[label].append(time.perf_counter() - start)
        return wrapper

    pinocchio_model.DynamicRegressor = timed("dynamic", originals["dynamic"])
    pinocchio_model.KinematicRegressor = timed("kinematic", originals["kinematic"])
    dynamics.pivoted_qr_base_columns = timed("dynamic QR", originals["dynamic QR"])
    kinematics.pivoted_qr_base_columns = timed("kinematic QR", originals["kinematic QR"])
    try:
        for _ in range(builds):
            start = time.perf_counter()
            pinocchio_model.PinocchioControlModel(loaded, unknown_tool_offset=True,
                                                  joint_terms=joint_terms)
            times["total"].append(time.perf_counter() - start)
    finally:
        pinocchio_model.DynamicRegressor = originals["dynamic"]
        pinocchio_model.KinematicRegressor = originals["kinematic"]
        dynamics.pivoted_qr_base_columns = originals["dynamic QR"]
        kinematics.pivoted_qr_base_columns = originals["kinematic QR"]
    times["other"] = [t - d - k for t, d, k in zip(times["total"], times["dynamic"],
                                                    times["kinematic"])]
    return times


def setup_medians(robot: str = "panda", builds: int = 20, load: bool = True,
                  joint_terms=None) -> dict[str, float]:
    """Median milliseconds per part over `builds` builds (after one warm-up build), with one
    core kept busy by a child process when `load`. A part that did not run (the QR on a
    structure-cache hit) is 0."""
    from adaptive_tracking.model import robots

    loaded = robots.load(robot)
    instrumented_builds(loaded, 1, joint_terms)  # warm-up: imports, first-call costs
    busy = busy_core() if load else None
    try:
        if busy is not None:
            time.sleep(0.2)  # let it reach the spinning loop
        times = instrumented_builds(loaded, builds, joint_terms)
    finally:
        if busy is not None:
            busy.terminate()
            busy.wait()
    return {label: statistics.median(values) * 1e3 if values else 0.0
            for label, values in times.items()}


def print_model(args) -> None:
    joint_terms = None
    if args.joint_terms:
        from adaptive_tracking.model.dynamics import JointTerms

        joint_terms = JointTerms()
    load = "quiet (no busy process)" if args.no_load else "one core kept busy by another process"
    with tempfile.TemporaryDirectory(prefix="bench_setup_model_") as cache:
        os.environ["ADAPTIVE_TRACKING_CACHE_DIR"] = cache
        for state, switch in (("cold: structure cache off", "off"), ("warm cache", "on")):
            os.environ["ADAPTIVE_TRACKING_STRUCTURE_CACHE"] = switch
            medians = setup_medians(args.robot, args.builds, not args.no_load, joint_terms)
            print(f"{args.robot} control-model set-up ({state}), median of {args.builds} builds, "
                  f"{load}{', joint terms' if args.joint_terms else ''}:")
            for label in ("total", "dynamic", "dynamic QR", "kinematic", "kinematic QR",
                          "other"):
                print(f"  {label:13s} {medians.get(label, 0.0):7.1f} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="process,imports,case,model",
                        help="comma-separated parts: process, imports, case, model")
    parser.add_argument("--repeats", type=int, default=3, help="processes per median")
    parser.add_argument("--cases", type=int, default=8, help="cases per robot and controller")
    parser.add_argument("--source", type=Path, default=REPOSITORY,
                        help="the package checkout to measure")
    parser.add_argument("--robot", default="panda")
    parser.add_argument("--builds", type=int, default=20)
    parser.add_argument("--no-load", action="store_true", help="model: no busy process")
    parser.add_argument("--joint-terms", action="store_true",
                        help="model: with the armature / viscous / Coulomb columns (run's default)")
    args = parser.parse_args()
    parts = {p.strip() for p in args.only.split(",") if p.strip()}
    source = args.source.resolve()
    sys.path.insert(0, str(source))  # the model part imports the package in this process
    print(f"source {source}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    if "process" in parts:
        print(f"`run panda --duration 2` as a whole process, median of {args.repeats}:")
        for label, result in process_medians(source, args.repeats).items():
            loaded = [name for name, present in result["heavy"].items() if present]
            print(f"  {label:26s} cold cache {result['cold']:6.2f} s (CPU {result['cold_cpu']:.2f}"
                  f" s), warm {result['warm']:6.2f} s (CPU {result['warm_cpu']:.2f} s)")
            print(f"  {'':26s} loads "
                  f"{', '.join(loaded) or 'none of ' + ', '.join(HEAVY_MODULES)}")
    if "imports" in parts:
        print(f"import time in a fresh process, median of {args.repeats}:")
        for module in ("adaptive_tracking.scenario", "pinocchio", "yourdfpy", "scipy.linalg",
                       "matplotlib.figure", "lxml.etree"):
            seconds = import_seconds(source, module, args.repeats)
            print(f"  {module:28s} " + ("not installed" if seconds is None
                                         else f"{seconds * 1e3:7.0f} ms"))
    if "case" in parts:
        with tempfile.TemporaryDirectory(prefix="bench_setup_cases_") as cache:
            for fixed, label in ((False, "as specified (tool offset drawn per case)"),
                                 (True, "tool offset fixed (the true arm's kinematics repeat)")):
                report = case_medians(source, args.cases, fixed, cache)
                print(f"study worker per-case set-up, {label}, median of {args.cases} cases:")
                for group, seconds in report["case"].items():
                    print(f"  {group:12s} {seconds * 1e3:6.0f} ms per case (models built once: "
                          f"{report['first_model'][group] * 1e3:.0f} ms)")
    if "model" in parts:
        print_model(args)


if __name__ == "__main__":
    main()
