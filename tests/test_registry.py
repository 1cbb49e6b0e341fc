"""The controller registry: the one list of controllers the commands, scenarios and metrics use."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from adaptive_tracking.io.choices import CONTROLLER_NAMES
from adaptive_tracking.controllers import ABTTC, AJAC, registry
from adaptive_tracking.exceptions import GainError, ParameterError
from adaptive_tracking.controllers.gains import ABTTCGains, AJACGains
from adaptive_tracking.scenario import ScenarioConfig, build_scenario


def test_names_classes_and_gains():
    assert registry.names() == ("abttc", "ajac")
    assert registry.get("abttc").controller_class is ABTTC
    assert registry.get("ajac").gains_class is AJACGains
    assert "eta" in registry.get("abttc").gain_names()
    with pytest.raises(ParameterError, match="unknown controller 'pid': use one of abttc, ajac"):
        registry.get("pid")
    # the CLI spells the names without importing numpy: they must be the registry's
    assert CONTROLLER_NAMES == registry.names()


def test_default_rule_builds_a_controller_for_the_model(robot_models):
    loaded, model = robot_models["panda"]
    q_rest = np.array(loaded.spec.ready_pose)
    theta_k0, theta_d0 = model.nominal_kinematic_parameters(), model.nominal_dynamic_parameters()
    for name in registry.names():
        entry = registry.get(name)
        gains, posture, details = entry.default_gains(model, q_rest, theta_k0, theta_d0, 1e-3)
        assert isinstance(gains, entry.gains_class)
        controller = entry.build(model, gains, theta_k0, theta_d0, posture=posture)
        assert isinstance(controller, entry.controller_class)
        assert controller.posture is posture and posture is not None  # panda is redundant
        assert "joint_bandwidth_used" in details


def test_gain_overrides_are_validated_and_recorded():
    gains = registry.with_overrides(ABTTCGains(), {"eta": 400.0}, "--gains")
    assert gains.eta == 400.0 and gains.beta == ABTTCGains().beta
    with pytest.raises(GainError, match="--gains: unknown gain.s. kp; the gains are alpha, beta"):
        registry.with_overrides(ABTTCGains(), {"kp": 1.0}, "--gains")
    with pytest.raises(GainError):
        registry.with_overrides(ABTTCGains(), {"eta": -1.0}, "--gains")


def test_scenario_applies_gain_overrides(robot_models):
    loaded, model = robot_models["ur5"]
    config = ScenarioConfig(robot="ur5", duration=1.0, gains=(("alpha", 4.0),))
    built = build_scenario(config, loaded, model)
    assert built.controller.gains.alpha == 4.0
    assert built.gain_details["overrides"] == {"alpha": 4.0}
    default = build_scenario(dataclasses.replace(config, gains=()), loaded, model)
    assert default.controller.gains.alpha != 4.0
    np.testing.assert_array_equal(default.controller.gains.eta, built.controller.gains.eta)


def test_metrics_ask_capabilities_not_names():
    assert {"theorem1_bound", "guaranteed_l2_gain"} <= ABTTC.capabilities
    assert AJAC.capabilities == frozenset()
