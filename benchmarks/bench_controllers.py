"""Speed of the closed loop on the paper's case 1 (40 s, RK4 at 1 ms = 40,000 steps = 160,000
controller + plant evaluations): wall and CPU time of the whole run per controller and model path,
and the per-evaluation cost of each controller beside the bare Pinocchio calls the URDF model path
makes, timed in the same run on the same states. Prints medians and ratios.

    python benchmarks/bench_controllers.py [--duration 40] [--models urdf,analytic] [--calls 2000]

Per evaluation the URDF path (adaptive_tracking/dynamics.py, kinematics.py) calls:
  Y_d           2 computeJointTorqueRegressor (polarization in two calls, the second on a
                gravity-free model copy), then one take() of the base columns;
  Y_k           computeJointJacobiansTimeVariation on the constant estimate model (virtual
                prismatic joints for theta_k, configuration [q, 0]) + getFrameJacobianTimeVariation;
  J_hat, rate   computeJointJacobiansTimeVariation on the estimate model at [q, theta_k_hat],
                [q', theta_k_hat'] + getFrameJacobian + getFrameJacobianTimeVariation (the theta_k'
                term comes with the virtual joints' velocity: no separate computeFrameJacobian).
The plant adds forwardKinematics + updateFramePlacement + getFrameVelocity (the measurement) and
aba. The "pin:" rows time exactly these calls on the same constant models (for the analytic
model, which calls no Pinocchio, those of the URDF model of the same robot, as a reference).
Everything else is the controller's own small-matrix algebra (numpy) and the loop.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _timing import median_microseconds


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
    from adaptive_tracking.pinocchio_model import PinocchioControlModel

    setup = paper_setup(1, model_path)
    plant, model = setup.plant, setup.control_model
    abttc, ajac = setup.controller("abttc"), setup.controller("ajac")
    # The constant models and Data of the URDF path's per-step calls (private members, read
    # here only to time the very same Pinocchio calls).
    urdf_model = model if isinstance(model, PinocchioControlModel) else PinocchioControlModel(setup.loaded)
    dynamic, kinematic = urdf_model.dynamic, urdf_model.kinematic
    gravity_free, gravity_free_data = dynamic._model_without_gravity, dynamic._data_without_gravity
    estimate, estimate_frame = kinematic._estimate_model, kinematic._estimate_frame
    estimate_data = estimate.createData()
    zero = np.zeros(plant.n)
    theta_k = urdf_model.nominal_kinematic_parameters()

    def estimate_vectors(q, dq, theta, dtheta):
        configuration, velocity = np.zeros(estimate.nq), np.zeros(estimate.nv)
        configuration[kinematic._real_q], velocity[kinematic._real_v] = q, dq
        configuration[kinematic._virtual_q], velocity[kinematic._virtual_v] = theta, dtheta
        return configuration, velocity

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
        tau = rng.standard_normal(3)
        # inputs of the bare calls: Y_d's two velocities, Y_k's and J_hat's estimate vectors
        half_sum = 0.5 * (dq + tau)
        bare = (half_sum, dq - half_sum, estimate_vectors(q, dq, 0.0 * theta_k, 0.0 * theta_k),
                estimate_vectors(q, dq, theta_k, 0.1 * theta_k))
        states.append((t, Measurement(q, dq, x, dx), reference, abttc_state, ajac_state, tau, bare))
    pmodel, pdata = plant.model, plant.model.createData()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def regressor_calls(t, m, r, sa, sj, tau, bare):
        pin.computeJointTorqueRegressor(dynamic.model, dynamic.data, m.q, bare[0], tau)
        pin.computeJointTorqueRegressor(gravity_free, gravity_free_data, m.q, bare[1], zero)

    def kinematic_calls(t, m, r, sa, sj, tau, bare):
        configuration, velocity = bare[2]
        pin.computeJointJacobiansTimeVariation(estimate, estimate_data, configuration, velocity)
        pin.getFrameJacobianTimeVariation(estimate, estimate_data, estimate_frame, lwa)

    def jacobian_calls(t, m, r, sa, sj, tau, bare):
        configuration, velocity = bare[3]
        pin.computeJointJacobiansTimeVariation(estimate, estimate_data, configuration, velocity)
        pin.getFrameJacobian(estimate, estimate_data, estimate_frame, lwa)
        pin.getFrameJacobianTimeVariation(estimate, estimate_data, estimate_frame, lwa)

    def plant_calls(t, m, r, sa, sj, tau, bare):
        plant.measure(m.q, m.dq)
        plant.acceleration(m.q, m.dq, tau)

    def bare_aba(t, m, r, sa, sj, tau, bare):
        pin.aba(pmodel, pdata, m.q, m.dq, tau)

    th = abttc.theta_k0

    timings = [
        ("pin: 2 x computeJointTorqueRegressor (Y_d)", median_microseconds(regressor_calls, states, repeats)),
        ("pin: JacobiansTimeVariation + getter (Y_k)", median_microseconds(kinematic_calls, states, repeats)),
        ("pin: JacobiansTimeVariation + 2 getters (J)", median_microseconds(jacobian_calls, states, repeats)),
        ("pin: aba", median_microseconds(bare_aba, states, repeats)),
        (f"{model_path}: Y_d(q, q', v, a)", median_microseconds(
            lambda t, m, r, sa, sj, tau, bare: model.dynamic_regressor(m.q, m.dq, tau, tau), states, repeats)),
        (f"{model_path}: Y_k(q, q')", median_microseconds(
            lambda t, m, r, sa, sj, tau, bare: model.kinematic_regressor(m.q, m.dq), states, repeats)),
        (f"{model_path}: J_hat and its rate", median_microseconds(
            lambda t, m, r, sa, sj, tau, bare: abttc._jacobian_and_rate(m.q, m.dq, th, 0.1 * th),
            states, repeats)),
        ("plant: measure + aba", median_microseconds(plant_calls, states, repeats)),
        ("trajectory.sample", median_microseconds(
            lambda t, m, r, sa, sj, tau, bare: setup.trajectory.sample(t), states, repeats)),
        ("ABTTC.output", median_microseconds(
            lambda t, m, r, sa, sj, tau, bare: abttc.output(t, m, r, sa), states, repeats)),
        ("AJAC.output", median_microseconds(
            lambda t, m, r, sa, sj, tau, bare: ajac.output(t, m, r, sj), states, repeats)),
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
            print(f"  {label:44s} {value:8.2f}")
        model_calls = sum(v for k, v in timings.items() if k.startswith(f"{model_path}:"))
        bare = sum(v for k, v in timings.items() if k.startswith("pin:") and "aba" not in k)
        for name in ("ABTTC.output", "AJAC.output"):
            own = timings[name] - model_calls
            print(f"  {name:13s} = {timings[name]:.1f} us: model-layer calls {model_calls:.1f} us "
                  f"(bare Pinocchio {bare:.1f} us; whole output / bare = {timings[name] / bare:.2f}), "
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
