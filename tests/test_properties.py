"""Property-based test (hypothesis) of every regressor identity on random serial chains.

Each example is a seeded random chain mixing revolute, continuous (q as (cos, sin)), prismatic
and fixed joints, with random axes, rotated placements and a random tool offset, random task axes
and kinematic mode. On fresh valid states it checks, against Pinocchio's own routines:

    Y_b E theta == Y theta                        (base reconstruction, arbitrary theta)
    Y_d theta == M a + C(q, q') v + g              (crba, computeCoriolisMatrix, computeGeneralizedGravity)
    M' - 2C skew                                   (M' by central differences along pin.integrate)
    Y_k theta_k + J_0 q' == J q'                   (frame Jacobian, LOCAL_WORLD_ALIGNED)
    J_hat(theta_k true) == J                       (frame Jacobian)
    d/dt J_hat == finite differences of J_hat(q(t), theta(t))   (q moved by pin.integrate)

Derandomized, so CI sees the same 200 chains on every run.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

hypothesis = pytest.importorskip("hypothesis", reason="the property-based test needs hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from random_chains import random_chain_model  # noqa: E402

from adaptive_tracking.model.dynamics import DynamicRegressor  # noqa: E402
from adaptive_tracking.model.joint_coordinates import JointCoordinates  # noqa: E402
from adaptive_tracking.model.kinematics import KinematicRegressor  # noqa: E402

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
TASK_ROWS = [[0], [1], [2], [0, 1], [0, 2], [1, 2], [0, 1, 2]]
EXAMPLES = 200
COUNTS = {"chains": 0, "continuous": 0, "prismatic": 0}


def close(actual, expected, relative):
    scale = max(1.0, float(np.abs(expected).max()))
    return float(np.abs(actual - expected).max()) <= relative * scale


def mass_matrix(model, data, q):
    inertia = pin.crba(model, data, q).reshape(model.nv, model.nv)  # 1-D when nv == 1
    return np.triu(inertia) + np.triu(inertia, 1).T


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    joints=st.integers(1, 4),
    continuous=st.sampled_from([0.0, 0.4, 0.8]),
    prismatic=st.sampled_from([0.0, 0.25, 0.5]),
    rows=st.sampled_from(TASK_ROWS),
    mode=st.sampled_from(["structured", "full"]),
    tool=st.booleans(),
)
def test_regressor_identities_on_random_chains(seed, joints, continuous, prismatic, rows, mode, tool):
    model, frame_id = random_chain_model(
        seed, joints=joints, continuous_probability=continuous, prismatic_probability=prismatic,
    )
    COUNTS["chains"] += 1
    coordinates = JointCoordinates(model)
    COUNTS["continuous"] += int(coordinates.continuous.sum())
    COUNTS["prismatic"] += coordinates.kinds.count("prismatic")
    data = model.createData()
    rows = np.array(rows)
    n = model.nv
    dynamic = DynamicRegressor(model, samples=40, seed=0)
    kinematic = KinematicRegressor(model, frame_id, rows, mode=mode, unknown_tool_offset=tool, samples=30)
    theta_d = dynamic.base_parameters()
    theta_k = kinematic.base_parameters()
    rng = np.random.default_rng(seed % 1000)
    arbitrary = rng.standard_normal(dynamic.n_full)
    arbitrary_k = rng.uniform(-0.5, 0.5, kinematic.n_full)
    step = 1e-6
    for q in coordinates.random_configurations(3, seed=seed % 1000 + 1):
        assert pin.isNormalized(model, q, 1e-12)
        dq, v, a = rng.standard_normal((3, n))
        # dynamics
        full = dynamic.full_regressor(q, dq, v, a)
        base = dynamic.regressor(q, dq, v, a)
        assert close(base @ (dynamic.E @ arbitrary), full @ arbitrary, 1e-10)
        inertia = mass_matrix(model, data, q)
        coriolis = pin.computeCoriolisMatrix(model, data, q, dq).reshape(n, n)
        reference = inertia @ a + coriolis @ v + pin.computeGeneralizedGravity(model, data, q)
        assert close(base @ theta_d, reference, 1e-10)
        zero = np.zeros(n)
        gravity_torque = dynamic.regressor(q, dq, zero, zero) @ theta_d
        implied_coriolis = np.column_stack(
            [dynamic.regressor(q, dq, e, zero) @ theta_d - gravity_torque for e in np.eye(n)]
        )
        inertia_rate = (
            mass_matrix(model, data, pin.integrate(model, q, step * dq))
            - mass_matrix(model, data, pin.integrate(model, q, -step * dq))
        ) / (2 * step)
        skew = inertia_rate - 2 * implied_coriolis
        assert np.abs(skew + skew.T).max() <= 1e-6 * max(1.0, float(np.abs(inertia_rate).max()))
        # kinematics
        jacobian = pin.computeFrameJacobian(model, data, q, frame_id, LWA).reshape(6, n)[:3][rows]
        predicted = kinematic.regressor(q, dq) @ theta_k + kinematic.known_jacobian(q) @ dq
        np.testing.assert_allclose(predicted, jacobian @ dq, rtol=0, atol=1e-12)
        np.testing.assert_allclose(kinematic.jacobian(q, theta_k), jacobian, rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            kinematic.regressor(q, dq) @ (kinematic.E @ arbitrary_k),
            kinematic.full_regressor(q, dq) @ arbitrary_k, rtol=0, atol=1e-12,
        )
        theta = theta_k + 0.1 * rng.standard_normal(kinematic.n_base)
        dtheta = rng.standard_normal(kinematic.n_base)
        _, rate = kinematic.jacobian_and_rate(q, dq, theta, dtheta)
        forward = kinematic.jacobian(pin.integrate(model, q, step * dq), theta + step * dtheta)
        backward = kinematic.jacobian(pin.integrate(model, q, -step * dq), theta - step * dtheta)
        np.testing.assert_allclose(rate, (forward - backward) / (2 * step), rtol=0, atol=1e-7)


def test_the_property_test_covered_continuous_and_prismatic_joints():
    """Runs after the property test (file order): its chains really mixed the joint types."""
    if COUNTS["chains"] == 0:
        pytest.skip("the property test did not run in this session")
    assert COUNTS["chains"] >= EXAMPLES
    assert COUNTS["continuous"] >= 50 and COUNTS["prismatic"] >= 50, COUNTS
