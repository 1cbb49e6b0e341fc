"""Unit tests of the controller layer: gains and eq. 47, J_hat inverses and their rates,
ABTTC/AJAC algebra on single evaluations, the URDF and analytic paths against each other,
trajectories and disturbances. Closed-loop proofs are in test_simulation.py.

Independent references: numpy's SVD pinv (never used by the library), central finite differences,
the paper's numbers, and H2's separately written formulas (PAPER_EXPERIMENT.disturbance_torque).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from adaptive_tracking.controllers import ABTTC, AJAC, Measurement, NullSpacePosture, Reference
from adaptive_tracking.references.disturbances import (
    ConstantDisturbance,
    PaperDisturbance,
    SinusoidalDisturbance,
)
from adaptive_tracking.exceptions import (
    GainError,
    ParameterError,
    SingularJacobianError,
    TrajectoryError,
)
from adaptive_tracking.controllers.gains import (
    ABTTCGains,
    AJACGains,
    gains_for_l2_gain,
    guaranteed_l2_gain,
)
from adaptive_tracking.controllers.inverse import DampedRightInverse, RightInverse
from adaptive_tracking.space_robot import (
    PAPER_EXPERIMENT,
    SpaceRobotAnalyticModel,
    fit_dynamic_parameters,
    paper_kinematic_parameters,
)
from adaptive_tracking.references.trajectories import Blend, Circle, FigureEight, MinimumJerk

RNG = np.random.default_rng(1234)


# --------------------------------------------------------------------------- gains


def test_abttc_defaults_are_table_2_and_resolve_to_model_sizes():
    gains = ABTTCGains()
    assert (gains.alpha, gains.beta, gains.eta) == (1.5, 15.0, 100.0)
    assert (gains.gamma_k, gains.gamma_d, gains.mu0, gains.nu0) == (2.0, 4.0, 1.0, 0.01)
    resolved = gains.resolve(SpaceRobotAnalyticModel())
    assert resolved.alpha.shape == (2,) and resolved.eta.shape == (3,)
    assert resolved.gamma_k.shape == (3,) and resolved.gamma_d.shape == (6,)
    assert np.all(resolved.nu0 == 0.01)


def test_ajac_defaults_are_the_papers_scalars_times_identity():
    resolved = AJACGains().resolve(SpaceRobotAnalyticModel())
    assert np.all(resolved.k_v == 2.0) and np.all(resolved.k_p == 10.0)
    assert np.all(resolved.k == 8.0) and resolved.k.shape == (3,)
    assert np.all(resolved.l_k == 0.2) and resolved.l_k.shape == (3,)
    assert np.all(resolved.l_d == 0.5) and resolved.l_d.shape == (6,)
    assert np.all(resolved.alpha == 0.01)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"alpha": -1.0}, "alpha=-1.0 must be positive"),
        ({"beta": 0.0}, "beta=0.0 must be positive"),
        ({"eta": float("nan")}, "eta=nan is not finite"),
        ({"gamma_k": float("inf")}, "gamma_k=inf is not finite"),
        ({"gamma_d": [1.0, -2.0]}, "gamma_d=[1.0, -2.0] must be positive"),
        ({"mu0": -0.1}, "mu0=-0.1 must be >= 0"),
        ({"eta": "fast"}, "eta='fast' is not a number"),
        ({"alpha": [[1.0, 0.0], [0.0, 1.0]]}, "give a scalar or the diagonal"),
    ],
)
def test_bad_abttc_gains_are_refused_naming_the_gain(kwargs, fragment):
    with pytest.raises(GainError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        ABTTCGains(**kwargs)


def test_bad_ajac_gains_are_refused():
    with pytest.raises(GainError, match="k_p=0 must be positive"):
        AJACGains(k_p=0)
    with pytest.raises(GainError, match="l_d"):
        AJACGains(l_d=-1)


def test_diagonal_gain_of_the_wrong_size_names_gain_and_needed_size():
    with pytest.raises(GainError, match=r"gain eta has 2 entries .* needs 3 \(one per joint\)"):
        ABTTCGains(eta=[1.0, 2.0]).resolve(SpaceRobotAnalyticModel())
    with pytest.raises(GainError, match=r"gain l_k has 2 entries .* needs 3 \(one per kinematic"):
        AJACGains(l_k=[0.2, 0.2]).resolve(SpaceRobotAnalyticModel())
    resolved = ABTTCGains(eta=[10.0, 20.0, 30.0], beta=[1.0, 2.0]).resolve(SpaceRobotAnalyticModel())
    assert resolved.eta.tolist() == [10.0, 20.0, 30.0] and resolved.beta.tolist() == [1.0, 2.0]


def test_guaranteed_l2_gain_of_table_2_is_not_the_papers_claim():
    # READING.md: rho = 1, eta = 100 guarantees only 1/(2 sqrt(99)) = 0.050, not 0.01.
    gamma = guaranteed_l2_gain(ABTTCGains(), rho=1.0)
    assert gamma == pytest.approx(1.0 / (2.0 * math.sqrt(99.0)), rel=1e-12)
    assert gamma == pytest.approx(0.0503, abs=1e-4)
    # eq. 47 fails when alpha < rho1^2 or eta <= rho3^2
    assert guaranteed_l2_gain(ABTTCGains(alpha=0.5), rho=1.0) is None
    assert guaranteed_l2_gain(ABTTCGains(eta=1.0), rho=1.0) is None
    # diagonal gains: the smallest entry rules
    assert guaranteed_l2_gain(ABTTCGains(eta=[100.0, 5.0, 300.0]), rho=1.0) == pytest.approx(
        1.0 / (2.0 * math.sqrt(4.0))
    )


def test_gains_for_l2_gain_meet_eq_47():
    gains = gains_for_l2_gain(0.01, rho=1.0)
    assert gains.eta == pytest.approx(1.0 + 1.0 / (4.0 * 0.01**2), rel=1e-9)  # 2501
    assert guaranteed_l2_gain(gains, rho=1.0) <= 0.01
    # rho > current alpha, beta raises them too; unrelated gains are kept
    gains = gains_for_l2_gain(0.05, rho=(2.0, 5.0, 1.0))
    assert gains.alpha == 4.0 and gains.beta == 25.0 and gains.gamma_d == 4.0
    assert guaranteed_l2_gain(gains, rho=(2.0, 5.0, 1.0)) <= 0.05
    with pytest.raises(GainError, match="gamma"):
        gains_for_l2_gain(0.0)


# --------------------------------------------------------------------------- inverses


def _random_jacobian(m, n, rng):
    return rng.standard_normal((m, n))


@pytest.mark.parametrize("m, n", [(2, 3), (3, 7), (1, 4), (3, 3), (2, 2)])
def test_right_inverse_is_a_right_inverse_and_the_minimum_norm_one(m, n):
    rng = np.random.default_rng(m * 10 + n)
    J = _random_jacobian(m, n, rng)
    factorization = RightInverse().factor(J)
    J_plus = factorization.matrix()
    assert np.allclose(J @ J_plus, np.eye(m), atol=1e-12)
    assert np.allclose(J_plus, np.linalg.pinv(J), atol=1e-10)  # full row rank: pinv = right inverse
    w = rng.standard_normal(m)
    assert np.allclose(factorization.apply(w), np.linalg.pinv(J) @ w, atol=1e-10)


def _curve(m, n, seed):
    """J(t), J'(t), w(t), w'(t) along a smooth random curve."""
    rng = np.random.default_rng(seed)
    J0, J1, J2 = (rng.standard_normal((m, n)) for _ in range(3))
    w0, w1, w2 = (rng.standard_normal(m) for _ in range(3))

    def at(t):
        return (J0 + t * J1 + np.sin(t) * J2, J1 + np.cos(t) * J2,
                w0 + np.sin(2 * t) * w1 + t * t * w2, 2 * np.cos(2 * t) * w1 + 2 * t * w2)

    return at


@pytest.mark.parametrize("m, n", [(2, 3), (3, 7), (3, 3)])
def test_right_inverse_rate_matches_finite_differences(m, n):
    at = _curve(m, n, seed=7 * m + n)
    inverse = RightInverse()
    t, h = 0.3, 1e-6
    J, Jdot, w, wdot = at(t)
    _, rate = inverse.factor(J, Jdot).apply_with_rate(w, wdot)
    plus = inverse.factor(at(t + h)[0]).apply(at(t + h)[2])
    minus = inverse.factor(at(t - h)[0]).apply(at(t - h)[2])
    numeric = (plus - minus) / (2 * h)
    assert np.allclose(rate, numeric, rtol=1e-6, atol=1e-7)


def test_nullspace_term_leaves_task_unchanged_and_its_rate_matches_finite_differences():
    at = _curve(3, 7, seed=3)
    rng = np.random.default_rng(5)
    p0, p1 = rng.standard_normal(7), rng.standard_normal(7)
    inverse = RightInverse()
    t, h = 0.2, 1e-6

    def projected(tt):
        J = at(tt)[0]
        p = p0 + np.sin(tt) * p1
        return inverse.factor(J).apply(J @ p), p

    J, Jdot, _, _ = at(t)
    term, rate = inverse.factor(J, Jdot).nullspace_with_rate(p0 + np.sin(t) * p1, np.cos(t) * p1)
    assert np.allclose(J @ term, 0.0, atol=1e-12)
    numeric = []
    for tt in (t + h, t - h):
        back, p = projected(tt)
        numeric.append(p - back)
    assert np.allclose(rate, (numeric[0] - numeric[1]) / (2 * h), rtol=1e-6, atol=1e-7)


def test_damped_inverse_is_the_right_inverse_away_from_singularities():
    J = np.array([[1.0, 0.2, 0.0], [0.0, 1.0, 0.5]])
    damped = DampedRightInverse(w0=0.05, lambda_max=0.1).factor(J, np.zeros_like(J))
    assert damped.damping == 0.0
    assert np.allclose(damped.matrix(), RightInverse().factor(J).matrix(), atol=1e-14)


def test_damped_inverse_near_and_at_a_singularity():
    inverse = DampedRightInverse(w0=0.2, lambda_max=0.1)
    singular = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])  # rank 1
    with pytest.raises(SingularJacobianError):
        RightInverse().factor(singular)
    factorization = inverse.factor(singular, np.zeros_like(singular))
    assert factorization.damping == pytest.approx(0.1**2)  # full damping at d = 0
    w = np.array([1.0, 1.0])
    expected = singular.T @ np.linalg.solve(singular @ singular.T + 0.01 * np.eye(2), w)
    assert np.allclose(factorization.apply(w), expected, atol=1e-12)


def test_damped_inverse_rate_matches_finite_differences_inside_the_damped_zone():
    # A curve that passes close to a singularity, so lambda changes along it.
    def at(t):
        J = np.array([[1.0, 0.5 * t, 0.1], [0.5, 0.25 * t + 0.05 * t * t, 0.05 + 0.02 * t]])
        Jdot = np.array([[0.0, 0.5, 0.0], [0.0, 0.25 + 0.1 * t, 0.02]])
        w = np.array([np.cos(t), np.sin(3 * t)])
        wdot = np.array([-np.sin(t), 3 * np.cos(3 * t)])
        return J, Jdot, w, wdot

    inverse = DampedRightInverse(w0=0.3, lambda_max=0.2)
    t, h = 0.4, 1e-6
    J, Jdot, w, wdot = at(t)
    factorization = inverse.factor(J, Jdot)
    assert factorization.damping > 0.0 and factorization.damping_rate != 0.0
    _, rate = factorization.apply_with_rate(w, wdot)
    plus = inverse.factor(at(t + h)[0]).apply(at(t + h)[2])
    minus = inverse.factor(at(t - h)[0]).apply(at(t - h)[2])
    assert np.allclose(rate, (plus - minus) / (2 * h), rtol=1e-6, atol=1e-7)


# --------------------------------------------------------------------------- controllers


@pytest.fixture(scope="module")
def analytic():
    return SpaceRobotAnalyticModel()


def _random_instant(model, rng):
    q = rng.uniform(-np.pi, np.pi, model.n)
    dq = rng.standard_normal(model.n)
    x = model.forward_kinematics(q, paper_kinematic_parameters())
    dx = model.kinematic_regressor(q, dq) @ paper_kinematic_parameters()
    reference = Reference(x + 0.1 * rng.standard_normal(2), rng.standard_normal(2),
                          rng.standard_normal(2))
    return Measurement(q, dq, x, dx), reference


def test_abttc_virtual_control_satisfies_its_defining_identities(analytic):
    controller = ABTTC(analytic, ABTTCGains(), PAPER_EXPERIMENT.theta_k_hat0, PAPER_EXPERIMENT.theta_d_hat0)
    state = controller.initial_state()
    for _ in range(5):
        measurement, reference = _random_instant(analytic, RNG)
        signals = controller.signals(measurement, reference, state)
        J_hat = analytic.jacobian(measurement.q, state[:3])
        # eq. 16: J_hat phi = x_d' - alpha z1 ; Remark 1: J_hat z2 = s_hat
        assert np.allclose(J_hat @ signals["phi"], reference.dx - 1.5 * signals["z1"], atol=1e-12)
        assert np.allclose(J_hat @ signals["z2"], signals["s_hat"], atol=1e-12)
        # eq. 12: s - s_hat = Y_k theta_k~
        Y_k = analytic.kinematic_regressor(measurement.q, measurement.dq)
        assert np.allclose(signals["s"] - signals["s_hat"],
                           Y_k @ (paper_kinematic_parameters() - state[:3]), atol=1e-12)


def test_abttc_output_is_pure_and_matches_the_equations_written_out(analytic):
    gains = ABTTCGains(alpha=[1.0, 2.0], beta=[3.0, 4.0], eta=[5.0, 6.0, 7.0])
    controller = ABTTC(analytic, gains, PAPER_EXPERIMENT.theta_k_hat0, PAPER_EXPERIMENT.theta_d_hat0)
    state = controller.initial_state() * (1.0 + 0.1 * RNG.standard_normal(controller.state_size))
    before = state.copy()
    measurement, reference = _random_instant(analytic, RNG)
    tau, rate = controller.output(0.0, measurement, reference, state)
    assert np.array_equal(state, before)
    # eqs. 7-30 written out with numpy's pinv and finite differences for phi' (no shared code)
    q, dq, x, dx = measurement.q, measurement.dq, measurement.x, measurement.dx
    alpha, beta, eta = np.array([1.0, 2.0]), np.array([3.0, 4.0]), np.array([5.0, 6.0, 7.0])
    th_k, mu, th_d, nu = state[:3], state[3:6], state[6:12], state[12:]
    z1 = x - reference.x
    s = dx - reference.dx + alpha * z1
    Y_k = analytic.kinematic_regressor(q, dq)
    dth_k = 2.0 * Y_k.T @ (z1 + 2 * beta * s) - mu * th_k

    def phi_at(h):  # phi along q + h q', theta_k + h theta_k', with w + h w'
        J = analytic.jacobian(q + h * dq, th_k + h * dth_k)
        w = reference.dx - alpha * z1 + h * (reference.ddx - alpha * (dx - reference.dx))
        return np.linalg.pinv(J) @ w

    phi = phi_at(0.0)
    dphi = (phi_at(1e-6) - phi_at(-1e-6)) / 2e-6
    J = analytic.jacobian(q, th_k)
    s_hat = J @ dq - reference.dx + alpha * z1
    z2 = dq - phi
    Y_d = analytic.dynamic_regressor(q, dq, phi, dphi)
    expected_tau = -J.T @ z1 - J.T @ (beta * s_hat) - eta * z2 + Y_d @ th_d
    assert np.allclose(tau, expected_tau, rtol=1e-6, atol=1e-6)
    assert np.allclose(rate[:3], dth_k, atol=1e-12)
    assert np.allclose(rate[3:6], -mu / 2.0, atol=1e-15)
    assert np.allclose(rate[6:12], -4.0 * Y_d.T @ z2 - nu * th_d, rtol=1e-6, atol=1e-6)
    assert np.allclose(rate[12:], -nu / 4.0, atol=1e-15)


def test_ajac_output_matches_the_law_written_out(analytic):
    controller = AJAC(analytic, AJACGains(), PAPER_EXPERIMENT.theta_k_hat0, PAPER_EXPERIMENT.theta_d_hat0)
    state = controller.initial_state()
    measurement, reference = _random_instant(analytic, RNG)
    tau, rate = controller.output(0.0, measurement, reference, state)
    q, dq, x, dx = measurement.q, measurement.dq, measurement.x, measurement.dx
    th_k, th_d = state[:3], state[3:]
    e, de = x - reference.x, dx - reference.dx
    feedback = 2.0 * de + 10.0 * e
    Y_k = analytic.kinematic_regressor(q, dq)
    dth_k = 0.2 * Y_k.T @ feedback

    def qr_at(h):
        J = analytic.jacobian(q + h * dq, th_k + h * dth_k)
        xr = reference.dx - 0.01 * e + h * (reference.ddx - 0.01 * de)
        return np.linalg.pinv(J) @ xr

    qr = qr_at(0.0)
    qr_dd = (qr_at(1e-6) - qr_at(-1e-6)) / 2e-6
    s = dq - qr
    Y_d = analytic.dynamic_regressor(q, dq, qr, qr_dd)
    J = analytic.jacobian(q, th_k)
    assert np.allclose(tau, -J.T @ feedback - 8.0 * s + Y_d @ th_d, rtol=1e-6, atol=1e-6)
    assert np.allclose(rate[:3], dth_k, atol=1e-12)
    assert np.allclose(rate[3:], -0.5 * Y_d.T @ s, rtol=1e-6, atol=1e-6)


def test_initial_estimates_of_the_wrong_size_are_refused(analytic):
    with pytest.raises(ParameterError, match="theta_k0 has 2 entries, the model has 3"):
        ABTTC(analytic, None, [1.0, 2.0], PAPER_EXPERIMENT.theta_d_hat0)
    with pytest.raises(ParameterError, match="theta_d0"):
        AJAC(analytic, None, PAPER_EXPERIMENT.theta_k_hat0, [1.0, float("nan"), 0, 0, 0, 0])
    with pytest.raises(ParameterError, match="q_rest has 2 entries"):
        ABTTC(analytic, None, PAPER_EXPERIMENT.theta_k_hat0, PAPER_EXPERIMENT.theta_d_hat0,
              posture=NullSpacePosture(q_rest=[0.0, 0.0]))


def test_posture_term_keeps_the_task_identity(analytic):
    posture = NullSpacePosture(q_rest=[0.3, 1.0, -1.0], k0=2.0)
    controller = ABTTC(analytic, None, PAPER_EXPERIMENT.theta_k_hat0, PAPER_EXPERIMENT.theta_d_hat0,
                       posture=posture)
    plain = ABTTC(analytic, None, PAPER_EXPERIMENT.theta_k_hat0, PAPER_EXPERIMENT.theta_d_hat0)
    state = controller.initial_state()
    measurement, reference = _random_instant(analytic, RNG)
    with_posture = controller.signals(measurement, reference, state)
    without = plain.signals(measurement, reference, state)
    J = analytic.jacobian(measurement.q, state[:3])
    assert np.allclose(J @ with_posture["phi"], J @ without["phi"], atol=1e-12)
    assert not np.allclose(with_posture["phi"], without["phi"])
    tau_posture, _ = controller.output(0.0, measurement, reference, state)
    tau_plain, _ = plain.output(0.0, measurement, reference, state)
    assert not np.allclose(tau_posture, tau_plain)


@pytest.fixture(scope="module")
def space_robot_urdf_model():
    from adaptive_tracking.model import robots
    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel

    loaded = robots.load("space_robot_2link")
    return loaded, PinocchioControlModel(loaded)


@pytest.mark.parametrize("controller_class", [ABTTC, AJAC])
def test_urdf_and_analytic_paths_give_the_same_torque(controller_class, space_robot_urdf_model, analytic):
    """Corresponding parameters (theta_k: the same (V0, V1, V2); theta_d: URDF base parameters
    of a physically different arm mapped to the paper's by fit_dynamic_parameters) give the
    same torque and the same theta_k_hat' on random states."""
    loaded, urdf_model = space_robot_urdf_model
    true_urdf = urdf_model.true_dynamic_parameters(loaded.model)
    names = urdf_model.dynamic_parameter_names
    rng = np.random.default_rng(42)
    # Perturb every parameter the paper's parameterization can also express (the link centres
    # of mass stay on the link axes: mc_y = 0, as in the paper's model).
    theta_d_urdf = true_urdf * (1.0 + 0.3 * rng.uniform(-1.0, 1.0, true_urdf.size))
    theta_d_urdf[[i for i, name in enumerate(names) if name.endswith("mc_y")]] = 0.0
    theta_d_paper, residual = fit_dynamic_parameters(urdf_model, theta_d_urdf, analytic)
    assert residual < 1e-10
    theta_k = np.array([0.6, 1.1, 1.2])
    urdf_controller = controller_class(urdf_model, None, theta_k, theta_d_urdf)
    paper_controller = controller_class(analytic, None, theta_k, theta_d_paper)
    urdf_state, paper_state = urdf_controller.initial_state(), paper_controller.initial_state()
    for _ in range(5):
        measurement, reference = _random_instant(analytic, rng)
        tau_u, rate_u = urdf_controller.output(0.0, measurement, reference, urdf_state)
        tau_p, rate_p = paper_controller.output(0.0, measurement, reference, paper_state)
        assert np.allclose(tau_u, tau_p, rtol=1e-9, atol=1e-9)
        assert np.allclose(rate_u[:3], rate_p[:3], rtol=1e-9, atol=1e-9)


# --------------------------------------------------------------------------- trajectories


def _check_derivatives(trajectory, times, h=1e-5):
    for t in times:
        reference = trajectory.sample(t)
        plus, minus = trajectory.sample(t + h), trajectory.sample(t - h)
        assert np.allclose(reference.dx, (plus.x - minus.x) / (2 * h), atol=1e-7)
        assert np.allclose(reference.ddx, (plus.dx - minus.dx) / (2 * h), atol=1e-6)


def test_paper_circle_is_eq_54():
    circle = Circle(center=(0.0, 0.0), radius=1.8, omega=1.0)
    for t in (0.0, 0.7, 3.0):
        assert np.allclose(circle.sample(t).x, 1.8 * np.array([np.cos(t), np.sin(t)]), atol=1e-15)
        assert np.allclose(circle.sample(t).x, PAPER_EXPERIMENT.desired_position(t), atol=1e-15)
    _check_derivatives(circle, (0.0, 0.4, 2.5))


def test_trajectory_derivatives_match_finite_differences():
    basis = ([1.0, 0.0, 1.0], [0.0, 1.0, 0.0])
    _check_derivatives(Circle(center=(0.4, 0.0, 0.5), radius=0.1, omega=-2.0, phase=0.3,
                              basis=basis), (0.0, 0.3, 1.7))
    _check_derivatives(FigureEight(center=(0.3, 0.1, 0.4), width=0.1, height=0.06, omega=1.5),
                       (0.0, 0.5, 2.2))
    ptp = MinimumJerk(start=(0.0, 0.0, 0.0), goal=(0.1, -0.2, 0.05), duration=2.0, t0=0.5)
    _check_derivatives(ptp, (0.6, 1.0, 2.3))
    assert np.allclose(ptp.sample(0.0).x, 0.0) and np.allclose(ptp.sample(9.0).x, [0.1, -0.2, 0.05])
    assert np.allclose(ptp.sample(2.5).dx, 0.0) and np.allclose(ptp.sample(0.5).ddx, 0.0)
    blend = Blend(Circle(center=(0.0, 0.0), radius=1.8), start=(1.3, -0.1), blend_time=1.0)
    _check_derivatives(blend, (0.2, 0.5, 0.9, 1.5))
    start = blend.sample(0.0)
    assert np.allclose(start.x, [1.3, -0.1]) and np.allclose(start.dx, 0.0)
    assert np.allclose(blend.sample(1.2).x, Circle(radius=1.8).sample(1.2).x)


@pytest.mark.parametrize(
    "build, fragment",
    [
        (lambda: Circle(radius=-1.0), "radius=-1.0 must be positive"),
        (lambda: Circle(center=(0.0, float("nan"))), "center=.* is not finite"),
        (lambda: Circle(omega=0.0), "omega=0"),
        (lambda: Circle(center=(0.0,)), "at least a 2-D task"),
        (lambda: Circle(center=(0, 0, 0), basis=([1, 0, 0], [1, 1, 0])), "not orthogonal"),
        (lambda: FigureEight(width=0.0), "width=0.0 must be positive"),
        (lambda: MinimumJerk((0, 0), (1, 1, 1), 1.0), "goal=.* has 3 entries, expected 2"),
        (lambda: MinimumJerk((0, 0), (1, 1), float("inf")), "duration=inf"),
        (lambda: Blend(Circle(), start=(0.0, 0.0), blend_time=-2), "blend_time=-2"),
    ],
)
def test_bad_trajectories_are_refused_with_clear_messages(build, fragment):
    with pytest.raises(TrajectoryError, match=fragment):
        build()


# --------------------------------------------------------------------------- disturbances


def test_paper_disturbance_is_eq_57():
    disturbance = PaperDisturbance()
    for t in (0.0, 0.013, 1.0, 7.3):
        assert np.allclose(disturbance(t), PAPER_EXPERIMENT.disturbance_torque(t), atol=1e-12)
    assert np.allclose(disturbance(0.0), [20 + 5 + 5, 15 + 0 + 5, 15 + 0 + 5])


def test_constant_and_sinusoidal_disturbances():
    assert np.allclose(ConstantDisturbance(2.0, n=3)(5.0), [2.0, 2.0, 2.0])
    sine = SinusoidalDisturbance(amplitude=[1.0, 2.0], omega=3.0, offset=0.5)
    assert np.allclose(sine(0.2), 0.5 + np.array([1.0, 2.0]) * np.sin(0.6))
    with pytest.raises(ParameterError, match="omega has 3 entries, expected 2"):
        SinusoidalDisturbance(amplitude=[1.0, 2.0], omega=[1.0, 2.0, 3.0])
