"""Speed of the closed loop on the paper's case 1 (40 s, RK4 at 1 ms = 40,000 steps = 160,000
controller + plant evaluations): wall and CPU time of the whole run per controller and model path,
and the per-evaluation cost of each controller beside the bare Pinocchio calls the URDF model path
makes, timed in the same run on the same states. Prints medians and ratios.

    python benchmarks/bench_controllers.py [--duration 40] [--models urdf,analytic] [--calls 2000]
                                           [--robots panda] [--skip-runs]

Per evaluation the URDF path (adaptive_tracking/model/dynamics.py, kinematics.py) calls:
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

`--robots panda` (default) adds the same table for a registered robot as `run` builds it
(scenario.build_scenario: unknown tool offset, null-space posture on a redundant arm), with
ABTTC's output split into its equation groups (each group timed alone on the intermediate
values of the same states), and ABTTC written as one function beside it (what the
one-method-per-equation-group structure costs).

This module is long because the paper's table, the `run`-built table and its what-if forms
(ABTTC as one function) time the same states side by side and share them.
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
            _, result = run_controller(setup, name, duration)
            cpu = time.process_time() - cpu
            evaluations = 4 * round(duration / 1e-3)
            rows.append((model_path, name, result.wall_time_s, cpu,
                         result.wall_time_s / evaluations * 1e6, result.diverged))
    return rows


def per_step(model_path: str, calls: int, repeats: int) -> list[tuple[str, float]]:
    import pinocchio as pin

    from adaptive_tracking.controllers import Measurement
    from adaptive_tracking.experiments.paper import paper_setup
    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel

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


def bare_pinocchio_calls(control_model):
    """A function of (q, dq, v, a, configuration, velocity) making exactly the Pinocchio calls
    of one controller evaluation on `control_model`'s constant models (module docstring)."""
    import pinocchio as pin

    dynamic, kinematic = control_model.dynamic, control_model.kinematic
    model, data = dynamic.model, dynamic.data
    gravity_free, gravity_free_data = dynamic._model_without_gravity, dynamic._data_without_gravity
    estimate, frame = kinematic._estimate_model, kinematic._estimate_frame
    estimate_data = estimate.createData()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    zero = np.zeros(control_model.n)
    regressor, time_variation = pin.computeJointTorqueRegressor, pin.computeJointJacobiansTimeVariation
    frame_jacobian, frame_rate = pin.getFrameJacobian, pin.getFrameJacobianTimeVariation

    def calls(q, half_sum, half_difference, a, configuration, velocity):
        regressor(model, data, q, half_sum, a)
        regressor(gravity_free, gravity_free_data, q, half_difference, zero)
        time_variation(estimate, estimate_data, configuration, velocity)  # Y_k
        frame_rate(estimate, estimate_data, frame, lwa)
        time_variation(estimate, estimate_data, configuration, velocity)  # J_hat, J_hat'
        frame_jacobian(estimate, estimate_data, frame, lwa)
        frame_rate(estimate, estimate_data, frame, lwa)

    return calls


def flat_abttc_output(controller):
    """ABTTC's output (position task, no projection) written as one function: the same
    equations in the same order, the posture term in one solve as ABTTC does it, no per-group
    method calls. Not a controller: what the equation-group structure costs, measured beside
    ABTTC.output (the bench checks it returns the same)."""
    c = controller
    model, solve = c.model, c.inverse.solve_with_rate
    alpha, beta, eta, two_beta = c.alpha, c.beta, c.eta, c.two_beta
    gamma_k, minus_gamma_d, mu_decay, nu_decay = c.gamma_k, c.minus_gamma_d, c.mu_decay, c.nu_decay
    k, mu_slice, d, nu_slice = c._k, c._mu, c._d, c._nu
    kinematic_regressor, jacobian_and_rate = model.kinematic_regressor, c._jacobian_and_rate
    dynamic_regressor = model.dynamic_regressor
    posture, difference = c.posture, c._difference
    if c.task.orientation or c.kinematic_bounds is not None or c.dynamic_bounds is not None:
        raise ValueError("flat_abttc_output covers position tasks without projection only")

    def output(t, measurement, reference, state):
        q, dq = measurement.q, measurement.dq
        theta_k, mu = state[k], state[mu_slice]
        theta_d, nu = state[d], state[nu_slice]
        z1 = measurement.x - reference.x
        dz1 = measurement.dx - reference.dx
        s = dz1 + alpha * z1
        Y_k = kinematic_regressor(q, dq)
        dtheta_k = gamma_k * (z1 + two_beta * s).dot(Y_k) - mu * theta_k
        J, J_rate = jacobian_and_rate(q, dq, theta_k, dtheta_k)
        w = reference.dx - alpha * z1
        dw = reference.ddx - alpha * dz1
        if posture is None:
            phi, dphi = solve(J, J_rate, w, dw)
        else:
            p = posture.k0 * posture.displacement(q, difference)
            dp = -posture.k0 * dq
            phi, dphi = solve(J, J_rate, w - J.dot(p), dw - J_rate.dot(p) - J.dot(dp))
            phi += p
            dphi += dp
        z2 = dq - phi
        Y_d = dynamic_regressor(q, dq, phi, dphi)
        tau = Y_d.dot(theta_d) - (z1 + beta * (J.dot(dq) - w)).dot(J) - eta * z2
        dtheta_d = minus_gamma_d * z2.dot(Y_d) - nu * theta_d
        return tau, np.concatenate((dtheta_k, mu_decay * mu, dtheta_d, nu_decay * nu))

    return output


