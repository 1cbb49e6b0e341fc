"""Cost of running a controller in a user's loop: `OnlineController.step` (measurement checks,
timing, the state's Euler update) against the pure `controller.output` it wraps, on the same
states, for ABTTC and AJAC on panda (unknown payload and tool, 30 % parameter error) and on the
paper's space robot. Prints medians (us per call) and the ratio; the issue's aim is <= 1.2.

    python benchmarks/bench_online.py [--calls 2000] [--repeats 7]
"""

from __future__ import annotations

import argparse

import numpy as np
from _timing import median_microseconds


def states_of(scenario, calls: int):
    """(t, Measurement, Reference) along a short simulated run (realistic, varied states)."""
    import adaptive_tracking as at

    result = scenario.simulate()
    plant = scenario.plant
    reference = scenario.placement.reference
    picks = np.linspace(0, result.t.size - 1, calls).astype(int)
    out = []
    for i in picks:
        q, dq = result.q[i], result.dq[i]
        out.append((float(result.t[i]), at.Measurement(q, dq, *plant.measure(q, dq)),
                    reference.sample(float(result.t[i]))))
    return out


def bench(scenario, calls: int, repeats: int) -> tuple[float, float]:
    import adaptive_tracking as at

    states = states_of(scenario, calls)
    controller = scenario.controller
    state = controller.initial_state()
    output_cost = median_microseconds(
        lambda t, measurement, reference: controller.output(t, measurement, reference, state),
        states, repeats)
    rate = 1000.0
    online = at.OnlineController(controller, rate)

    def step(t, measurement, reference):
        online.resume(t)  # every call its own clock: the states are not one period apart
        online.step(t, measurement, reference)

    step_cost = median_microseconds(step, states, repeats)
    return output_cost, step_cost


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    print(f"{'robot':<20}{'controller':<12}{'output (us)':>12}{'step (us)':>12}{'ratio':>8}")
    for robot, extra in (("panda", dict(payload=1.0, tool_offset=(0, 0, 0.1), param_error=0.3)),
                         ("space_robot_2link", dict(param_error=0.3))):
        for name in ("abttc", "ajac"):
            scenario = build_scenario(ScenarioConfig(robot=robot, controller=name, duration=2.0,
                                                     rate=1000.0, **extra))
            output_cost, step_cost = bench(scenario, args.calls, args.repeats)
            print(f"{robot:<20}{name:<12}{output_cost:>12.1f}{step_cost:>12.1f}"
                  f"{step_cost / output_cost:>8.2f}")


if __name__ == "__main__":
    main()
