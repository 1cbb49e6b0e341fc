"""The kinematic law's options against drift (controllers.excitation, the kinematic prediction
error of controllers.abttc / ajac): the Riccati form of the excitation state against the
information matrix it inverts (integrated independently), the leakage's direction (full where
nothing is excited, none along an excited direction), V2 (ABTTC) and V (AJAC) non-increasing on
an exact-structure loop where the proof says so (prediction error on; leakage on with the prior
at the truth), the unexcited directions held at the prior on a short panda run, and the runs
unchanged when the options are off."""

from __future__ import annotations

import numpy as np
import pytest

from adaptive_tracking.controllers import ABTTC, AJAC
from adaptive_tracking.controllers.excitation import ExcitationLeakage
from adaptive_tracking.controllers.gains import ABTTCGains, AJACGains
from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.model import robots
from adaptive_tracking.model.pinocchio_model import PinocchioControlModel
from adaptive_tracking.references.trajectories import Circle
from adaptive_tracking.simulation import PinocchioPlant, Truth, simulate
from adaptive_tracking.space_robot import PAPER_EXPERIMENT


def test_riccati_state_is_the_inverse_of_the_regularized_information_matrix():
    """S' = (S - eps S G^-1 S - S Y^T Y S) / T from S(0) = G / eps equals (R + eps G^-1)^-1
    with R' = (Y^T Y - R) / T integrated on its own (fine Euler steps of both)."""
    rng = np.random.default_rng(3)
    nk, m = 5, 3
    gain = rng.uniform(0.2, 3.0, nk)
    law = ExcitationLeakage(rate=0.5, threshold=0.05, window=2.0)
    law.set_up(nk, gain, np.zeros(nk))
    state = law.initial_state()
    R = np.zeros((nk, nk))
    h = 2e-4
    basis = rng.normal(size=(m, nk))
    for k in range(10000):  # 2 s, one direction left out of Y (column 4 never excited)
        Y = basis * np.sin(0.7 * k * h + np.arange(nk))
        Y[:, 4] = 0.0
        _, rate = law.leakage_and_rates(Y, np.zeros(nk), 1.0 / gain, state)
        state = state + h * rate
        R = R + h * (Y.T @ Y - R) / law.window
    S, _ = law.split(state)
    expected = np.linalg.inv(R + law.threshold * np.diag(1.0 / gain))
    assert np.allclose(S, S.T, rtol=0, atol=1e-12 * np.abs(S).max())
    assert np.max(np.abs(S - expected)) < 2e-3 * np.abs(expected).max()
    assert np.allclose(law.information(state, 1.0 / gain), R, atol=2e-3 * np.abs(R).max())
    # the unexcited coordinate leaks at the full rate sigma, an excited one much less
    error = np.zeros(nk)
    error[4] = 1.0
    leak, _ = law.leakage_and_rates(np.zeros((m, nk)), error, 1.0 / gain, state)
    assert leak[4] == pytest.approx(law.rate, rel=1e-2)
    # along the most excited direction (eigenvalue lambda of Gamma^1/2 R Gamma^1/2) the
    # leakage is sigma eps / (lambda + eps) of the error there
    root = np.sqrt(gain)
    values, vectors = np.linalg.eigh(root[:, None] * R * root[None, :])
    direction = root * vectors[:, -1]
    leak, _ = law.leakage_and_rates(np.zeros((m, nk)), direction, 1.0 / gain, state)
    expected_share = law.rate * law.threshold / (values[-1] + law.threshold)
    assert np.allclose(leak, expected_share * direction, atol=3e-3 * law.rate)
    assert expected_share < 0.2 * law.rate


def test_without_motion_the_state_rests_and_the_estimate_returns_to_the_prior():
    gain = np.array([0.5, 2.0, 3.0])
    prior = np.array([0.1, -0.2, 0.3])
    law = ExcitationLeakage(rate=0.2, threshold=0.01, window=5.0, prior=prior)
    law.set_up(3, gain, np.zeros(3))
    state = law.initial_state()
    theta = prior + np.array([0.05, -0.01, 0.02])
    leak, rate = law.leakage_and_rates(np.zeros((2, 3)), theta, 1.0 / gain, state)
    assert np.allclose(rate, 0.0, atol=1e-12)
    assert np.allclose(leak, 0.2 * (theta - prior))
    with pytest.raises(ParameterError, match="rate"):
        ExcitationLeakage(rate=0.0)
    with pytest.raises(ParameterError, match="SIGMA"):
        ExcitationLeakage.from_text("fast")
    with pytest.raises(ParameterError, match="prior"):
        ExcitationLeakage(prior=[1.0]).set_up(3, gain, np.zeros(3))


