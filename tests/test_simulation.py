"""Closed-loop tests: the paper's theorems checked on simulated runs, tracking with exact
estimates on every registered robot, the sampled-data mode, divergence, saturation, logs.

The Lyapunov tests use the proofs' exact identities, computed here independently of the
controllers (numpy pinv for J_hat^+, the READING.md formulas): without disturbance
    ABTTC  V2' = -W2,  W2 = alpha|z1|^2 + beta|s|^2 + eta|z2|^2 + beta|Y_k th_k~|^2
                 - sum mu_i/G_ki (th~_i th^_i - th_i^2) - sum nu_i/G_di (...)   (>= 0)
    AJAC   V'  = -W,   W = s^T K s + dx'^T K_v dx' + alpha dx^T K_p dx
so V(t) + int_0^t W = V(0) along the exact solution. On the RK4 solution (dt = 1 ms) the only
discrepancy is the trapezoid quadrature of W, whose error is estimated from the data itself,
sum_k h/12 |W_{k+1} - 2 W_k + W_{k-1}| (the composite-trapezoid error term h^3/12 |W''|), and
RK4's own O(dt^4) error, far below it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from adaptive_tracking.model import robots
from adaptive_tracking.controllers import ABTTC, AJAC, Measurement, Reference
from adaptive_tracking.references.disturbances import PaperDisturbance
from adaptive_tracking.exceptions import ParameterError, TrajectoryError
from adaptive_tracking.controllers.gains import ABTTCGains, AJACGains, guaranteed_l2_gain
from adaptive_tracking.simulation.metrics import METRIC_KEYS, compute_metrics
from adaptive_tracking.simulation import PinocchioPlant, Truth, load_npz, simulate
from adaptive_tracking.space_robot import (
    PAPER_EXPERIMENT,
    SpaceRobotAnalyticModel,
    paper_dynamic_parameters,
    paper_kinematic_parameters,
)
from adaptive_tracking.references.trajectories import Circle, MinimumJerk

DT = 1e-3
PAPER = PAPER_EXPERIMENT


@pytest.fixture(scope="module")
def space_robot():
    loaded = robots.load("space_robot_2link")
    return loaded, PinocchioPlant.from_loaded(loaded)


@pytest.fixture(scope="module")
def analytic():
    return SpaceRobotAnalyticModel()


@pytest.fixture(scope="module")
def paper_truth():
    return Truth(paper_kinematic_parameters(), paper_dynamic_parameters())


def _circle():
    return Circle(center=PAPER.circle_center, radius=PAPER.circle_radius, omega=PAPER.circle_angular_rate)


def _trapezoid(values, t):
    return np.concatenate(([0.0], np.cumsum(0.5 * np.diff(t) * (values[1:] + values[:-1]))))


def _quadrature_tolerance(values, t):
    """Composite-trapezoid error estimate of int values dt, accumulated (times 3 for safety)."""
    h = float(np.mean(np.diff(t)))
    second = np.abs(np.diff(values, 2))  # h^2 W'' at t_1 .. t_{N-2}
    # interval [t_k, t_k+1] takes the larger W'' of its two ends (one-sided at the run's ends)
    ends = np.maximum(np.concatenate(([second[0]], second)), np.concatenate((second, [second[-1]])))
    return 3.0 * np.concatenate(([0.0], np.cumsum(h / 12.0 * ends))) + 1e-9


def _reference(result, i):
    return Reference(result.x_d[i], result.dx_d[i], result.extras["ddx_d"][i])


def _abttc_dissipation(result, model, controller, truth):
    """W2(t) of the proof (eq. 37 with its leakage terms), from the log."""
    alpha, beta, eta = controller.alpha, controller.beta, controller.eta
    gk, gd = controller.gamma_k, controller.gamma_d
    values = []
    for i in range(result.t.size):
        q, dq = result.q[i], result.dq[i]
        th_k, th_d = result.theta_k_hat[i], result.theta_d_hat[i]
        mu, nu = result.extras["mu"][i], result.extras["nu"][i]
        z1 = result.x[i] - result.x_d[i]
        s = result.dx[i] - result.dx_d[i] + alpha * z1
        J_hat = model.jacobian(q, th_k)
        z2 = dq - np.linalg.pinv(J_hat) @ (result.dx_d[i] - alpha * z1)
        tk, td = truth.theta_k - th_k, truth.theta_d - th_d
        Yk_tk = model.kinematic_regressor(q, dq) @ tk
        values.append(
            z1 @ (alpha * z1) + s @ (beta * s) + z2 @ (eta * z2) + Yk_tk @ (beta * Yk_tk)
            - np.sum(mu / gk * (tk * th_k - truth.theta_k**2))
            - np.sum(nu / gd * (td * th_d - truth.theta_d**2))
        )
    return np.array(values)


def _ajac_dissipation(result, model, controller):
    values = []
    for i in range(result.t.size):
        q, dq = result.q[i], result.dq[i]
        dx = result.x[i] - result.x_d[i]
        ddx = result.dx[i] - result.dx_d[i]
        J_hat = model.jacobian(q, result.theta_k_hat[i])
        s = dq - np.linalg.pinv(J_hat) @ (result.dx_d[i] - controller.alpha * dx)
        values.append(s @ (controller.k * s) + ddx @ (controller.k_v * ddx)
                      + dx @ (controller.alpha * controller.k_p * dx))
    return np.array(values)


def _run(plant, controller, duration, truth, disturbance=None, log_every=DT, **kwargs):
    return simulate(plant, controller, _circle(), duration, dt=DT, q0=PAPER.q0, truth=truth,
                    disturbance=disturbance, log_every=log_every, **kwargs)


# --------------------------------------------------------------------------- Lyapunov, Theorem 1


@pytest.fixture(scope="module")
def abttc_case1(space_robot, analytic, paper_truth):
    _, plant = space_robot
    controller = ABTTC(analytic, ABTTCGains(), PAPER.theta_k_hat0, PAPER.theta_d_hat0)
    return controller, _run(plant, controller, 3.0, paper_truth)


def test_abttc_v2_never_increases_and_dissipates_exactly_w2(abttc_case1, analytic, paper_truth):
    controller, result = abttc_case1
    V = result.lyapunov
    assert not result.diverged and np.all(np.isfinite(V))
    # With mu, nu > 0 the proof gives V2' <= -sum mu_i/(2 G_i)(th^2 + th_hat^2) < 0 strictly,
    # a decrease of >= 1e-5 per 1 ms step here: no tolerance is needed.
    assert np.max(np.diff(V)) < 0.0
    W = _abttc_dissipation(result, analytic, controller, paper_truth)
    assert np.all(W > 0.0)
    balance = V + _trapezoid(W, result.t) - V[0]
    assert np.all(np.abs(balance) <= _quadrature_tolerance(W, result.t))
    assert V[-1] < 0.7 * V[0]


def test_theorem_1_integral_of_tracking_error(abttc_case1):
    controller, result = abttc_case1
    V = result.lyapunov
    alpha = float(np.min(controller.alpha))
    # int_0^T |z1|^2 <= (V2(0) - V2(T)) / alpha <= V2(0) / alpha, at the integration step
    assert result.ise <= (V[0] - V[-1]) / alpha
    metrics = compute_metrics(result, controller)
    assert metrics["theorem1_bound"] == pytest.approx(V[0] / alpha)
    assert metrics["ise"] <= metrics["theorem1_bound"]
    # int |z2|^2 <= V2(0) / eta as well (eq. 44), from the logged signals
    z2 = []
    for i in range(result.t.size):
        measurement = Measurement(result.q[i], result.dq[i], result.x[i], result.dx[i])
        state = np.concatenate([result.theta_k_hat[i], result.extras["mu"][i],
                                result.theta_d_hat[i], result.extras["nu"][i]])
        z2.append(controller.signals(measurement, _reference(result, i), state)["z2"])
    z2 = np.array(z2)
    assert _trapezoid(np.sum(z2**2, axis=1), result.t)[-1] <= V[0] / float(np.min(controller.eta))


def test_ajac_v_never_increases_and_dissipates_exactly_w(space_robot, analytic, paper_truth):
    _, plant = space_robot
    controller = AJAC(analytic, AJACGains(), PAPER.theta_k_hat0, PAPER.theta_d_hat0)
    result = _run(plant, controller, 3.0, paper_truth)
    V = result.lyapunov
    W = _ajac_dissipation(result, analytic, controller)
    tolerance = _quadrature_tolerance(W, result.t)
    balance = V + _trapezoid(W, result.t) - V[0]
    assert np.all(np.abs(balance) <= tolerance)
    # Never increases: each step's change is -int W over the step (W >= 0) up to that step's
    # quadrature error.
    assert np.all(np.diff(V) <= np.diff(tolerance) + 1e-12)
    assert V[-1] < V[0]


def test_null_space_posture_keeps_the_proof(space_robot, analytic, paper_truth):
    """Any phi with J_hat phi = x_d' - alpha z1 keeps V2' = -W2: with the posture term on,
    V2 still never increases and dissipates exactly W2 (z2 taken with the posture's phi)."""
    from adaptive_tracking.controllers import NullSpacePosture

    _, plant = space_robot
    posture = NullSpacePosture(q_rest=np.array(PAPER.q0), k0=2.0)
    controller = ABTTC(analytic, ABTTCGains(), PAPER.theta_k_hat0, PAPER.theta_d_hat0, posture=posture)
    result = _run(plant, controller, 1.5, paper_truth)
    V = result.lyapunov
    assert not result.diverged and np.max(np.diff(V)) < 0.0
    alpha, beta, eta = controller.alpha, controller.beta, controller.eta
    W = []
    for i in range(result.t.size):
        measurement = Measurement(result.q[i], result.dq[i], result.x[i], result.dx[i])
        state = np.concatenate([result.theta_k_hat[i], result.extras["mu"][i],
                                result.theta_d_hat[i], result.extras["nu"][i]])
        signals = controller.signals(measurement, _reference(result, i), state)
        z1, s, z2 = signals["z1"], signals["s"], signals["z2"]
        th_k, th_d = result.theta_k_hat[i], result.theta_d_hat[i]
        tk, td = paper_truth.theta_k - th_k, paper_truth.theta_d - th_d
        Yk_tk = analytic.kinematic_regressor(result.q[i], result.dq[i]) @ tk
        W.append(z1 @ (alpha * z1) + s @ (beta * s) + z2 @ (eta * z2) + Yk_tk @ (beta * Yk_tk)
                 - np.sum(result.extras["mu"][i] / controller.gamma_k * (tk * th_k - paper_truth.theta_k**2))
                 - np.sum(result.extras["nu"][i] / controller.gamma_d * (td * th_d - paper_truth.theta_d**2)))
    W = np.array(W)
    balance = V + _trapezoid(W, result.t) - V[0]
    assert np.all(np.abs(balance) <= _quadrature_tolerance(W, result.t))


@pytest.mark.parametrize("controller_name", ["abttc", "ajac"])
def test_lyapunov_never_increases_on_the_urdf_model_path(controller_name):
    """The generic path: PinocchioControlModel of the URDF, truth from the plant model."""
    from adaptive_tracking.experiments.paper import paper_setup, run_controller

    setup = paper_setup(case=1, model_path="urdf")
    controller, result = run_controller(setup, controller_name, duration=1.5, log_every=DT)
    V = result.lyapunov
    assert not result.diverged
    if controller_name == "abttc":
        assert np.max(np.diff(V)) < 0.0
    else:
        W = _ajac_dissipation(result, setup.control_model, controller)
        assert np.all(np.diff(V) <= np.diff(_quadrature_tolerance(W, result.t)) + 1e-12)
    assert V[-1] < V[0]


# --------------------------------------------------------------------------- Theorem 2


def test_theorem_2_l2_gain_inequality_with_the_paper_disturbance(space_robot, analytic, paper_truth):
    _, plant = space_robot
    gains = ABTTCGains()  # Table 2: eq. 47 holds with rho = 1 for gamma = 1/(2 sqrt(99))
    gamma = guaranteed_l2_gain(gains, rho=1.0)
    assert gamma is not None
    controller = ABTTC(analytic, gains, PAPER.theta_k_hat0, PAPER.theta_d_hat0)
    result = _run(plant, controller, 3.0, paper_truth, disturbance=PaperDisturbance())
    assert not result.diverged
    y2, tau_d2 = [], []
    for i in range(result.t.size):
        measurement = Measurement(result.q[i], result.dq[i], result.x[i], result.dx[i])
        state = np.concatenate([result.theta_k_hat[i], result.extras["mu"][i],
                                result.theta_d_hat[i], result.extras["nu"][i]])
        signals = controller.signals(measurement, _reference(result, i), state)
        y2.append(signals["z1"] @ signals["z1"] + signals["s"] @ signals["s"]
                  + signals["z2"] @ signals["z2"])
        tau_d2.append(result.extras["tau_d"][i] @ result.extras["tau_d"][i])
    y2, tau_d2 = np.array(y2), np.array(tau_d2)
    int_y2, int_tau_d2 = _trapezoid(y2, result.t), _trapezoid(tau_d2, result.t)
    V = result.lyapunov
    slack = _quadrature_tolerance(y2, result.t) + gamma**2 * _quadrature_tolerance(tau_d2, result.t)
    # eq. 52 at every time: int |y|^2 <= gamma^2 int |tau_d|^2 - (V2(t) - V2(0))
    assert np.all(int_y2 <= gamma**2 * int_tau_d2 - (V - V[0]) + slack)
    # eq. 48/53: ||y||_L2 <= gamma ||tau_d||_L2 + sqrt(V2(0))
    assert np.sqrt(int_y2[-1]) <= gamma * np.sqrt(int_tau_d2[-1]) + np.sqrt(V[0])


# --------------------------------------------------------------------------- any robot


def _exact_estimate_run(loaded, q0, controller_class, duration=1.0):
    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel

    model = PinocchioControlModel(loaded, samples=120)
    plant = PinocchioPlant.from_loaded(loaded)
    theta_k = model.true_kinematic_parameters(loaded.model, loaded.frame_id)
    theta_d = model.true_dynamic_parameters(loaded.model)
    x0, _ = plant.measure(q0, np.zeros(plant.n))
    goal = x0 + np.array([0.03, -0.02, 0.02])[: plant.m]
    trajectory = MinimumJerk(start=x0, goal=goal, duration=duration)
    inertia = np.diag(plant.mass_matrix(q0))
    if controller_class is ABTTC:
        # No leakage (mu0 = nu0 = 0), so exact estimates stay exact; eta scaled per joint by the
        # joint's inertia keeps RK4 at 1 ms well inside its stability region on every arm.
        gains = ABTTCGains(alpha=2.0, beta=1.0, eta=(5.0 * inertia).tolist(), gamma_k=1.0,
                           gamma_d=1.0, mu0=0.0, nu0=0.0)
    else:
        gains = AJACGains(alpha=2.0, k_v=1.0, k_p=2.0, k=(5.0 * inertia).tolist(), l_k=1.0, l_d=1.0)
    controller = controller_class(model, gains, theta_k, theta_d)
    result = simulate(plant, controller, trajectory, duration + 0.2, dt=DT, q0=q0,
                      truth=Truth(theta_k, theta_d), log_every=0.01)
    return result


def _comfortable_configuration(loaded):
    from adaptive_tracking.model.robots import sample_configurations

    if loaded.spec.name == "space_robot_2link":
        return np.array(PAPER.q0)
    import pinocchio as pin

    candidates = sample_configurations(loaded.model, 40, seed=3, margin=0.25)

    data = loaded.model.createData()
    best, best_sigma = None, -1.0
    for q in candidates:
        J = pin.computeFrameJacobian(loaded.model, data, q, loaded.frame_id,
                                     pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3][loaded.task_rows]
        sigma = np.linalg.svd(J, compute_uv=False).min()
        if sigma > best_sigma:
            best, best_sigma = q, sigma
    return best


@pytest.mark.parametrize("name", sorted(robots.registered_robots()))
def test_exact_initial_estimates_track_with_near_zero_error_on_every_registered_robot(name):
    loaded = robots.load(name)
    q0 = _comfortable_configuration(loaded)
    for controller_class in (ABTTC, AJAC):
        result = _exact_estimate_run(loaded, q0, controller_class)
        assert not result.diverged, (name, controller_class.name, result.divergence_reason)
        # 3-5 cm moves tracked to integration accuracy: the feedforward Y_d(q, q', phi, phi')
        # theta_d and J_hat^+ with its rate are exact (no joint acceleration used).
        assert np.max(result.error) < 1e-7, (name, controller_class.name, np.max(result.error))
        assert np.ptp(result.x, axis=0).max() > 0.02


def test_exact_initial_estimates_track_on_a_random_chain_with_prismatic_joints(tmp_path):
    """x' = Y_k theta_k + J_0 q' with J_0 != 0 (prismatic joints on the support)."""
    from random_chains import TOOL_FRAME, write_random_chain

    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel

    for seed in range(20):
        path = write_random_chain(tmp_path, seed, joints=5, prismatic_probability=0.5)
        loaded = robots.load(path, frame=TOOL_FRAME, task="xyz")
        kinds = [loaded.model.joints[j].shortname() for j in range(1, loaded.model.njoints)]
        if any("P" in kind for kind in kinds):
            break
    model = PinocchioControlModel(loaded, samples=80)
    q0 = _comfortable_configuration(loaded)
    assert np.abs(model.known_jacobian(q0)).max() > 0.0
    for controller_class in (ABTTC, AJAC):
        result = _exact_estimate_run(loaded, q0, controller_class)
        assert not result.diverged, result.divergence_reason
        assert np.max(result.error) < 1e-7


# --------------------------------------------------------------------------- modes and logs


def test_sampled_mode_at_1khz_agrees_with_continuous_and_zero_order_hold_limits_the_rate(
        space_robot, analytic, paper_truth):
    _, plant = space_robot
    make = lambda: ABTTC(analytic, None, PAPER.theta_k_hat0, PAPER.theta_d_hat0)  # noqa: E731
    continuous = _run(plant, make(), 2.0, paper_truth, log_every=0.01)
    sampled = _run(plant, make(), 2.0, paper_truth, log_every=0.01, mode="sampled", rate=1000.0)
    assert sampled.t.shape == continuous.t.shape
    assert np.max(np.abs(sampled.error - continuous.error)) < 0.02 * continuous.error[0]
    slow = _run(plant, make(), 2.0, paper_truth, log_every=0.01, mode="sampled", rate=250.0)
    assert not slow.diverged and slow.error[-1] < 0.1 * slow.error[0]
    assert slow.meta["substeps"] == 4
    # Table 2's stiff joint loop (eigenvalues of M^-1 (eta I + beta J^T J) of 140-600 1/s along
    # the run) cannot be held for 10 ms: lambda T > 2 and the digital loop goes unstable.
    too_slow = _run(plant, make(), 2.0, None, log_every=0.01, mode="sampled", rate=100.0)
    assert too_slow.diverged and too_slow.diverged_at < 1.0


def test_divergence_stops_the_run_and_keeps_the_log(space_robot, analytic, tmp_path):
    _, plant = space_robot
    # eta = 1e5 on ~0.3 kg m^2 inertias: RK4 at 1 ms is far outside its stability region.
    controller = ABTTC(analytic, ABTTCGains(eta=1e5), PAPER.theta_k_hat0, PAPER.theta_d_hat0)
    result = _run(plant, controller, 2.0, None, log_every=0.001)
    assert result.diverged and result.diverged_at is not None and result.diverged_at < 2.0
    assert result.divergence_reason
    assert result.t.size > 0 and result.t[-1] <= result.diverged_at
    assert np.all(np.isfinite(result.q))
    metrics = compute_metrics(result, controller)
    assert metrics["diverged"] is True and metrics["diverged_at"] == result.diverged_at
    json.dumps(metrics, allow_nan=False)
    loaded = load_npz(result.save_npz(tmp_path / "diverged.npz"))
    assert loaded.diverged and loaded.t.size == result.t.size


def test_effort_limits_saturate_the_applied_torque(space_robot, analytic, paper_truth):
    loaded, _ = space_robot
    plant = PinocchioPlant.from_loaded(loaded, effort_limit=30.0)
    controller = ABTTC(analytic, None, PAPER.theta_k_hat0, PAPER.theta_d_hat0)
    result = _run(plant, controller, 0.5, paper_truth, log_every=0.01)
    assert np.max(result.max_abs_tau) == pytest.approx(30.0)
    assert np.max(np.abs(result.tau)) <= 30.0
    with pytest.raises(ParameterError, match="effort_limit has 2 entries"):
        PinocchioPlant.from_loaded(loaded, effort_limit=[1.0, 2.0])


def test_log_npz_has_the_agreed_keys_and_metrics_the_agreed_names(space_robot, analytic, paper_truth, tmp_path):
    _, plant = space_robot
    controller = AJAC(analytic, None, PAPER.theta_k_hat0, PAPER.theta_d_hat0)
    calls = []
    result = _run(plant, controller, 1.0, paper_truth, log_every=0.01,
                  observer=lambda t, q, x, x_d: calls.append((t, q.shape, x.shape, x_d.shape)),
                  meta={"robot": "space_robot_2link"})
    assert 29 <= len(calls) <= 32 and calls[0][1:] == ((3,), (2,), (2,))
    path = result.save_npz(tmp_path / "log.npz")
    with np.load(path) as data:
        for key, shape in {"t": (101,), "q": (101, 3), "dq": (101, 3), "x": (101, 2),
                           "dx": (101, 2), "x_d": (101, 2), "dx_d": (101, 2), "tau": (101, 3),
                           "theta_k_hat": (101, 3), "theta_d_hat": (101, 6),
                           "lyapunov": (101,)}.items():
            assert data[key].shape == shape, key
        meta = json.loads(str(data["meta"]))
    assert meta["robot"] == "space_robot_2link" and meta["controller"] == "ajac"
    assert meta["controller_config"]["gains"]["k"] == 8.0
    assert meta["dt"] == DT
    metrics = compute_metrics(result, controller)
    assert tuple(metrics) == METRIC_KEYS
    assert metrics["theorem1_bound"] is None and metrics["guaranteed_l2_gain"] is None
    json.dumps(metrics, allow_nan=False)


def test_bad_simulation_inputs_are_refused(space_robot, analytic):
    _, plant = space_robot
    controller = ABTTC(analytic, None, PAPER.theta_k_hat0, PAPER.theta_d_hat0)
    with pytest.raises(TrajectoryError, match="trajectory is 3-D but the task has 2 axes"):
        simulate(plant, controller, Circle(center=(0, 0, 0)), 1.0, q0=PAPER.q0)
    with pytest.raises(ParameterError, match="duration=-1.0 must be positive"):
        simulate(plant, controller, _circle(), -1.0, q0=PAPER.q0)
    with pytest.raises(ParameterError, match="q0 and dq0 must be finite 3-vectors"):
        simulate(plant, controller, _circle(), 1.0, q0=[0.0, 1.0])
    with pytest.raises(ParameterError, match="sampled mode needs the controller rate"):
        simulate(plant, controller, _circle(), 1.0, q0=PAPER.q0, mode="sampled")
    with pytest.raises(ParameterError, match="mode='rk45'"):
        simulate(plant, controller, _circle(), 1.0, q0=PAPER.q0, mode="rk45")
    with pytest.raises(ParameterError, match="disturbance gives shape"):
        simulate(plant, controller, _circle(), 1.0, q0=PAPER.q0, disturbance=lambda t: np.zeros(2))
