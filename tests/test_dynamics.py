"""Slotine-Li dynamic regressor in base parameters (adaptive_tracking.model.dynamics), checked against
Pinocchio's own crba / computeCoriolisMatrix / computeGeneralizedGravity, finite differences and
rnea, on every registered robot and on seeded random serial chains (fixed and prismatic joints;
the "mixed" chains add continuous joints, q as (cos, sin))."""

from __future__ import annotations

from functools import cache

import numpy as np
import pinocchio as pin
import pytest
from random_chains import random_chain_model

from adaptive_tracking.model import robots
from adaptive_tracking.model.dynamics import DynamicRegressor, pivoted_qr_base_columns
from adaptive_tracking.exceptions import ParameterError

# Base-parameter counts: panda/ur5/xarm7 as in FACTS.md (and the issue); z1 with its gripper
# locked; the space robot's equivalent planar arm with no gravity: 7 (its URDF lets the centres of
# mass leave the link axes, which the paper's 6 parameters of eq. 56 assume they do not).
EXPECTED_BASE = {"panda": 43, "ur5": 36, "xarm7": 43, "z1": 36, "space_robot_2link": 7}
REGISTERED = sorted(EXPECTED_BASE)
CHAIN_SEEDS = [0, 1, 2, 3, 4, 5]
# Chains mixing revolute, continuous, prismatic and fixed joints (each has nq > nv).
MIXED_CHAIN_SEEDS = [11, 12, 13, 18]
MIXED = {"continuous_probability": 0.4}


@cache
def registered(name: str):
    loaded = robots.load(name)
    return loaded, DynamicRegressor(loaded.model, samples=300, seed=0)


@cache
def chain(seed: int, gravity: bool = True, mixed: bool = False):
    model, frame_id = random_chain_model(
        seed, joints=6, gravity=(0.0, 0.0, -9.81) if gravity else (0.0, 0.0, 0.0),
        **(MIXED if mixed else {}),
    )
    return model, frame_id, DynamicRegressor(model, samples=150, seed=0)


def all_cases():
    return (
        [pytest.param(("robot", name), id=name) for name in REGISTERED]
        + [pytest.param(("chain", seed), id=f"chain{seed}") for seed in CHAIN_SEEDS]
        + [pytest.param(("mixed", seed), id=f"mixed{seed}") for seed in MIXED_CHAIN_SEEDS]
    )


def case_model(case):
    kind, key = case
    if kind == "robot":
        loaded, regressor = registered(key)
        return loaded.model, regressor
    model, _, regressor = chain(key, mixed=kind == "mixed")
    return model, regressor


def random_states(model, count: int, seed: int):
    rng = np.random.default_rng(seed)
    for q in robots.sample_configurations(model, count, seed=seed):
        dq, v, a = rng.standard_normal((3, model.nv))
        yield q, dq, v, a


def test_mixed_chains_have_continuous_joints():
    """The mixed cases really exercise nq != nv (and their samples are valid configurations)."""
    for seed in MIXED_CHAIN_SEEDS:
        model, _, _ = chain(seed, mixed=True)
        assert model.nq > model.nv
        for q in robots.sample_configurations(model, 20, seed=1):
            assert pin.isNormalized(model, q, 1e-12)


def slotine_li_reference(model, data, q, dq, v, a):
    """M a + C(q, q') v + g from Pinocchio's own routines (no regressor involved)."""
    inertia = pin.crba(model, data, q)
    inertia = np.triu(inertia) + np.triu(inertia, 1).T
    coriolis = pin.computeCoriolisMatrix(model, data, q, dq)
    return inertia @ a + coriolis @ v + pin.computeGeneralizedGravity(model, data, q)


def assert_close(actual, expected, relative=1e-10):
    scale = max(1.0, float(np.abs(expected).max()))
    assert np.abs(actual - expected).max() <= relative * scale, np.abs(actual - expected).max()