def scenario_per_step(robot: str, calls: int, repeats: int) -> tuple[list[tuple[str, float]], float]:
    """Per-evaluation costs on `robot` as `run` builds it (module docstring); also returns the
    largest relative difference of ABTTC as one function from ABTTC.output."""
    from adaptive_tracking.controllers import Measurement, registry
    from adaptive_tracking.scenario import build_scenario
    from adaptive_tracking.scenario.build import ScenarioConfig

    scenario = build_scenario(ScenarioConfig(robot=robot))
    abttc, model, plant = scenario.controller, scenario.control_model, scenario.plant
    entry = registry.get("ajac")
    step = scenario.config.dt
    gains, posture, _ = entry.default_gains(model, scenario.placement.q_rest, scenario.theta_k0,
                                            scenario.theta_d0, step)
    ajac = entry.build(model, gains, scenario.theta_k0, scenario.theta_d0, posture=posture)
    kinematic = model.kinematic
    rng = np.random.default_rng(0)
    states, groups = [], []
    for _ in range(calls):
        q = model.coordinates.clip(scenario.placement.q0 + 0.1 * rng.standard_normal(model.nq))
        dq = 0.3 * rng.standard_normal(model.n)
        x, dx, *rotation = plant.measure(q, dq)
        measurement = Measurement(q, dq, x, dx, *rotation)
        reference = scenario.placement.reference.sample(float(rng.uniform(0.0, 10.0)))
        abttc_state = abttc.initial_state() * (1 + 0.01 * rng.standard_normal(abttc.state_size))
        ajac_state = ajac.initial_state() * (1 + 0.01 * rng.standard_normal(ajac.state_size))
        # ABTTC's intermediate values, in output()'s order, for timing each group alone
        theta_k, mu = abttc_state[abttc._k], abttc_state[abttc._mu]
        theta_d, nu = abttc_state[abttc._d], abttc_state[abttc._nu]
        z1, dz1, s, r, dr, aux = abttc.tracking_errors(measurement, reference)
        Y_k = model.kinematic_regressor(q, dq)
        dtheta_k, dmu = abttc.kinematic_update(Y_k, z1, s, theta_k, mu)
        J_hat, J_rate = abttc.task.jacobian(*abttc._jacobian_and_rate(q, dq, theta_k, dtheta_k), aux)
        phi, dphi, w = abttc.virtual_control(J_hat, J_rate, z1, dz1, r, dr, q, dq)
        z2 = dq - phi
        s_hat = abttc.estimated_sliding(J_hat, dq, w)
        Y_d = model.dynamic_regressor(q, dq, phi, dphi)
        _, dnu = abttc.dynamic_update(Y_d, z2, theta_d, nu)
        configuration = np.zeros(kinematic._estimate_model.nq)
        velocity = np.zeros(kinematic._estimate_model.nv)
        configuration[kinematic._real_q], velocity[kinematic._real_v] = q, dq
        configuration[kinematic._virtual_q], velocity[kinematic._virtual_v] = theta_k, dtheta_k
        half_sum = 0.5 * (dq + phi)
        states.append((measurement, reference, abttc_state, ajac_state,
                       (q, half_sum, dq - half_sum, dphi, configuration, velocity)))
        groups.append((q, dq, z1, dz1, s, r, dr, aux, theta_k, dtheta_k, mu, J_hat, J_rate, w,
                       phi, dphi, z2, s_hat, Y_k, Y_d, theta_d, nu, dmu, dnu, measurement,
                       reference))
    bare = bare_pinocchio_calls(model)
    flat = flat_abttc_output(abttc)
    largest = 0.0
    for st in states:
        (tau, rate), (flat_tau, flat_rate) = abttc.output(0.0, *st[:3]), flat(0.0, *st[:3])
        largest = max(largest, float(np.abs(flat_tau - tau).max() / np.abs(tau).max()),
                      float(np.abs(flat_rate - rate).max() / np.abs(rate).max()))

    def each(function, items):
        return function, [(item,) for item in items]

    timings = [
        ("pin: the 7 calls of one evaluation", each(lambda st: bare(*st[4]), states)),
        (f"{robot}: Y_d(q, q', phi, phi')", each(
            lambda g: model.dynamic_regressor(g[0], g[1], g[14], g[15]), groups)),
        (f"{robot}: Y_k(q, q')", each(lambda g: model.kinematic_regressor(g[0], g[1]), groups)),
        (f"{robot}: J_hat and its rate", each(
            lambda g: abttc._jacobian_and_rate(g[0], g[1], g[8], g[9]), groups)),
        ("ABTTC.output", each(lambda st: abttc.output(0.0, st[0], st[1], st[2]), states)),
        ("AJAC.output", each(lambda st: ajac.output(0.0, st[0], st[1], st[3]), states)),
        ("alternative: ABTTC as one function", each(
            lambda st: flat(0.0, st[0], st[1], st[2]), states)),
        ("group: tracking errors (eqs. 7, 10)", each(
            lambda g: abttc.tracking_errors(g[24], g[25]), groups)),
        ("group: kinematic update (eq. 17)", each(
            lambda g: abttc.kinematic_update(g[18], g[2], g[4], g[8], g[10]), groups)),
        ("group: virtual control + rate (eq. 16)", each(
            lambda g: abttc.virtual_control(g[11], g[12], g[2], g[3], g[5], g[6], g[0], g[1]),
            groups)),
        ("group: s_hat, z2 (eqs. 8, 11)", each(
            lambda g: (g[1] - g[14], abttc.estimated_sliding(g[11], g[1], g[13])), groups)),
        ("group: control torque (eq. 27)", each(
            lambda g: abttc.control_torque(g[11], g[2], g[17], g[16], g[19], g[20]), groups)),
        ("group: dynamic update (eq. 30)", each(
            lambda g: abttc.dynamic_update(g[19], g[16], g[20], g[21]), groups)),
        ("group: state rate concatenation", each(
            lambda g: np.concatenate((g[9], g[22], g[20], g[23])), groups)),
    ]
    medians = interleaved_medians([timed for _, timed in timings], repeats)
    return [(label, value) for (label, _), value in zip(timings, medians)], largest


