"""OnlineController(backend="compiled"): the controller's own laws as one compiled step give the
Python step's torques and states, with the same refusals, timing and checkpoints."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import adaptive_tracking as at
from adaptive_tracking.compiled import cache
from adaptive_tracking.controllers.inverse import DampedRightInverse
from adaptive_tracking.exceptions import (
    CompiledBackendUnsupported,
    MeasurementError,
    ParameterError,
    SingularJacobianError,
)
from adaptive_tracking.scenario import ScenarioConfig, build_scenario

RATE = 1000.0
TESTS = str(Path(__file__).parent) + "/"
TOLERANCE = 1e-9


@pytest.fixture(scope="module")
def space_robot():
    return build_scenario(ScenarioConfig(robot="space_robot_2link", payload=0.2, param_error=0.2,
                                         rate=RATE, duration=1.0))


@pytest.fixture
def interpreted(monkeypatch, tmp_path):
    """CasADi's interpreter: no compiler run, same expressions."""
    monkeypatch.setenv("ADAPTIVE_TRACKING_COMPILER", "none")
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(tmp_path / "cache"))


def closed_loop(scenario, onlines, ticks, t0=0.0, q=None, dq=None):
    """Drive the plant with the first controller's torque; every controller sees the same
    measurements. Returns (torques per controller (ticks, n), q, dq)."""
    plant = scenario.plant
    stepper = at.PlantStepper(plant)
    q = scenario.placement.q0.copy() if q is None else q
    dq = scenario.placement.dq0.copy() if dq is None else dq
    torques = [[] for _ in onlines]
    for tick in range(ticks):
        t = t0 + tick / RATE
        measurement = at.Measurement(q, dq, *plant.measure(q, dq))  # (x, dx[, R])
        reference = scenario.placement.reference.sample(t)
        for online, record in zip(onlines, torques):
            record.append(online.step(t, measurement, reference))
        q, dq = stepper.advance(t, q, dq, torques[0][-1], 1.0 / RATE)
    return [np.array(record) for record in torques], q, dq


def assert_same(python, compiled):
    scale = np.maximum(1.0, np.abs(python))
    assert np.max(np.abs(python - compiled) / scale) <= TOLERANCE


@pytest.mark.slow
def test_compiled_step_on_panda_gives_the_python_torques(robot_models, panda_scenario_config,
                                                         monkeypatch, tmp_path):
    """300 steps of panda's closed loop (payload, tool, 30 % error, null-space posture), the
    step compiled with the system compiler into a fresh cache, then loaded from it."""
    monkeypatch.delenv("ADAPTIVE_TRACKING_COMPILER", raising=False)
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(tmp_path / "cache"))
    if cache.find_compiler() is None:
        pytest.skip("no C compiler")
    loaded, control_model = robot_models["panda"]
    panda = build_scenario(dataclasses.replace(panda_scenario_config, duration=1.0), loaded,
                           control_model)
    python = at.OnlineController(panda.controller, RATE)
    compiled = at.OnlineController(panda.controller, RATE, backend="compiled")
    assert compiled.backend_info["mechanism"] == "compiled"
    again = at.OnlineController(panda.controller, RATE, backend="compiled")
    assert again.backend_info["cache_hit"] is True and again.backend_info["compile_s"] == 0.0
    (tau_python, tau_compiled), _, _ = closed_loop(panda, [python, compiled], 300)
    assert_same(tau_python, tau_compiled)
    np.testing.assert_allclose(compiled.state, python.state, rtol=0, atol=1e-9)
    assert not np.allclose(python.state, panda.controller.initial_state())  # it adapted