@pytest.mark.parametrize("name", REGISTERED)
def test_base_parameter_counts_of_registered_robots(name):
    loaded, regressor = registered(name)
    assert regressor.n_full == 10 * loaded.n
    assert regressor.n_base == EXPECTED_BASE[name]
    assert len(regressor.parameter_names) == regressor.n_base
    assert len(set(regressor.parameter_names)) == regressor.n_base


def test_space_robot_base_parameters_depend_on_gravity():
    # No gravity: masses and first moments enter only through the inertia matrix. With gravity
    # along -y (in the plane of motion), the first moments become separately identifiable.
    loaded = robots.load("space_robot_2link", gravity="0,-9.81,0")
    assert DynamicRegressor(loaded.model).n_base > EXPECTED_BASE["space_robot_2link"]


@pytest.mark.parametrize("case", all_cases())
def test_base_reconstruction_on_fresh_samples(case):
    """Y theta == Y_b (E theta) for arbitrary theta (not only physical ones), fresh states."""
    model, regressor = case_model(case)
    theta = np.random.default_rng(7).standard_normal(regressor.n_full)
    for q, dq, v, a in random_states(model, 10, seed=11):
        full = regressor.full_regressor(q, dq, v, a)
        base = regressor.regressor(q, dq, v, a)
        assert_close(base @ (regressor.E @ theta), full @ theta)
        assert_close(base, full[:, regressor.base_indices], relative=1e-13)


@pytest.mark.parametrize("case", all_cases())
def test_slotine_li_identity_against_pinocchio(case):
    model, regressor = case_model(case)
    data = model.createData()
    theta = regressor.base_parameters()
    for q, dq, v, a in random_states(model, 10, seed=12):
        assert_close(
            regressor.regressor(q, dq, v, a) @ theta,
            slotine_li_reference(model, data, q, dq, v, a),
        )


@pytest.mark.parametrize("case", all_cases())
def test_plain_torque_regressor_is_not_slotine_li(case):
    """The identity above could fail: rnea's regressor at (q, v, a) uses C(q, v), not C(q, q')."""
    model, regressor = case_model(case)
    data = model.createData()
    theta = regressor.full_parameters()
    q, dq, v, a = next(random_states(model, 1, seed=13))
    plain = pin.computeJointTorqueRegressor(model, data, q, v, a) @ theta
    reference = slotine_li_reference(model, data, q, dq, v, a)
    assert np.abs(plain - reference).max() > 1e-6


@pytest.mark.parametrize("case", all_cases())
def test_skew_symmetry_of_M_dot_minus_2C(case):
    """For the C implied by Y_d (columns Y_d(q, q', e_j, 0) theta - g), M' - 2C is skew, with
    M' by central finite differences of crba along q'."""
    model, regressor = case_model(case)
    data = model.createData()
    theta = regressor.base_parameters()
    n = model.nv
    step = 1e-6
    for q, dq, _, _ in random_states(model, 4, seed=14):
        zero = np.zeros(n)
        gravity_torque = regressor.regressor(q, dq, zero, zero) @ theta
        coriolis = np.column_stack(
            [regressor.regressor(q, dq, e, zero) @ theta - gravity_torque for e in np.eye(n)]
        )

        def mass_matrix(configuration):
            inertia = pin.crba(model, data, configuration)
            return np.triu(inertia) + np.triu(inertia, 1).T

        # along q' on the configuration manifold (q + h q' is not a configuration when a
        # continuous joint's (cos, sin) is in q)
        inertia_rate = (
            mass_matrix(pin.integrate(model, q, step * dq)) - mass_matrix(pin.integrate(model, q, -step * dq))
        ) / (2 * step)
        residual = inertia_rate - 2 * coriolis
        scale = max(1.0, float(np.abs(inertia_rate).max()))
        assert np.abs(residual + residual.T).max() <= 1e-6 * scale
        # and it is not trivially skew because C vanished
        assert np.abs(coriolis).max() > 1e-3 * scale


