"""Scenarios: the true plant (payload, tool, lengths) against independent Pinocchio computations,
the controller's knowledge (nominal only, physically valid errors), trajectory placement and its
refusals, the default-gain rule, and closed-loop tracking with ABTTC on every registered robot.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from adaptive_tracking.simulation.plant import PinocchioPlant
from adaptive_tracking import scenario
from adaptive_tracking.model import robots
from adaptive_tracking.controllers.default_gains import (
    abttc_default_gains,
    estimated_mass_matrix,
    payload_parameter_change,
)
from adaptive_tracking.exceptions import ParameterError, TrajectoryError
from adaptive_tracking.model.pinocchio_model import PinocchioControlModel

ARMS = ("panda", "ur5", "xarm7", "z1")
ALL_ROBOTS = ARMS + ("space_robot_2link",)


@pytest.fixture(scope="module")
def models():
    """Each registered robot loaded once with its control model (tool offset unknown)."""
    built = {}
    for name in ALL_ROBOTS:
        loaded = robots.load(name)
        built[name] = (loaded, PinocchioControlModel(loaded, unknown_tool_offset=True))
    return built


def _tool(name: str) -> tuple[float, float, float]:
    return (0.1, 0.0, 0.0) if name == "space_robot_2link" else (0.0, 0.0, 0.1)


# --------------------------------------------------------------------------- true plant


@pytest.mark.parametrize("name", ARMS)
def test_payload_gravity_and_inertia_match_independent_computation(models, name):
    """The payload merged into the parent joint must act exactly like a point-held sphere:
    g_true - g_nominal = -J_tip^T m g, and M_true - M_nominal = J6^T I_sphere J6 (6-D Jacobian of
    the tip frame in its own axes), both from plain Pinocchio calls on the unedited model."""
    loaded, _ = models[name]
    mass, offset = 1.3, np.array([0.03, -0.02, 0.1])
    true = scenario.build_true_plant(loaded, mass, offset)
    nominal, model = loaded.model, true.model
    data, nominal_data = model.createData(), nominal.createData()
    for q in robots.sample_configurations(nominal, 4, seed=5, margin=0.1):
        g_difference = (pin.computeGeneralizedGravity(model, data, q)
                        - pin.computeGeneralizedGravity(nominal, nominal_data, q))
        J_tip = pin.computeFrameJacobian(model, data, q, true.frame_id,
                                         pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
        np.testing.assert_allclose(g_difference, -J_tip.T @ (mass * model.gravity.linear),
                                   atol=1e-12)
        M_difference = pin.crba(model, data, q) - pin.crba(nominal, nominal_data, q)
        J_local = pin.computeFrameJacobian(model, data, q, true.frame_id, pin.ReferenceFrame.LOCAL)
        sphere = scenario.payload_inertia(mass).matrix()
        np.testing.assert_allclose(np.triu(M_difference), np.triu(J_local.T @ sphere @ J_local),
                                   atol=1e-12)
        # the tool tip is the task frame composed with the offset
        pin.framesForwardKinematics(nominal, nominal_data, q)
        pin.framesForwardKinematics(model, data, q)
        expected = nominal_data.oMf[loaded.frame_id].act(offset)
        np.testing.assert_allclose(data.oMf[true.frame_id].translation, expected, atol=1e-14)
    # the nominal model is untouched
    assert nominal.nframes == true.model.nframes - 1
    np.testing.assert_allclose(robots.load(name).model.inertias[nominal.njoints - 1].mass,
                               nominal.inertias[nominal.njoints - 1].mass)


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_true_parameters_reproduce_the_true_plant(models, name):
    """Truth mapped into the controller's parameterization reproduces the true plant, checked
    against Pinocchio on the true model: Y_k theta_k + J_0 q' = the true tool tip's velocity (with
    perturbed lengths and the tool), Y_d theta_d = rnea (payload merged; the dynamic regressor is
    built on the nominal geometry, so this identity needs the nominal lengths)."""
    loaded, control_model = models[name]
    stretched = scenario.build_true_plant(loaded, 0.8, _tool(name), length_perturbation=0.05,
                                          seed=4)
    assert np.all(np.abs(stretched.length_factors - 1) <= 0.05)
    assert np.any(np.abs(stretched.length_factors - 1) > 0.005)
    loaded_payload = scenario.build_true_plant(loaded, 0.8, _tool(name))
    theta_k = control_model.true_kinematic_parameters(stretched.model, stretched.frame_id)
    theta_d = control_model.true_dynamic_parameters(loaded_payload.model)
    kinematic_data = stretched.model.createData()
    dynamic_data = loaded_payload.model.createData()
    rng = np.random.default_rng(7)
    for q in robots.sample_configurations(loaded.model, 4, seed=9, margin=0.1):
        dq, ddq = rng.standard_normal(q.size), rng.standard_normal(q.size)
        pin.forwardKinematics(stretched.model, kinematic_data, q, dq)
        velocity = pin.getFrameVelocity(stretched.model, kinematic_data, stretched.frame_id,
                                        pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear
        predicted = (control_model.kinematic_regressor(q, dq) @ theta_k
                     + control_model.known_jacobian(q) @ dq)
        np.testing.assert_allclose(predicted, velocity[loaded.task_rows], atol=1e-12)
        torque = pin.rnea(loaded_payload.model, dynamic_data, q, dq, ddq)
        np.testing.assert_allclose(control_model.dynamic_regressor(q, dq, dq, ddq) @ theta_d,
                                   torque, atol=1e-9)


def test_bad_plant_inputs_are_refused(models):
    loaded, _ = models["ur5"]
    with pytest.raises(ParameterError, match="payload mass"):
        scenario.build_true_plant(loaded, -1.0)
    with pytest.raises(ParameterError, match="tool offset"):
        scenario.build_true_plant(loaded, 1.0, "0,0")
    with pytest.raises(ParameterError, match="length perturbation"):
        scenario.build_true_plant(loaded, 1.0, (0, 0, 0), length_perturbation=1.5)


# --------------------------------------------------------------------------- knowledge


@pytest.mark.parametrize("name", ("panda", "z1"))
def test_initial_estimates_are_physical_seeded_and_blind_to_the_payload(models, name):
    loaded, control_model = models[name]
    error = 0.3
    perturbed = scenario.perturbed_nominal_model(loaded, error, error / 3, seed=11)
    for k in range(1, loaded.model.njoints):
        nominal, estimate = loaded.model.inertias[k], perturbed.inertias[k]
        assert (1 - error) * nominal.mass - 1e-12 <= estimate.mass <= (1 + error) * nominal.mass + 1e-12
        about_com = estimate.inertia
        assert np.all(np.linalg.eigvalsh(about_com) >= -1e-15)
        eig = np.linalg.eigvalsh(about_com)
        assert eig[0] + eig[1] >= eig[2] - 1e-12  # triangle inequality of a rigid body
    theta_k0, theta_d0 = scenario.nominal_estimates(control_model, loaded, error, seed=11)
    again = scenario.nominal_estimates(control_model, loaded, error, seed=11)
    np.testing.assert_array_equal(theta_d0, again[1])
    other = scenario.nominal_estimates(control_model, loaded, error, seed=12)
    assert not np.allclose(theta_d0, other[1])
    exact_k, exact_d = scenario.nominal_estimates(control_model, loaded, 0.0, seed=11)
    np.testing.assert_allclose(exact_d, control_model.nominal_dynamic_parameters(), atol=1e-14)
    np.testing.assert_allclose(exact_k, control_model.nominal_kinematic_parameters(), atol=1e-14)
    # the estimate's mass matrix stays positive definite (a physically valid robot)
    q = np.array(loaded.spec.ready_pose)
    assert np.linalg.eigvalsh(estimated_mass_matrix(control_model, q, theta_d0)).min() > 0
    with pytest.raises(ParameterError, match="parameter error"):
        scenario.nominal_estimates(control_model, loaded, 1.0)


def test_truth_never_reaches_the_controller(models):
    """The controller is built from the nominal URDF only: its model is the nominal spec with no
    tool frame and the nominal inertias, and its initial estimates differ from the truth."""
    config = scenario.ScenarioConfig(robot="panda", payload=2.0, tool_offset=(0.0, 0.05, 0.12),
                                     param_error=0.2, length_perturbation=0.03, duration=2.0)
    built = scenario.build_scenario(config)
    known = built.controller.model
    assert known is built.control_model
    assert known.loaded.spec == robots.resolve_robot("panda")
    assert scenario.TOOL_TIP_FRAME not in [f.name for f in known.loaded.model.frames]
    fresh = PinocchioControlModel(robots.load("panda"), unknown_tool_offset=True)
    np.testing.assert_array_equal(known.nominal_dynamic_parameters(),
                                  fresh.nominal_dynamic_parameters())
    np.testing.assert_array_equal(known.nominal_kinematic_parameters(),
                                  fresh.nominal_kinematic_parameters())
    assert built.plant.model is built.true_plant.model
    assert built.plant.model is not known.loaded.model
    state = built.controller.unpack(built.controller.initial_state())
    assert np.abs(state["theta_k_hat"] - built.truth.theta_k).max() > 0.05  # the unknown tool
    assert np.abs(state["theta_d_hat"] - built.truth.theta_d).max() > 0.1
    # the gains come from knowledge only: same knowledge, different truth -> same gains
    lighter = scenario.build_scenario(scenario.ScenarioConfig(
        robot="panda", payload=0.0, tool_offset=(0.0, 0.05, 0.12), param_error=0.2,
        length_perturbation=0.03, duration=2.0))
    np.testing.assert_array_equal(np.asarray(lighter.controller.gains.eta),
                                  np.asarray(built.controller.gains.eta))


# --------------------------------------------------------------------------- placement


def test_placement_starts_at_rest_off_the_path_and_blends_onto_it(models):
    loaded, _ = models["ur5"]
    true = scenario.build_true_plant(loaded, 1.0, (0, 0, 0.1))
    kinematics = scenario.TaskKinematics(PinocchioPlant.from_truth(true))
    placement = scenario.place_trajectory(kinematics, "ur5", duration=8.0,
                                         ready_pose=loaded.spec.ready_pose)
    first = placement.base_trajectory.sample(0.0).x
    assert np.linalg.norm(placement.x0 - first) == pytest.approx(0.03, abs=1e-5)
    np.testing.assert_allclose(kinematics.position(placement.q0), placement.x0, atol=1e-12)
    start = placement.reference.sample(0.0)
    np.testing.assert_allclose(start.x, placement.x0, atol=1e-12)
    np.testing.assert_allclose(start.dx, 0.0, atol=1e-12)
    np.testing.assert_allclose(start.ddx, 0.0, atol=1e-12)
    later = placement.reference.sample(2.0)
    np.testing.assert_allclose(later.x, placement.base_trajectory.sample(2.0).x, atol=1e-12)
    # the IK path really reaches every sampled point with the TRUE arm
    for t, q in zip(placement.path.t[::50], placement.path.q[::50]):
        np.testing.assert_allclose(kinematics.position(q), placement.reference.sample(t).x,
                                   atol=1e-5)
    assert placement.path.min_singular_value > placement.path.singular_threshold


def test_unreachable_and_singular_trajectories_are_refused_with_where_and_why(models):
    loaded, _ = models["space_robot_2link"]
    true = scenario.build_true_plant(loaded)
    kinematics = scenario.TaskKinematics(PinocchioPlant.from_truth(true))
    with pytest.raises(TrajectoryError, match=r"reachable workspace.*t=0\.00 s.*beyond its reach"):
        scenario.place_trajectory(kinematics, "space_robot_2link", center=np.array([5.0, 0.0]),
                                  duration=4.0, ready_pose=loaded.spec.ready_pose)
    # a stroke ending 5 mm short of full stretch: reachable, but through a near-singularity
    # from the paper's posture (given, so the search cannot pick another elbow configuration)
    with pytest.raises(TrajectoryError, match=r"singularity.*t=1\.\d\d s.*smallest singular value"):
        scenario.place_trajectory(kinematics, "space_robot_2link", kind="ptp",
                                  center=np.array([2.2, 0.0]), size=0.0825, duration=4.0,
                                  q_rest=np.array(loaded.spec.ready_pose))
    with pytest.raises(TrajectoryError, match="unknown trajectory"):
        scenario.place_trajectory(kinematics, "space_robot_2link", kind="spiral")


# --------------------------------------------------------------------------- gains


def test_default_gains_scale_with_each_joints_inertia(models):
    """eta_i / (M_hat^-1)_ii is one bandwidth on every joint (so the panda's light wrist gets a
    small eta and its shoulder a large one), capped so lambda dt stays in RK4's stable range."""
    loaded, control_model = models["panda"]
    theta_k0, theta_d0 = scenario.nominal_estimates(control_model, loaded, 0.3, seed=0)
    q = np.array(loaded.spec.ready_pose)
    gains, posture, details = abttc_default_gains(control_model, q, theta_k0, theta_d0, 1e-3)
    M = estimated_mass_matrix(control_model, q, theta_d0)
    eta = np.asarray(gains.eta)
    np.testing.assert_allclose(eta * np.diag(np.linalg.inv(M)), details["joint_bandwidth_used"],
                               rtol=1e-12)
    assert eta[0] > 20 * eta[-1]
    J = control_model.jacobian(q, theta_k0)
    fastest = np.max(np.real(np.linalg.eigvals(np.linalg.solve(M, np.diag(eta) + 15 * J.T @ J))))
    assert fastest * 1e-3 <= 0.25 + 1e-9
    assert posture is not None and posture.q_rest.size == 7  # redundant arm
    coarse, _, coarse_details = abttc_default_gains(control_model, q, theta_k0, theta_d0, 1e-2)
    assert coarse_details["joint_bandwidth_used"] < details["joint_bandwidth_used"]
    # the prior payload changes only the parameters of the last link's regrouped set
    change = payload_parameter_change(control_model, 1.0, 0.1)
    assert np.all(change >= 0) and change.max() > 0.05
    assert np.all(np.asarray(gains.gamma_d) > 0) and np.all(np.asarray(gains.gamma_k) > 0)


