"""Issue 13's done-when experiments for `adaptive-tracking study`, end to end through the CLI:

1. kill:    the study on a 2-worker LocalCluster; one worker is SIGKILLed once `--kill-at`
            cases are stored, the driver gets SIGINT (Ctrl-C) once `--interrupt-at` are; then
            `--resume` runs the rest. Checks: no finished case lost at the kill, the study
            completes, the resume runs only the missing cases.
2. serial:  `--serial` cases of the study (spread over robots, controllers, draws) rerun in
            this process with run_case; their metrics must equal the cluster's bitwise.
3. cluster: the same study against `dask scheduler --host 127.0.0.1` + `dask worker ...
            --nworkers 2 --nthreads 1` started here as separate processes (stopped after);
            its results must equal the LocalCluster's.
4. rate:    throughput (cases per minute) of a `--rate-samples` subset on 1 and 2 workers,
            run alternately `--repeats` times (medians; the machine is shared and noisy).

    PYTHONPATH=$PWD python benchmarks/bench_study.py [--spec benchmarks/studies/panda-ur5-400.toml]
        [--out /tmp/bench_study] [--steps kill serial cluster rate]

Prints one line per finding and a Markdown summary; exits non-zero if a check fails.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
METRIC_SKIP = {"wall_time_s", "case_wall_time_s", "worker"}


def study_command(spec: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "adaptive_tracking", "study", str(spec), "--out", str(out),
            "--no-progress", *extra]


def environment() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def stored(out: Path) -> int:
    cases = out / "cases"
    return sum(1 for p in cases.glob("*.json") if not p.name.startswith(".")) if cases.is_dir() else 0


def worker_processes(driver: psutil.Process) -> list[psutil.Process]:
    """The LocalCluster's worker processes: the driver's spawned children (its nannies run
    inside the driver)."""
    found = []
    for child in driver.children(recursive=True):
        try:
            line = " ".join(child.cmdline())
        except psutil.Error:
            continue
        if "spawn_main" in line and "resource_tracker" not in line:
            found.append(child)
    return found


def _in_session(process: psutil.Process, session: int) -> bool:
    try:  # a zombie has exited already (its reaping is its new parent's business)
        return os.getsid(process.pid) == session and process.status() != psutil.STATUS_ZOMBIE
    except (OSError, psutil.Error):
        return False


def read_rows(out: Path) -> dict[str, dict]:
    import pyarrow.parquet as pq

    return {row["case_id"]: row for row in pq.read_table(out / "results.parquet").to_pylist()}


def same_metrics(a: dict, b: dict) -> bool:
    keys = (set(a) | set(b)) - METRIC_SKIP
    return all(a.get(k) == b.get(k) for k in keys)


def wait_for(condition, timeout: float, process: subprocess.Popen | None = None) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        if process is not None and process.poll() is not None:
            return condition()
        time.sleep(0.2)
    return False


def _interrupt_run(driver, out: Path, kill_at: int, interrupt_at: int, findings: dict) -> None:
    """Kill one worker at `kill_at` stored cases, Ctrl-C the driver's group at `interrupt_at`."""
    start = time.perf_counter()
    parent = psutil.Process(driver.pid)
    assert wait_for(lambda: stored(out) >= kill_at, 3600, driver), "study ended early"
    workers = worker_processes(parent)
    assert len(workers) == 2, f"expected 2 worker processes, found {len(workers)}"
    before = stored(out)
    findings["ids_at_kill"] = sorted(p.stem for p in (out / "cases").glob("[!.]*.json"))
    workers[0].send_signal(signal.SIGKILL)
    findings["killed_worker_pid"] = workers[0].pid
    findings["stored_at_kill"] = before
    time.sleep(1.0)
    findings["stored_1s_after_kill"] = stored(out)
    assert wait_for(lambda: stored(out) >= interrupt_at, 3600, driver), "study ended early"
    findings["workers_after_kill"] = len(worker_processes(parent))
    os.killpg(driver.pid, signal.SIGINT)
    code = driver.wait(timeout=120)
    findings["first_run_s"] = time.perf_counter() - start
    findings["interrupt_exit_code"] = code
    findings["stored_after_interrupt"] = stored(out)
    time.sleep(1.0)
    left = [p for p in psutil.process_iter() if _in_session(p, driver.pid)]
    findings["processes_left_after_interrupt"] = len(left)
    findings["left"] = [" ".join(p.cmdline())[:200] for p in left]