def _exact_loop(controller_class, duration=1.5, **options):
    """The paper's space robot, the rigid-body model exact (Pinocchio plant, no friction), 30 %
    off dynamic and the paper's kinematic start, no leakage (mu, nu = 0) and no projection."""
    loaded = robots.load("space_robot_2link")
    model = PinocchioControlModel(loaded, samples=120)
    plant = PinocchioPlant.from_loaded(loaded)
    truth = Truth(model.true_kinematic_parameters(loaded.model, loaded.frame_id),
                  model.dynamic.full_parameters(loaded.model) @ model.dynamic.E.T)
    theta_d0 = 0.7 * truth.theta_d
    gains = ABTTCGains(mu0=0.0, nu0=0.0) if controller_class is ABTTC else AJACGains(k=20.0)
    if "excitation" in options:  # the prior at the truth: d = 0 in the module's argument
        options["excitation"] = ExcitationLeakage(**options["excitation"], prior=truth.theta_k)
    controller = controller_class(model, gains, np.array(PAPER_EXPERIMENT.theta_k_hat0),
                                  theta_d0, **options)
    result = simulate(plant, controller, Circle(radius=1.8), duration, dt=1e-3,
                      q0=PAPER_EXPERIMENT.q0, truth=truth, log_every=1e-3)
    return result, truth


@pytest.mark.slow
@pytest.mark.parametrize("controller_class", [ABTTC, AJAC])
def test_lyapunov_never_increases_with_the_kinematic_options_where_the_proof_says_so(
        controller_class):
    """Prediction error on (V2' gains -2 rho |Y_k th_k~|_beta^2) and leakage on with the prior
    at the truth (d = 0: the leakage adds -|th_k~|_P^2): V2 / V never increase."""
    options = {"kinematic_prediction": 4.0,
               "excitation": {"rate": 0.5, "threshold": 0.05, "window": 1.0}}
    result, truth = _exact_loop(controller_class, **options)
    assert not result.diverged
    V = result.lyapunov
    assert np.all(np.isfinite(V))
    assert np.max(np.diff(V)) <= 1e-9 * V[0]
    assert V[-1] < 0.9 * V[0]
    assert np.max(np.abs(result.theta_k_hat[-1] - result.theta_k_hat[0])) > 1e-3


def _panda(leakage, duration=3.0):
    from adaptive_tracking.scenario.build import ScenarioConfig, build_scenario

    return build_scenario(ScenarioConfig(
        robot="panda", duration=duration, payload=1.0, tool_offset=(0.0, 0.0, 0.1),
        param_error=0.3, rate=1000.0, model_friction=True, projection=True, log_every=0.01,
        kinematic_leakage=leakage))


@pytest.mark.slow
def test_unexcited_directions_stay_at_the_prior_on_a_short_panda_run():
    """On the panda's circle, the directions of theta_k with the least information (mean of
    Y_k^T Y_k over the run, computed here from the logged q, q': the placements the planar path
    never moves) stay near the prior with the leakage and wander more without it; the tool
    length, which the path excites, still learns."""
    leaking = _panda("1,0.02,1")
    result = leaking.simulate()
    plain = _panda(None).simulate()
    controller = leaking.controller
    model = leaking.control_model
    R = np.mean([controller.task.kinematic_rows(model.kinematic_regressor(q, dq)).T
                 @ controller.task.kinematic_rows(model.kinematic_regressor(q, dq))
                 for q, dq in zip(result.q[100:], result.dq[100:])], axis=0)
    gain_root = np.sqrt(controller.gamma_k)
    values, vectors = np.linalg.eigh(gain_root[:, None] * R * gain_root[None, :])
    unexcited = vectors[:, values < 0.1 * controller.excitation.threshold]
    assert unexcited.shape[1] >= 2
    prior = leaking.theta_k0

    def wander(theta):  # in the coordinates Gamma^-1/2 theta, where the eigenvectors live
        return np.linalg.norm(unexcited.T @ ((theta - prior) / gain_root))

    assert not result.diverged
    assert wander(result.theta_k_hat[-1]) < 0.5 * wander(plain.theta_k_hat[-1])
    z = model.kinematic_parameter_names.index("panda_hand_tcp.offset_z")
    start = abs(prior[z] - leaking.truth.theta_k[z])
    assert abs(result.theta_k_hat[-1, z] - leaking.truth.theta_k[z]) < 0.3 * start


