"""The compiled backend on what issue 18 item 1 added to it, against the Python path: the damped
inverse (its zone crossed during the run), a square task Jacobian (a 3-joint arm on a 3-axis
position task), continuous joints (the 5-DOF fixture) and pose tasks (issue 19's 6-DOF arm with
three continuous joints, square; panda, redundant), and on what issue 18's laws item added:
panda with the physically consistent law (continuous and sampled at 1 kHz), with composite
adaptation and with both (`run`'s defaults for an arm, payload and 20 % parameter error).
For each case: the Python and compiled wall
times (cold: graph and C compiler; warm: the loop from memory), the worst relative difference
over the compared signals (t, q, q', x, x', x_d, tau, estimates, Lyapunov values, and the
rotations on pose tasks) and over the float metrics of `compute_metrics`.

    python benchmarks/compiled_coverage.py [--duration 5] [--cases damped,square,...]
                                           [--cache DIR]

--cache: the compiled loops' cache (default a fresh temporary directory, so every case is a
cold build: a minute or more per 6-7 joint case on a loaded 2-core machine). Without a C
compiler the loops run in CasADi's interpreter (the times then say so).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures"
SIGNALS = ("t", "q", "dq", "x", "dx", "x_d", "tau", "theta_k_hat", "theta_d_hat", "lyapunov")


def relative_difference(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.size == 0:
        return 0.0
    return float(np.nanmax(np.abs(a - b))) / max(float(np.nanmax(np.abs(a))), 1e-300)


def scenario_of(case: str, duration: float, directory: Path):
    from adaptive_tracking.controllers import registry
    from adaptive_tracking.controllers.inverse import DampedRightInverse
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    common = dict(duration=duration, payload=0.3, param_error=0.2, truth_friction="none")
    if case == "damped":
        scenario = build_scenario(ScenarioConfig(robot="ur5", disturbance="paper", **{
            k: v for k, v in common.items() if k != "truth_friction"}))
        built = registry.get("abttc").build(
            scenario.control_model, scenario.controller.gains, scenario.theta_k0,
            scenario.theta_d0, inverse=DampedRightInverse(w0=0.2, lambda_max=0.1),
            posture=scenario.controller.posture)
        return dataclasses.replace(scenario, controller=built)
    if case == "square":
        sys.path.insert(0, str(ROOT / "tests"))
        from random_chains import TOOL_FRAME, write_random_chain

        path = write_random_chain(directory, 2, joints=3, prismatic_probability=0.0)
        return build_scenario(ScenarioConfig(robot=str(path), frame=TOOL_FRAME, size=0.03,
                                             disturbance="paper", **{
                                                 k: v for k, v in common.items()
                                                 if k != "truth_friction"}))
    if case == "continuous":
        return build_scenario(ScenarioConfig.for_arm(
            str(FIXTURES / "arm5_continuous_prismatic.urdf"), frame="tool", **common))
    if case == "pose-arm6":
        return build_scenario(ScenarioConfig.for_arm(
            str(FIXTURES / "arm6_offset_wrist.urdf"), frame="hand", task="pose",
            orientation_rate=0.2, **common))
    laws = {"physical": dict(adaptation="physical"),
            "physical-sampled": dict(adaptation="physical", rate=1000.0),
            "composite": dict(composite=5.0),
            "physical-composite": dict(adaptation="physical", composite=5.0)}
    if case in laws:
        return build_scenario(ScenarioConfig.for_arm("panda", **laws[case], **{
            k: v for k, v in common.items() if k != "truth_friction"}))
    if case == "pose-panda":
        return build_scenario(ScenarioConfig.for_arm("panda", task="pose", orientation_rate=0.2,
                                                     **common))
    raise SystemExit(f"unknown case {case!r}")


def run(scenario, backend: str):
    from adaptive_tracking.simulation import simulate

    c = scenario.config
    clock = time.perf_counter()
    result = simulate(scenario.plant, scenario.controller, scenario.placement.reference,
                      c.duration, dt=c.dt, mode="sampled" if c.rate else "continuous",
                      rate=c.rate, disturbance=scenario.disturbance, truth=scenario.truth,
                      q0=scenario.placement.q0, dq0=scenario.placement.dq0,
                      log_every=c.log_every, backend=backend)
    return time.perf_counter() - clock, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--cases", default="damped,square,continuous,pose-arm6,pose-panda,"
                        "physical,physical-sampled,composite,physical-composite")
    parser.add_argument("--cache", default=None)
    args = parser.parse_args()
    from adaptive_tracking.simulation.metrics import compute_metrics

    with tempfile.TemporaryDirectory() as scratch:
        os.environ["ADAPTIVE_TRACKING_CACHE_DIR"] = args.cache or str(Path(scratch) / "cache")
        for case in args.cases.split(","):
            scenario = scenario_of(case, args.duration, Path(scratch))
            python_s, python = run(scenario, "python")
            cold_s, _ = run(scenario, "compiled")
            warm_s, compiled = run(scenario, "compiled")
            worst = max(relative_difference(getattr(python, k), getattr(compiled, k))
                        for k in SIGNALS)
            for key in ("rotation", "rotation_d", "orientation_error"):
                if key in python.extras:
                    worst = max(worst, relative_difference(python.extras[key],
                                                           compiled.extras[key]))
            metrics = compute_metrics(python, scenario.controller)
            other = compute_metrics(compiled, scenario.controller)
            metric, name = max((relative_difference(v, other[k]), k) for k, v in metrics.items()
                               if isinstance(v, float) and k != "wall_time_s"
                               and np.isfinite(v))
            torque = float(np.max(np.abs(python.tau - compiled.tau)))
            state = max(float(np.max(np.abs(python.q - compiled.q))),
                        float(np.max(np.abs(python.dq - compiled.dq))))
            mechanism = compiled.meta["backend"]["mechanism"]
            print(f"{case:18s} {args.duration:g} s: python {python_s:6.2f} s, compiled "
                  f"({mechanism}) cold {cold_s:6.2f} s, warm {warm_s:5.2f} s "
                  f"({python_s / warm_s:4.0f}x); worst signal {worst:.1e}, worst metric "
                  f"{metric:.1e} ({name}); max |tau diff| {torque:.1e} N m, |q, q' diff| "
                  f"{state:.1e}; diverged {python.diverged}/{compiled.diverged}",
                  flush=True)


if __name__ == "__main__":
    main()
