"""How many Newton steps the compiled plant's soft Coulomb solve needs (compiled/friction.py):
the worst relative difference of q'' from the Python plant's exact solve
(`simulation.friction.soft_coulomb_acceleration`, run to termination) after k steps, over
random states and over the states of a closed-loop run, and the compiled plant end to end
(symbolic M(q), bias and the solve: at most NEWTON_STEPS steps, stopped once settled) at the
same states, with how many Newton steps that solve ran (mean, max, how often none, how often
the cap).

    python benchmarks/soft_friction_solve.py [--samples 400] [--run-duration 3]

Random states: configurations drawn by `JointCoordinates.random_configurations`, speeds
N(0, s^2) per joint for s in 0, 1e-4, 1e-2, 0.1, 1, 3 rad/s (half of them with some joints at
exactly 0: held by stiction), torques gravity compensation plus c F N(0, 1) per joint for c
drawn from 0.3, 1, 3, 10 (inside the friction band to far beyond it). Run states: the log of
`run ROBOT`'s scenario (ABTTC, continuous) on the Python path. Difference: max |q''_k - q''| /
max(1 rad/s^2, max |q''|) per state; the table prints its worst over all states and how many
states still differ by more than 1e-11.
"""

from __future__ import annotations

import argparse

import numpy as np

CASES = (("xarm7", None), ("z1", None), ("panda", "1,0.5"))


def states_of(scenario, samples: int, rng) -> list[tuple]:
    import pinocchio as pin

    from adaptive_tracking.model.joint_coordinates import JointCoordinates

    plant = scenario.plant
    model, data, n = plant.model, plant.model.createData(), plant.n
    coulomb = plant.friction.coulomb
    states = []
    configurations = JointCoordinates(model).random_configurations(samples, seed=3)
    for j, q in enumerate(configurations):
        for speed in (0.0, 1e-4, 1e-2, 0.1, 1.0, 3.0):
            dq = speed * rng.standard_normal(n)
            if speed and j % 2:
                dq[rng.random(n) < 0.5] = 0.0
            gravity = pin.rnea(model, data, q, np.zeros(n), np.zeros(n))
            tau = gravity + rng.choice([0.3, 1.0, 3.0, 10.0]) * coulomb * rng.standard_normal(n)
            states.append((q, dq, tau))
    return states


def run_states(scenario, duration: float) -> list[tuple]:
    from adaptive_tracking.simulation import simulate

    c = scenario.config
    log = simulate(scenario.plant, scenario.controller, scenario.placement.reference, duration,
                   dt=c.dt, truth=scenario.truth, q0=scenario.placement.q0,
                   dq0=scenario.placement.dq0, log_every=c.dt)
    return list(zip(log.q, log.dq, log.tau))


def zones(a, dq, regularization, limit) -> np.ndarray:
    """Each row's zone at q'' = a (+1 / -1 saturated, 0 quadratic or no friction)."""
    from adaptive_tracking.simulation.friction import SOFT_VELOCITY_GAIN

    r = a + SOFT_VELOCITY_GAIN * dq
    band = regularization * limit
    return np.where(limit > 0, np.where(r > band, 1, np.where(r < -band, -1, 0)), 0)


def settled_after(iterates, dq, regularization, limit, cap: int) -> int:
    """The Newton steps `friction.soft_coulomb_solver` runs: 0 when the start's pattern is
    all-quadratic, else the first k whose step left the zone pattern unchanged (at most cap)."""
    previous = zones(iterates[0], dq, regularization, limit)
    if not previous.any():
        return 0
    for k in range(1, min(cap, len(iterates) - 1) + 1):
        current = zones(iterates[k], dq, regularization, limit)
        if np.array_equal(previous, current):
            return k
        previous = current
    return cap


def differences(scenario, states, max_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(per step count k = 1..max_steps, per state), the end-to-end compiled plant's (the
    settled solve) and the Newton steps the settled solve ran, per state."""
    import casadi as ca
    import pinocchio as pin

    from adaptive_tracking.compiled import friction
    from adaptive_tracking.compiled.models import SymbolicPlant

    plant = scenario.plant
    model, data, n = plant.model, plant.model.createData(), plant.n
    M_symbol, rhs, dq, R, F = (ca.SX.sym(name, *shape) for name, shape in (
        ("M", (n, n)), ("rhs", (n, 1)), ("dq", (n, 1)), ("R", (n, 1)), ("F", (n, 1))))
    solves = [ca.Function(f"soft{k}", [M_symbol, rhs, dq, R, F], [
        friction.soft_coulomb_acceleration(M_symbol, rhs, dq, R, F, k)])
        for k in range(0, max_steps + 1)]
    symbolic = SymbolicPlant(plant)
    parameters = SymbolicPlant.parameter_vector(plant)
    per_step = np.zeros((max_steps, len(states)))
    end_to_end = np.zeros(len(states))
    taken = np.zeros(len(states), dtype=int)
    for i, (q, v, tau) in enumerate(states):
        expected = plant.acceleration(q, v, tau)
        scale = max(1.0, np.abs(expected).max())
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        balance = tau - plant.friction.viscous * v - pin.rnea(model, data, q, v, np.zeros(n))
        iterates = [np.array(solve(M, balance, v, plant.soft_regularization,
                                   plant.friction.coulomb)).ravel() for solve in solves]
        for k, got in enumerate(iterates[1:]):
            per_step[k, i] = np.abs(got - expected).max() / scale
        taken[i] = settled_after(iterates, v, plant.soft_regularization, plant.friction.coulomb,
                                 friction.NEWTON_STEPS)
        got = np.array(symbolic.acceleration(q, v, tau, parameters)).ravel()
        end_to_end[i] = np.abs(got - expected).max() / scale
    return per_step, end_to_end, taken


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=400, help="random configurations")
    parser.add_argument("--run-duration", type=float, default=3.0, help="s of each run")
    parser.add_argument("--max-steps", type=int, default=12)
    args = parser.parse_args()
    from adaptive_tracking.compiled.friction import NEWTON_STEPS
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    rng = np.random.default_rng(7)
    print(f"NEWTON_STEPS = {NEWTON_STEPS}")
    for robot, friction_text in CASES:
        scenario = build_scenario(ScenarioConfig.for_arm(robot, duration=args.run_duration,
                                                         friction=friction_text))
        label = robot + ("" if friction_text is None else f" --friction {friction_text}")
        for source, states in (("random", states_of(scenario, args.samples, rng)),
                               ("run", run_states(scenario, args.run_duration))):
            per_step, end_to_end, taken = differences(scenario, states, args.max_steps)
            print(f"\n{label}, {source} states ({len(states)}): k, worst difference, "
                  "states > 1e-11")
            for k, row in enumerate(per_step, start=1):
                print(f"  {k:2d}  {row.max():.1e}  {int((row > 1e-11).sum())}")
            print(f"  compiled plant end to end (at most {NEWTON_STEPS} steps, stopped once "
                  f"settled): worst {end_to_end.max():.1e}; Newton steps run: mean "
                  f"{taken.mean():.2f}, max {taken.max()}, none {np.mean(taken == 0):.0%}, "
                  f"capped {int((taken == NEWTON_STEPS).sum())}")


if __name__ == "__main__":
    main()
