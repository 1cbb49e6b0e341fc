"""Per-step cost of the issue-10 features: ABTTC.output and AJAC.output on the panda (1 kg
payload scenario, states logged along a real run) with the rigid-body model, with the model's
joint terms (armature, viscous, Coulomb columns), and with those plus the drift projection; and
the camera model's per-tick cost. Prints medians in microseconds.

    python benchmarks/bench_physics_cost.py [--states 400] [--repeats 7] [--rounds 5]
"""

from __future__ import annotations

import argparse

import numpy as np
from _timing import median_microseconds

from adaptive_tracking.controllers import Measurement
from adaptive_tracking.model.dynamics import JointTerms
from adaptive_tracking.scenario import ScenarioConfig, build_scenario
from adaptive_tracking.scenario.physics import Physics, apply_physics
from adaptive_tracking.simulation.sensors import CameraModel


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    base = build_scenario(ScenarioConfig(robot="panda", payload=1.0, tool_offset=(0, 0, 0.1),
                                         param_error=0.3, duration=2.0))
    variants = {
        "rigid, no projection": Physics(),
        "joint terms": Physics(model_terms=JointTerms()),
        "joint terms + projection": Physics(model_terms=JointTerms(), projection=True),
    }
    # states along a real run (the rigid case), replayed for every variant
    result = base.simulate()
    picks = np.linspace(0, result.t.size - 1, args.states).astype(int)
    reference = base.placement.reference
    calls = {}
    for controller in ("abttc", "ajac"):
        for label, physics in variants.items():
            scenario = apply_physics(base, physics, controller=controller)
            c = scenario.controller
            state0 = c.initial_state()
            states = []
            for i in picks:
                q, dq = result.q[i], result.dq[i]
                x, dx = scenario.plant.measure(q, dq)
                states.append((float(result.t[i]), Measurement(q, dq, x, dx),
                               reference.sample(float(result.t[i])), state0))
            calls[(controller, label)] = (c.output, states)
    # On shared cores the load changes by the second: the variants are timed in interleaved
    # rounds and each reports its best round's median.
    best = {key: float("inf") for key in calls}
    for _ in range(args.rounds):
        for key, (call, states) in calls.items():
            best[key] = min(best[key], median_microseconds(call, states, args.repeats))
    for (controller, label), cost in best.items():
        print(f"{controller}.output  {label:<28} {cost:7.1f} us", flush=True)
    camera = CameraModel(rate=100.0, latency=0.01, noise=2e-4)
    ticks = [(k * 1e-3, Measurement(np.zeros(7), np.zeros(7), np.zeros(3), np.zeros(3)))
             for k in range(args.states)]
    camera.reset()
    cost = median_microseconds(lambda t, m: camera(t, m), ticks, 1)
    print(f"camera per tick (100 Hz frames at 1 kHz ticks) {cost:7.1f} us")


if __name__ == "__main__":
    main()
