"""Kinematic regressor, J_0, estimated Jacobian and its rate (adaptive_tracking.model.kinematics) and the
ControlModel wrapper (adaptive_tracking.model.pinocchio_model), checked against Pinocchio's frame
Jacobians and finite differences on every registered robot and on seeded random serial chains
(random axes and placement rotations, fixed and prismatic joints; the "mixed" chains add
continuous joints, q as (cos, sin), so finite differences move q with pin.integrate)."""

from __future__ import annotations

from functools import cache

import numpy as np
import pinocchio as pin
import pytest
from random_chains import random_chain_model

from adaptive_tracking.model import robots
from adaptive_tracking.model.control_model import ControlModel
from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.model.kinematics import KinematicRegressor
from adaptive_tracking.model.pinocchio_model import PinocchioControlModel

REGISTERED = sorted(robots.registered_robots())
CHAIN_SEEDS = [0, 1, 2, 3, 6, 7]
MIXED_CHAIN_SEEDS = [11, 13, 18]  # revolute, continuous, prismatic and fixed joints
MODES = ["structured", "full"]
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@cache
def loaded_robot(name: str):
    return robots.load(name)


@cache
def chain(seed: int, mixed: bool = False):
    return random_chain_model(seed, joints=6, continuous_probability=0.4 if mixed else 0.0)


@cache
def regressor_for(kind: str, key, mode: str, tool: bool = False):
    if kind == "robot":
        loaded = loaded_robot(key)
        model, frame_id, rows = loaded.model, loaded.frame_id, loaded.task_rows
    else:
        model, frame_id = chain(key, mixed=kind == "mixed")
        rows = np.array([0, 1, 2]) if key % 2 else np.array([0, 2])
    regressor = KinematicRegressor(model, frame_id, rows, mode=mode, unknown_tool_offset=tool, samples=150)
    return model, frame_id, rows, regressor


def all_cases():
    cases = []
    for mode in MODES:
        cases += [pytest.param(("robot", name, mode), id=f"{name}-{mode}") for name in REGISTERED]
        cases += [pytest.param(("chain", seed, mode), id=f"chain{seed}-{mode}") for seed in CHAIN_SEEDS]
        cases += [pytest.param(("mixed", seed, mode), id=f"mixed{seed}-{mode}")
                  for seed in MIXED_CHAIN_SEEDS]
    return cases


def random_states(model, count: int, seed: int):
    rng = np.random.default_rng(seed)
    for q in robots.sample_configurations(model, count, seed=seed):
        yield q, rng.standard_normal(model.nv)


def frame_jacobian(model, data, q, frame_id, rows):
    return pin.computeFrameJacobian(model, data, q, frame_id, LWA).reshape(6, model.nv)[:3][rows]


