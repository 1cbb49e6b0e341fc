"""OnlineController: a controller in the user's own loop. It reproduces the simulator's
sampled-data mode, refuses bad measurements and bad timing without touching its state, and its
checkpoints restore a run exactly."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import adaptive_tracking as at
from adaptive_tracking.controllers.base import Controller
from adaptive_tracking.exceptions import (
    ControllerOutputError,
    ControllerTimingError,
    MeasurementError,
    ParameterError,
)
from adaptive_tracking.scenario import build_scenario

RATE = 1000.0


@pytest.fixture(scope="module")
def panda(robot_models, panda_scenario_config):
    loaded, control_model = robot_models["panda"]
    return build_scenario(dataclasses.replace(panda_scenario_config, duration=20.0), loaded,
                          control_model)


def _user_loop(scenario, duration, online=None, q=None, dq=None, t0=0.0, record=None):
    """What a user writes: measure, step, hold the torque for one period (the plant advanced by
    the project's PlantStepper, as a real robot would move)."""
    plant = scenario.plant
    online = online or at.OnlineController(scenario.controller, RATE)
    stepper = at.PlantStepper(plant)
    q = scenario.placement.q0.copy() if q is None else q
    dq = scenario.placement.dq0.copy() if dq is None else dq
    ticks = int(round(duration * RATE))
    for tick in range(ticks + 1):
        t = t0 + tick / RATE
        x, dx = plant.measure(q, dq)
        tau = online.step(t, at.Measurement(q, dq, x, dx), scenario.placement.reference.sample(t))
        if record is not None:
            record.append((t, q.copy(), plant.saturate(tau)))
        if tick == ticks:
            break
        q, dq = stepper.advance(t, q, dq, tau, 1.0 / RATE)
    return online, q, dq


@pytest.mark.slow
def test_a_user_loop_reproduces_simulate_sampled_at_1khz(panda):
    """20 s of panda through OnlineController.step in a plain loop equals simulate(rate=1000)."""
    result = panda.simulate()
    assert not result.diverged
    record: list = []
    online, q, dq = _user_loop(panda, 20.0, record=record)
    stride = int(round(panda.config.log_every * RATE))
    t = np.array([r[0] for r in record])[::stride]
    joints = np.array([r[1] for r in record])[::stride]
    torques = np.array([r[2] for r in record])[::stride]
    np.testing.assert_allclose(t, result.t, atol=1e-12)
    np.testing.assert_allclose(joints, result.q, atol=1e-12, rtol=0)
    np.testing.assert_allclose(torques, result.tau, atol=1e-12, rtol=0)
    # the log holds the state each torque came from (before that call's update)
    last = panda.controller.unpack(online.last_state)
    np.testing.assert_allclose(last["theta_k_hat"], result.theta_k_hat[-1], atol=1e-12, rtol=0)
    np.testing.assert_allclose(last["theta_d_hat"], result.theta_d_hat[-1], atol=1e-12, rtol=0)
    # the loop did track (the comparison is not between two failures)
    assert result.error[-1] < 1e-3


def _measurement(scenario, q=None):
    q = scenario.placement.q0 if q is None else q
    dq = np.zeros(scenario.plant.n)
    x, dx = scenario.plant.measure(q, dq)
    return at.Measurement(q.copy(), dq, x, dx)


def test_bad_measurements_are_refused_and_leave_the_state_alone(panda):
    online = at.OnlineController(panda.controller, RATE)
    reference = panda.placement.reference.sample(0.0)
    online.step(0.0, _measurement(panda), reference)
    before = online.state
    good = _measurement(panda)
    with pytest.raises(MeasurementError, match=r"measurement q has shape \(6,\), expected \(7,\)"):
        online.step(0.001, dataclasses.replace(good, q=good.q[:6]), reference)
    bad_x = good.x.copy()
    bad_x[1] = np.nan
    with pytest.raises(MeasurementError, match=r"measurement x = \[.*nan.*\] is not finite"):
        online.step(0.001, dataclasses.replace(good, x=bad_x), reference)
    bad_dq = good.dq.copy()
    bad_dq[3] = np.inf
    with pytest.raises(MeasurementError, match="measurement dq"):
        online.step(0.001, dataclasses.replace(good, dq=bad_dq), reference)
    np.testing.assert_array_equal(online.state, before)
    assert online.steps == 1


def test_timing_late_calls_are_integrated_honestly_or_refused(panda):
    online = at.OnlineController(panda.controller, RATE, max_late_periods=5)
    reference = panda.placement.reference
    measurement = _measurement(panda)
    online.step(0.0, measurement, reference.sample(0.0))
    start = online.last_state.copy()
    rate0 = (online.state - start) * RATE  # the state rate the first call held
    online.step(0.003, measurement, reference.sample(0.003))  # 3 periods late
    # the state the second torque came from: the first state advanced over 3 ms, not 1 ms
    np.testing.assert_allclose(online.last_state, start + 0.003 * rate0, rtol=0, atol=1e-15)
    before = online.state
    with pytest.raises(ControllerTimingError, match="does not come after"):
        online.step(0.003, measurement, reference.sample(0.003))
    with pytest.raises(ControllerTimingError, match=r"10\.0 periods after the previous one"):
        online.step(0.013, measurement, reference.sample(0.013))
    np.testing.assert_array_equal(online.state, before)
    online.resume(0.5)  # after a pause: restart the clock, keep the estimates
    online.step(0.5, measurement, reference.sample(0.5))
    np.testing.assert_array_equal(online.last_state, before)


def test_checkpoint_written_to_disk_restores_the_run_exactly(panda, tmp_path):
    first: list = []
    online, q, dq = _user_loop(panda, 0.3)
    path = online.save(tmp_path / "abttc.json")
    _user_loop(panda, 0.2, online=online, q=q, dq=dq, t0=0.301, record=first)

    fresh = at.OnlineController(panda.controller, RATE)
    fresh.load(path)
    second: list = []
    _user_loop(panda, 0.2, online=fresh, q=q, dq=dq, t0=0.301, record=second)
    np.testing.assert_array_equal(np.array([r[2] for r in first]), np.array([r[2] for r in second]))
    np.testing.assert_array_equal(online.state, fresh.state)

    other = at.OnlineController(at.AJAC(panda.control_model, None, panda.theta_k0, panda.theta_d0),
                                RATE)
    with pytest.raises(ParameterError, match="checkpoint is for controller='abttc'"):
        other.load(path)
    with pytest.raises(ParameterError, match="cannot read checkpoint"):
        other.load(tmp_path / "missing.json")


def test_estimates_are_named_copies_and_reset_restarts(panda):
    online = at.OnlineController(panda.controller, RATE)
    _user_loop(panda, 0.05, online=online)
    estimates = online.estimates
    assert set(estimates) == {"theta_k_hat", "mu", "theta_d_hat", "nu"}
    assert estimates["theta_k_hat"].size == panda.controller.n_kinematic
    estimates["theta_k_hat"][:] = 123.0
    assert not np.any(online.estimates["theta_k_hat"] == 123.0)
    assert not np.allclose(online.estimates["theta_d_hat"], panda.theta_d0)  # it adapted
    online.reset()
    np.testing.assert_array_equal(online.state, panda.controller.initial_state())
    assert online.time is None and online.steps == 0
    with pytest.raises(ParameterError, match="state must be"):
        online.state = np.zeros(3)


class _Exploding(Controller):
    """A controller whose torque becomes NaN after its first call."""

    name = "exploding"

    def __init__(self, model) -> None:
        super().__init__(model)
        self.calls = 0

    def initial_state(self):
        return np.zeros(2)

    def output(self, t, measurement, reference, state):
        self.calls += 1
        tau = np.full(self.n, np.nan if self.calls > 1 else 1.0)
        return tau, np.ones(2)

    def lyapunov(self, *args):
        return 0.0

    def unpack(self, state):
        return {"theta_k_hat": state[:1], "theta_d_hat": state[1:]}


def test_non_finite_output_is_refused_and_torque_is_clipped(panda):
    online = at.OnlineController(_Exploding(panda.control_model), RATE, effort_limit=0.25)
    tau = online.step(0.0, _measurement(panda), panda.placement.reference.sample(0.0))
    np.testing.assert_array_equal(tau, np.full(7, 0.25))
    before = online.state
    with pytest.raises(ControllerOutputError, match="non-finite torque"):
        online.step(0.001, _measurement(panda), panda.placement.reference.sample(0.001))
    np.testing.assert_array_equal(online.state, before)
    with pytest.raises(ParameterError, match="rate"):
        at.OnlineController(panda.controller, 0.0)