def step_kill(spec: Path, out: Path, kill_at: int, interrupt_at: int, total: int,
              log: Path) -> dict:
    findings: dict = {}
    shutil.rmtree(out, ignore_errors=True)  # counting case files must not see an old run's
    with open(log, "w") as sink:
        # its own session, so the Ctrl-C below reaches its whole process group as a
        # terminal's would (driver and workers); main() made SIGINT not ignored
        driver = subprocess.Popen(study_command(spec, out, "--workers", "2", "--overwrite"),
                                  env=environment(), stdout=sink, stderr=subprocess.STDOUT,
                                  start_new_session=True)
        try:
            _interrupt_run(driver, out, kill_at, interrupt_at, findings)
        finally:
            if driver.poll() is None:  # a failed check above: stop what this script started
                os.killpg(driver.pid, signal.SIGKILL)
                driver.wait()
        start = time.perf_counter()
        resumed = subprocess.run(study_command(spec, out, "--workers", "2", "--resume"),
                                 check=False, env=environment(), stdout=sink, stderr=subprocess.STDOUT)
        findings["resume_s"] = time.perf_counter() - start
        findings["resume_exit_code"] = resumed.returncode
    meta = json.loads((out / "study.json").read_text())
    findings["resume_ran"] = meta["ran_now"]
    findings["resume_cases_per_minute"] = meta["cases_per_minute"]
    findings["complete"] = meta["complete"]
    rows = read_rows(out)
    findings["rows"] = len(rows)
    kept = findings.pop("ids_at_kill")
    findings["counts"] = meta["counts"]
    checks = {
        "no finished case lost at the kill":
            all(rows.get(key, {}).get("status") == "ok" for key in kept),
        "interrupt exits 130": findings["interrupt_exit_code"] == 130,
        "no process left after the interrupt": findings["processes_left_after_interrupt"] == 0,
        "resume ran only the missing cases":
            findings["resume_ran"] == total - findings["stored_after_interrupt"],
        "study complete with one row per case": findings["complete"] and findings["rows"] == total,
    }
    return {"findings": findings, "checks": checks}