@pytest.mark.parametrize("name", ["panda", "ur5", "space_robot_2link"])
def test_payload_changes_theta_not_the_regressor(name):
    """A payload rigidly held at the task frame: Y_b E theta_payload == the payload model's
    M a + C v + g, with the regressor built from the nominal model."""
    loaded, regressor = registered(name)
    plant = loaded.model.copy()
    frame = plant.frames[loaded.frame_id]
    payload = pin.Inertia(1.3, np.array([0.02, -0.01, 0.08]), np.diag([2e-3, 3e-3, 1.5e-3]))
    plant.inertias[frame.parentJoint] = plant.inertias[frame.parentJoint] + frame.placement.act(payload)
    data = plant.createData()
    theta_payload = regressor.base_parameters(plant)
    assert np.abs(theta_payload - regressor.base_parameters()).max() > 1e-3
    for q, dq, v, a in random_states(plant, 8, seed=15):
        assert_close(
            regressor.regressor(q, dq, v, a) @ theta_payload,
            slotine_li_reference(plant, data, q, dq, v, a),
        )
        # with v = q', a = q'' it is rnea of the payload model
        assert_close(regressor.regressor(q, dq, dq, a) @ theta_payload, pin.rnea(plant, data, q, dq, a))


def test_base_selection_is_deterministic_and_sorted():
    loaded, first = registered("panda")
    second = DynamicRegressor(loaded.model, samples=300, seed=0)
    np.testing.assert_array_equal(first.base_indices, second.base_indices)
    np.testing.assert_array_equal(first.E, second.E)
    assert np.all(np.diff(first.base_indices) > 0)
    np.testing.assert_array_equal(first.E[:, first.base_indices], np.eye(first.n_base))
    # the dependent and independent columns partition the full set
    together = np.sort(np.concatenate([first.base_indices, first.dependent_indices]))
    np.testing.assert_array_equal(together, np.arange(first.n_full))


def test_parameter_names_follow_links():
    _, regressor = registered("panda")
    assert regressor.full_parameter_names[:10] == [
        "panda_link1." + s for s in ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")
    ]
    assert regressor.parameter_names == [regressor.full_parameter_names[i] for i in regressor.base_indices]


def test_full_parameters_are_the_stacked_inertias():
    loaded, regressor = registered("ur5")
    theta = regressor.full_parameters()
    for k in range(1, loaded.model.njoints):
        inertia = pin.Inertia.FromDynamicParameters(theta[10 * (k - 1): 10 * k])
        assert inertia.isApprox(loaded.model.inertias[k], 1e-12)


def test_armature_becomes_a_parameter():
    """The torque regressor omits armature; DoFs with non-zero armature get their own column."""
    model, _, _ = chain(2)
    model = model.copy()
    armature = np.zeros(model.nv)
    armature[[1, 4]] = [0.05, 0.2]
    model.armature = armature
    regressor = DynamicRegressor(model, samples=150)
    assert regressor.n_full == 10 * model.nv + 2
    assert regressor.full_parameter_names[-2:] == [f"{model.names[2]}.armature", f"{model.names[5]}.armature"]
    data = model.createData()
    theta = regressor.base_parameters()
    for q, dq, v, a in random_states(model, 6, seed=16):
        assert_close(regressor.regressor(q, dq, v, a) @ theta, slotine_li_reference(model, data, q, dq, v, a))
    # a plant with armature where the nominal model has none cannot be represented
    _, _, nominal = chain(2)
    with pytest.raises(ParameterError, match="armature"):
        nominal.base_parameters(model)


def test_different_joint_tree_is_refused():
    _, regressor = registered("panda")
    with pytest.raises(ParameterError, match="joint tree"):
        regressor.base_parameters(robots.load("ur5").model)


@pytest.mark.parametrize("seed", [0, 3])
def test_zero_gravity_chain(seed):
    model, _, regressor = chain(seed, gravity=False)
    data = model.createData()
    theta = regressor.base_parameters()
    # gravity can only make more parameters identifiable (not always: chain 3 starts prismatic)
    assert regressor.n_base <= chain(seed)[2].n_base
    for q, dq, v, a in random_states(model, 5, seed=17):
        assert_close(regressor.regressor(q, dq, v, a) @ theta, slotine_li_reference(model, data, q, dq, v, a))


