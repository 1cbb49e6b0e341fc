"""Per-step cost of the model layer on a robot (default panda): the base Slotine-Li regressor Y_d,
the kinematic regressor Y_k, J_hat and its rate, each beside the bare Pinocchio calls it makes,
timed in the same run on the same states and the same constant models. Prints median
microseconds per call and the ratios (ours / bare: the cost of the wrapper's index writes and
column selection).

    python benchmarks/bench_regressors.py [--robot panda] [--calls 2000] [--repeats 7]

What the per-step path calls (adaptive_tracking/model/dynamics.py, kinematics.py):
  Y_d            two computeJointTorqueRegressor calls (polarization folded into two): one on the
                 model at ((q' + v)/2, a), one on its gravity-free copy at ((q' - v)/2, 0), then
                 one take() of the base columns.
  Y_k            computeJointJacobiansTimeVariation on the constant estimate model (the nominal
                 tree with a virtual prismatic joint per base parameter, configuration
                 [q, theta] with theta = 0, velocity [q', 0]) + getFrameJacobianTimeVariation;
                 Y_k is its virtual columns.
  J_hat          computeFrameJacobian on the estimate model at [q, theta_k].
  J_hat + rate   computeJointJacobiansTimeVariation on the estimate model at [q, theta_k],
                 [q', theta_k'] + getFrameJacobian + getFrameJacobianTimeVariation (real
                 columns); no separate computeFrameJacobian. jacobian_rate is the same call.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin
from _timing import median_microseconds

from adaptive_tracking.model import robots
from adaptive_tracking.model.pinocchio_model import PinocchioControlModel


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="panda")
    parser.add_argument("--calls", type=int, default=2000, help="states per timing pass")
    parser.add_argument("--repeats", type=int, default=7, help="timing passes (median taken)")
    args = parser.parse_args()

    loaded = robots.load(args.robot)
    start = time.perf_counter()
    control = PinocchioControlModel(loaded)
    build_ms = (time.perf_counter() - start) * 1e3
    model = loaded.model
    rng = np.random.default_rng(0)
    configurations = robots.sample_configurations(model, args.calls, seed=1)
    theta_k = control.nominal_kinematic_parameters()
    states = [
        (q, *rng.standard_normal((3, model.nv)), theta_k, 0.01 * rng.standard_normal(theta_k.size))
        for q in configurations
    ]
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    # The constant models and Data the per-step path uses (private members, read here only to
    # time the very same Pinocchio calls), and each state's inputs in their layout.
    dynamic, kinematic = control.dynamic, control.kinematic
    gravity_free, gravity_free_data = dynamic._model_without_gravity, dynamic._data_without_gravity
    estimate, estimate_frame = kinematic._estimate_model, kinematic._estimate_frame
    estimate_data = estimate.createData()
    zero = np.zeros(model.nv)

    def estimate_vectors(q, dq, theta, dtheta):
        configuration, velocity = np.zeros(estimate.nq), np.zeros(estimate.nv)
        configuration[kinematic._real_q], velocity[kinematic._real_v] = q, dq
        configuration[kinematic._virtual_q], velocity[kinematic._virtual_v] = theta, dtheta
        return configuration, velocity

    bare_inputs = {}
    for q, dq, v, _a, th, dth in states:
        half_sum = 0.5 * (dq + v)
        bare_inputs[id(q)] = (
            half_sum, dq - half_sum,
            estimate_vectors(q, dq, np.zeros_like(th), np.zeros_like(dth)),
            estimate_vectors(q, dq, th, dth),
        )

    def bare_regressor(q, dq, v, a, th, dth):
        half_sum, half_difference, _, _ = bare_inputs[id(q)]
        pin.computeJointTorqueRegressor(model, dynamic.data, q, half_sum, a)
        pin.computeJointTorqueRegressor(gravity_free, gravity_free_data, q, half_difference, zero)

    def bare_kinematic_regressor(q, dq, v, a, th, dth):
        configuration, velocity = bare_inputs[id(q)][2]
        pin.computeJointJacobiansTimeVariation(estimate, estimate_data, configuration, velocity)
        pin.getFrameJacobianTimeVariation(estimate, estimate_data, estimate_frame, lwa)

    def bare_frame_jacobian(q, dq, v, a, th, dth):
        configuration, _ = bare_inputs[id(q)][3]
        pin.computeFrameJacobian(estimate, estimate_data, configuration, estimate_frame, lwa)

    def bare_jacobian_and_rate(q, dq, v, a, th, dth):
        configuration, velocity = bare_inputs[id(q)][3]
        pin.computeJointJacobiansTimeVariation(estimate, estimate_data, configuration, velocity)
        pin.getFrameJacobian(estimate, estimate_data, estimate_frame, lwa)
        pin.getFrameJacobianTimeVariation(estimate, estimate_data, estimate_frame, lwa)

    def bare_rnea(q, dq, v, a, th, dth):
        pin.rnea(model, dynamic.data, q, dq, a)

    jacobian_passes = "JacobiansTimeVariation + 2 getters"
    rows = [
        ("Y_d base (Slotine-Li)", lambda q, dq, v, a, th, dth: control.dynamic_regressor(q, dq, v, a),
         "2 x computeJointTorqueRegressor", bare_regressor),
        ("Y_k base", lambda q, dq, v, a, th, dth: control.kinematic_regressor(q, dq),
         "JacobiansTimeVariation + rate getter", bare_kinematic_regressor),
        ("J_hat", lambda q, dq, v, a, th, dth: control.jacobian(q, th),
         "computeFrameJacobian", bare_frame_jacobian),
        ("J_hat + rate (jacobian_and_rate)",
         lambda q, dq, v, a, th, dth: control.jacobian_and_rate(q, dq, th, dth),
         jacobian_passes, bare_jacobian_and_rate),
        ("J_hat rate (jacobian_rate)",
         lambda q, dq, v, a, th, dth: control.jacobian_rate(q, dq, th, dth),
         jacobian_passes, bare_jacobian_and_rate),
    ]
    print(f"{args.robot}: n = {control.n}, m = {control.m}, n_dynamic = {control.n_dynamic}, "
          f"n_kinematic = {control.n_kinematic}; model built in {build_ms:.0f} ms")
    print(f"median of {args.repeats} passes x {args.calls} random states, microseconds per call")
    print(f"{'ours':<34}{'us':>8}   {'bare Pinocchio (same models)':<38}{'us':>8}{'ratio':>8}")
    bare_cache: dict[str, float] = {}
    for label, ours, bare_label, bare in rows:
        ours_us = median_microseconds(ours, states, args.repeats)
        if bare_label not in bare_cache:
            bare_cache[bare_label] = median_microseconds(bare, states, args.repeats)
        bare_us = bare_cache[bare_label]
        print(f"{label:<34}{ours_us:>8.2f}   {bare_label:<38}{bare_us:>8.2f}{ours_us / bare_us:>8.2f}")
    print(f"{'(reference) rnea':<34}{median_microseconds(bare_rnea, states, args.repeats):>8.2f}")


if __name__ == "__main__":
    main()
