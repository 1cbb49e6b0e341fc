"""Pose tasks: the orientation error of `controllers.task` and the desired orientations of
`orientation`, checked against finite differences, and ABTTC / AJAC tracking position and
orientation with their Lyapunov functions non-increasing (the derivation holds on SO(3))."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import adaptive_tracking as at
from adaptive_tracking.controllers.base import Measurement, Reference
from adaptive_tracking.controllers.task import PoseTask, orientation_error_angle
from adaptive_tracking.controllers.default_gains import abttc_default_gains, ajac_default_gains
from adaptive_tracking.exceptions import TaskSpecError, TrajectoryError
from adaptive_tracking.simulation.metrics import compute_metrics
from adaptive_tracking.references.orientation import OrientationReference, PoseTrajectory
from adaptive_tracking.references.trajectories import Blend

H = 1e-6


def _rotation_rate(R_minus, R_plus, h):
    """World angular velocity from a central difference of R(t)."""
    dR = (R_plus - R_minus) / (2 * h)
    W = dR @ (0.5 * (R_plus + R_minus)).T
    return 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])


def test_desired_orientation_rates_match_finite_differences():
    rng = np.random.default_rng(3)
    R0 = pin.exp3(rng.normal(size=3))
    start = R0 @ pin.exp3(np.array([0.2, -0.3, 0.1]))
    reference = OrientationReference(R0, axis=(0.3, 0.1, 1.0), rate=0.4, start=start,
                                     blend_time=1.5)
    R_start, omega_start, _ = reference.sample(0.0)
    np.testing.assert_allclose(R_start, start, atol=1e-12)
    np.testing.assert_allclose(omega_start, 0.4 * reference.axis, atol=1e-12)
    for t in (0.3, 0.9, 1.4, 2.5):
        R, omega, domega = reference.sample(t)
        np.testing.assert_allclose(
            omega, _rotation_rate(reference.sample(t - H)[0], reference.sample(t + H)[0], H),
            atol=1e-7)
        np.testing.assert_allclose(
            domega, (reference.sample(t + H)[1] - reference.sample(t - H)[1]) / (2 * H), atol=1e-6)
    with pytest.raises(TrajectoryError, match="needs a blend time"):
        OrientationReference(R0, start=start)
    with pytest.raises(TrajectoryError, match="not a rotation matrix"):
        OrientationReference(2 * np.eye(3))


def test_orientation_error_rate_and_desired_rate_match_finite_differences():
    """z1_o' = E omega_e and r_o' along R(t) = Exp(omega t) R1 and a blended, rotating R_d(t)."""
    rng = np.random.default_rng(7)
    task = PoseTask(6)
    R1, Rd1 = pin.exp3(rng.normal(size=3) * 0.5), pin.exp3(rng.normal(size=3) * 0.5)
    omega = rng.normal(size=3)
    p, v, a = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)

    desired = OrientationReference(Rd1, axis=(0.2, -1.0, 0.4), rate=0.7,
                                   start=Rd1 @ pin.exp3(np.array([0.3, 0.1, -0.2])), blend_time=1.0)

    def errors(t):
        R = pin.exp3(omega * t) @ R1
        R_d, w_d, dw_d = desired.sample(t)  # analytic rates (checked in the test above)
        measurement = Measurement(np.zeros(1), np.zeros(1), p, np.concatenate((v, omega)), R)
        reference = Reference(p, np.concatenate((v, w_d)), np.concatenate((a, dw_d)), R_d)
        return task.errors(measurement, reference)

    t = 0.2
    z1, dz1, r, dr, _ = errors(t)
    z1_plus, _, r_plus, _, _ = errors(t + 1e-4)
    z1_minus, _, r_minus, _, _ = errors(t - 1e-4)
    np.testing.assert_allclose(dz1[3:], (z1_plus[3:] - z1_minus[3:]) / 2e-4, atol=1e-6)
    np.testing.assert_allclose(dr[3:], (r_plus[3:] - r_minus[3:]) / 2e-4, atol=1e-6)
    assert orientation_error_angle(R1, R1) == 0.0
    angle = 0.7
    assert orientation_error_angle(pin.exp3(np.array([0, 0, angle])) @ R1, R1) == pytest.approx(angle)


@pytest.fixture(scope="module")
def panda_pose():
    loaded = at.load("panda", task="pose")
    return loaded, at.PinocchioControlModel(loaded), at.PinocchioPlant.from_loaded(loaded)


def _pose_run(panda_pose, controller_name, theta_k0, theta_d0, duration, rate=0.0):
    loaded, model, plant = panda_pose
    q0 = np.array(loaded.spec.ready_pose)
    x0, _, R0 = plant.measure(q0, np.zeros(7))
    circle = at.Circle(center=x0 + np.array([0.0, -0.05, 0.0]), radius=0.05, omega=1.0,
                       phase=np.pi / 2)  # starts at x0
    trajectory = PoseTrajectory(Blend(circle, x0, 1.0),
                                OrientationReference(R0, axis=(0, 0, 1), rate=rate))
    rule = abttc_default_gains if controller_name == "abttc" else ajac_default_gains
    gains, posture, _ = rule(model, q0, theta_k0, theta_d0, 1e-3)
    cls = at.ABTTC if controller_name == "abttc" else at.AJAC
    controller = cls(model, gains, theta_k0, theta_d0, posture=posture)
    truth = at.Truth(model.nominal_kinematic_parameters(), model.nominal_dynamic_parameters())
    result = at.simulate(plant, controller, trajectory, duration, truth=truth, q0=q0)
    return controller, result


@pytest.mark.parametrize("name", ["abttc", "ajac"])
def test_exact_estimates_track_position_and_orientation(panda_pose, name):
    _, model, _ = panda_pose
    _, result = _pose_run(panda_pose, name, model.nominal_kinematic_parameters(),
                          model.nominal_dynamic_parameters(), 1.5)
    assert not result.diverged
    assert result.error.max() < 1e-7
    assert result.extras["orientation_error"].max() < 1e-6
    assert result.q.shape[1] == 7 and result.x.shape[1] == 3 and result.dx.shape[1] == 6


@pytest.mark.slow
@pytest.mark.parametrize("name", ["abttc", "ajac"])
def test_lyapunov_function_never_increases_on_a_pose_task(panda_pose, name):
    """Wrong lengths and inertias, a rotating desired orientation: V2 (ABTTC) and V (AJAC)
    still never increase, and Theorem 1 bounds ABTTC's integral of |z1|^2."""
    _, model, _ = panda_pose
    rng = np.random.default_rng(5)
    theta_k0 = model.nominal_kinematic_parameters() * (1 + 0.05 * rng.uniform(-1, 1, model.n_kinematic))
    theta_d0 = model.nominal_dynamic_parameters() * (1 + 0.2 * rng.uniform(-1, 1, model.n_dynamic))
    controller, result = _pose_run(panda_pose, name, theta_k0, theta_d0, 2.0, rate=0.2)
    assert not result.diverged
    V = result.lyapunov
    assert V[0] > 1e-6  # the run starts away from the truth: something to decrease
    assert np.max(np.diff(V)) <= 1e-9 * V[0]
    assert V[-1] < V[0]
    metrics = compute_metrics(result, controller)
    assert metrics["rms_orientation_error_tail"] is not None
    assert metrics["max_orientation_error_tail"] >= metrics["rms_orientation_error_tail"]
    if name == "abttc":
        assert result.ise <= controller.theorem1_bound(V[0])