@pytest.mark.parametrize("name", ["abttc", "ajac"])
def test_interpreted_step_gives_the_python_torques_and_states(interpreted, space_robot, name):
    controller = at.controller_registry.get(name).build(
        space_robot.control_model, None, space_robot.theta_k0, space_robot.theta_d0) \
        if name == "ajac" else space_robot.controller
    python = at.OnlineController(controller, RATE)
    compiled = at.OnlineController(controller, RATE, backend="compiled")
    assert compiled.backend == "compiled" and compiled.backend_info["mechanism"] == "interpreted"
    assert python.backend_info == {"backend": "python"}
    (tau_python, tau_compiled), q, dq = closed_loop(space_robot, [python, compiled], 200)
    assert_same(tau_python, tau_compiled)
    np.testing.assert_allclose(compiled.state, python.state, rtol=0, atol=1e-12)
    assert np.max(np.abs(tau_python)) > 0.01  # a real torque, not two zeros
    # a call three periods late is integrated over the time that really elapsed, alike
    (late_python, late_compiled), _, _ = closed_loop(space_robot, [python, compiled], 1,
                                                     t0=0.202, q=q, dq=dq)
    assert_same(late_python, late_compiled)
    np.testing.assert_allclose(compiled.last_state, python.last_state, rtol=0, atol=1e-12)


def test_checkpoints_cross_backends(interpreted, space_robot, tmp_path):
    """A compiled run's checkpoint continues in a Python controller and vice versa."""
    compiled = at.OnlineController(space_robot.controller, RATE, backend="compiled")
    _, q, dq = closed_loop(space_robot, [compiled], 100)
    path = compiled.save(tmp_path / "compiled.json")
    python = at.OnlineController(space_robot.controller, RATE)
    python.load(path)
    again = at.OnlineController(space_robot.controller, RATE, backend="compiled")
    again.restore(python.checkpoint())
    (tau_python, tau_compiled), _, _ = closed_loop(space_robot, [python, again], 50,
                                                   t0=0.1, q=q, dq=dq)
    assert_same(tau_python, tau_compiled)
    assert python.steps == again.steps == 150


def test_refusals_and_singular_jacobian_match_the_python_step(interpreted, space_robot):
    python = at.OnlineController(space_robot.controller, RATE)
    compiled = at.OnlineController(space_robot.controller, RATE, backend="compiled")
    q = space_robot.placement.q0
    x, dx = space_robot.plant.measure(q, np.zeros(3))
    good = at.Measurement(q.copy(), np.zeros(3), x, dx)
    reference = space_robot.placement.reference.sample(0.0)
    messages = []
    for online in (python, compiled):
        online.step(0.0, good, reference)
        before = online.state
        with pytest.raises(MeasurementError) as refused:
            online.step(0.001, dataclasses.replace(good, dq=np.array([0.0, np.nan, 0.0])),
                        reference)
        messages.append(str(refused.value))
        # a stretched arm: J_hat is singular, the Python right inverse raises
        stretched = np.zeros(3)
        x0, dx0 = space_robot.plant.measure(stretched, np.zeros(3))
        with pytest.raises(SingularJacobianError) as singular:
            online.step(0.001, at.Measurement(stretched, np.zeros(3), x0, dx0), reference)
        messages.append(str(singular.value))
        np.testing.assert_array_equal(online.state, before)
    assert messages[:2] == messages[2:]


def test_interpreted_damped_step_gives_the_python_torques(interpreted, space_robot):
    """The damped inverse with its zone reaching the start (det(J J^T) = 1.8 < w0^2 = 2.25)."""
    damped = at.ABTTC(space_robot.control_model, space_robot.controller.gains,
                      space_robot.theta_k0, space_robot.theta_d0,
                      inverse=DampedRightInverse(w0=1.5, lambda_max=0.1))
    python = at.OnlineController(damped, RATE)
    compiled = at.OnlineController(damped, RATE, backend="compiled")
    (tau_python, tau_compiled), _, _ = closed_loop(space_robot, [python, compiled], 100)
    assert_same(tau_python, tau_compiled)
    np.testing.assert_allclose(compiled.state, python.state, rtol=0, atol=1e-12)


