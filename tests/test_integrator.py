"""The simulator's one RK4 step: classical fourth order on vectors, and on a configuration with
a continuous joint (cos, sin) it moves on the circle exactly as the angle would."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.simulation import PinocchioPlant
from adaptive_tracking.simulation.integrator import RK4, PlantStepper


def test_rk4_is_fourth_order_on_a_linear_system():
    A = np.array([[0.0, 1.0], [-4.0, -0.3]])
    exact = None
    errors = []
    for h in (0.02, 0.01):
        rk4 = RK4(2, 2, 0)
        y = np.array([1.0, 0.0])
        steps = int(round(1.0 / h))
        for k in range(steps):
            y, _ = rk4.step(lambda t, yy, out: out.__setitem__(slice(None), A @ yy), k * h, y, h)
        if exact is None:
            w, V = np.linalg.eig(A)
            exact = (V @ np.diag(np.exp(w)) @ np.linalg.solve(V, [1.0, 0.0])).real
        errors.append(np.linalg.norm(y - exact))
    assert 14.0 < errors[0] / errors[1] < 18.0  # 2^4 = 16


def _pendulum(joint):
    model = pin.Model()
    joint_id = model.addJoint(0, joint, pin.SE3.Identity(), "swing")
    model.appendBodyToJoint(joint_id, pin.Inertia(1.5, np.array([0.4, 0.0, 0.0]),
                                                  np.diag([0.01, 0.02, 0.03])), pin.SE3.Identity())
    tip = pin.SE3(np.eye(3), np.array([0.8, 0.0, 0.0]))
    frame = model.addFrame(pin.Frame("tip", joint_id, 0, tip, pin.FrameType.OP_FRAME))
    model.gravity.linear = np.array([0.0, -9.81, 0.0])
    return PinocchioPlant(model, frame, [0, 1])


def test_a_continuous_joint_swings_like_its_revolute_twin():
    revolute, continuous = _pendulum(pin.JointModelRZ()), _pendulum(pin.JointModelRUBZ())
    assert (revolute.nq, continuous.nq, continuous.n) == (1, 2, 1)
    angle, speed = np.array([2.5]), np.array([6.0])  # fast enough to go over the top
    q_c = pin.integrate(continuous.model, pin.neutral(continuous.model), angle)
    np.testing.assert_allclose(continuous.joint_angles(q_c), angle, atol=1e-15)
    y_r, y_c = np.concatenate((angle, speed)), np.concatenate((q_c, speed))
    steppers = PlantStepper(revolute), PlantStepper(continuous)
    crossed = False
    for k in range(2000):  # 2 s at 1 ms
        t = k * 1e-3
        y_r = steppers[0].advance_state(t, y_r, np.zeros(1), 1e-3)
        y_c = steppers[1].advance_state(t, y_c, np.zeros(1), 1e-3)
        wrapped = (y_r[0] + np.pi) % (2 * np.pi) - np.pi
        np.testing.assert_allclose(continuous.joint_angles(y_c[:2]), [wrapped], atol=1e-9)
        np.testing.assert_allclose(y_c[2], y_r[1], atol=1e-9)
        # the configuration stays on the circle (never q + h q' in the cos/sin slots)
        assert abs(np.hypot(*y_c[:2]) - 1.0) < 1e-12
        np.testing.assert_allclose(continuous.measure(y_c[:2], y_c[2:])[0],
                                   revolute.measure(y_r[:1], y_r[1:])[0], atol=1e-9)
        crossed |= abs(y_r[0]) > np.pi
    assert crossed


def test_a_configuration_with_continuous_joints_needs_the_plants_integrate():
    with pytest.raises(ParameterError, match="needs the plant's integrate"):
        RK4(2, 1, 1)
