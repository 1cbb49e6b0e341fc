"""Tests of the paper's space robot: Table 1 -> eq. 56, the equivalent fixed-base arm against
the physical floating robot, the analytic oracle against Pinocchio and against the URDF-generic
model, and the parameter maps between the two parameterizations."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from adaptive_tracking.model import robots
from adaptive_tracking.exceptions import ParameterError, RobotLoadError
from adaptive_tracking.space_robot import (
    PAPER_EXPERIMENT,
    TABLE1,
    SpaceRobotAnalyticModel,
    SpaceRobotTable,
    base_position,
    equivalent_arm_parameters,
    fit_dynamic_parameters,
    fit_kinematic_parameters,
    fit_paper_initial_estimates,
    floating_configuration,
    floating_robot_models,
    paper_dynamic_parameters,
    paper_kinematic_parameters,
)

ANALYTIC = SpaceRobotAnalyticModel()
THETA_K = paper_kinematic_parameters(TABLE1)
THETA_D = paper_dynamic_parameters(TABLE1)


@pytest.fixture(scope="module")
def equivalent():
    loaded = robots.load("space_robot_2link")
    return loaded, loaded.model.createData()


@pytest.fixture(scope="module")
def floating():
    model, visual = floating_robot_models()
    return model, model.createData(), visual


@pytest.fixture(scope="module")
def generic(equivalent):
    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel

    return PinocchioControlModel(equivalent[0])


def random_states(count: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = rng.uniform(-np.pi, np.pi, 3)
        dq, v, a = rng.standard_normal((3, 3))
        yield q, dq, v, a


def symmetric(upper: np.ndarray) -> np.ndarray:
    return np.triu(upper) + np.triu(upper, 1).T


# ---------------------------------------------------------------------- Table 1 -> eq. 56


def test_table1_gives_the_printed_parameters_of_eq56():
    # eq. 56 prints 0.4225 for theta_k1: a typo for m0 b0 / M = 0.4255 (READING.md)
    np.testing.assert_array_equal(np.round(THETA_K, 4), [0.4255, 0.8936, 0.9681])
    np.testing.assert_array_equal(
        np.round(THETA_D, 4), [2.1277, 1.3404, 0.6383, 12.9096, 4.7532, 0.9521]
    )
    assert TABLE1.total_mass == 47.0


def test_parameters_follow_the_table_not_constants():
    heavier = SpaceRobotTable(m0=80.0)
    assert paper_kinematic_parameters(heavier)[0] == pytest.approx(80 * 0.5 / 87)
    assert not np.allclose(paper_dynamic_parameters(heavier), THETA_D)
    with pytest.raises(ValueError, match="m1"):
        SpaceRobotTable(m1=-1.0)


def test_equivalent_urdf_carries_the_equivalent_arm_numbers(equivalent):
    model = equivalent[0].model
    arm = equivalent_arm_parameters(TABLE1)
    joint1, joint2 = model.getJointId("joint1"), model.getJointId("joint2")
    assert model.jointPlacements[joint1].translation == pytest.approx([arm.V0, 0, 0], abs=1e-15)
    assert model.jointPlacements[joint2].translation == pytest.approx([arm.V1, 0, 0], abs=1e-15)
    frame = model.frames[equivalent[0].frame_id]
    assert frame.name == "end_effector"
    assert frame.placement.translation == pytest.approx([arm.V2, 0, 0], abs=1e-15)
    link1, link2 = model.inertias[joint1], model.inertias[joint2]
    assert link1.mass == pytest.approx(arm.mass1, rel=1e-15)
    assert link2.mass == pytest.approx(arm.mass2, rel=1e-15)
    assert link1.lever == pytest.approx([arm.com1, 0, 0], abs=1e-15)
    assert link2.lever == pytest.approx([arm.com2, 0, 0], abs=1e-15)
    assert link1.inertia[2, 2] == pytest.approx(TABLE1.I1)
    assert model.inertias[model.getJointId("base_attitude")].inertia[2, 2] == pytest.approx(
        TABLE1.I0
    )
    assert np.all(model.gravity.linear == 0)


# ---------------------------------------------------------------------- floating vs equivalent


def test_floating_reduced_inertia_and_end_effector_equal_the_equivalent_arm(equivalent, floating):
    loaded, data = equivalent
    fmodel, fdata, _ = floating
    ee = fmodel.getFrameId("end_effector")
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 3)
        q_floating = floating_configuration(q)
        H_floating = symmetric(pin.crba(fmodel, fdata, q_floating))
        # zero linear momentum: H_tt v_t + H_tr q' = 0 eliminates the base translation
        H_tt, H_tr, H_rr = H_floating[:2, :2], H_floating[:2, 2:], H_floating[2:, 2:]
        reduced = H_rr - H_tr.T @ np.linalg.solve(H_tt, H_tr)
        H_equivalent = symmetric(pin.crba(loaded.model, data, q))
        np.testing.assert_allclose(reduced, H_equivalent, rtol=0, atol=1e-10)

        pin.framesForwardKinematics(fmodel, fdata, q_floating)
        pin.framesForwardKinematics(loaded.model, data, q)
        np.testing.assert_allclose(
            fdata.oMf[ee].translation, data.oMf[loaded.frame_id].translation, atol=1e-10
        )
        assert fdata.oMf[ee].translation[2] == 0.0


def test_reduced_inertia_matches_the_paper_formula(floating):
    fmodel, fdata, _ = floating
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 3)
        H = symmetric(pin.crba(fmodel, fdata, floating_configuration(q)))
        reduced = H[2:, 2:] - H[:2, 2:].T @ np.linalg.solve(H[:2, :2], H[:2, 2:])
        np.testing.assert_allclose(ANALYTIC.mass_matrix(q, THETA_D), reduced, atol=1e-10)


def test_floating_configuration_keeps_the_centre_of_mass_at_the_origin(floating):
    fmodel, fdata, _ = floating
    qs = np.random.default_rng(3).uniform(-np.pi, np.pi, (25, 3))
    batch = floating_configuration(qs)
    assert batch.shape == (25, fmodel.nq)
    for q, q_floating in zip(qs, batch):
        np.testing.assert_allclose(floating_configuration(q), q_floating, rtol=0, atol=1e-15)
        assert np.hypot(q_floating[2], q_floating[3]) == pytest.approx(1.0)
        assert np.arctan2(q_floating[3], q_floating[2]) == pytest.approx(
            np.arctan2(np.sin(q[0]), np.cos(q[0]))
        )
        np.testing.assert_allclose(pin.centerOfMass(fmodel, fdata, q_floating), 0, atol=1e-14)
    assert base_position(qs).shape == (25, 2)


def test_floating_configuration_has_zero_momentum_along_a_trajectory(floating):
    fmodel, fdata, _ = floating
    dt = 1e-5

    def q_of(t):
        return np.array([0.3 * np.sin(t), np.pi / 3 + 0.8 * np.sin(2 * t), -2 * np.pi / 3 + t])

    for t in np.linspace(0.0, 3.0, 7):
        before, after = floating_configuration(q_of(t - dt)), floating_configuration(q_of(t + dt))
        v = pin.difference(fmodel, before, after) / (2 * dt)
        q_mid = floating_configuration(q_of(t))
        momentum = pin.computeCentroidalMomentum(fmodel, fdata, q_mid, v)
        assert np.abs(v).max() > 0.5  # the base really moves
        assert np.abs(momentum.linear).max() < 1e-8
        # the eliminated base velocity of the Schur complement is the one that happens
        H = symmetric(pin.crba(fmodel, fdata, q_mid))
        dq = (q_of(t + dt) - q_of(t - dt)) / (2 * dt)
        np.testing.assert_allclose(v[:2], -np.linalg.solve(H[:2, :2], H[:2, 2:] @ dq), atol=1e-8)


def test_floating_models_are_planar_rooted_with_visuals(floating):
    fmodel, _, visual = floating
    assert (fmodel.nq, fmodel.nv) == (6, 5)
    assert fmodel.joints[1].shortname() == "JointModelPlanar"
    assert [fmodel.names[i] for i in range(2, 4)] == ["joint1", "joint2"]
    assert sum(fmodel.inertias[i].mass for i in range(1, 4)) == pytest.approx(47.0)
    assert visual.ngeoms >= 3
    with pytest.raises(RobotLoadError, match="not found"):
        floating_robot_models("/nonexistent/robot.urdf")


# ---------------------------------------------------------------------- analytic vs Pinocchio


def test_analytic_model_satisfies_the_control_model_protocol():
    from adaptive_tracking.model.control_model import ControlModel

    assert isinstance(ANALYTIC, ControlModel)
    q, dq, v, a = next(random_states(1, seed=9))
    assert ANALYTIC.dynamic_regressor(q, dq, v, a).shape == (3, 6)
    assert ANALYTIC.kinematic_regressor(q, dq).shape == (2, 3)
    assert ANALYTIC.jacobian(q, THETA_K).shape == (2, 3)
    assert ANALYTIC.jacobian_rate(q, dq, THETA_K, v).shape == (2, 3)
    assert ANALYTIC.known_jacobian(q).shape == (2, 3)
    np.testing.assert_array_equal(ANALYTIC.true_dynamic_parameters(), THETA_D)
    np.testing.assert_array_equal(ANALYTIC.true_kinematic_parameters(), THETA_K)


def test_analytic_dynamics_match_crba_and_coriolis(equivalent):
    loaded, data = equivalent
    for q, dq, v, a in random_states(20, seed=4):
        M = symmetric(pin.crba(loaded.model, data, q))
        C = pin.computeCoriolisMatrix(loaded.model, data, q, dq)
        np.testing.assert_allclose(ANALYTIC.mass_matrix(q, THETA_D), M, atol=1e-12)
        np.testing.assert_allclose(ANALYTIC.coriolis_matrix(q, dq, THETA_D), C, atol=1e-12)
        np.testing.assert_allclose(
            ANALYTIC.dynamic_regressor(q, dq, v, a) @ THETA_D, M @ a + C @ v, atol=1e-12
        )
        # with v = q' the regressor is the inverse dynamics
        np.testing.assert_allclose(
            ANALYTIC.dynamic_regressor(q, dq, dq, a) @ THETA_D,
            pin.rnea(loaded.model, data, q, dq, a),
            atol=1e-12,
        )


def test_analytic_kinematics_match_frame_jacobian(equivalent):
    loaded, data = equivalent
    frame, rows, world = loaded.frame_id, loaded.task_rows, pin.LOCAL_WORLD_ALIGNED
    for q, dq, _, _ in random_states(20, seed=5):
        pin.computeJointJacobians(loaded.model, data, q)
        pin.framesForwardKinematics(loaded.model, data, q)
        J = pin.getFrameJacobian(loaded.model, data, frame, world)[rows]
        np.testing.assert_allclose(ANALYTIC.jacobian(q, THETA_K), J, atol=1e-14)
        np.testing.assert_allclose(
            ANALYTIC.forward_kinematics(q, THETA_K), data.oMf[frame].translation[rows], atol=1e-14
        )
        np.testing.assert_allclose(
            ANALYTIC.kinematic_regressor(q, dq) @ THETA_K, J @ dq, atol=1e-14
        )
        pin.computeJointJacobiansTimeVariation(loaded.model, data, q, dq)
        dJ = pin.getFrameJacobianTimeVariation(loaded.model, data, frame, world)[rows]
        np.testing.assert_allclose(
            ANALYTIC.jacobian_rate(q, dq, THETA_K, np.zeros(3)), dJ, atol=1e-13
        )
        assert not ANALYTIC.known_jacobian(q).any()


def test_analytic_coriolis_makes_mass_rate_minus_2c_skew():
    h = 1e-6
    for q, dq, _, _ in random_states(20, seed=6):
        M_rate = (
            ANALYTIC.mass_matrix(q + h * dq, THETA_D) - ANALYTIC.mass_matrix(q - h * dq, THETA_D)
        ) / (2 * h)
        C = np.column_stack(
            [ANALYTIC.dynamic_regressor(q, dq, e, np.zeros(3)) @ THETA_D for e in np.eye(3)]
        )
        np.testing.assert_allclose(C, ANALYTIC.coriolis_matrix(q, dq, THETA_D), atol=1e-14)
        N = M_rate - 2 * C
        np.testing.assert_allclose(N + N.T, 0, atol=1e-8)
        assert np.abs(N).max() > 1e-3


def test_analytic_jacobian_and_rate_match_finite_differences():
    h = 1e-6
    rng = np.random.default_rng(7)
    for q, dq, _, _ in random_states(20, seed=7):
        theta, dtheta = THETA_K + 0.3 * rng.standard_normal(3), rng.standard_normal(3)
        J_fd = np.column_stack(
            [
                (ANALYTIC.forward_kinematics(q + h * e, theta)
                 - ANALYTIC.forward_kinematics(q - h * e, theta)) / (2 * h)
                for e in np.eye(3)
            ]
        )
        np.testing.assert_allclose(ANALYTIC.jacobian(q, theta), J_fd, atol=1e-9)
        dJ_fd = (
            ANALYTIC.jacobian(q + h * dq, theta + h * dtheta)
            - ANALYTIC.jacobian(q - h * dq, theta - h * dtheta)
        ) / (2 * h)
        np.testing.assert_allclose(ANALYTIC.jacobian_rate(q, dq, theta, dtheta), dJ_fd, atol=1e-8)
        np.testing.assert_allclose(
            ANALYTIC.kinematic_regressor(q, dq) @ theta, ANALYTIC.jacobian(q, theta) @ dq,
            atol=1e-14,
        )


def test_analytic_jacobian_and_rate_in_one_pass_matches_the_separate_calls():
    from adaptive_tracking.controllers.base import jacobian_and_rate_of

    h = 1e-6
    rng = np.random.default_rng(11)
    for q, dq, _, _ in random_states(20, seed=11):
        theta, dtheta = THETA_K + 0.3 * rng.standard_normal(3), rng.standard_normal(3)
        J, rate = ANALYTIC.jacobian_and_rate(q, dq, theta, dtheta)
        assert J.shape == rate.shape == (2, 3)
        # the same float operations as the separate methods: equal to the last bit
        np.testing.assert_array_equal(J, ANALYTIC.jacobian(q, theta))
        np.testing.assert_array_equal(rate, ANALYTIC.jacobian_rate(q, dq, theta, dtheta))
        dJ_fd = (
            ANALYTIC.jacobian(q + h * dq, theta + h * dtheta)
            - ANALYTIC.jacobian(q - h * dq, theta - h * dtheta)
        ) / (2 * h)
        np.testing.assert_allclose(rate, dJ_fd, atol=1e-8)
        # plain sequences give the same as arrays
        J_list, rate_list = ANALYTIC.jacobian_and_rate(
            list(q), tuple(dq), list(theta), list(dtheta))
        np.testing.assert_array_equal(J_list, J)
        np.testing.assert_array_equal(rate_list, rate)
    # the controllers take the one-pass call
    assert jacobian_and_rate_of(ANALYTIC) == ANALYTIC.jacobian_and_rate


# ---------------------------------------------------------------------- analytic vs generic


def test_analytic_and_generic_models_agree(equivalent, generic):
    loaded = equivalent[0]
    theta_d_base = generic.true_dynamic_parameters(loaded.model)
    theta_k_base = generic.true_kinematic_parameters(loaded.model, loaded.frame_id)
    assert (generic.n, generic.m, generic.n_kinematic, generic.n_dynamic) == (3, 2, 3, 7)
    np.testing.assert_allclose(theta_k_base, THETA_K, atol=1e-15)
    for q, dq, v, a in random_states(30, seed=8):
        np.testing.assert_allclose(
            generic.dynamic_regressor(q, dq, v, a) @ theta_d_base,
            ANALYTIC.dynamic_regressor(q, dq, v, a) @ THETA_D,
            atol=1e-11,
        )
        np.testing.assert_allclose(
            generic.kinematic_regressor(q, dq) @ theta_k_base,
            ANALYTIC.kinematic_regressor(q, dq) @ THETA_K,
            atol=1e-14,
        )
        theta_hat = np.array(PAPER_EXPERIMENT.theta_k_hat0)
        np.testing.assert_allclose(
            generic.jacobian(q, theta_hat), ANALYTIC.jacobian(q, theta_hat), atol=1e-14
        )
        np.testing.assert_allclose(
            generic.jacobian_rate(q, dq, theta_hat, v),
            ANALYTIC.jacobian_rate(q, dq, theta_hat, v),
            atol=1e-13,
        )


# ---------------------------------------------------------------------- parameter fitting


def test_fit_maps_the_true_paper_parameters_onto_the_urdf_base_parameters(equivalent, generic):
    theta, residual = fit_dynamic_parameters(ANALYTIC, THETA_D, generic, seed=0)
    assert residual < 1e-12
    true_base = generic.true_dynamic_parameters(equivalent[0].model)
    np.testing.assert_allclose(theta, true_base, atol=1e-10)
    # and back: the URDF's truth is the paper's truth
    back, residual_back = fit_dynamic_parameters(generic, theta, ANALYTIC, seed=1)
    assert residual_back < 1e-12
    np.testing.assert_allclose(back, THETA_D, atol=1e-10)


def test_fit_of_the_paper_initial_estimates(generic):
    theta_k, residual_k = fit_kinematic_parameters(
        ANALYTIC, PAPER_EXPERIMENT.theta_k_hat0, generic, seed=0
    )
    assert residual_k < 1e-14
    np.testing.assert_allclose(theta_k, PAPER_EXPERIMENT.theta_k_hat0, atol=1e-14)
    # (3, 1, 1, 20, 4, 1) has t2 / t3 = 1, while any arm with the URDF's lengths has
    # t2 / t3 = V1 / V0: the URDF's base parameters can represent it only approximately.
    theta_d, residual_d = fit_dynamic_parameters(
        ANALYTIC, PAPER_EXPERIMENT.theta_d_hat0, generic, seed=0
    )
    assert theta_d.shape == (7,)
    assert 1e-3 < residual_d < 0.5
    again, _ = fit_dynamic_parameters(ANALYTIC, PAPER_EXPERIMENT.theta_d_hat0, generic, seed=0)
    np.testing.assert_array_equal(theta_d, again)
    fitted = fit_paper_initial_estimates(generic, seed=0)
    np.testing.assert_array_equal(fitted.theta_d_hat0, theta_d)
    np.testing.assert_array_equal(fitted.theta_k_hat0, theta_k)
    assert (fitted.kinematic_residual, fitted.dynamic_residual) == (residual_k, residual_d)
    # onto the paper's own parameterization the map is the identity
    same = fit_paper_initial_estimates(ANALYTIC)
    np.testing.assert_allclose(same.theta_d_hat0, PAPER_EXPERIMENT.theta_d_hat0, atol=1e-12)
    assert same.dynamic_residual < 1e-14


def test_fit_refuses_mismatched_models_and_vectors(generic):
    class Planar2:
        n, m, n_kinematic, n_dynamic = 2, 2, 2, 3

    with pytest.raises(ParameterError, match="same joints"):
        fit_dynamic_parameters(ANALYTIC, THETA_D, Planar2())
    with pytest.raises(ParameterError, match="theta_source must be 6"):
        fit_dynamic_parameters(ANALYTIC, THETA_D[:5], generic)
    with pytest.raises(ParameterError, match="not identifiable"):
        fit_dynamic_parameters(generic, np.ones(7), ANALYTIC, samples=1)


# ---------------------------------------------------------------------- experiment settings


def test_paper_experiment_settings():
    e = PAPER_EXPERIMENT
    assert e.q0 == pytest.approx((0.0, np.pi / 3, -2 * np.pi / 3))
    np.testing.assert_allclose(e.desired_position(np.pi / 2), [0.0, 1.8], atol=1e-15)
    np.testing.assert_allclose(e.disturbance_torque(0.0), [30.0, 20.0, 20.0])
    t = 0.7
    np.testing.assert_allclose(
        e.disturbance_torque(t),
        [
            20 + 5 * np.cos(20 * t) + 5 * np.exp(-3 * t),
            15 + 5 * np.sin(30 * t) + 5 * np.exp(-2 * t),
            15 + 5 * np.sin(40 * t) + 5 * np.exp(-t),
        ],
    )
    assert (e.alpha, e.beta, e.eta, e.gamma_k, e.gamma_d) == (1.5, 15.0, 100.0, 2.0, 4.0)
    assert (e.ajac_k_v, e.ajac_k_p, e.ajac_k, e.ajac_l_k, e.ajac_l_d) == (2, 10, 8, 0.2, 0.5)
    assert e.duration == 40.0