def test_interpreted_pose_step_gives_the_python_torques(interpreted):
    """A pose task (issue 19's 6-DOF arm, three continuous joints: square, the LU of J_hat) with
    a turning desired orientation: the measured and desired rotations enter the step."""
    scenario = build_scenario(ScenarioConfig(
        robot=TESTS + "fixtures/arm6_spherical_wrist.urdf", frame="hand", task="pose",
        payload=0.3, param_error=0.2, rate=RATE, orientation_rate=0.2, duration=1.0))
    python = at.OnlineController(scenario.controller, RATE)
    compiled = at.OnlineController(scenario.controller, RATE, backend="compiled")
    (tau_python, tau_compiled), _, _ = closed_loop(scenario, [python, compiled], 100)
    assert_same(tau_python, tau_compiled)
    np.testing.assert_allclose(compiled.state, python.state, rtol=0, atol=1e-12)
    assert np.max(np.abs(tau_python)) > 0.01


def test_what_the_compiled_laws_do_not_cover_is_refused(interpreted, space_robot):
    class TruncatedInverse(at.RightInverse):
        """An inverse the compiled laws do not know."""

    unknown = at.ABTTC(space_robot.control_model, space_robot.controller.gains,
                       space_robot.theta_k0, space_robot.theta_d0, inverse=TruncatedInverse())
    with pytest.raises(CompiledBackendUnsupported, match="the inverse TruncatedInverse"):
        at.OnlineController(unknown, RATE, backend="compiled")

    with pytest.raises(ParameterError, match="backend='fast': choose one of python, compiled"):
        at.OnlineController(space_robot.controller, RATE, backend="fast")


def test_without_casadi_the_compiled_step_says_so(monkeypatch, space_robot):
    from adaptive_tracking import compiled

    monkeypatch.setattr(compiled, "available", lambda: False)
    with pytest.raises(CompiledBackendUnsupported, match="CasADi is missing"):
        at.OnlineController(space_robot.controller, RATE, backend="compiled")


def test_the_whole_tick_call_refuses_and_clips_as_the_python_step(interpreted, space_robot):
    """The compiled backend's whole-tick path (float arrays on a position task) and its general
    path (signals given as lists) against the Python step: the same torque under an effort
    limit, the same refusal in the same order (a bad measurement is named before a timing
    error), a non-finite reference refused as a non-finite torque, the state unchanged."""
    from adaptive_tracking.exceptions import ControllerOutputError, ControllerTimingError

    limit = 0.05
    python = at.OnlineController(space_robot.controller, RATE, effort_limit=limit)
    compiled = at.OnlineController(space_robot.controller, RATE, effort_limit=limit,
                                   backend="compiled")
    assert compiled._advance is not None and python._advance is None
    (tau_python, tau_compiled), q, dq = closed_loop(space_robot, [python, compiled], 50)
    assert_same(tau_python, tau_compiled)
    assert np.max(np.abs(tau_python)) == pytest.approx(limit)  # the limit was reached
    x, dx = space_robot.plant.measure(q, dq)
    reference = space_robot.placement.reference.sample(0.05)
    as_lists = at.Measurement(q.tolist(), dq.tolist(), x.tolist(), dx.tolist())
    assert_same(python.step(0.05, at.Measurement(q, dq, x, dx), reference),
                compiled.step(0.05, as_lists, reference))  # the general path, same numbers
    outcomes = []
    for online in (python, compiled):
        before = online.state
        bad = at.Measurement(q, dq, np.array([np.inf, 0.0]), dx)
        with pytest.raises(MeasurementError) as first:  # bad AND earlier than the last call
            online.step(0.01, bad, reference)
        with pytest.raises(ControllerTimingError) as timing:
            online.step(0.01, at.Measurement(q, dq, x, dx), reference)
        nan_reference = dataclasses.replace(reference, ddx=np.array([np.nan, 0.0]))
        with pytest.raises(ControllerOutputError) as output:
            online.step(0.051, at.Measurement(q, dq, x, dx), nan_reference)
        np.testing.assert_array_equal(online.state, before)
        outcomes.append((str(first.value), str(timing.value), str(output.value)))
    assert outcomes[0] == outcomes[1]
