"""Task axes as any subset of position and orientation (`--task xyrz`, `xyzrz`, `rxry`):
the subset's orientation error (controllers.task.SubsetPoseTask) against finite differences,
its agreement with the three-axis error where they must agree, the task grammar, and a
planar arm tracking a circle with a turning yaw with V2 non-increasing."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import adaptive_tracking as at
from adaptive_tracking.controllers.base import Measurement, Reference
from adaptive_tracking.controllers.task import (
    PoseTask,
    SubsetPoseTask,
    orientation_error_angle,
)
from adaptive_tracking.references.orientation import OrientationReference

H = 1e-5


def _errors_along(task, t, R1, omega, desired, p, v, a):
    R = pin.exp3(omega * t) @ R1
    R_d, w_d, dw_d = desired.sample(t)
    measurement = Measurement(np.zeros(1), np.zeros(1), p, np.concatenate((v, omega)), R)
    reference = Reference(p, np.concatenate((v, w_d)), np.concatenate((a, dw_d)), R_d)
    return task.errors(measurement, reference), measurement, reference


@pytest.mark.parametrize("axes", ["z", "x", "xy", "yz"])
def test_subset_error_rates_match_finite_differences(axes):
    """z1_o' = G omega_e and r_o' (which uses G') along a general 3-D motion, and J_task's
    rows are G J_w with J_task' = d/dt J_task."""
    rng = np.random.default_rng(11)
    task = SubsetPoseTask(6, axes)
    R1, Rd1 = pin.exp3(rng.normal(size=3) * 0.4), pin.exp3(rng.normal(size=3) * 0.4)
    omega = rng.normal(size=3)
    p, v, a = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    desired = OrientationReference(Rd1, axis=(0.2, -1.0, 0.4), rate=0.7,
                                   start=Rd1 @ pin.exp3(np.array([0.3, 0.1, -0.2])),
                                   blend_time=1.0)
    t = 0.3
    (z1, dz1, r, dr, aux), _, _ = _errors_along(task, t, R1, omega, desired, p, v, a)
    (z1_p, _, r_p, _, aux_p), _, _ = _errors_along(task, t + H, R1, omega, desired, p, v, a)
    (z1_m, _, r_m, _, aux_m), _, _ = _errors_along(task, t - H, R1, omega, desired, p, v, a)
    assert z1.shape == (3 + len(axes),)
    np.testing.assert_allclose(dz1, (z1_p - z1_m) / (2 * H), atol=1e-7)
    np.testing.assert_allclose(dr[3:], (r_p[3:] - r_m[3:]) / (2 * H), atol=1e-7)  # orientation
    np.testing.assert_allclose(aux[1], (aux_p[0] - aux_m[0]) / (2 * H), atol=1e-7)  # G'
    J = rng.normal(size=(6, 4))
    J_rate = rng.normal(size=(6, 4))
    J_task, J_task_rate = task.jacobian(J, J_rate, aux)
    assert J_task.shape == (3 + len(axes), 4)
    np.testing.assert_allclose(J_task[3:], aux[0] @ J[3:])
    np.testing.assert_allclose(J_task_rate[3:], aux[1] @ J[3:] + aux[0] @ J_rate[3:])


def test_one_axis_error_is_the_angle_about_that_world_axis():
    """On a rotation about z the yaw error is the angle itself (not its sine), G is the axis,
    and rotations about perpendicular axes are not seen; two axes keep the three-axis rows."""
    task = SubsetPoseTask(6, "z")
    R_d = pin.exp3(np.array([0.1, -0.2, 0.3]))
    for angle in (0.2, 1.2, -2.5):
        R = pin.exp3(np.array([0.0, 0.0, angle])) @ R_d
        measurement = Measurement(np.zeros(1), np.zeros(1), np.zeros(3), np.zeros(6), R)
        reference = Reference(np.zeros(3), np.zeros(6), np.zeros(6), R_d)
        z1, _, _, _, (G, _) = task.errors(measurement, reference)
        assert z1[3] == pytest.approx(task.scale * angle, abs=1e-12)
        np.testing.assert_allclose(G, task.scale * np.array([[0.0, 0.0, 1.0]]), atol=1e-12)
        assert orientation_error_angle(R, R_d, "z") == pytest.approx(abs(angle), abs=1e-12)
    tilted = pin.exp3(np.array([0.4, -0.3, 0.0])) @ R_d  # a swing: no twist about z
    measurement = Measurement(np.zeros(1), np.zeros(1), np.zeros(3), np.zeros(6), tilted)
    reference = Reference(np.zeros(3), np.zeros(6), np.zeros(6), R_d)
    assert task.errors(measurement, reference)[0][3] == pytest.approx(0.0, abs=1e-15)
    assert orientation_error_angle(tilted, R_d, "xy") == pytest.approx(0.5, abs=1e-12)
    turned = pin.exp3(np.array([0.0, 0.0, 0.9])) @ R_d  # about the free axis: no error
    assert orientation_error_angle(turned, R_d, "xy") == pytest.approx(0.0, abs=1e-12)
    full, pair = PoseTask(6), SubsetPoseTask(6, "xy")
    R = pin.exp3(np.array([0.3, 0.2, -0.5])) @ R_d
    measurement = Measurement(np.zeros(1), np.zeros(1), np.zeros(3), np.zeros(6), R)
    np.testing.assert_allclose(pair.errors(measurement, reference)[0],
                               full.errors(measurement, reference)[0][:5], atol=1e-15)


def test_task_grammar_takes_any_subset():
    from adaptive_tracking.model.robots import parse_task

    assert parse_task("pose") == ("xyz", "xyz")
    assert parse_task("xyzrxryrz") == ("xyz", "xyz")
    assert parse_task("xyrz") == ("xy", "z")
    assert parse_task("xyzrz") == ("xyz", "z")
    assert parse_task("x,y,rx,ry") == ("xy", "xy")
    assert parse_task("xyz") == ("xyz", "")
    loaded = at.load("space_robot_2link", task="xyrz")
    assert loaded.task_rows.tolist() == [0, 1, 3, 4, 5]
    assert loaded.rotation_axes == "z" and loaded.m == 5 and loaded.m_task == 3
    model = at.PinocchioControlModel(loaded)
    assert model.m_task == 3


@pytest.mark.slow
def test_planar_arm_tracks_a_circle_with_a_turning_yaw_and_v2_never_rises():
    """space_robot_2link (a planar 3R arm) on x, y, yaw: a square 3 x 3 task. Wrong lengths
    and inertias, the yaw turning at 0.05 rad/s: V2 never rises, the errors shrink."""
    from adaptive_tracking.scenario.build import ScenarioConfig, build_scenario

    scenario = build_scenario(ScenarioConfig(
        robot="space_robot_2link", task="xyrz", orientation_rate=0.05, param_error=0.2,
        duration=2.0))
    assert scenario.controller.task.m_task == 3 and scenario.controller.posture is None
    result = scenario.simulate()
    assert not result.diverged
    V = result.lyapunov
    assert V[0] > 1e-8
    assert np.max(np.diff(V)) <= 1e-9 * V[0]
    R_d = result.extras["rotation_d"]  # past the 1 s blend the reference turns at 0.05 rad/s
    after_blend = int(np.searchsorted(result.t, 1.0 + 1e-9))
    assert orientation_error_angle(R_d[-1], R_d[after_blend], "z") == pytest.approx(
        0.05 * (result.t[-1] - result.t[after_blend]), rel=1e-9)
    tail = result.t > 1.5
    assert result.error[tail].max() < 1e-3
    assert result.extras["orientation_error"][tail].max() < 2e-3


def test_square_pose_paths_near_a_singularity_are_refused_before_the_run():
    """On a square task the reference fixes the joint path: the pose path check
    (scenario.pose_path) refuses the turning yaw that folds the planar arm's elbow (it
    diverged at 3.3 s with the torques at their limit) and a spherical wrist held straight,
    and accepts a slower turn."""
    from adaptive_tracking.exceptions import TrajectoryError
    from adaptive_tracking.scenario.build import ScenarioConfig, build_scenario

    with pytest.raises(TrajectoryError, match=r"near a singularity at t=3\.2\d s"):
        build_scenario(ScenarioConfig(robot="space_robot_2link", task="xyrz",
                                      orientation_rate=0.2, duration=20.0))
    accepted = build_scenario(ScenarioConfig(robot="space_robot_2link", task="xyrz",
                                             orientation_rate=0.02, duration=20.0))
    pose_path = accepted.meta["pose_path"]
    assert pose_path["min_singular_value"] > pose_path["threshold"]
    from pathlib import Path

    arm = Path(__file__).parent / "fixtures" / "arm6_spherical_wrist.urdf"
    with pytest.raises(TrajectoryError, match=r"near a singularity at t=0\.00 s"):
        build_scenario(ScenarioConfig(robot=str(arm), frame="hand", task="pose", duration=1.0,
                                      rest_posture=(0.86, -0.61, -1.43, -3.04, 0.0, 2.59)))
