"""Set-up time of a panda control model under load: the median of 20 builds of
`PinocchioControlModel(loaded panda, unknown_tool_offset=True)` (what `run` and `bench` build:
scenario/build.py, study.execution.models_for) while another process keeps one core busy, with a breakdown.

    python benchmarks/bench_setup.py [--robot panda] [--builds 20] [--no-load] [--joint-terms]

The busy process (`python -c "while True: pass"`) is started here and stopped at the end. The
breakdown times the two regressors' constructors inside the same builds (thin timing wrappers
around the names pinocchio_model.py calls, and around each module's pivoted QR):
  dynamic    DynamicRegressor: regressor sampling (300 computeJointTorqueRegressor calls) + QR
  kinematic  KinematicRegressor: Y_k sampling (300 states) + QR + the per-step estimate model
  other      the rest of PinocchioControlModel.__init__
Prints median milliseconds of each part (each part's own median: they need not add up exactly).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from collections import defaultdict


def busy_core():
    """A child process spinning on one core (the caller stops it)."""
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def instrumented_builds(loaded, builds: int, joint_terms) -> dict[str, list[float]]:
    """Build `builds` control models; per build the seconds of each part (module docstring)."""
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
    core kept busy by a child process when `load`."""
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
    return {label: statistics.median(values) * 1e3 for label, values in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="panda")
    parser.add_argument("--builds", type=int, default=20)
    parser.add_argument("--no-load", action="store_true", help="no busy process")
    parser.add_argument("--joint-terms", action="store_true",
                        help="with the armature / viscous / Coulomb columns (run's default)")
    args = parser.parse_args()
    joint_terms = None
    if args.joint_terms:
        from adaptive_tracking.model.dynamics import JointTerms

        joint_terms = JointTerms()
    medians = setup_medians(args.robot, args.builds, not args.no_load, joint_terms)
    load = "quiet (no busy process)" if args.no_load else "one core kept busy by another process"
    print(f"{args.robot} control-model set-up, median of {args.builds} builds, {load}"
          f"{', joint terms' if args.joint_terms else ''}:")
    for label in ("total", "dynamic", "dynamic QR", "kinematic", "kinematic QR", "other"):
        print(f"  {label:13s} {medians[label]:7.1f} ms")


if __name__ == "__main__":
    main()