# --------------------------------------------------------------------------- closed loop


# Measured (seed 0, 1 kg payload, 0.1 m tool, 30 % parameter error, 3.5 s, dt = 1 ms): max
# |x - x_d| over 2-3.5 s was panda 0.54, ur5 0.26, xarm7 0.68, z1 0.52 and space robot 0.044 mm;
# the same runs with adaptation switched off (Gamma -> 0) keep 7.6, 6.5, 11.8, 43 and 1.2 mm.
# Bounds: 2 mm on the arms (3x the worst measured value, 3x below the best unadapted one) and
# 0.2 mm on the space robot (4.5x its measured value, 6x below its unadapted error).
TRACKING_BOUND = {"space_robot_2link": 2e-4}
ARM_TRACKING_BOUND = 2e-3  # m


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_abttc_tracks_every_robot_under_payload_and_tool_uncertainty(models, name):
    loaded, control_model = models[name]
    config = scenario.ScenarioConfig(robot=name, payload=1.0, tool_offset=_tool(name),
                                     param_error=0.3, duration=3.5)
    built = scenario.build_scenario(config, loaded, control_model)
    result = built.simulate()
    metrics = built.metrics(result)
    assert not result.diverged, result.divergence_reason
    after = result.t >= 2.0
    assert result.error[after].max() < TRACKING_BOUND.get(name, ARM_TRACKING_BOUND)
    assert metrics["within_effort_limits"] is True and metrics["max_torque_ratio"] < 1.0
    # V2 never increases (Lyapunov, no disturbance): up to RK4 round-off relative to V2(0)
    assert metrics["lyapunov_max_increase"] <= 1e-9 * max(result.lyapunov[0], 1.0)
