"""Issue 12's Python-path numbers in one run: ABTTC's and AJAC's per-evaluation cost over the
bare Pinocchio calls they make (panda as `run` builds it, with its null-space posture term, and
the paper's space robot), the panda control-model set-up under load, the paper's figures and
`adaptive-tracking --help`. Each line is measured here, now, on this machine (medians).

    python benchmarks/bench_speed.py [--calls 1000] [--repeats 7] [--logs DIR] [--quick]

Targets (issue 12, "Done when"): ABTTC / bare <= 3 on panda; set-up <= 40 ms under load;
figures "a fraction of a second"; --help numpy-free (~0.03 s). The details of each line are
printed by bench_controllers.py, bench_setup.py and bench_figures.py.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

import bench_controllers
import bench_figures
import bench_setup


def help_seconds(repeats: int = 5) -> float:
    """Median wall seconds of `python -m adaptive_tracking --help` in a fresh interpreter."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "adaptive_tracking", "--help"], check=True,
                       capture_output=True)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def space_robot_ratios(calls: int, repeats: int) -> dict[str, float]:
    """ABTTC and AJAC output / bare Pinocchio on the paper's URDF model path (space robot)."""
    timings = dict(bench_controllers.per_step("urdf", calls, repeats))
    bare = sum(v for k, v in timings.items() if k.startswith("pin:") and "aba" not in k)
    return {"bare": bare, "ABTTC.output": timings["ABTTC.output"],
            "AJAC.output": timings["AJAC.output"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=1000, help="states per timing pass")
    parser.add_argument("--repeats", type=int, default=7, help="timing passes (median)")
    parser.add_argument("--logs", help="case-1 logs for the figures (else simulated, ~15 s)")
    parser.add_argument("--quick", action="store_true",
                        help="fewer states and passes, one fresh process per figure drawing")
    args = parser.parse_args()
    calls, repeats = (300, 5) if args.quick else (args.calls, args.repeats)

    rows = []
    panda, _ = bench_controllers.scenario_per_step("panda", calls, repeats)
    panda = dict(panda)
    panda_bare = panda["pin: the 7 calls of one evaluation"]
    space = space_robot_ratios(calls, repeats)
    for robot, values, bare in (("panda", panda, panda_bare), ("space robot", space, space["bare"])):
        for name in ("ABTTC", "AJAC"):
            own = values[f"{name}.output"]
            target = " (target <= 3)" if (robot, name) == ("panda", "ABTTC") else ""
            rows.append((f"{name} per evaluation / bare Pinocchio, {robot}",
                         f"{own:.1f} / {bare:.1f} us = {own / bare:.2f}{target}"))
    setup = bench_setup.setup_medians("panda", 20, load=True)
    rows.append(("panda control-model set-up, one core busy",
                 f"{setup['total']:.1f} ms median of 20 (target <= 40)"))
    figures = bench_figures.figure_seconds(args.logs, repeats=3 if args.quick else 5,
                                           cold_repeats=1 if args.quick else 3)
    current, before = figures["current"], figures["reference"]
    fresh_now = current["import_s"] + current["first_s"]
    fresh_before = before["import_s"] + before["first_s"]
    rows.append(("paper figures, fresh process (7 PNGs)",
                 f"{fresh_now:.2f} s (drawn as before: {fresh_before:.2f} s)"))
    rows.append(("paper figures, later call",
                 f"{current['warm_s']:.2f} s (drawn as before: {before['warm_s']:.2f} s)"))
    rows.append(("adaptive-tracking --help", f"{help_seconds():.3f} s median of 5"))

    print("issue 12, Python path (medians, this machine, now):")
    for label, value in rows:
        print(f"  {label:52s} {value}")


if __name__ == "__main__":
    main()