@pytest.mark.parametrize("case", all_cases())
def test_regressor_reproduces_frame_velocity(case):
    """Y_k theta + J_0 q' == J q' with J Pinocchio's frame Jacobian of the nominal model."""
    model, frame_id, rows, regressor = regressor_for(*case)
    data = model.createData()
    theta = regressor.base_parameters()
    for q, dq in random_states(model, 10, seed=21):
        expected = frame_jacobian(model, data, q, frame_id, rows) @ dq
        predicted = regressor.regressor(q, dq) @ theta + regressor.known_jacobian(q) @ dq
        np.testing.assert_allclose(predicted, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("case", all_cases())
def test_estimated_jacobian_at_true_parameters_is_the_frame_jacobian(case):
    model, frame_id, rows, regressor = regressor_for(*case)
    data = model.createData()
    theta = regressor.base_parameters()
    for q, _ in random_states(model, 10, seed=22):
        np.testing.assert_allclose(
            regressor.jacobian(q, theta), frame_jacobian(model, data, q, frame_id, rows), rtol=0, atol=1e-12
        )


@pytest.mark.parametrize("case", all_cases())
def test_base_reconstruction_and_arbitrary_estimates(case):
    """For arbitrary full theta: Y theta == Y_b (E theta), and J(q, E theta) q' matches it."""
    model, _, _, regressor = regressor_for(*case)
    theta = np.random.default_rng(5).uniform(-0.5, 0.5, regressor.n_full)
    for q, dq in random_states(model, 8, seed=23):
        full = regressor.full_regressor(q, dq) @ theta
        np.testing.assert_allclose(regressor.regressor(q, dq) @ (regressor.E @ theta), full, rtol=0, atol=1e-12)
        estimated = regressor.jacobian(q, regressor.E @ theta) @ dq
        np.testing.assert_allclose(estimated, full + regressor.known_jacobian(q) @ dq, rtol=0, atol=1e-12)


@pytest.mark.parametrize("case", all_cases())
def test_jacobian_rate_matches_finite_differences(case):
    """d/dt J(q(t), theta(t)) with q' and theta' (the theta' term included), central differences."""
    model, _, _, regressor = regressor_for(*case)
    rng = np.random.default_rng(24)
    step = 1e-6
    for q, dq in random_states(model, 4, seed=24):
        theta = regressor.base_parameters() + 0.1 * rng.standard_normal(regressor.n_base)
        dtheta = rng.standard_normal(regressor.n_base)
        jacobian, rate = regressor.jacobian_and_rate(q, dq, theta, dtheta)
        forward = regressor.jacobian(pin.integrate(model, q, step * dq), theta + step * dtheta)
        backward = regressor.jacobian(pin.integrate(model, q, -step * dq), theta - step * dtheta)
        np.testing.assert_allclose(rate, (forward - backward) / (2 * step), rtol=0, atol=1e-7)
        np.testing.assert_allclose(jacobian, regressor.jacobian(q, theta), rtol=0, atol=1e-14)
        np.testing.assert_allclose(regressor.jacobian_rate(q, dq, theta, dtheta), rate, rtol=0, atol=1e-14)
        if regressor.n_base:
            # the theta' term matters: dropping it breaks the match
            without = regressor.jacobian_rate(q, dq, theta, np.zeros_like(dtheta))
            assert np.abs(without - rate).max() > 1e-4


def test_known_jacobian_is_zero_for_revolute_arms_and_not_with_prismatic_joints():
    model, _, _, regressor = regressor_for("robot", "panda", "structured")
    q = robots.sample_configurations(model, 1, seed=3)[0]
    assert not regressor.known_jacobian(q).any()
    model, _, _, regressor = regressor_for("chain", 1, "structured")  # has a PY joint
    kinds = [model.joints[j].shortname() for j in range(1, model.njoints)]
    assert "JointModelPY" in kinds
    q = robots.sample_configurations(model, 1, seed=3)[0]
    sliding = regressor.known_jacobian(q)
    prismatic = kinds.index("JointModelPY")
    assert np.linalg.norm(sliding[:, prismatic]) > 0.1
    # without placement translations a revolute joint moves the frame only by turning the
    # sliding displacement of prismatic joints before it: those after the last one contribute 0
    last_prismatic = max(i for i, kind in enumerate(kinds) if kind.startswith("JointModelP"))
    assert not sliding[:, last_prismatic + 1:].any()
    assert np.abs(sliding[:, :prismatic]).max() > 1e-3


def test_column_block_is_skew_of_parent_angular_velocity_times_its_rotation():
    """The block of the frame offset is skew(w_p) R_p of the frame's parent joint."""
    model, frame_id, rows, regressor = regressor_for("chain", 6, "full")
    data = model.createData()
    q, dq = next(random_states(model, 1, seed=25))
    pin.forwardKinematics(model, data, q, dq)
    parent = model.frames[frame_id].parentJoint
    rotation = data.oMi[parent].rotation
    omega = rotation @ data.v[parent].angular
    skew = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
    full = regressor.full_regressor(q, dq)
    offset_columns = [i for i, name in enumerate(regressor.full_parameter_names) if ".offset_" in name]
    np.testing.assert_allclose(full[:, offset_columns], (skew @ rotation)[rows], atol=1e-14)


def test_space_robot_structured_parameters_are_the_papers():
    model = PinocchioControlModel(loaded_robot("space_robot_2link"))
    assert (model.n, model.m, model.n_kinematic) == (3, 2, 3)
    assert model.kinematic_parameter_names == [
        "joint1.placement_x", "joint2.placement_x", "end_effector.offset_x"
    ]
    # eq. 56: theta_k = (V0, V1, V2) = (0.4255, 0.8936, 0.9681)
    np.testing.assert_allclose(model.nominal_kinematic_parameters(), [0.4255, 0.8936, 0.9681], atol=5e-5)


def test_structured_mode_unknowns_are_the_nonzero_components():
    _, _, _, regressor = regressor_for("robot", "panda", "structured")
    nominal = regressor.full_parameters()
    assert np.all(np.abs(nominal) > 1e-12)
    # panda: joint1 z (not identifiable from velocities: its parent is the world), joint3 y,
    # joint4 x, joint5 x and y, joint7 x, hand tcp z
    assert regressor.n_full == 7 and regressor.n_base == 6
    assert "panda_joint1.placement_z" not in regressor.parameter_names


def test_control_model_protocol_and_parameters_of_a_true_plant():
    """A perturbed-length plant with a tool offset: true_kinematic_parameters reads it, and J_hat
    at those parameters is the plant's frame Jacobian; an offset outside the unknown set is refused."""
    loaded = loaded_robot("ur5")
    structured = PinocchioControlModel(loaded, samples=150)
    tooled = PinocchioControlModel(loaded, unknown_tool_offset=True, samples=150)
    assert isinstance(structured, ControlModel)
    assert tooled.n_kinematic == structured.n_kinematic + 2  # tool0 offset: y known, x and z added
    plant = loaded.model.copy()
    for joint in range(2, plant.njoints):
        translation = plant.jointPlacements[joint].translation
        plant.jointPlacements[joint].translation = translation * 1.1
    frame = plant.frames[loaded.frame_id]
    tip = pin.Frame("tool_tip", frame.parentJoint, frame.parentFrame,
                    frame.placement * pin.SE3(np.eye(3), np.array([0.03, 0.0, 0.1])), pin.FrameType.OP_FRAME)
    tip_id = plant.addFrame(tip)
    with pytest.raises(ParameterError, match="'tool_tip'.*tool0.offset_x = 0.03 m"):
        structured.true_kinematic_parameters(plant, tip_id)
    theta = tooled.true_kinematic_parameters(plant, tip_id)
    data = plant.createData()
    for q, _ in random_states(plant, 5, seed=26):
        np.testing.assert_allclose(
            tooled.jacobian(q, theta), frame_jacobian(plant, data, q, tip_id, loaded.task_rows), atol=1e-12
        )


def test_true_parameters_refuse_a_different_structure():
    loaded = loaded_robot("panda")
    model = PinocchioControlModel(loaded, samples=150)
    with pytest.raises(ParameterError, match="joint tree"):
        model.true_kinematic_parameters(loaded_robot("xarm7").model, loaded_robot("xarm7").frame_id)
    with pytest.raises(ParameterError, match="joint tree"):
        model.true_dynamic_parameters(loaded_robot("ur5").model)
    rotated = loaded.model.copy()
    rotated.jointPlacements[3].rotation = pin.utils.rotate("x", 0.1) @ rotated.jointPlacements[3].rotation
    with pytest.raises(ParameterError, match="rotation"):
        model.true_kinematic_parameters(rotated, loaded.frame_id)
    elsewhere = loaded.model.getFrameId("panda_link3")
    with pytest.raises(ParameterError, match="hangs on"):
        model.true_kinematic_parameters(loaded.model, elsewhere)


def test_bad_mode_and_wrong_sizes_are_refused():
    loaded = loaded_robot("panda")
    with pytest.raises(ParameterError, match="kinematics mode"):
        KinematicRegressor(loaded.model, loaded.frame_id, loaded.task_rows, mode="approximate")
    _, _, _, regressor = regressor_for("robot", "panda", "structured")
    q = np.zeros(7)
    with pytest.raises(ParameterError, match="expected \\(6,\\)"):
        regressor.jacobian(q, np.zeros(5))


def test_base_selection_is_deterministic():
    loaded = loaded_robot("xarm7")
    first = KinematicRegressor(loaded.model, loaded.frame_id, loaded.task_rows, mode="full", samples=150)
    second = KinematicRegressor(loaded.model, loaded.frame_id, loaded.task_rows, mode="full", samples=150)
    np.testing.assert_array_equal(first.base_indices, second.base_indices)
    np.testing.assert_array_equal(first.E, second.E)
    assert np.all(np.diff(first.base_indices) > 0)


def _scalar_full_regressor(regressor, q, dq):
    """The set-up regressor as it was first written: one cross product per slot (a reference for
    the vectorised form, which does one call per sample)."""
    model, data = regressor.model, regressor.model.createData()
    pin.forwardKinematics(model, data, q, dq)
    blocks = np.zeros((len(regressor.slot_names), 3, 3))
    for slot, parent in enumerate(regressor.slot_parents):
        if parent == 0:
            continue
        rotation = data.oMi[int(parent)].rotation
        omega = rotation @ data.v[int(parent)].angular
        blocks[slot] = np.cross(omega, rotation.T).T
    full = blocks[regressor.full_slots, :, regressor.full_components]
    return full.T[regressor.task_rows]


@pytest.mark.parametrize("case", [("robot", "panda", "full"), ("chain", 6, "full"), ("mixed", 13, "full")])
def test_vectorised_set_up_regressor_matches_the_scalar_form(case):
    model, _, _, regressor = regressor_for(*case)
    for q, dq in random_states(model, 10, seed=27):
        reference = _scalar_full_regressor(regressor, q, dq)
        np.testing.assert_allclose(regressor.full_regressor(q, dq), reference, rtol=0,
                                   atol=1e-15 * max(1.0, float(np.abs(reference).max())))


@pytest.mark.parametrize("case", [("robot", "panda", "full"), ("robot", "space_robot_2link", "structured"),
                                  ("chain", 6, "full"), ("mixed", 13, "full")])
def test_batched_set_up_regressor_equals_the_per_state_one(case):
    """The set-up samples all states in one batch; each state's block must be exactly the
    regressor of that state alone (same floats: the base selection depends on them)."""
    model, _, _, regressor = regressor_for(*case)
    states = list(random_states(model, 6, seed=31))
    configurations = np.array([q for q, _ in states])
    velocities = np.array([dq for _, dq in states])
    batch = regressor._full_regressors(configurations, velocities)
    assert batch.shape == (6, regressor.m, regressor.n_full)
    for k, (q, dq) in enumerate(states):
        np.testing.assert_array_equal(batch[k], regressor.full_regressor(q, dq))


def test_panda_base_selection_is_pinned():
    """The base kinematic parameters of panda with an unknown tool (what `run` builds): a change
    in the set-up's sampling or algebra must not move them."""
    loaded = loaded_robot("panda")
    regressor = KinematicRegressor(loaded.model, loaded.frame_id, loaded.task_rows,
                                   unknown_tool_offset=True)
    assert regressor.parameter_names == [
        "panda_joint3.placement_y", "panda_joint4.placement_x", "panda_joint5.placement_x",
        "panda_joint5.placement_y", "panda_joint7.placement_x", "panda_hand_tcp.offset_x",
        "panda_hand_tcp.offset_y", "panda_hand_tcp.offset_z"]
    np.testing.assert_array_equal(regressor.base_indices, np.arange(1, 9))
