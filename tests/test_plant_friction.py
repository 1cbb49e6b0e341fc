"""Friction and armature of the Pinocchio plant: the JointFriction description (validation, the
command-line form, URDF defaults versus explicit values) and the plant's q'' checked against
independent computations (M from crba of the unedited model, the friction torque by hand)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from adaptive_tracking import scenario
from adaptive_tracking.model import robots
from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.simulation import PinocchioPlant
from adaptive_tracking.simulation.friction import DEFAULT_COULOMB_WIDTH, JointFriction


@pytest.fixture(scope="module")
def panda():
    loaded = robots.load("panda")
    return loaded, scenario.build_true_plant(loaded, 1.0, (0.0, 0.0, 0.1), 0.05, seed=3)


# --------------------------------------------------------------------------- the description


@pytest.mark.parametrize("kwargs, message", [
    ({"coulomb": -1.0}, "coulomb=[-1.0] must be finite and >= 0"),
    ({"viscous": float("nan")}, "viscous=[nan] must be finite and >= 0"),
    ({"armature": (0.1, -0.2)}, "armature=[0.1, -0.2] must be finite and >= 0"),
    ({"coulomb": "lots"}, "coulomb='lots' is not a number"),
    ({"viscous": ()}, "viscous is empty"),
    ({"coulomb_width": 0.0}, "coulomb_width=0.0 must be > 0 rad/s"),
    ({"coulomb_width": "wide"}, "coulomb_width='wide' is not a number"),
    ({"coulomb_model": "lugre"}, "coulomb_model='lugre': use one of soft, tanh"),
])
def test_bad_friction_values_are_refused_in_one_line(kwargs, message):
    with pytest.raises(ParameterError) as error:
        JointFriction(**kwargs)
    assert message in str(error.value) and "\n" not in str(error.value)


@pytest.mark.parametrize("friction, armature, expected", [
    ("1", None, JointFriction(coulomb=1.0)),
    ("2,0.5", "0.1", JointFriction(coulomb=2.0, viscous=0.5, armature=0.1)),
    ("1:2:3,0", None, JointFriction(coulomb=(1.0, 2.0, 3.0), viscous=0.0)),
    (None, "0.1:0.2", JointFriction(armature=(0.1, 0.2))),
    (None, None, JointFriction()),
])
def test_command_line_form(friction, armature, expected):
    assert JointFriction.from_text(friction, armature) == expected


@pytest.mark.parametrize("friction, message", [
    ("1,2,3", "expected C or C,V"), ("1,", "expected C or C,V"), ("a", "bad Coulomb friction"),
    ("1,x", "bad viscous friction"), ("-1", "must be finite and >= 0"),
])
def test_bad_command_line_friction(friction, message):
    with pytest.raises(ParameterError, match=message):
        JointFriction.from_text(friction)


def test_urdf_values_by_default_explicit_values_replace_them(panda):
    """Panda's URDF says damping 0.003, friction 0: a field left None takes it, a given one
    replaces it on every joint, and a per-joint list must match the joint count."""
    _, true = panda
    assert np.all(true.model.damping == 0.003)  # what the URDF holds (Pinocchio parses it)
    default = JointFriction().resolve(true.model)
    np.testing.assert_array_equal(default.viscous, np.full(7, 0.003))
    np.testing.assert_array_equal(default.coulomb, np.zeros(7))
    assert default.sources == {"coulomb": "urdf", "viscous": "urdf", "armature": "model"}
    given = JointFriction(coulomb=1.0, viscous=tuple(range(7))).resolve(true.model)
    np.testing.assert_array_equal(given.viscous, np.arange(7.0))
    np.testing.assert_array_equal(given.coulomb, np.ones(7))
    np.testing.assert_array_equal(JointFriction.none().resolve(true.model).viscous, np.zeros(7))
    with pytest.raises(ParameterError, match="coulomb has 3 entries, the robot has 7 joints"):
        JointFriction(coulomb=(1.0, 1.0, 1.0)).resolve(true.model)


# --------------------------------------------------------------------------- the plant


def _independent_acceleration(model, q, dq, tau, armature):
    """(M + diag(A))^-1 (tau - rnea(q, q', 0)) on a model whose armature is zero."""
    data = model.createData()
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T + np.diag(armature)
    return np.linalg.solve(M, tau - pin.rnea(model, data, q, dq, np.zeros(model.nv)))


def test_friction_none_is_the_frictionless_plant_of_before(panda):
    """Backward compatible: no friction argument, the URDF's damping is not applied."""
    _, true = panda
    plant = PinocchioPlant(true.model, true.frame_id, true.task_rows)
    assert plant.model is true.model
    q, dq, tau = np.full(7, 0.3), np.full(7, 2.0), np.linspace(-5, 5, 7)
    np.testing.assert_array_equal(plant.acceleration(q, dq, tau),
                                  pin.aba(true.model, true.model.createData(), q, dq, tau))
    assert plant.describe()["friction"]["viscous_Nms_per_rad"] == [0.0] * 7


def test_viscous_coulomb_and_armature_against_independent_dynamics(panda):
    _, true = panda
    coulomb = np.array([1.0, 2.0, 0.5, 1.0, 0.3, 0.3, 0.2])
    friction = JointFriction(coulomb=tuple(coulomb), viscous=0.5, armature=0.1, coulomb_width=0.02,
                             coulomb_model="tanh")
    plant = PinocchioPlant.from_truth(true, friction=friction)
    assert plant.model is not true.model and np.all(true.model.armature == 0)  # caller untouched
    np.testing.assert_array_equal(plant.model.armature, np.full(7, 0.1))
    rng = np.random.default_rng(4)
    for q in robots.sample_configurations(true.model, 5, seed=6, margin=0.1):
        dq, tau = rng.uniform(-1, 1, 7), rng.uniform(-10, 10, 7)
        dq[0] = 1e-3  # one joint inside the smooth sign's width
        friction_torque = -0.5 * dq - coulomb * np.tanh(dq / 0.02)
        np.testing.assert_allclose(plant.friction_torque(dq), friction_torque, rtol=1e-15)
        expected = _independent_acceleration(true.model, q, dq, tau + friction_torque, np.full(7, 0.1))
        np.testing.assert_allclose(plant.acceleration(q, dq, tau), expected, rtol=1e-10, atol=1e-10)
        M = plant.mass_matrix(q)
        M0 = pin.crba(true.model, true.model.createData(), q)
        np.testing.assert_allclose(M, np.triu(M0) + np.triu(M0, 1).T + 0.1 * np.eye(7), atol=1e-13)


def test_coulomb_friction_dissipates_and_saturates(panda):
    """Away from rest the smooth sign is the sign: the friction torque is -F_c sgn(q') to
    tanh's precision, and it never adds energy (q'^T tau_f <= 0)."""
    _, true = panda
    plant = PinocchioPlant.from_truth(true, friction=JointFriction(coulomb=2.0, viscous=0.0,
                                                                   coulomb_model="tanh"))
    dq = np.array([1.0, -0.5, 0.2, -0.2, 1e-4, -1e-4, 0.0])
    torque = plant.friction_torque(dq)
    np.testing.assert_allclose(torque[:4], -2.0 * np.sign(dq[:4]), rtol=1e-7)
    assert abs(torque[4]) < 0.03 and torque[6] == 0.0
    assert dq @ torque <= 0
    assert DEFAULT_COULOMB_WIDTH == plant.friction.coulomb_width


def test_describe_says_what_the_truth_contains(panda):
    _, true = panda
    plant = PinocchioPlant.from_truth(true, friction=JointFriction(coulomb=1.0, armature=0.1))
    described = plant.describe()
    assert described["engine"] == "pinocchio"
    assert described["payload_kg"] == 1.0 and described["tool_offset_m"] == [0.0, 0.0, 0.1]
    assert described["length_factors"] == true.length_factors.tolist()
    friction = described["friction"]
    assert friction["coulomb_Nm"] == [1.0] * 7 and friction["viscous_Nms_per_rad"] == [0.003] * 7
    assert friction["armature_kgm2"] == [0.1] * 7
    assert friction["sources"] == {"coulomb": "given", "viscous": "urdf", "armature": "given"}
    assert friction["coulomb_model"].startswith("soft (MuJoCo frictionloss")
    with pytest.raises(ParameterError, match="friction must be a JointFriction"):
        PinocchioPlant.from_truth(true, friction=1.0)


def test_soft_coulomb_model_meets_its_definition(panda):
    """The "soft" model (MuJoCo's frictionloss) checked from its definition, with quantities
    computed here: the friction force f = M (q'' - a0) is zero on frictionless joints, within
    |f_i| <= F_i, equal to -(q''_i + b q'_i) / R_i inside the band and to -+F_i outside it,
    R_i = (1 - 0.9) / 0.9 (M0^-1)_ii at the neutral configuration; the line-search Newton
    fallback finds the same q''."""
    from adaptive_tracking.simulation import friction as module

    _, true = panda
    coulomb = np.array([1.0, 2.0, 0.0, 1.0, 0.5, 0.5, 0.5])
    plant = PinocchioPlant.from_truth(true, friction=JointFriction(coulomb=tuple(coulomb),
                                                                   viscous=0.5, armature=0.1))
    free = PinocchioPlant.from_truth(true, friction=JointFriction(coulomb=0.0, viscous=0.5,
                                                                  armature=0.1))
    M0 = plant.mass_matrix(pin.neutral(true.model))
    R = (1 - 0.9) / 0.9 * np.diag(np.linalg.inv(M0))
    b = 2.0 / (0.95 * 0.02)
    rng = np.random.default_rng(11)
    regimes = {"held": 0, "sliding": 0}
    for k, q in enumerate(robots.sample_configurations(true.model, 40, seed=12)):
        dq = rng.uniform(-1, 1, 7) * (0.0, 0.01, 0.3, 3.0)[k % 4]
        tau = rng.uniform(-4, 4, 7)
        a, a0 = plant.acceleration(q, dq, tau), free.acceleration(q, dq, tau)
        M = plant.mass_matrix(q)
        f = M @ (a - a0)
        assert abs(f[2]) < 1e-10
        for i in np.flatnonzero(coulomb):
            assert abs(f[i]) <= coulomb[i] * (1 + 1e-12)
            band = R[i] * coulomb[i]
            residual = a[i] + b * dq[i]
            if abs(residual) < band * (1 - 1e-9):
                assert f[i] == pytest.approx(-residual / R[i], rel=1e-9, abs=1e-10)
                regimes["held"] += 1
            else:
                assert f[i] == pytest.approx(-coulomb[i] * np.sign(residual), rel=1e-9)
                regimes["sliding"] += 1
        rows = np.flatnonzero(coulomb)
        newton = module.soft_coulomb_acceleration(M, a0, dq, rows, R[rows], coulomb[rows],
                                                  pattern_iterations=0)
        np.testing.assert_allclose(newton, a, rtol=0, atol=1e-10 * np.abs(a).max())
        guess = np.ones(rows.size)  # a wrong first pattern changes the path, not the answer
        guessed = module.soft_coulomb_acceleration(M, a0, dq, rows, R[rows], coulomb[rows],
                                                   zones=guess)
        np.testing.assert_allclose(guessed, a, rtol=0, atol=1e-10 * np.abs(a).max())
    assert min(regimes.values()) > 20  # both regimes were exercised


def test_mujoco_plant_without_mujoco_says_how_to_install(panda, monkeypatch):
    import sys

    from adaptive_tracking.simulation.engines import make_plant

    loaded, true = panda
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises ImportError
    with pytest.raises(ParameterError, match=r"needs the 'mujoco' package: pip install"):
        make_plant("mujoco", loaded, true)
