"""Physically consistent adaptation (controllers.physical): the pseudo-inertia map and its
gradient matrix against independent computations, the discrete update's positive definiteness
for any step, and on closed loops of ABTTC and AJAC (a plant with friction and armature the model
represents exactly) that V2 / V never increase with the Bregman term, that every logged
estimate is physical, and that the estimated mass matrix stays positive definite."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from adaptive_tracking.model import robots
from adaptive_tracking.controllers import ABTTC, AJAC
from adaptive_tracking.controllers.physical import (
    PhysicalAdaptation,
    gradient_matrix,
    is_positive_definite,
    link_parameters,
    log_det_divergence,
    pseudo_inertia,
)
from adaptive_tracking.model.dynamics import JointTerms
from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.controllers.gains import ABTTCGains, AJACGains
from adaptive_tracking.model.pinocchio_model import PinocchioControlModel
from adaptive_tracking.scenario.knowledge import perturbed_nominal_model
from adaptive_tracking.simulation import PinocchioPlant, Truth, simulate
from adaptive_tracking.simulation.friction import JointFriction
from adaptive_tracking.space_robot import PAPER_EXPERIMENT
from adaptive_tracking.references.trajectories import Circle

WIDTH = 0.05
GAMMA = 0.2  # per link: the natural law moves J by gamma J G J, fast on 5 kg links


def _random_inertia(rng):
    mass = rng.uniform(0.2, 3.0)
    rotation = pin.exp3(rng.normal(size=3))
    principal = rng.uniform(0.01, 0.1, 3)
    principal[2] = rng.uniform(abs(principal[0] - principal[1]) + 1e-3, principal[0] + principal[1])
    return pin.Inertia(mass, rng.normal(scale=0.1, size=3),
                       rotation @ np.diag(principal) @ rotation.T)


def test_pseudo_inertia_is_the_second_moment_and_round_trips():
    """J = int [r; 1][r; 1]^T dm: for a point mass m at p it is m [p; 1][p; 1]^T, and sums
    of point masses add; link_parameters inverts pseudo_inertia."""
    rng = np.random.default_rng(0)
    points = rng.normal(scale=0.2, size=(5, 3))
    masses = rng.uniform(0.1, 1.0, 5)
    total = pin.Inertia.Zero()
    for m, p in zip(masses, points):
        total = total + pin.Inertia(m, p, np.zeros((3, 3)))
    J = pseudo_inertia(total.toDynamicParameters())
    expected = sum(m * np.outer(np.append(p, 1), np.append(p, 1)) for m, p in zip(masses, points))
    assert np.allclose(J, expected, atol=1e-12)
    for _ in range(20):
        p = _random_inertia(rng).toDynamicParameters()
        assert np.allclose(link_parameters(pseudo_inertia(p)), p, atol=1e-14)
        assert is_positive_definite(pseudo_inertia(p))


def test_gradient_matrix_represents_the_gradient_and_a_bad_inertia_is_not_physical():
    rng = np.random.default_rng(1)
    for _ in range(20):
        g, p = rng.normal(size=(2, 10))
        assert np.trace(gradient_matrix(g) @ pseudo_inertia(p)) == pytest.approx(g @ p, abs=1e-12)
    # a rod's inertia that breaks the triangle inequality (I_zz > I_xx + I_yy)
    assert not is_positive_definite(pseudo_inertia([1, 0, 0, 0, 0.01, 0, 0.01, 0, 0, 0.03]))


def test_the_discrete_update_stays_positive_definite_for_any_step_and_matches_the_flow():
    rng = np.random.default_rng(2)
    p = _random_inertia(rng).toDynamicParameters()
    E = np.eye(10)
    for step in (1e-3, 1.0, 1e3):
        law = PhysicalAdaptation(E, 1, p, gamma_links=50.0, step=step, leakage=2.0,
                                 prior=1.2 * p)
        for _ in range(50):
            g = rng.normal(scale=100, size=10)
            after = p + step * law.rate(p, g)
            assert is_positive_definite(pseudo_inertia(after))
    # for small steps it is the continuous law (first order in the step)
    g = rng.normal(size=10)
    continuous = PhysicalAdaptation(E, 1, p, gamma_links=1.0).rate(p, g)
    discrete = PhysicalAdaptation(E, 1, p, gamma_links=1.0, step=1e-6).rate(p, g)
    assert np.allclose(discrete, continuous, rtol=1e-4, atol=1e-12)
    # the natural law's divergence rate is gamma g^T (pi* - pi) (module docstring)
    truth = _random_inertia(rng).toDynamicParameters()
    h = 1e-7
    rate = continuous
    d = (log_det_divergence(pseudo_inertia(truth), pseudo_inertia(p + h * rate))
         - log_det_divergence(pseudo_inertia(truth), pseudo_inertia(p - h * rate))) / (2 * h)
    assert d == pytest.approx(g @ (truth - p), rel=1e-5)


def test_joint_terms_never_go_negative_and_bad_starts_are_refused():
    E = np.eye(12)
    p = np.concatenate([_random_inertia(np.random.default_rng(3)).toDynamicParameters(),
                        [0.0, 0.5]])
    law = PhysicalAdaptation(E, 1, p, gamma_links=1.0, gamma_terms=10.0, step=1e-3)
    rate = law.rate(p, np.concatenate([np.zeros(10), [5.0, 1e4]]))
    after = p + 1e-3 * rate
    # clipped at the bound (a few ulps above it, so that rounding never goes below)
    assert after[10] == 0.0 and 0.0 <= after[11] <= 1e-14
    with pytest.raises(ParameterError, match="negative"):
        PhysicalAdaptation(E, 1, np.concatenate([p[:10], [-0.1, 0.0]]), gamma_links=1.0,
                           gamma_terms=1.0)
    with pytest.raises(ParameterError, match="dynamic bounds"):
        from adaptive_tracking.controllers.projection import BoxBounds

        loaded = robots.load("space_robot_2link")
        model = PinocchioControlModel(loaded, samples=60)
        pi = model.dynamic.full_parameters()
        law = PhysicalAdaptation(model.dynamic.E, 3, pi, gamma_links=1.0)
        ABTTC(model, ABTTCGains(), np.array(PAPER_EXPERIMENT.theta_k_hat0), None, physical=law,
              dynamic_bounds=BoxBounds.around(law.base(pi), 1.0))


# --------------------------------------------------------------------------- closed loops

def _solid_space_robot():
    """The paper's space robot with its links made solids: its URDF links are flat laminae
    (I_zz = I_xx + I_yy), whose pseudo-inertia is singular (no log-det divergence; the law
    freezes such links). Each gets a thickness: I_xx, I_yy raised by 10 % of I_zz."""
    loaded = robots.load("space_robot_2link")
    model = pin.Model(loaded.model)
    for k in range(1, model.njoints):
        inertia = model.inertias[k]
        rotational = inertia.inertia.copy()
        rotational[0, 0] += 0.1 * rotational[2, 2]
        rotational[1, 1] += 0.1 * rotational[2, 2]
        model.inertias[k] = pin.Inertia(max(inertia.mass, 0.5), inertia.lever, rotational)
    return dataclasses.replace(loaded, model=model)


def _exact_structure():
    """(loaded, control model, plant, truth, pi0): the solid space robot whose truth has the
    model's own friction form (tanh Coulomb at the model's width), and a start 30 % off."""
    loaded = _solid_space_robot()
    model = PinocchioControlModel(loaded, samples=120, joint_terms=JointTerms(coulomb_width=WIDTH))
    friction = JointFriction(coulomb=(3.0, 2.0, 1.5), viscous=(2.0, 1.0, 0.5), armature=0.5,
                             coulomb_model="tanh", coulomb_width=WIDTH)
    plant = PinocchioPlant.from_loaded(loaded, friction=friction)
    full_true = model.dynamic.full_parameters(loaded.model, plant.friction)
    truth = Truth(model.true_kinematic_parameters(loaded.model, loaded.frame_id),
                  model.dynamic.E @ full_true, full_true)
    start = perturbed_nominal_model(loaded, 0.3, 0.0, 1)
    pi0 = model.dynamic.full_parameters(
        start, JointFriction(coulomb=1.0, viscous=0.3, armature=0.2).resolve(start))
    return loaded, model, plant, truth, pi0


def _physical_loop(controller_class, duration=1.5):
    loaded, model, plant, truth, pi0 = _exact_structure()
    law = PhysicalAdaptation(model.dynamic.E, loaded.model.njoints - 1, pi0, gamma_links=GAMMA,
                             gamma_terms=2.0)
    assert law.frozen.size == 0
    gains = ABTTCGains(mu0=0.0, nu0=0.0) if controller_class is ABTTC else AJACGains(k=20.0)
    controller = controller_class(model, gains, np.array(PAPER_EXPERIMENT.theta_k_hat0), None,
                                  physical=law)
    result = simulate(plant, controller, Circle(radius=1.8), duration, dt=1e-3,
                      q0=PAPER_EXPERIMENT.q0, truth=truth, log_every=1e-3)
    return result, law, model


@pytest.mark.slow
@pytest.mark.parametrize("controller_class", [ABTTC, AJAC])
def test_lyapunov_never_increases_under_the_physical_law_and_estimates_stay_physical(
        controller_class):
    result, law, model = _physical_loop(controller_class)
    assert not result.diverged
    V = result.lyapunov
    assert np.all(np.isfinite(V))
    assert np.max(np.diff(V)) <= 1e-9 * V[0]
    assert V[-1] < 0.9 * V[0]
    full = result.extras["full_dynamic_hat"]
    assert np.allclose(full @ law.E.T, result.theta_d_hat)
    assert min(law.link_minimum_eigenvalues(p).min() for p in full) > 0
    # the continuous-time projection of the joint terms is exact in continuous time only: an
    # RK4 step may overshoot 0 by part of one step's move (here ~5e-5); the sampled law's
    # max(x + T r, 0) is exact (the scenario test below)
    assert full[:, 30:].min() > -1e-4
    # and the estimates moved (the law acted)
    assert np.max(np.abs(full[-1] - full[0])) > 1e-3


def test_the_compiled_backend_covers_the_physical_law():
    """No refusal (tests/test_compiled_laws.py holds the compiled law to the Python one)."""
    pytest.importorskip("casadi")
    from adaptive_tracking.compiled.laws import check_supported

    loaded = robots.load("ur5")
    model = PinocchioControlModel(loaded, samples=60)
    pi = model.dynamic.full_parameters()
    law = PhysicalAdaptation(model.dynamic.E, loaded.model.njoints - 1, pi, gamma_links=1.0)
    controller = ABTTC(model, ABTTCGains(), model.nominal_kinematic_parameters(), None,
                       physical=law)
    check_supported(controller)


# --------------------------------------------------------------------------- on a scenario

def _mass_matrix_lowest_eigenvalues(control_model, theta_d, samples=1000):
    from adaptive_tracking.controllers.default_gains import estimated_mass_matrix

    configurations = control_model.coordinates.random_configurations(samples, seed=11)
    return np.array([np.linalg.eigvalsh(estimated_mass_matrix(control_model, q, theta_d))[0]
                     for q in configurations])


def _panda_scenario(law, duration=1.5):
    from adaptive_tracking.scenario.build import ScenarioConfig, build_scenario

    return build_scenario(ScenarioConfig(
        robot="panda", duration=duration, payload=1.0, tool_offset=(0.0, 0.0, 0.1),
        param_error=0.3, rate=1000.0, friction="1,0.5", armature="0.1", truth_friction="none",
        model_friction=True, projection=True, adaptation=law, log_every=0.01))


@pytest.mark.slow
def test_mass_matrix_stays_positive_definite_where_todays_law_makes_it_indefinite():
    """The panda (1 kg on 0.1 m, 30 % error, Coulomb 1, viscous 0.5, armature 0.1, 1 kHz) with
    adaptation 30x faster than the default (to see in 1.5 s what the default law shows after
    20-120 s): the base-parameter law leaves M_hat(q) indefinite on a large share of random
    configurations (43 % with today's defaults; most of them before the armature and viscous
    rows got their own rate, default_gains.joint_term_adaptation_gains, and the Coulomb width
    its 0.01 rad/s, which both keep its estimate closer to physical); the physical law with its default rates (which adapt the panda's torque
    error faster than today's) keeps it positive definite on all 1000, and every logged
    estimate physical (sampled law: joint terms exactly >= 0)."""
    plain = _panda_scenario("plain")
    c = plain.controller
    fast = dataclasses.replace(c.gains, gamma_d=tuple(30 * np.asarray(c.gains.gamma_d)))
    plain = dataclasses.replace(plain, controller=ABTTC(
        c.model, fast, c.theta_k0, c.theta_d0, posture=c.posture,
        kinematic_bounds=c.kinematic_bounds))
    result = plain.simulate()
    assert not result.diverged
    assert np.mean(_mass_matrix_lowest_eigenvalues(plain.control_model,
                                                   result.theta_d_hat[-1]) <= 0) > 0.3
    assert plain.metrics(result)["learning"]["payload_estimate_kg"] is None

    physical = _panda_scenario("physical")
    law = physical.controller.physical
    assert law.step == pytest.approx(1e-3)
    result = physical.simulate()
    assert not result.diverged
    full = result.extras["full_dynamic_hat"]
    assert all(law.physical(p) for p in full)
    assert full[:, 70:].min() >= 0.0
    assert np.max(np.abs(full[-1] - full[0])) > 1e-3  # it adapted
    assert np.all(_mass_matrix_lowest_eigenvalues(physical.control_model,
                                                  result.theta_d_hat[-1]) > 0)
    # what metrics.json reports of it
    learning = physical.metrics(result)["learning"]
    assert learning["estimates_physical_every_logged_tick"] is True
    error = learning["base_parameter_error"]
    assert error["end"] < error["start"] and error["fall_factor"] > 1
    prediction = learning["torque_prediction_rms_n_m"]
    assert np.mean(prediction["final_estimate"]) < 0.5 * np.mean(prediction["initial_estimate"])
    assert np.isfinite(learning["payload_estimate_kg"]) and learning["payload_true_kg"] == 1.0
    assert "payload" in learning["not_identifiable"]


def test_adaptation_choice_reaches_the_controller_and_the_command_line():
    from adaptive_tracking.commands.physics import add_physics_arguments, physics_fields
    from adaptive_tracking.scenario.adaptation import adaptation_of
    import argparse

    parser = argparse.ArgumentParser()
    add_physics_arguments(parser)
    assert physics_fields(parser.parse_args(["--adaptation", "physical"]))["adaptation"] == "physical"
    with pytest.raises(SystemExit):
        parser.parse_args(["--adaptation", "lmi"])

    class Config:
        projection = True
        adaptation = None

    assert adaptation_of(Config()) == "box"
    Config.adaptation = "bregman"
    with pytest.raises(ParameterError, match="adaptation"):
        adaptation_of(Config())
    scenario = _panda_scenario("physical", duration=0.05)
    assert scenario.controller.physical is not None
    assert scenario.controller.dynamic_bounds is None
    assert scenario.controller.kinematic_bounds is not None
    assert scenario.meta["physics"]["adaptation"] == "physical"
    assert np.allclose(scenario.controller.theta_d0, scenario.theta_d0)
    assert scenario.truth.theta_d_full is not None
    result = scenario.simulate()
    assert np.all(np.isfinite(result.lyapunov))


# --------------------------------------------------------------------------- composite adaptation

def test_momentum_regressors_give_the_momentum_and_the_rest_of_the_torque():
    """Y_p theta = (M + A) q' and Y_r theta = g - C^T q' + F_v q' + F_c tanh(q'/w) against
    Pinocchio's crba, computeCoriolisMatrix and gravity (M' = C + C^T)."""
    loaded = robots.load("panda")
    model = PinocchioControlModel(loaded, samples=100, joint_terms=JointTerms(coulomb_width=WIDTH))
    rng = np.random.default_rng(4)
    q = model.coordinates.random_configurations(1, seed=4)[0]
    dq = rng.normal(size=7)
    full = model.dynamic.full_parameters()
    full[70:77], full[77:84], full[84:91] = 0.1, 0.5, 1.0
    theta = model.dynamic.E @ full
    Y_p, Y_r = model.dynamic.momentum_regressors(q, dq)
    data = loaded.model.createData()
    M = pin.crba(loaded.model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    C = pin.computeCoriolisMatrix(loaded.model, loaded.model.createData(), q, dq)
    g = pin.computeGeneralizedGravity(loaded.model, loaded.model.createData(), q)
    assert np.allclose(Y_p @ theta, (M + 0.1 * np.eye(7)) @ dq, atol=1e-12)
    assert np.allclose(Y_r @ theta, g - C.T @ dq + 0.5 * dq + np.tanh(dq / WIDTH), atol=1e-8)


@pytest.mark.slow
@pytest.mark.parametrize("law, controller_class",
                         [("plain", ABTTC), ("physical", ABTTC), ("plain", AJAC)])
def test_composite_adaptation_keeps_v2_non_increasing_and_lowers_it_further(law,
                                                                             controller_class):
    """ABTTC with composite adaptation on the exact-structure loop: V2 never increases (the
    filters are outside V2; the new term adds -|W th_d~|^2 to V2'), and (base law) ends lower
    than without the prediction error, with a smaller base-parameter error."""
    from adaptive_tracking.controllers.composite import CompositeAdaptation

    loaded, model, plant, truth, pi0 = _exact_structure()
    composite = CompositeAdaptation(bandwidth=10.0, weight=1.0)
    theta_k0 = np.array(PAPER_EXPERIMENT.theta_k_hat0)
    gains = ABTTCGains(mu0=0.0, nu0=0.0) if controller_class is ABTTC else AJACGains(k=20.0)
    if law == "physical":
        physical = PhysicalAdaptation(model.dynamic.E, loaded.model.njoints - 1, pi0,
                                      gamma_links=GAMMA, gamma_terms=2.0)
        controller = controller_class(model, gains, theta_k0, None, physical=physical,
                                      composite=composite)
    else:
        controller = controller_class(model, gains, theta_k0, model.dynamic.E @ pi0,
                                      composite=composite)
    result = simulate(plant, controller, Circle(radius=1.8), 1.5, dt=1e-3,
                      q0=PAPER_EXPERIMENT.q0, truth=truth, log_every=1e-3)
    assert not result.diverged
    V = result.lyapunov
    assert np.max(np.diff(V)) <= 1e-9 * V[0]
    assert V[-1] < 0.9 * V[0]
    if law == "plain":
        without = simulate(plant, controller_class(model, gains, theta_k0,
                                                   model.dynamic.E @ pi0),
                           Circle(radius=1.8), 1.5, dt=1e-3, q0=PAPER_EXPERIMENT.q0, truth=truth,
                           log_every=1e-3)
        assert V[-1] < without.lyapunov[-1]
        error = np.linalg.norm(result.theta_d_hat[-1] - truth.theta_d)
        assert error < np.linalg.norm(without.theta_d_hat[-1] - truth.theta_d)
    with pytest.raises(ParameterError, match="bandwidth"):
        CompositeAdaptation(bandwidth=0.0)


def test_torque_prediction_filter_warm_up_is_the_whole_log_filter(monkeypatch, robot_models):
    """learning's prediction error starts its filter 20 time constants before the scored
    quarter: the same numbers as filtering the whole log, to exp(-20). A 12 s log of smooth
    joint motion and torques on panda (only t, q, q', tau are read)."""
    import types

    from adaptive_tracking.scenario import learning

    control_model = robot_models["panda"][1]
    t = np.arange(0.0, 12.0 + 1e-9, 0.01)
    phase = np.arange(1, 8)
    q = 0.3 * np.sin(np.outer(t, 0.5 * phase) + phase)
    dq = 0.3 * 0.5 * phase * np.cos(np.outer(t, 0.5 * phase) + phase)
    tau = 2.0 * np.cos(np.outer(t, 0.3 * phase))
    log = types.SimpleNamespace(t=t, q=q, dq=dq, tau=tau)
    rng = np.random.default_rng(0)
    estimates = [rng.normal(size=control_model.n_dynamic) for _ in range(2)]
    warm = learning.torque_prediction_rms_of(control_model, log, estimates)
    monkeypatch.setattr(learning, "FILTER_WARM_UP", 1e9)  # from the log's first sample
    whole = learning.torque_prediction_rms_of(control_model, log, estimates)
    for a, b in zip(warm, whole):
        np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-12)
    assert warm != whole  # the shortcut was taken (the numbers differ in their last digits)