def test_pivoted_qr_on_a_known_matrix():
    """Column 2 = column 0 + 2 column 1, column 3 independent, column 4 zero."""
    rng = np.random.default_rng(0)
    a, b, c = rng.standard_normal((3, 20))
    stacked = np.column_stack([a, b, a + 2 * b, c, np.zeros(20)])
    base, dependent, regrouping = pivoted_qr_base_columns(stacked)
    assert len(base) == 3 and set(dependent) | set(base) == set(range(5))
    theta = rng.standard_normal(5)
    np.testing.assert_allclose(stacked[:, base] @ (regrouping @ theta), stacked @ theta, atol=1e-12)
    assert 4 in dependent


@pytest.mark.parametrize("name", ["panda", "space_robot_2link"])
def test_base_count_does_not_depend_on_the_samples(name):
    loaded, reference = registered(name)
    for samples, seed in ((60, 1), (200, 2)):
        other = DynamicRegressor(loaded.model, samples=samples, seed=seed)
        assert other.n_base == reference.n_base
        # a different selection may come out, but it spans the same parameter combinations:
        # both reconstruct Y theta for arbitrary theta
        theta = np.random.default_rng(seed).standard_normal(reference.n_full)
        for q, dq, v, a in random_states(loaded.model, 3, seed=30 + seed):
            assert_close(other.regressor(q, dq, v, a) @ (other.E @ theta),
                         reference.regressor(q, dq, v, a) @ (reference.E @ theta))


def test_batched_set_up_regressor_equals_per_state_rnea_regressors():
    """The set-up fills one array from one Pinocchio call per state (and the per-DoF columns in
    one batch): each state's rows must be exactly that state's torque regressor and columns."""
    from adaptive_tracking.model.dynamics import JointTerms

    loaded = robots.load("panda")
    regressor = DynamicRegressor(loaded.model, samples=5, joint_terms=JointTerms())
    states = list(random_states(loaded.model, 4, seed=8))
    stacked = regressor._full_rnea_regressors(
        np.array([s[0] for s in states]), np.array([s[1] for s in states]),
        np.array([s[3] for s in states]))
    n, width = regressor.n, regressor.coulomb_width
    for k, (q, v, _, a) in enumerate(states):
        rows = stacked[k * n:(k + 1) * n]
        np.testing.assert_array_equal(
            rows[:, :70], pin.computeJointTorqueRegressor(loaded.model, loaded.model.createData(),
                                                          q, v, a))
        np.testing.assert_array_equal(
            rows[:, 70:], np.hstack([np.diag(a), np.diag(v), np.diag(np.tanh(v / width))]))


PANDA_BASE = [11, 15, 16, 17, 18, 19, 21, 22, 23, 24, 25, 26, 27, 28, 31, 35, 36, 37, 38, 39, 41,
              42, 43, 45, 46, 47, 48, 49, 51, 54, 55, 56, 57, 58, 61, 62, 63, 64, 65, 66, 67, 68, 69]


def test_panda_base_selection_is_pinned():
    """Panda's base columns (as `run` builds them, with and without the joint terms): a change in
    the set-up's sampling or algebra must not move them. With the terms, joint1's armature
    (column 70) regroups with the rotational inertia about joint1's fixed axis, which moves one
    base column; the other 20 per-DoF columns are independent."""
    from adaptive_tracking.model.dynamics import JointTerms

    _, plain = registered("panda")
    np.testing.assert_array_equal(plain.base_indices, PANDA_BASE)
    extended = DynamicRegressor(robots.load("panda").model, joint_terms=JointTerms())
    expected = [i for i in PANDA_BASE if i != 19] + list(range(71, 91))
    np.testing.assert_array_equal(extended.base_indices, expected)