def test_pose_task_grammar():
    from adaptive_tracking.model.robots import parse_task

    assert parse_task("pose") == ("xyz", "xyz")
    assert parse_task("xy,rx,ry,rz") == ("xy", "xyz")
    assert parse_task("xyz") == ("xyz", "")
    assert parse_task("xyzrz") == ("xyz", "z")  # a subset (tests/test_task_subsets.py)
    with pytest.raises(TaskSpecError, match="bad task axes"):
        parse_task("xxrz")
    loaded = at.load("ur5", task="pose")
    assert loaded.task_rows.tolist() == [0, 1, 2, 3, 4, 5] and loaded.m == 6


def test_pose_runs_draw_an_orientation_figure(panda_pose, tmp_path):
    from adaptive_tracking.viz.figures import write_figures

    _, model, _ = panda_pose
    _, result = _pose_run(panda_pose, "abttc", model.nominal_kinematic_parameters(),
                          model.nominal_dynamic_parameters(), 0.3, rate=0.2)
    written = write_figures(tmp_path, {"abttc": result})
    assert tmp_path / "orientation_error.png" in written
    assert (tmp_path / "orientation_error.png").stat().st_size > 10_000


def test_pose_replays_draw_a_triad_riding_on_the_task_point(panda_pose, tmp_path):
    from adaptive_tracking.viz.replay import ReplayRun, replay_summary, write_replay

    loaded, model, _ = panda_pose
    _, result = _pose_run(panda_pose, "abttc", model.nominal_kinematic_parameters(),
                          model.nominal_dynamic_parameters(), 0.3, rate=0.2)
    common = dict(label="ABTTC", robot=loaded.spec, t=result.t, q=result.q, x=result.x,
                  x_d=result.x_d)
    with_triad = replay_summary(write_replay(tmp_path / "pose.html", [ReplayRun(
        **common, rotation=result.extras["rotation"])]))
    without = replay_summary(write_replay(tmp_path / "plain.html", [ReplayRun(**common)]))
    assert any(path.endswith("/task_frame") for path in with_triad["objects"])
    assert not any(path.endswith("/task_frame") for path in without["objects"])
    assert set(with_triad["clips"]) - set(without["clips"]) == {
        next(path for path in with_triad["objects"] if path.endswith("/task_frame"))}
    triad_clip = with_triad["clips"][next(iter(set(with_triad["clips"]) - set(without["clips"])))]
    assert triad_clip["tracks"] == [".position", ".quaternion"]
