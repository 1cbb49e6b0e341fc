"""JointCoordinates: readable angles versus Pinocchio configurations (continuous joints as
(cos, sin)), integrate / difference on the manifold, valid random configurations within finite
bounds, clipping, and the refusal of joints that are not revolute, continuous or prismatic."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from random_chains import random_chain_model

from adaptive_tracking.model import robots
from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.model.joint_coordinates import JointCoordinates


def mixed_model():
    model, _ = random_chain_model(13, joints=6, continuous_probability=0.4)
    return model


def test_attributes_of_a_mixed_chain():
    model = mixed_model()
    coordinates = JointCoordinates(model)
    assert (coordinates.nq, coordinates.nv) == (model.nq, model.nv) and not coordinates.flat
    kinds = [model.joints[j].shortname() for j in range(1, model.njoints)]
    expected = [("Unbounded" in kind or kind.startswith("JointModelRUB")) for kind in kinds]
    np.testing.assert_array_equal(coordinates.continuous, expected)
    assert coordinates.kinds.count("continuous") == model.nq - model.nv
    assert np.all(np.isfinite(coordinates.lower)) and np.all(np.isfinite(coordinates.upper))
    np.testing.assert_array_equal(coordinates.lower[coordinates.continuous], -np.pi)
    np.testing.assert_array_equal(coordinates.upper[coordinates.continuous], np.pi)


def test_configuration_and_angles_are_inverse_and_match_pinocchio():
    model = mixed_model()
    coordinates = JointCoordinates(model)
    rng = np.random.default_rng(0)
    angles = rng.uniform(-3.0, 3.0, (20, model.nv))
    q = coordinates.configuration(angles)
    assert q.shape == (20, model.nq)
    np.testing.assert_allclose(coordinates.angles(q), angles, atol=1e-15)
    neutral = pin.neutral(model)
    for row, configuration in zip(angles, q):
        assert pin.isNormalized(model, configuration, 1e-14)
        # the readable angles are the tangent displacement from neutral (|angle| < pi)
        np.testing.assert_allclose(pin.difference(model, neutral, configuration), row, atol=1e-14)
        np.testing.assert_allclose(pin.integrate(model, neutral, row), configuration, atol=1e-15)


def test_integrate_and_difference_are_pinocchios_and_inverse():
    model = mixed_model()
    coordinates = JointCoordinates(model)
    rng = np.random.default_rng(1)
    q0, q1 = coordinates.random_configurations(2, seed=4)
    v = rng.standard_normal(model.nv)
    np.testing.assert_allclose(coordinates.integrate(q0, v), pin.integrate(model, q0, v), atol=0)
    np.testing.assert_allclose(coordinates.difference(q0, q1), pin.difference(model, q0, q1), atol=0)
    np.testing.assert_allclose(coordinates.integrate(q0, coordinates.difference(q0, q1)), q1, atol=1e-14)
    # a continuous joint goes the short way round: from 3 rad to -3 rad is +0.28, not -6
    index = int(np.flatnonzero(coordinates.continuous)[0])
    a, b = np.zeros(model.nv), np.zeros(model.nv)
    a[index], b[index] = 3.0, -3.0
    step = coordinates.difference(coordinates.configuration(a), coordinates.configuration(b))
    assert step[index] == pytest.approx(2 * np.pi - 6.0, abs=1e-12)


def test_flat_model_is_plain_arithmetic():
    model = robots.load("ur5").model
    coordinates = JointCoordinates(model)
    assert coordinates.flat and not coordinates.continuous.any()
    q0, q1 = coordinates.random_configurations(2, seed=2)
    np.testing.assert_array_equal(coordinates.difference(q0, q1), q1 - q0)
    np.testing.assert_array_equal(coordinates.integrate(q0, q1), q0 + q1)
    np.testing.assert_array_equal(coordinates.angles(q0), q0)
    np.testing.assert_array_equal(coordinates.configuration(q0), q0)


def test_flat_samples_are_the_historical_draws():
    """For a model without continuous joints the samples are exactly what sample_configurations
    drew before continuous joints were supported, so base-parameter selections do not move."""
    model = robots.load("panda").model
    lower, upper = np.array(model.lowerPositionLimit), np.array(model.upperPositionLimit)
    rng = np.random.default_rng(5)
    expected = lower + (upper - lower) * rng.random((30, model.nq))
    np.testing.assert_array_equal(JointCoordinates(model).random_configurations(30, seed=5), expected)


def test_random_configurations_are_valid_within_bounds_and_seeded():
    model = mixed_model()
    coordinates = JointCoordinates(model)
    samples = coordinates.random_configurations(400, seed=7, margin=0.1)
    assert samples.shape == (400, model.nq)
    np.testing.assert_array_equal(samples, coordinates.random_configurations(400, seed=7, margin=0.1))
    angles = coordinates.angles(samples)
    # the margin keeps bounded joints away from their limits; continuous joints have none
    shrink = np.where(coordinates.continuous, 0.0, 0.1) * (coordinates.upper - coordinates.lower)
    assert np.all(angles >= coordinates.lower + shrink - 1e-12)
    assert np.all(angles <= coordinates.upper - shrink + 1e-12)
    for q in samples:
        assert pin.isNormalized(model, q, 1e-12)
    # continuous angles cover their range (the same law as pin.randomConfiguration's)
    continuous = angles[:, coordinates.continuous]
    assert continuous.min() < -3.0 and continuous.max() > 3.0


def test_hand_built_unbounded_joint_with_infinite_limits_samples_finite_values():
    """pin.randomConfiguration returns NaN/inf on a hand-built model with infinite limits."""
    model = pin.Model()
    joint = model.addJoint(0, pin.JointModelRUBZ(), pin.SE3.Identity(), "spin")
    model.addJoint(joint, pin.JointModelPX(), pin.SE3.Identity(), "slide")  # limits +-inf
    coordinates = JointCoordinates(model)
    samples = coordinates.random_configurations(50, seed=0)
    assert np.all(np.isfinite(samples))
    np.testing.assert_array_equal(coordinates.lower, [-np.pi, -np.pi])


def test_clip_clips_bounded_and_renormalises_continuous():
    model = mixed_model()
    coordinates = JointCoordinates(model)
    q = coordinates.random_configurations(1, seed=3)[0]
    bounded = np.flatnonzero(~coordinates.continuous)
    angles = coordinates.angles(q)
    angles[bounded[0]] = coordinates.upper[bounded[0]] + 1.0
    wild = coordinates.configuration(angles)
    cos_index = model.joints[1 + int(np.flatnonzero(coordinates.continuous)[0])].idx_q
    wild[cos_index:cos_index + 2] *= 3.0  # off the circle, same angle
    clipped = coordinates.clip(wild)
    assert pin.isNormalized(model, clipped, 1e-14)
    result = coordinates.angles(clipped)
    assert result[bounded[0]] == coordinates.upper[bounded[0]]
    np.testing.assert_allclose(np.delete(result, bounded[0]), np.delete(angles, bounded[0]), atol=1e-14)
    assert coordinates.within_limits(clipped) and not coordinates.within_limits(wild)


@pytest.mark.parametrize("joint, name", [(pin.JointModelSpherical(), "Spherical"),
                                         (pin.JointModelPlanar(), "Planar"),
                                         (pin.JointModelFreeFlyer(), "FreeFlyer")])
def test_unsupported_joints_are_refused_by_name(joint, name):
    model = pin.Model()
    first = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "yaw")
    model.addJoint(first, joint, pin.SE3.Identity(), "ball")
    with pytest.raises(ParameterError, match=f"'ball' \\(JointModel{name}\\)"):
        JointCoordinates(model)


def test_wrong_sizes_are_refused():
    coordinates = JointCoordinates(mixed_model())
    with pytest.raises(ParameterError, match="joint coordinates"):
        coordinates.configuration(np.zeros(coordinates.nq))
    with pytest.raises(ParameterError, match="configuration of"):
        coordinates.angles(np.zeros(coordinates.nv))


def test_pinocchio_mimic_joints_are_refused_by_name():
    """pin 4.1 builds JointModelMimic only when asked (mimic=True); robots.load never does (it
    locks mimic joints off the chain and refuses them on it), a hand-built model is refused."""
    from pathlib import Path

    path = Path(__file__).parent / "fixtures" / "arm5_continuous_prismatic.urdf"
    model = pin.buildModelFromUrdf(str(path), mimic=True)
    with pytest.raises(ParameterError, match="'finger_right_joint' \\(JointModelMimic\\)"):
        JointCoordinates(model)
