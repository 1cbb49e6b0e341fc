"""Cost of one controller step in the user's own loop, on panda (ABTTC, unknown 1 kg payload on
an unknown 0.1 m tool, 30 % parameter error, null-space posture): `OnlineController.step` with
backend="python" and backend="compiled" (median us per call over STEPS consecutive 1 kHz
ticks of a simulated run, each call timed alone), the evaluation each wraps (controller.output
and the compiled step alone), and the exported C step (`export-c`) timed in C by its example
harness compiled with -O2 and with -O2 -march=native. Also prints the largest relative torque
difference between the two backends over those steps. The issue's goal: <= 10 us per compiled
step on panda.

    PYTHONPATH=. python benchmarks/bench_user_loop.py [--steps 5000] [--controller abttc]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np


def ticks_of(scenario, steps: int):
    """(t, Measurement, Reference) of `steps` consecutive controller ticks of a run."""
    import adaptive_tracking as at

    result = scenario.simulate()
    plant, reference = scenario.plant, scenario.placement.reference
    out = []
    for i in range(min(steps, result.t.size)):
        q, dq = result.q[i], result.dq[i]
        t = float(result.t[i])
        out.append((t, at.Measurement(q, dq, *plant.measure(q, dq)), reference.sample(t)))
    return out


def per_call(call, ticks) -> tuple[float, np.ndarray]:
    """(median us of one call, the torques)."""
    costs, torques = [], []
    clock = time.perf_counter
    for t, measurement, reference in ticks:
        start = clock()
        tau = call(t, measurement, reference)
        costs.append(clock() - start)
        torques.append(tau)
    return statistics.median(costs) * 1e6, np.array(torques)


def exported_cost(controller, ticks, steps: int, flags: tuple[str, ...]) -> str:
    """The harness's own timing line of the exported step compiled with `flags`."""
    from adaptive_tracking.compiled.export import export_c

    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        return "no C compiler"
    _, measurement, reference = ticks[0]
    example = (measurement.q, measurement.dq, measurement.x, measurement.dx,
               np.concatenate((reference.x, reference.dx, reference.ddx)))
    with tempfile.TemporaryDirectory() as directory:
        out = Path(directory)
        paths = export_c(controller, out, example=example)
        clock = time.perf_counter()
        subprocess.run([compiler, "-std=c99", *flags, "-o", str(out / "example"),
                        str(out / "example.c"), str(paths["source"]), "-lm"], check=True)
        built = time.perf_counter() - clock
        ran = subprocess.run([str(out / "example"), "--time", str(steps)], check=True,
                             capture_output=True, text=True)
    return f"{ran.stdout.strip()} (compiled in {built:.1f} s)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--controller", default="abttc", choices=("abttc", "ajac"))
    args = parser.parse_args()
    import adaptive_tracking as at
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    rate = 1000.0
    scenario = build_scenario(ScenarioConfig(
        robot="panda", controller=args.controller, payload=1.0, tool_offset=(0.0, 0.0, 0.1),
        param_error=0.3, rate=rate, duration=args.steps / rate + 0.01, log_every=1.0 / rate))
    controller = scenario.controller
    ticks = ticks_of(scenario, args.steps)
    clock = time.perf_counter()
    compiled = at.OnlineController(controller, rate, backend="compiled")
    info = compiled.backend_info
    print(f"compiled step ready in {time.perf_counter() - clock:.2f} s ({info['mechanism']}, "
          f"cache hit {info['cache_hit']}, build {info['build_s']:.2f} s, compile "
          f"{info['compile_s']:.2f} s)")
    python = at.OnlineController(controller, rate)
    state = controller.initial_state()
    evaluation = compiled._output
    rows = [
        ("OnlineController.step, python", per_call(python.step, ticks)),
        ("OnlineController.step, compiled", per_call(compiled.step, ticks)),
        ("controller.output alone", per_call(
            lambda t, m, r: controller.output(t, m, r, state)[0], ticks)),
        ("compiled evaluation alone", per_call(lambda t, m, r: evaluation(t, m, r, state)[0],
                                               ticks)),
    ]
    print(f"panda {args.controller.upper()}, {len(ticks)} consecutive 1 kHz ticks, median us "
          "per call:")
    for label, (cost, _) in rows:
        print(f"  {label:<36}{cost:>9.2f}")
    python_tau, compiled_tau = rows[0][1][1], rows[1][1][1]
    difference = np.max(np.abs(python_tau - compiled_tau) / np.maximum(1.0, np.abs(python_tau)))
    print(f"  largest relative torque difference, python vs compiled: {difference:.2e}")
    for flags in (("-O2",), ("-O2", "-march=native")):
        print(f"  exported C step, {' '.join(flags):<20}"
              + exported_cost(controller, ticks, args.steps, flags))


if __name__ == "__main__":
    main()
