"""Speed of the closed loop on the paper's case 1 (40 s, RK4 at 1 ms = 40,000 steps = 160,000
controller + plant evaluations): wall and CPU time of the whole run per controller and model path,
and the per-evaluation cost of each controller beside the bare Pinocchio calls it makes, timed in
the same run on the same states. Prints medians and ratios.

    python benchmarks/bench_controllers.py [--duration 40] [--models urdf,analytic] [--calls 2000]

Per evaluation the URDF path calls: Y_d = 2 computeJointTorqueRegressor (polarization),
Y_k = forwardKinematics (+ numpy blocks), J_hat and its rate = computeJointJacobiansTimeVariation
+ frame Jacobian and its variation + computeFrameJacobian (theta_k' term); the plant adds
forwardKinematics + frame velocity (the measurement) and aba. Everything else is the controller's
own small-matrix algebra (numpy) and the loop.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def median_microseconds(call, states, repeats: int) -> float:
    """Median over `repeats` passes of the mean time per call over all `states` (us)."""
    for state in states[:50]:
        call(*state)
    per_call = []
    for _ in range(repeats):
        start = time.perf_counter()
        for state in states:
            call(*state)
        per_call.append((time.perf_counter() - start) / len(states) * 1e6)
    return statistics.median(per_call)


def full_runs(models, duration: float) -> list[tuple]:
    from adaptive_tracking.experiments.paper import paper_setup, run_controller

    rows = []
    for model_path in models:
        setup = paper_setup(1, model_path)
        for name in ("abttc", "ajac"):
            cpu = time.process_time()
            controller, result = run_controller(setup, name, duration)
            cpu = time.process_time() - cpu
            evaluations = 4 * round(duration / 1e-3)
            rows.append((model_path, name, result.wall_time_s, cpu,
                         result.wall_time_s / evaluations * 1e6, result.diverged))
    return rows


def per_step(model_path: str, calls: int, repeats: int) -> list[tuple[str, float]]:
    import pinocchio as pin

    from adaptive_tracking.controllers import Measurement
    from adaptive_tracking.experiments.paper import paper_setup

    setup = paper_setup(1, model_path)
    plant, model = setup.plant, setup.control_model
    abttc, ajac = setup.controller("abttc"), setup.controller("ajac")
    rng = np.random.default_rng(0)
    states = []
    for _ in range(calls):
        q = setup.q0 + 0.3 * rng.standard_normal(3)
        dq = rng.standard_normal(3)
        t = float(rng.uniform(0, 40))
        x, dx = plant.measure(q, dq)
        reference = setup.trajectory.sample(t)
        abttc_state = abttc.initial_state() * (1 + 0.05 * rng.standard_normal(abttc.state_size))
        ajac_state = ajac.initial_state() * (1 + 0.05 * rng.standard_normal(ajac.state_size))
        states.append((t, Measurement(q, dq, x, dx), reference, abttc_state, ajac_state,
                       rng.standard_normal(3)))
    pmodel, pdata, frame_id = plant.model, plant.model.createData(), plant.frame_id
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    zero = np.zeros(3)

    def regressor_calls(t, m, r, sa, sj, tau):
        pin.computeJointTorqueRegressor(pmodel, pdata, m.q, m.dq, tau)
        pin.computeJointTorqueRegressor(pmodel, pdata, m.q, m.dq, zero)

    def jacobian_calls(t, m, r, sa, sj, tau):
        pin.computeJointJacobiansTimeVariation(pmodel, pdata, m.q, m.dq)
        pin.updateFramePlacement(pmodel, pdata, frame_id)
        pin.getFrameJacobian(pmodel, pdata, frame_id, lwa)
        pin.getFrameJacobianTimeVariation(pmodel, pdata, frame_id, lwa)
        pin.computeFrameJacobian(pmodel, pdata, m.q, frame_id, lwa)

    def kinematic_calls(t, m, r, sa, sj, tau):
        pin.forwardKinematics(pmodel, pdata, m.q, m.dq)

    def plant_calls(t, m, r, sa, sj, tau):
        plant.measure(m.q, m.dq)
        plant.acceleration(m.q, m.dq, tau)

    def bare_aba(t, m, r, sa, sj, tau):
        pin.aba(pmodel, pdata, m.q, m.dq, tau)

    th = abttc.theta_k0

    timings = [
        ("pin: 2 x computeJointTorqueRegressor", median_microseconds(regressor_calls, states, repeats)),
        ("pin: Jacobian + rate + theta' Jacobian", median_microseconds(jacobian_calls, states, repeats)),
        ("pin: forwardKinematics (Y_k)", median_microseconds(kinematic_calls, states, repeats)),
        ("pin: aba", median_microseconds(bare_aba, states, repeats)),
        (f"{model_path}: Y_d(q, q', v, a)", median_microseconds(
            lambda t, m, r, sa, sj, tau: model.dynamic_regressor(m.q, m.dq, tau, tau), states, repeats)),
        (f"{model_path}: Y_k(q, q')", median_microseconds(
            lambda t, m, r, sa, sj, tau: model.kinematic_regressor(m.q, m.dq), states, repeats)),
        (f"{model_path}: J_hat and its rate", median_microseconds(
            lambda t, m, r, sa, sj, tau: abttc._jacobian_and_rate(m.q, m.dq, th, 0.1 * th), states, repeats)),
        ("plant: measure + aba", median_microseconds(plant_calls, states, repeats)),
        ("trajectory.sample", median_microseconds(
            lambda t, m, r, sa, sj, tau: setup.trajectory.sample(t), states, repeats)),
        ("ABTTC.output", median_microseconds(
            lambda t, m, r, sa, sj, tau: abttc.output(t, m, r, sa), states, repeats)),
        ("AJAC.output", median_microseconds(
            lambda t, m, r, sa, sj, tau: ajac.output(t, m, r, sj), states, repeats)),
    ]
    return timings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=40.0, help="simulated seconds (case 1)")
    parser.add_argument("--models", default="urdf,analytic", help="comma-separated model paths")
    parser.add_argument("--calls", type=int, default=2000, help="states per timing pass")
    parser.add_argument("--repeats", type=int, default=7, help="timing passes (median taken)")
    parser.add_argument("--skip-runs", action="store_true", help="only the per-step table")
    args = parser.parse_args()
    models = [m.strip() for m in args.models.split(",") if m.strip()]

    for model_path in models:
        timings = dict(per_step(model_path, args.calls, args.repeats))
        print(f"\nper-evaluation cost, {model_path} model (median us per call, {args.calls} states "
              f"x {args.repeats} passes)")
        for label, value in timings.items():
            print(f"  {label:42s} {value:8.2f}")
        model_calls = sum(v for k, v in timings.items() if k.startswith(f"{model_path}:"))
        bare = sum(v for k, v in timings.items() if k.startswith("pin:") and "aba" not in k)
        for name in ("ABTTC.output", "AJAC.output"):
            own = timings[name] - model_calls
            print(f"  {name:13s} = {timings[name]:.1f} us: model-layer calls {model_calls:.1f} us "
                  f"(bare Pinocchio {bare:.1f} us, ratio {timings[name] / bare:.2f}), "
                  f"controller's own algebra {own:.1f} us")
        loop = timings["ABTTC.output"] + timings["plant: measure + aba"] + 0.5 * timings["trajectory.sample"]
        print(f"  one ABTTC closed-loop evaluation ~ {loop:.1f} us -> 160,000 evaluations ~ "
              f"{loop * 0.16:.1f} s (+ loop overhead)")

    if args.skip_runs:
        return
    print(f"\ncase 1, {args.duration:g} s simulated, RK4 at 1 ms (wall time under the machine's "
          "current load; CPU time of this process)")
    print(f"  {'model':9s} {'controller':10s} {'wall (s)':>9s} {'CPU (s)':>9s} {'us/eval':>9s}")
    for model_path, name, wall, cpu, per_eval, diverged in full_runs(models, args.duration):
        flag = "  DIVERGED" if diverged else ""
        print(f"  {model_path:9s} {name:10s} {wall:9.2f} {cpu:9.2f} {per_eval:9.1f}{flag}")


if __name__ == "__main__":
    main()