def step_serial(out: Path, count: int) -> dict:
    sys.path.insert(0, str(ROOT))
    from adaptive_tracking.study import expand, load_spec, run_case
    from adaptive_tracking.study.store import normalized

    spec = load_spec(out / "spec.toml")
    cases = expand(spec)
    stride = max(1, len(cases) // count)
    chosen = cases[::stride][:count]
    rows = read_rows(out)
    start = time.perf_counter()
    equal = sum(same_metrics(normalized(run_case(case)), rows[case.case_id]) for case in chosen)
    elapsed = time.perf_counter() - start
    return {"findings": {"serial_cases": len(chosen), "equal_bitwise": equal,
                         "serial_cases_per_minute": 60 * len(chosen) / elapsed},
            "checks": {"serial run equals the cluster's results": equal == len(chosen)}}


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def step_cluster(spec: Path, reference: Path, out: Path, log: Path) -> dict:
    port = 8786
    address = f"tcp://127.0.0.1:{port}"
    bin_dir = Path(sys.executable).parent
    with open(log, "w") as sink:
        scheduler = subprocess.Popen(
            [str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--dashboard-address", f"127.0.0.1:{free_port()}"],
            env=environment(), stdout=sink, stderr=subprocess.STDOUT)
        workers = None
        try:
            time.sleep(3)
            workers = subprocess.Popen(
                [str(bin_dir / "dask"), "worker", address, "--nworkers", "2", "--nthreads", "1",
                 "--host", "127.0.0.1", "--dashboard-address", "127.0.0.1:0"],
                env=environment(), stdout=sink, stderr=subprocess.STDOUT)
            time.sleep(5)
            start = time.perf_counter()
            run = subprocess.run(study_command(spec, out, "--scheduler", address, "--overwrite"),
                                 check=False, env=environment(), stdout=sink,
                                 stderr=subprocess.STDOUT)
            elapsed = time.perf_counter() - start
        finally:
            if workers is not None:
                stop(workers)
            stop(scheduler)
    rows, expected = read_rows(out), read_rows(reference)
    equal = sum(same_metrics(rows[k], expected[k]) for k in expected if k in rows)
    meta = json.loads((out / "study.json").read_text())
    return {"findings": {"exit_code": run.returncode, "rows": len(rows), "equal": equal,
                         "elapsed_s": elapsed, "cases_per_minute": meta["cases_per_minute"],
                         "scheduler_stopped": scheduler.poll() is not None,
                         "workers_stopped": workers is None or workers.poll() is not None},
            "checks": {"external cluster ran every case": run.returncode == 0
                       and len(rows) == len(expected),
                       "external cluster equals the LocalCluster": equal == len(expected)}}


def step_rate(spec: Path, out: Path, samples: int, repeats: int, log: Path) -> dict:
    text = spec.read_text()
    lines = [f"samples = {samples}" if line.startswith("samples") else line
             for line in text.splitlines()]
    subset = out / "rate.toml"
    subset.parent.mkdir(parents=True, exist_ok=True)
    subset.write_text("\n".join(lines) + "\n")
    rates: dict[int, list[float]] = {1: [], 2: []}
    with open(log, "w") as sink:
        for _ in range(repeats):
            for workers in (1, 2):
                target = out / f"rate-{workers}"
                subprocess.run(study_command(subset, target, "--workers", str(workers),
                                             "--overwrite"),
                               env=environment(), stdout=sink, stderr=subprocess.STDOUT, check=True)
                meta = json.loads((target / "study.json").read_text())
                rates[workers].append(meta["cases_per_minute"])
    median = {w: statistics.median(r) for w, r in rates.items()}
    return {"findings": {"cases": samples * 4, "cases_per_minute": rates, "median": median,
                         "speedup": median[2] / median[1]},
            "checks": {}}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", type=Path, default=ROOT / "benchmarks/studies/panda-ur5-400.toml")
    parser.add_argument("--out", type=Path, default=Path("/tmp/bench_study"))
    parser.add_argument("--steps", nargs="+", default=["kill", "serial", "cluster", "rate"])
    parser.add_argument("--kill-at", type=int, default=60)
    parser.add_argument("--interrupt-at", type=int, default=200)
    parser.add_argument("--serial", type=int, default=24)
    parser.add_argument("--rate-samples", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    # A shell starts background jobs with SIGINT ignored and children inherit that, so the
    # driver's Ctrl-C below would be ignored too: a handled signal is reset to the default on exec.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    sys.path.insert(0, str(ROOT))
    from adaptive_tracking.study import expand, load_spec

    total = len(expand(load_spec(args.spec)))
    args.out.mkdir(parents=True, exist_ok=True)
    local = args.out / "localcluster"
    results = {}
    for step in args.steps:
        started = time.perf_counter()
        if step == "kill":
            result = step_kill(args.spec, local, args.kill_at, args.interrupt_at, total,
                               args.out / "kill.log")
        elif step == "serial":
            result = step_serial(local, args.serial)
        elif step == "cluster":
            result = step_cluster(args.spec, local, args.out / "external", args.out / "cluster.log")
        elif step == "rate":
            result = step_rate(args.spec, args.out / "rate", args.rate_samples, args.repeats,
                               args.out / "rate.log")
        else:
            raise SystemExit(f"unknown step {step!r}")
        result["seconds"] = time.perf_counter() - started
        results[step] = result
        print(f"{step}: {json.dumps(result['findings'], default=str)}", flush=True)
        for name, ok in result["checks"].items():
            print(f"  [{'ok' if ok else 'FAILED'}] {name}", flush=True)
    (args.out / "bench_study.json").write_text(json.dumps(results, indent=2, default=str))
    failed = [name for r in results.values() for name, ok in r["checks"].items() if not ok]
    if "rate" in results:
        median = results["rate"]["findings"]["median"]
        print(f"\n| workers | cases/min (median of {args.repeats}) |\n|---|---|\n"
              f"| 1 | {median[1]:.1f} |\n| 2 | {median[2]:.1f} |")
    print("all checks passed" if not failed else f"FAILED: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