def interleaved_medians(timed: list[tuple], repeats: int) -> list[float]:
    """Median us per call of each (function, argument tuples), the passes taken in turns (one
    pass of every function, then the next round), so a change in the machine's load between
    rounds reaches every function alike and their ratios stay comparable."""
    for function, arguments in timed:  # warm-up
        for args in arguments[:50]:
            function(*args)
    rounds = []
    for _ in range(repeats):
        row = []
        for function, arguments in timed:
            start = time.perf_counter()
            for args in arguments:
                function(*args)
            row.append((time.perf_counter() - start) / len(arguments) * 1e6)
        rounds.append(row)
    return [float(np.median(column)) for column in zip(*rounds)]


def print_scenario_table(robot: str, calls: int, repeats: int) -> dict[str, float]:
    timings, largest = scenario_per_step(robot, calls, repeats)
    values = dict(timings)
    print(f"\nper-evaluation cost, {robot} as `run` builds it (median us per call, {calls} states x "
          f"{repeats} passes)")
    for label, value in timings:
        print(f"  {label:44s} {value:8.2f}")
    bare = values["pin: the 7 calls of one evaluation"]
    layer = sum(v for k, v in values.items() if k.startswith(f"{robot}:"))
    groups = sum(v for k, v in values.items() if k.startswith("group:"))
    print(f"  model-layer calls {layer:.1f} us = {layer / bare:.2f} x bare Pinocchio ({bare:.1f} us)")
    for name in ("ABTTC.output", "AJAC.output"):
        print(f"  {name:13s} / bare Pinocchio = {values[name] / bare:.2f}")
    print(f"  ABTTC: model layer {layer:.1f} + groups {groups:.1f} = {layer + groups:.1f} us "
          f"(output {values['ABTTC.output']:.1f}: the rest is output()'s own unpacking and calls)")
    flat = values["alternative: ABTTC as one function"]
    print(f"  ABTTC as one function: {flat:.1f} us = {flat / bare:.2f} x bare; "
          f"largest relative difference of tau and the state rate from ABTTC.output "
          f"{largest:.1e}")
    return values


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=40.0, help="simulated seconds (case 1)")
    parser.add_argument("--models", default="urdf,analytic", help="comma-separated model paths")
    parser.add_argument("--calls", type=int, default=2000, help="states per timing pass")
    parser.add_argument("--repeats", type=int, default=7, help="timing passes (median taken)")
    parser.add_argument("--skip-runs", action="store_true", help="only the per-step table")
    parser.add_argument("--robots", default="panda",
                        help="comma-separated registered robots for the `run`-built table ('' for none)")
    args = parser.parse_args()
    models = [m.strip() for m in args.models.split(",") if m.strip()]

    for robot in [r.strip() for r in args.robots.split(",") if r.strip()]:
        print_scenario_table(robot, args.calls, args.repeats)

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