def test_options_off_change_nothing_and_refuse_bad_weights():
    """Off (None) and rho = 0 are the paper's law: the same state layout and the same output."""
    loaded = robots.load("space_robot_2link")
    model = PinocchioControlModel(loaded, samples=60)
    theta_k0 = np.array(PAPER_EXPERIMENT.theta_k_hat0)
    theta_d0 = model.dynamic.full_parameters(loaded.model) @ model.dynamic.E.T
    from adaptive_tracking.controllers.base import Measurement, Reference

    rng = np.random.default_rng(0)
    q, dq = rng.normal(size=model.nq), rng.normal(size=model.n)
    x = rng.normal(size=model.m)
    measurement = Measurement(q, dq, x + 0.01, rng.normal(size=model.m))
    reference = Reference(x, rng.normal(size=model.m), rng.normal(size=model.m))
    for cls in (ABTTC, AJAC):
        plain = cls(model, None, theta_k0, theta_d0)
        zero = cls(model, None, theta_k0, theta_d0, kinematic_prediction=0.0)
        assert plain.state_size == zero.state_size
        state = plain.initial_state()
        for a, b in zip(plain.output(0.0, measurement, reference, state),
                        zero.output(0.0, measurement, reference, state)):
            assert np.array_equal(a, b)
        on = cls(model, None, theta_k0, theta_d0, kinematic_prediction=3.0,
                 excitation=ExcitationLeakage())
        assert on.state_size == plain.state_size + model.n_kinematic ** 2 + model.n_kinematic
        tau_on, rate_on = on.output(0.0, measurement, reference, on.initial_state())
        tau, rate = plain.output(0.0, measurement, reference, state)
        assert not np.allclose(rate_on[:model.n_kinematic], rate[:model.n_kinematic])
        with pytest.raises(ParameterError, match="kinematic_prediction"):
            cls(model, None, theta_k0, theta_d0, kinematic_prediction=-1.0)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["abttc", "ajac"])
def test_the_compiled_backend_runs_the_kinematic_options_through_the_same_laws(
        monkeypatch, tmp_path, controller):
    """Sampled panda loop, both options on: CasADi's interpreter of the compiled loop gives the
    Python path's torques and estimates to 1e-9 (the laws are plain arithmetic)."""
    pytest.importorskip("casadi")
    from adaptive_tracking.compiled import loop as compiled_loop
    from adaptive_tracking.controllers import registry
    from adaptive_tracking.scenario.build import ScenarioConfig, build_scenario

    monkeypatch.setenv("ADAPTIVE_TRACKING_COMPILER", "none")
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(compiled_loop, "CHUNK", 40)
    monkeypatch.setattr(compiled_loop, "_LOADED", {})
    scenario = build_scenario(ScenarioConfig(robot="panda", controller=controller, duration=0.2,
                                             rate=1000.0, payload=0.3, param_error=0.2))
    built = registry.get(controller).build(
        scenario.control_model, scenario.controller.gains, scenario.theta_k0, scenario.theta_d0,
        posture=scenario.controller.posture, kinematic_prediction=9.0,
        excitation=ExcitationLeakage(0.5, 0.05, 2.0))
    runs = [simulate(scenario.plant, built, scenario.placement.reference, 0.2, dt=scenario.config.dt,
                     mode="sampled", rate=1000.0, truth=scenario.truth, q0=scenario.placement.q0,
                     dq0=scenario.placement.dq0, log_every=scenario.config.log_every,
                     backend=backend) for backend in ("python", "compiled")]
    python, compiled = runs
    assert compiled.meta["backend"]["mechanism"] == "interpreted"
    for key in ("tau", "theta_k_hat", "theta_d_hat", "x"):
        a, b = getattr(python, key), getattr(compiled, key)
        assert np.max(np.abs(a - b)) <= 1e-9 * max(np.max(np.abs(a)), 1e-300), key


def test_the_flags_reach_both_controllers_and_the_kinematic_gain_is_divided():
    from adaptive_tracking.cli import build_parser
    from adaptive_tracking.commands.run import config_from_args
    from adaptive_tracking.scenario.build import build_scenario

    def built(*flags):
        arguments = build_parser().parse_args(["run", "panda", *flags, "--out", "o"])
        return build_scenario(config_from_args(arguments)).controller

    for name, gain in (("abttc", "gamma_k"), ("ajac", "l_k")):
        plain = built("--controller", name)
        on = built("--controller", name, "--kinematic-prediction", "9",
                   "--kinematic-leakage", "0.1,0.01,5")
        assert plain.kinematic_prediction == 0.0 and plain.excitation is None
        assert on.kinematic_prediction == 9.0
        assert on.excitation.describe() == {"rate_1_s": 0.1, "threshold_1_s": 0.01,
                                            "window_s": 5.0}
        assert np.allclose(getattr(on, gain), getattr(plain, gain) / 10.0)
        assert built("--controller", name, "--kinematic-leakage", "off").excitation is None
    with pytest.raises(ParameterError, match="SIGMA"):
        built("--kinematic-leakage", "1,2,3,4")
