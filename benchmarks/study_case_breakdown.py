"""Where a study case's time goes: the cases of a study spec run in THIS process, one after
another, each split into the steps a study worker and its driver take, in wall and CPU time:

    set-up     `execution.models_for` (per process, then cached) and `build_scenario` (truth,
               estimates, gains, placement: from the placement cache when a draw's arm repeats)
    simulate   `Scenario.simulate()` (the compiled loop by default)
    metrics    `Scenario.metrics(result)` and the row's flattening
    store      the driver's `StudyStore.save` of the row (JSON normalization, the case's
               definition, an atomic write)

so that the figures do not depend on Dask's scheduling or on what else shares the machine
(the CPU time is the figure to compare under load). Before the measured cases one case of each
(robot, controller, friction level) runs unmeasured: it loads (or compiles) the loops and
builds the per-process models, which a study pays once per worker. The placement cache is
emptied first unless --warm-placement (a fresh study computes each draw's placement once, for
its first controller).

    PYTHONPATH=$PWD python benchmarks/study_case_breakdown.py \
        [--spec benchmarks/studies/throughput-400.toml] [--draws 10] [--warm-placement]

Prints per-case means and medians per step, per friction level (the spec's `friction` factor,
if any), and the rate the CPU time allows on 1 and 2 workers (60 s / mean case CPU time x
workers, without the cluster's start and scheduling).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STEPS = ("setup", "simulate", "metrics", "store")


class Clock:
    """Wall and CPU time of consecutive steps."""

    def __init__(self) -> None:
        self.times: dict[str, tuple[float, float]] = {}
        self._wall, self._cpu = time.perf_counter(), time.process_time()

    def lap(self, name: str) -> None:
        wall, cpu = time.perf_counter(), time.process_time()
        self.times[name] = (wall - self._wall, cpu - self._cpu)
        self._wall, self._cpu = wall, cpu


def run_measured(case, store) -> dict[str, tuple[float, float]]:
    from adaptive_tracking.scenario import build_scenario
    from adaptive_tracking.study import execution

    clock = Clock()
    loaded, control_model = execution.models_for(case.config)
    scenario = build_scenario(case.config, loaded, control_model)
    clock.lap("setup")
    search = scenario.placement.search or {}
    searched = 0.0 if search.get("cached") else float(search.get("seconds", 0.0))
    result = scenario.simulate()
    clock.lap("simulate")
    row = {"case_id": case.case_id, "study": case.study, "robot": case.robot,
           "frame": case.frame, "controller": case.controller, "draw": case.draw,
           "sample": case.sample, "seed": case.seed, "status": "ok", "error": None,
           "wall_time_s": None, "case_wall_time_s": None, "worker": None}
    row.update(case.factor_columns())
    row.update(execution.flatten(scenario.metrics(result)))
    clock.lap("metrics")
    store.save(case, row)
    clock.lap("store")
    clock.times["placement search"] = (searched, float("nan"))
    return clock.times


def summary(label: str, measured: list[dict]) -> None:
    if not measured:
        return
    print(f"\n{label}: {len(measured)} cases")
    print("| step | wall mean (s) | wall median | CPU mean (s) | CPU median |")
    print("|---|---|---|---|---|")
    for step in (*STEPS, "placement search", "total"):
        wall = [m[step][0] for m in measured]
        cpu = [m[step][1] for m in measured]
        cpu_text = ("- | -" if step == "placement search" else
                    f"{statistics.mean(cpu):.3f} | {statistics.median(cpu):.3f}")
        print(f"| {step} | {statistics.mean(wall):.3f} | {statistics.median(wall):.3f} | "
              f"{cpu_text} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", default=str(ROOT / "benchmarks/studies/throughput-400.toml"))
    parser.add_argument("--draws", type=int, default=10, help="draws per robot (x controllers)")
    parser.add_argument("--warm-placement", action="store_true",
                        help="keep the placement cache (a rerun of the same study)")
    args = parser.parse_args()
    from adaptive_tracking.io.disk_cache import cache_root
    from adaptive_tracking.study.cases import expand
    from adaptive_tracking.study.spec import load_spec
    from adaptive_tracking.study.store import StudyStore

    print(f"load average: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    if not args.warm_placement:
        shutil.rmtree(cache_root("placement"), ignore_errors=True)
    cases = expand(load_spec(args.spec))
    chosen = [case for case in cases if case.draw < args.draws]
    friction = {case.case_id: dict(case.factors).get("friction") for case in cases}
    with tempfile.TemporaryDirectory() as folder:
        store = StudyStore(Path(folder))
        store.cases_dir.mkdir(parents=True, exist_ok=True)
        warmed = set()
        for case in cases:  # a draw beyond the measured ones, per cell and friction level
            cell = (case.robot, case.controller, friction[case.case_id])
            if case.draw >= args.draws and cell not in warmed:
                warmed.add(cell)
                start = time.perf_counter()
                run_measured(case, store)
                print(f"warm-up {cell}: {time.perf_counter() - start:.2f} s", file=sys.stderr)
        measured = []
        for case in chosen:
            times = run_measured(case, store)
            times["total"] = (sum(times[step][0] for step in STEPS),
                              sum(times[step][1] for step in STEPS))
            times["friction"] = friction[case.case_id]
            measured.append(times)
    print(f"spec {args.spec}: {len(chosen)} cases ({args.draws} draws per robot x controller)")
    summary("all cases", measured)
    for level in sorted({m["friction"] for m in measured if m["friction"] is not None}):
        summary(f"friction = {level}", [m for m in measured if m["friction"] == level])
    cpu = statistics.mean(m["total"][1] for m in measured)
    wall = statistics.mean(m["total"][0] for m in measured)
    print(f"\nmean case: {wall:.3f} s wall, {cpu:.3f} s CPU; the CPU time allows "
          f"{60 / cpu:.0f} cases/min on 1 worker, {120 / cpu:.0f} on 2 (2 free cores, no "
          "scheduling or cluster start)")


if __name__ == "__main__":
    main()
