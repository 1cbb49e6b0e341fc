"""The camera measurement model (simulation.sensors): frame timing and latency, the
constant-velocity Kalman filter (exact on constant velocity through latency, noise reduced,
seeded), and its place in the simulator (sampled mode only; logs keep the true position)."""

from __future__ import annotations

import numpy as np
import pytest

from adaptive_tracking.controllers import Measurement
from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.simulation.sensors import CameraModel, camera_model

TICK = 1e-3


def _feed(camera, position, duration, velocity=None):
    """Run the camera over control ticks with x = position(t); returns t, x_hat, x'_hat."""
    out_t, out_x, out_v = [], [], []
    for k in range(int(round(duration / TICK)) + 1):
        t = k * TICK
        x = np.atleast_1d(position(t)).astype(float)
        dx = np.zeros_like(x) if velocity is None else np.atleast_1d(velocity(t)).astype(float)
        seen = camera(t, Measurement(np.zeros(2), np.zeros(2), x, dx))
        out_t.append(t)
        out_x.append(seen.x)
        out_v.append(seen.dx)
    return np.array(out_t), np.array(out_x), np.array(out_v)


def test_constant_velocity_is_tracked_exactly_through_latency_and_between_frames():
    camera = CameraModel(rate=100.0, latency=0.01)
    speed = np.array([0.1, -0.05, 0.02])
    t, x, v = _feed(camera, lambda t: speed * t, 2.0, velocity=lambda t: speed)
    late = t > 1.0
    assert np.max(np.abs(x[late] - speed * t[late, None])) < 1e-7
    assert np.max(np.abs(v[late] - speed)) < 1e-6


def test_a_step_is_seen_only_after_the_next_frame_plus_the_latency():
    camera = CameraModel(rate=100.0, latency=0.01)
    t, x, _ = _feed(camera, lambda t: 0.0 if t < 0.5 - 1e-9 else 0.01, 1.0)
    moved = t[np.flatnonzero(np.abs(x[:, 0]) > 1e-6)[0]]
    assert moved == pytest.approx(0.5 + 0.01)


def test_noise_is_reduced_and_seeded():
    runs = []
    for seed in (3, 3, 4):
        camera = CameraModel(rate=100.0, latency=0.01, noise=2e-4, seed=seed)
        _, x, v = _feed(camera, lambda t: np.zeros(3), 5.0)
        runs.append((x, v))
    x, v = runs[0]
    settled = slice(1000, None)
    # x is predicted 10-20 ms ahead (latency plus the time since the frame), which adds the
    # velocity noise times that; the velocity is far less noisy than a finite difference
    assert np.std(x[settled]) < 1.3 * 2e-4
    assert np.std(v[settled]) < 0.01  # m/s: a finite difference of the frames gives 0.028
    still = CameraModel(rate=100.0, noise=2e-4, seed=3)  # no latency: the noise is reduced
    _, x0, _ = _feed(still, lambda t: np.zeros(3), 5.0)
    assert np.std(x0[settled]) < 0.95 * 2e-4
    assert np.array_equal(runs[0][0], runs[1][0])
    assert not np.array_equal(runs[0][0], runs[2][0])


def test_bad_camera_settings_and_pose_tasks_are_refused():
    assert camera_model(None) is None
    with pytest.raises(ParameterError, match="camera rate"):
        camera_model(None, latency=0.01)
    with pytest.raises(ParameterError, match="camera rate"):
        CameraModel(rate=0.0)
    with pytest.raises(ParameterError, match="latency"):
        CameraModel(rate=100.0, latency=-1.0)
    camera = CameraModel(rate=100.0)
    with pytest.raises(ParameterError, match="pose"):
        camera(0.0, Measurement(np.zeros(2), np.zeros(2), np.zeros(3), np.zeros(6), np.eye(3)))


def test_the_simulator_feeds_the_camera_to_the_controller_and_logs_the_truth():
    from adaptive_tracking.experiments.paper import paper_setup, run_controller  # noqa: F401
    from adaptive_tracking.controllers import ABTTC
    from adaptive_tracking.controllers.gains import ABTTCGains
    from adaptive_tracking.simulation import simulate

    setup = paper_setup(case=1, model_path="urdf")

    def run(camera, mode="sampled"):
        controller = ABTTC(setup.control_model, ABTTCGains(), setup.theta_k0, setup.theta_d0)
        return simulate(setup.plant, controller, setup.trajectory, 0.5, mode=mode,
                        rate=1000.0 if mode == "sampled" else None, q0=setup.q0,
                        measurement_model=camera)

    with pytest.raises(ParameterError, match="sampled mode"):
        run(CameraModel(rate=100.0), mode="continuous")
    ideal = run(None)
    # the paper's start (a large initial error, Table 2's stiff gains) is violent: a 100 Hz
    # camera with latency destabilises it, so the plumbing is checked with a fast, slightly
    # noisy camera (the 100 Hz study is benchmarks/friction_study.py, on the panda)
    camera = CameraModel(rate=1000.0, noise=1e-6, seed=1)
    seen = run(camera)
    assert not seen.diverged
    assert seen.meta["measurement_model"]["rate_hz"] == 1000.0
    # the log holds the plant's true x (not the camera's): measure it again from q, q'
    for i in (10, 30, 49):
        x, _ = setup.plant.measure(seen.q[i], seen.dq[i])
        assert np.allclose(seen.x[i], x, atol=1e-15)
    assert not np.allclose(seen.x, ideal.x)  # the controller did see something else
