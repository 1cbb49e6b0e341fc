"""Per-step cost of the model layer on a robot (default panda): the base Slotine-Li regressor Y_d,
the kinematic regressor Y_k, J_hat and its rate, each beside the bare Pinocchio calls it needs,
timed in the same run. Prints median microseconds per call and the ratios.

    python benchmarks/bench_regressors.py [--robot panda] [--calls 2000] [--repeats 7]

Y_d is three computeJointTorqueRegressor calls (polarization) plus column selection, so its
ratio to ONE bare call should be about 3-4; J_hat with its rate is one Jacobian time-variation
pass plus one frame Jacobian on a second model copy (the theta' term).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import pinocchio as pin

from adaptive_tracking import robots
from adaptive_tracking.pinocchio_model import PinocchioControlModel


def median_microseconds(call, states, repeats: int) -> float:
    """Median over `repeats` passes of the mean time per call over all `states` (us)."""
    for state in states[:50]:  # warm-up
        call(*state)
    per_call = []
    for _ in range(repeats):
        start = time.perf_counter()
        for state in states:
            call(*state)
        per_call.append((time.perf_counter() - start) / len(states) * 1e6)
    return statistics.median(per_call)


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
    model, frame_id = loaded.model, loaded.frame_id
    data = model.createData()
    rng = np.random.default_rng(0)
    configurations = robots.sample_configurations(model, args.calls, seed=1)
    theta_k = control.nominal_kinematic_parameters()
    states = [
        (q, *rng.standard_normal((3, model.nv)), theta_k, 0.01 * rng.standard_normal(theta_k.size))
        for q in configurations
    ]
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def bare_regressor(q, dq, v, a, th, dth):
        pin.computeJointTorqueRegressor(model, data, q, dq, a)

    def bare_forward_kinematics(q, dq, v, a, th, dth):
        pin.forwardKinematics(model, data, q, dq)

    def bare_frame_jacobian(q, dq, v, a, th, dth):
        pin.computeFrameJacobian(model, data, q, frame_id, lwa)

    def bare_jacobian_and_rate(q, dq, v, a, th, dth):
        pin.computeJointJacobiansTimeVariation(model, data, q, dq)
        pin.updateFramePlacement(model, data, frame_id)
        pin.getFrameJacobian(model, data, frame_id, lwa)
        pin.getFrameJacobianTimeVariation(model, data, frame_id, lwa)

    def bare_rnea(q, dq, v, a, th, dth):
        pin.rnea(model, data, q, dq, a)

    rows = [
        ("Y_d base (Slotine-Li)", lambda q, dq, v, a, th, dth: control.dynamic_regressor(q, dq, v, a),
         "computeJointTorqueRegressor", bare_regressor),
        ("Y_k base", lambda q, dq, v, a, th, dth: control.kinematic_regressor(q, dq),
         "forwardKinematics(q, v)", bare_forward_kinematics),
        ("J_hat", lambda q, dq, v, a, th, dth: control.jacobian(q, th),
         "computeFrameJacobian", bare_frame_jacobian),
        ("J_hat + rate (jacobian_and_rate)",
         lambda q, dq, v, a, th, dth: control.jacobian_and_rate(q, dq, th, dth),
         "FK + frame Jacobian + time variation", bare_jacobian_and_rate),
        ("J_hat rate (jacobian_rate)",
         lambda q, dq, v, a, th, dth: control.jacobian_rate(q, dq, th, dth),
         "FK + frame Jacobian + time variation", bare_jacobian_and_rate),
    ]
    print(f"{args.robot}: n = {control.n}, m = {control.m}, n_dynamic = {control.n_dynamic}, "
          f"n_kinematic = {control.n_kinematic}; model built in {build_ms:.0f} ms")
    print(f"median of {args.repeats} passes x {args.calls} random states, microseconds per call")
    print(f"{'ours':<34}{'us':>8}   {'bare Pinocchio':<38}{'us':>8}{'ratio':>8}")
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
