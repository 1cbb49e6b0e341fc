"""The per-step fast paths against the general ones they replace: the inverse's
`solve_with_rate` (scalar code for m = 2, 3) against its Factorization, the controllers' output
through it against the output through the factorization, and the kinematic regressor's estimate
model (virtual prismatic joints) on a tree with a continuous joint (nq != nv) and a side branch,
against Pinocchio's frame Jacobian, frame velocity and finite differences of the Jacobian."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from adaptive_tracking.controllers import ABTTC, AJAC, Measurement, Reference
from adaptive_tracking.exceptions import SingularJacobianError
from adaptive_tracking.controllers.inverse import DampedRightInverse, RightInverse
from adaptive_tracking.model.kinematics import KinematicRegressor
from adaptive_tracking.space_robot import SpaceRobotAnalyticModel

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@pytest.mark.parametrize("m", [1, 2, 3, 4])
def test_solve_with_rate_matches_the_factorization(m):
    rng = np.random.default_rng(m)
    for inverse in (RightInverse(), DampedRightInverse(w0=0.05, lambda_max=0.05)):
        for n in range(m, m + 4):
            for _ in range(20):
                J, Jdot = rng.standard_normal((m, n)), rng.standard_normal((m, n))
                w, wdot = rng.standard_normal(m), rng.standard_normal(m)
                phi, dphi = inverse.solve_with_rate(J, Jdot, w, wdot)
                phi_ref, dphi_ref = inverse.factor(J, Jdot).apply_with_rate(w, wdot)
                scale = 1.0 + np.abs(phi_ref).max() + np.abs(dphi_ref).max()
                assert phi.shape == dphi.shape == (n,)
                assert np.abs(phi - phi_ref).max() < 1e-12 * scale
                assert np.abs(dphi - dphi_ref).max() < 1e-12 * scale


def test_damped_solve_inside_the_damping_zone_matches_the_factorization():
    J = np.array([[1.0, 0.0, 0.0], [0.0, 1e-3, 0.0]])  # manipulability 1e-3 < w0
    Jdot = np.array([[0.1, 0.2, -0.3], [0.0, 0.5, 0.1]])
    w, wdot = np.array([0.3, -0.2]), np.array([0.1, 0.4])
    inverse = DampedRightInverse(w0=0.05, lambda_max=0.05)
    assert inverse.damping(J, Jdot)[0] > 0.0
    expected = inverse.factor(J, Jdot).apply_with_rate(w, wdot)
    for value, reference in zip(inverse.solve_with_rate(J, Jdot, w, wdot), expected):
        assert np.allclose(value, reference, rtol=0, atol=1e-13)


@pytest.mark.parametrize("m", [2, 3])
def test_scalar_right_inverse_refuses_singular_jacobians_like_the_factorization(m):
    rng = np.random.default_rng(10 + m)
    J = rng.standard_normal((m, 5))
    J[-1] = 2.0 * J[0]  # rank m - 1
    Jdot, w = rng.standard_normal((m, 5)), rng.standard_normal(m)
    with pytest.raises(SingularJacobianError):
        RightInverse().factor(J, Jdot)
    with pytest.raises(SingularJacobianError):
        RightInverse().solve_with_rate(J, Jdot, w, w)


class _FactorOnly:
    """An inverse that only offers `factor`, so controllers take the general path."""

    def __init__(self, inverse) -> None:
        self.inverse = inverse

    def factor(self, J, Jdot=None):
        return self.inverse.factor(J, Jdot)


@pytest.mark.parametrize("controller_class", [ABTTC, AJAC])
def test_controller_output_through_solve_with_rate_matches_the_factorization_path(controller_class):
    model = SpaceRobotAnalyticModel()
    rng = np.random.default_rng(5)
    theta_k0, theta_d0 = np.array([0.8, 1.3, 1.5]), np.array([3.0, 1.0, 1.0, 20.0, 4.0, 1.0])
    fast = controller_class(model, theta_k0=theta_k0, theta_d0=theta_d0)
    general = controller_class(model, theta_k0=theta_k0, theta_d0=theta_d0, inverse=_FactorOnly(RightInverse()))
    assert fast._solve_with_rate is not None
    for _ in range(20):
        q, dq = rng.uniform(-1, 1, 3) + np.array([0.0, 0.6, 0.9]), rng.standard_normal(3)
        x = model.forward_kinematics(q, np.array([0.6, 1.4, 1.6]))
        measurement = Measurement(q, dq, x, rng.standard_normal(2))
        reference = Reference(x + 0.05 * rng.standard_normal(2), rng.standard_normal(2), rng.standard_normal(2))
        state = fast.initial_state() * (1.0 + 0.1 * rng.standard_normal(fast.state_size))
        tau, rate = fast.output(0.0, measurement, reference, state)
        tau_ref, rate_ref = general.output(0.0, measurement, reference, state)
        # same formula, other rounding; J_hat's condition number reaches ~100 on these states
        assert np.abs(tau - tau_ref).max() <= 1e-10 * np.abs(tau_ref).max()
        assert np.abs(rate - rate_ref).max() <= 1e-10 * np.abs(rate_ref).max()


def _tree_with_continuous_joint():
    """Root revolute, a continuous joint (nq = 2, nv = 1), a side branch off the support, a
    prismatic joint and a revolute one, then the task frame with an offset."""
    model = pin.Model()
    rotation = pin.utils.rpyToMatrix(0.3, -0.2, 0.5)
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([0.1, 0.0, 0.2])), "j1")
    j2 = model.addJoint(j1, pin.JointModelRUBY(), pin.SE3(rotation, np.array([0.0, 0.0, 0.4])), "j2")
    model.addJoint(j1, pin.JointModelRX(), pin.SE3(np.eye(3), np.array([0.2, 0.3, 0.0])), "side")
    j4 = model.addJoint(j2, pin.JointModelPX(), pin.SE3(np.eye(3), np.array([0.3, 0.0, 0.1])), "slide")
    j5 = model.addJoint(j4, pin.JointModelRY(), pin.SE3(rotation.T, np.array([0.0, 0.25, 0.0])), "j5")
    for joint in range(1, model.njoints):
        model.appendBodyToJoint(joint, pin.Inertia.Random(), pin.SE3.Identity())
    model.lowerPositionLimit = -np.ones(model.nq)  # finite limits for the set-up's sampling
    model.upperPositionLimit = np.ones(model.nq)
    frame = model.addFrame(pin.Frame("tool", j5, 0, pin.SE3(np.eye(3), np.array([0.05, 0.1, 0.15])),
                                     pin.FrameType.OP_FRAME))
    return model, frame


def _configuration(model, rng):
    q = rng.uniform(-1.0, 1.0, model.nq)
    j2 = model.joints[model.getJointId("j2")]
    angle = rng.uniform(-np.pi, np.pi)
    q[j2.idx_q:j2.idx_q + 2] = np.cos(angle), np.sin(angle)
    return q


def test_estimate_model_on_a_tree_with_a_continuous_joint_and_a_side_branch():
    model, frame = _tree_with_continuous_joint()
    assert model.nq == model.nv + 1
    rows = np.array([0, 2])
    regressor = KinematicRegressor(model, frame, rows, mode="structured", samples=60)
    theta = regressor.base_parameters()
    data = model.createData()
    rng = np.random.default_rng(3)
    for _ in range(10):
        q, dq = _configuration(model, rng), rng.standard_normal(model.nv)
        jacobian = pin.computeFrameJacobian(model, data, q, frame, LWA)[:3][rows]
        assert np.allclose(regressor.jacobian(q, theta), jacobian, atol=1e-12)
        J, _ = regressor.jacobian_and_rate(q, dq, theta, np.zeros_like(theta))
        assert np.allclose(J, jacobian, atol=1e-12)
        pin.forwardKinematics(model, data, q, dq)
        velocity = pin.getFrameVelocity(model, data, frame, LWA).linear[rows]
        predicted = regressor.regressor(q, dq) @ theta + regressor.known_jacobian(q) @ dq
        assert np.allclose(predicted, velocity, atol=1e-12)
        # the rate along (q', theta') by central differences of J(q(t), theta(t))
        dtheta, h = rng.standard_normal(theta.size), 1e-6
        _, rate = regressor.jacobian_and_rate(q, dq, theta, dtheta)
        plus = regressor.jacobian(pin.integrate(model, q, h * dq), theta + h * dtheta)
        minus = regressor.jacobian(pin.integrate(model, q, -h * dq), theta - h * dtheta)
        assert np.allclose(rate, (plus - minus) / (2 * h), atol=1e-7)
