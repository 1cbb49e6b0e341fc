"""Pose tasks on the 6-DOF light-wrist arms of issue 19 (tests/fixtures/arm6_*: continuous
joints 1, 4, 6, a 15 N m wrist pitch, 0.35-0.9 kg wrist links, a rotated hand, mimic fingers).

The divergence's cause was the default-gain rule: the weighted orientation rows' share of the
joint loop, M^-1 beta J^T J, is ~355 1/s on these wrists, above the whole step budget
(step_margin / dt = 250 1/s at 1 ms), so the step-stability cap dropped the joint bandwidth
from 100 1/s to 5e-4 1/s, eta by the same factor and Gamma_d (scaled by eta) with it: the
payload was never adapted and the arm ended 30-36 mm, 0.1 rad off. The rule now lowers the
orientation rows' beta first (controllers.default_gains.task_damping_rows)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from adaptive_tracking.controllers.default_gains import (
    DEFAULT_RULE,
    abttc_default_gains,
    ajac_default_gains,
)
from adaptive_tracking.scenario.build import ScenarioConfig, build_scenario

FIXTURES = Path(__file__).parent / "fixtures"


def _config(arm, **changes):
    """The run CLI's physics (the URDF's friction in the truth, joint terms, projection) with
    0.5 kg payload and 30 % parameter error, as issue 19 states the case."""
    settings = dict(robot=str(FIXTURES / f"{arm}.urdf"), frame="hand", task="pose",
                    payload=0.5, param_error=0.3, truth_friction="urdf", model_friction=True,
                    projection=True, duration=2.0)
    settings.update(changes)
    return ScenarioConfig(**settings)


@pytest.fixture(scope="module")
def spherical_scenario():
    return build_scenario(_config("arm6_spherical_wrist"))


def test_the_arms_have_the_traits_of_issue_19(spherical_scenario):
    scenario = spherical_scenario
    loaded = scenario.loaded
    assert loaded.model.nv == 6 and loaded.m == 6
    assert list(scenario.meta["joint_kinds"]) == [
        "continuous", "revolute", "revolute", "continuous", "revolute", "continuous"]
    assert sorted(loaded.locked_joints) == ["finger_left_joint", "finger_right_joint"]
    assert float(loaded.model.effortLimit[4]) == 15.0


@pytest.mark.parametrize("rule", [abttc_default_gains, ajac_default_gains])
def test_light_wrist_keeps_the_joint_bandwidth_and_lowers_only_orientation_damping(
        spherical_scenario, rule):
    """The orientation rows' beta (AJAC: K_v) is lowered, the position rows' and the joint
    bandwidth are kept, and the fastest joint-loop mode fits the step budget."""
    s = spherical_scenario
    gains, _, details = rule(s.control_model, s.placement.q_rest, s.theta_k0, s.theta_d0, 1e-3)
    assert details["joint_bandwidth_used"] == pytest.approx(DEFAULT_RULE.joint_bandwidth)
    rows = np.asarray(details["task_damping_rows"])
    task_damping = DEFAULT_RULE.beta if rule is abttc_default_gains else DEFAULT_RULE.ajac_k_v
    np.testing.assert_array_equal(rows[:3], task_damping)
    assert 0 < rows[3] < task_damping and np.all(rows[3:] == rows[3])
    np.testing.assert_allclose(gains.beta if rule is abttc_default_gains else gains.k_v, rows)
    # without the lowering the same arm had its bandwidth cut to ~5e-4 1/s
    from adaptive_tracking.controllers import default_gains

    M = default_gains.estimated_mass_matrix(s.control_model, s.placement.q_rest, s.theta_d0)
    J = s.control_model.jacobian(s.placement.q_rest, s.theta_k0).copy()
    J[3:] *= 0.1
    if rule is abttc_default_gains:  # the case: beta's rows alone exceed the whole budget
        full = default_gains._fastest_task_mode(M, J, np.full(6, DEFAULT_RULE.beta))
        assert full > DEFAULT_RULE.step_margin / 1e-3
    assert default_gains._fastest_task_mode(M, J, rows) < DEFAULT_RULE.step_margin / 1e-3


def test_position_task_gains_are_unchanged():
    """Only pose tasks have rows to lower: a position task keeps one scalar beta."""
    s = build_scenario(_config("arm6_spherical_wrist", task="xyz", duration=0.5))
    assert s.gain_details["task_damping_rows"] == [DEFAULT_RULE.beta] * 3
    assert s.controller.gains.beta == DEFAULT_RULE.beta


@pytest.mark.slow
def test_pose_task_under_payload_and_error_converges_with_v2_non_increasing():
    """Continuous controller, 0.5 kg unknown payload, 30 % parameter error: no divergence,
    V2 never rises (no torque saturates), and within 2 s the pose is within 2 mm / 5 mrad
    (it was 30-36 mm / 0.1 rad at 6 s before)."""
    scenario = build_scenario(_config("arm6_spherical_wrist"))
    result = scenario.simulate()
    metrics = scenario.metrics(result)
    assert not result.diverged
    assert metrics["within_effort_limits"]
    V = result.lyapunov
    assert np.max(np.diff(V)) <= 1e-9 * V[0]
    tail = result.t > 1.5
    assert result.error[tail].max() < 2e-3
    assert result.extras["orientation_error"][tail].max() < 5e-3


@pytest.mark.slow
def test_pose_task_sampled_at_1khz_with_coulomb_friction_converges():
    """Sampled at 1 kHz with 1 N m Coulomb friction in the truth on every joint."""
    scenario = build_scenario(_config("arm6_offset_wrist", rate=1000.0, friction="1"))
    result = scenario.simulate()
    assert not result.diverged
    tail = result.t > 1.5
    assert result.error[tail].max() < 2e-3
    assert result.extras["orientation_error"][tail].max() < 5e-3
