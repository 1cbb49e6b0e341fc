"""Friction and armature in the MODEL (dynamics.JointTerms): the extended Slotine-Li regressor
against Pinocchio's crba / Coriolis / gravity plus the joint terms, the rank of the new columns,
the parameter names and truths, and the Lyapunov argument of the dynamics module docstring on a
closed loop (a plant with viscous + tanh Coulomb friction + armature: V2 never increases with
the columns, and does increase without them)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from adaptive_tracking.model import robots
from adaptive_tracking.controllers import ABTTC, AJAC
from adaptive_tracking.model.dynamics import JointTerms
from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.controllers.gains import ABTTCGains, AJACGains
from adaptive_tracking.model.pinocchio_model import PinocchioControlModel
from adaptive_tracking.simulation import PinocchioPlant, Truth, simulate
from adaptive_tracking.simulation.friction import JointFriction
from adaptive_tracking.space_robot import PAPER_EXPERIMENT
from adaptive_tracking.references.trajectories import Circle

WIDTH = 0.05


@pytest.fixture(scope="module")
def panda():
    return robots.load("panda")


@pytest.fixture(scope="module")
def panda_models(panda):
    rigid = PinocchioControlModel(panda, unknown_tool_offset=True, samples=150)
    full = PinocchioControlModel(panda, unknown_tool_offset=True, samples=150,
                                 joint_terms=JointTerms(coulomb_width=WIDTH))
    return rigid, full


def _symmetric(M):
    return np.triu(M) + np.triu(M, 1).T


def test_extended_regressor_matches_crba_coriolis_gravity_plus_joint_terms(panda, panda_models):
    _, model = panda_models
    friction = JointFriction(coulomb=(1, 2, 1, 2, 1, 0.5, 0.3), viscous=0.5, armature=0.1)
    theta = model.true_dynamic_parameters(panda.model, friction)
    truth = pin.Model(panda.model)
    truth.armature = np.full(7, 0.1)
    data = truth.createData()
    rng = np.random.default_rng(4)
    coulomb = np.array([1, 2, 1, 2, 1, 0.5, 0.3])
    for q in robots.sample_configurations(truth, 20, seed=5):
        dq, v, a = rng.standard_normal((3, 7))
        M = _symmetric(pin.crba(truth, data, q))  # armature included
        C = pin.computeCoriolisMatrix(truth, data, q, dq)
        g = pin.computeGeneralizedGravity(truth, data, q)
        reference = M @ a + C @ v + g + 0.5 * v + coulomb * np.tanh(v / WIDTH)
        assert np.max(np.abs(model.dynamic_regressor(q, dq, v, a) @ theta - reference)) < 1e-11
        full = model.dynamic.full_regressor(q, dq, v, a)
        assert np.max(np.abs(full @ model.dynamic.full_parameters(truth, friction) - reference)) < 1e-11


def test_new_columns_are_independent_except_two_armatures(panda_models):
    rigid, model = panda_models
    names = model.dynamic_parameter_names
    assert rigid.n_dynamic == 43
    for kind in ("viscous", "coulomb"):
        assert [n for n in names if n.endswith("." + kind)] == [
            f"panda_joint{i}.{kind}" for i in range(1, 8)]
    # The rank, by numpy's SVD on a fresh stack (not the QR that chose the base): each viscous
    # and Coulomb column adds one; the armature of joints 1 and 2 lies in the span of the
    # rigid-body columns (link inertias about those axes enter like rotor inertia), the other
    # five add one each: 43 + 14 + 5.
    dynamic = model.dynamic
    rng = np.random.default_rng(7)
    stack = np.vstack([dynamic.full_regressor(q, *rng.standard_normal((3, 7)))
                       for q in dynamic.coordinates.random_configurations(120, seed=9)])
    rank = np.linalg.matrix_rank
    rigid_columns = stack[:, :70]
    assert rank(rigid_columns) == 43
    added = [rank(np.hstack([rigid_columns, stack[:, [70 + i]]])) - 43 for i in range(7)]
    assert added == [0, 0, 1, 1, 1, 1, 1]
    assert rank(stack) == model.n_dynamic == 43 + 14 + 5
    # the rigid part of the model is unchanged: same columns, same values
    rng = np.random.default_rng(0)
    q = robots.sample_configurations(rigid.loaded.model, 1, seed=2)[0]
    dq, v, a = rng.standard_normal((3, 7))
    nominal = model.nominal_dynamic_parameters()
    assert np.allclose(model.dynamic_regressor(q, dq, v, a) @ nominal,
                       rigid.dynamic_regressor(q, dq, v, a) @ rigid.nominal_dynamic_parameters()
                       + rigid.loaded.model.damping * v
                       + rigid.loaded.model.friction * np.tanh(v / WIDTH), atol=1e-11)


def test_truth_from_a_plant_friction_and_unmodelled_terms(panda, panda_models):
    rigid, model = panda_models
    friction = JointFriction(coulomb=1.0, viscous=0.5, armature=0.1)
    plant = PinocchioPlant.from_loaded(panda, friction=friction)
    by_description = model.true_dynamic_parameters(panda.model, friction)
    by_plant = model.true_dynamic_parameters(panda.model, plant.friction)
    assert np.array_equal(by_description, by_plant)
    index = model.dynamic_parameter_names.index("panda_joint4.viscous")
    assert by_plant[index] == pytest.approx(0.5)
    # a rigid model leaves the given terms out (unmodelled) but still refuses a model whose
    # own armature it has no column for
    assert np.allclose(rigid.true_dynamic_parameters(panda.model, friction),
                       rigid.true_dynamic_parameters(panda.model))
    with_armature = pin.Model(panda.model)
    with_armature.armature = np.full(7, 0.1)
    with pytest.raises(ParameterError, match="armature"):
        rigid.true_dynamic_parameters(with_armature)
    with pytest.raises(ParameterError, match="width"):
        JointTerms(coulomb_width=0.0)


HEAVY = dict(coulomb=(3.0, 2.0, 1.5), viscous=8.0, armature=3.0)


def _friction_loop(controller_class, joint_terms, duration=1.5, coulomb=(3.0, 2.0, 1.5),
                   viscous=(2.0, 1.0, 0.5), armature=0.5):
    """The space robot (paper's start) on a plant with viscous, tanh Coulomb (the model's width)
    and armature; wrong initial estimates; returns the result."""
    loaded = robots.load("space_robot_2link")
    model = PinocchioControlModel(loaded, samples=120, joint_terms=joint_terms)
    friction = JointFriction(coulomb=coulomb, viscous=viscous, armature=armature,
                             coulomb_model="tanh", coulomb_width=WIDTH)
    plant = PinocchioPlant.from_loaded(loaded, friction=friction)
    theta_k = model.true_kinematic_parameters(loaded.model, loaded.frame_id)
    theta_d = model.true_dynamic_parameters(loaded.model, plant.friction)
    rng = np.random.default_rng(1)
    theta_d0 = theta_d * (1 + 0.3 * rng.uniform(-1, 1, theta_d.size)) + 0.2 * rng.uniform(-1, 1, theta_d.size)
    theta_k0 = np.array(PAPER_EXPERIMENT.theta_k_hat0)
    if controller_class is ABTTC:
        controller = ABTTC(model, ABTTCGains(mu0=0.0, nu0=0.0), theta_k0, theta_d0)
    else:
        controller = AJAC(model, AJACGains(k=20.0), theta_k0, theta_d0)
    return simulate(plant, controller, Circle(radius=1.8), duration, dt=1e-3,
                    q0=PAPER_EXPERIMENT.q0, truth=Truth(theta_k, theta_d), log_every=1e-3)


@pytest.mark.parametrize("controller_class, heavy", [(ABTTC, False), (AJAC, False), (ABTTC, True)])
def test_lyapunov_never_increases_with_friction_and_armature_in_plant_and_model(controller_class,
                                                                               heavy):
    result = _friction_loop(controller_class, JointTerms(coulomb_width=WIDTH),
                            **(HEAVY if heavy else {}))
    assert not result.diverged
    V = result.lyapunov
    assert np.max(np.diff(V)) <= 1e-9 * V[0]
    assert V[-1] < 0.9 * V[0]


def test_without_the_columns_the_same_plant_makes_v2_increase():
    """The negative control: the armature's (M + A) phi' and the viscous F_v phi are then
    unmodelled, and V2 rises at times. (Unmodelled friction alone is largely dissipative: with
    the lighter friction of the test above V2 happens to keep falling without the columns.)"""
    result = _friction_loop(ABTTC, None, **HEAVY)
    assert np.max(np.diff(result.lyapunov)) > 1e-6 * result.lyapunov[0]
