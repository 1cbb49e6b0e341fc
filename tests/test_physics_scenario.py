"""scenario.physics: the plant engine, truth friction, model joint terms, projection bounds and
camera wired into a built scenario; default bounds hold the truth and the initial estimates."""

from __future__ import annotations

import numpy as np
import pytest

from adaptive_tracking.io.choices import CONTROL_COULOMB_WIDTH
from adaptive_tracking.model.dynamics import JointTerms
from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.scenario import ScenarioConfig, build_scenario
from adaptive_tracking.scenario.physics import ARM_DEFAULT, PAPER_DEFAULT, Physics, apply_physics
from adaptive_tracking.simulation.friction import JointFriction
from adaptive_tracking.simulation.sensors import CameraModel


@pytest.fixture(scope="module")
def base():
    return build_scenario(ScenarioConfig(robot="panda", payload=1.0, tool_offset=(0, 0, 0.15),
                                         param_error=0.3, rate=1000.0, duration=1.0))


def test_defaults_for_arms_and_the_paper():
    # the controllers' Coulomb width (io.choices), narrower than identification's JointTerms()
    assert ARM_DEFAULT.model_terms == JointTerms(coulomb_width=CONTROL_COULOMB_WIDTH)
    assert CONTROL_COULOMB_WIDTH < JointTerms().coulomb_width and ARM_DEFAULT.projection
    assert PAPER_DEFAULT.model_terms is None and not PAPER_DEFAULT.projection


def test_apply_physics_wires_truth_model_bounds_and_camera(base):
    friction = JointFriction(coulomb=1.0, viscous=0.5, armature=0.1, coulomb_model="tanh")
    camera = CameraModel(rate=250.0, latency=0.004, noise=1e-4)
    physics = Physics(friction=friction, model_terms=JointTerms(), projection=True, camera=camera)
    scenario = apply_physics(base, physics)
    model = scenario.control_model
    names = model.dynamic_parameter_names
    assert scenario.truth.theta_d[names.index("panda_joint5.coulomb")] == pytest.approx(1.0)
    assert scenario.truth.theta_d[names.index("panda_joint5.viscous")] == pytest.approx(0.5)
    controller = scenario.controller
    for bounds, truth, start in ((controller.kinematic_bounds, scenario.truth.theta_k, scenario.theta_k0),
                                 (controller.dynamic_bounds, scenario.truth.theta_d, scenario.theta_d0)):
        assert bounds.contains(truth, inner=True) and bounds.contains(start)
    result = scenario.simulate()
    assert not result.diverged
    assert result.meta["physics"]["camera"]["rate_hz"] == 250.0
    assert result.meta["plant"]["friction"]["coulomb_Nm"] == [1.0] * 7
    error = np.linalg.norm(result.x - result.x_d, axis=1)
    assert error[-1] < 0.03  # tracking (it starts 3 cm off the path)
    # the same truth and start for AJAC, reusing the model
    ajac = apply_physics(base, physics, controller="ajac", control_model=model)
    assert ajac.controller.name == "ajac" and ajac.control_model is model
    assert np.array_equal(ajac.theta_d0, scenario.theta_d0)


def test_a_camera_needs_a_sampled_controller():
    continuous = build_scenario(ScenarioConfig(robot="panda", duration=0.1))
    scenario = apply_physics(continuous, Physics(camera=CameraModel(rate=100.0)))
    with pytest.raises(ParameterError, match="rate"):
        scenario.simulate()


def test_physics_of_a_config_reads_the_optional_fields_with_arm_and_paper_defaults():
    from types import SimpleNamespace

    from adaptive_tracking.scenario.physics import physics_of

    plain = physics_of(SimpleNamespace())
    assert plain.plant == "pinocchio" and plain.projection
    assert plain.model_terms == JointTerms(coulomb_width=CONTROL_COULOMB_WIDTH)
    assert plain.friction == JointFriction() and plain.camera is None
    paper = physics_of(SimpleNamespace(), paper=True)
    assert paper.model_terms is None and not paper.projection
    stated = physics_of(SimpleNamespace(plant="mujoco", friction="1,0.5", armature="0.1",
                                        model_friction=False, projection=False,
                                        camera_rate=100.0, camera_latency=0.01,
                                        camera_noise=2e-4, bounds=(("tool_reach", 0.2),)))
    assert stated.friction == JointFriction(coulomb=1.0, viscous=0.5, armature=0.1)
    assert stated.model_terms is None and not stated.projection
    assert stated.camera.rate == 100.0 and stated.bounds.tool_reach == 0.2
    with pytest.raises(ParameterError, match="unknown"):
        physics_of(SimpleNamespace(bounds=(("nonsense", 1.0),)))
    with pytest.raises(ParameterError, match="camera rate"):
        physics_of(SimpleNamespace(camera_noise=1e-4))
