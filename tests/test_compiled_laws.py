"""The compiled backend on the physically consistent law (controllers.physical) and composite
adaptation (controllers.composite), against the Python path.

- The law's own `rate`, with its numbers given back as inputs and numpy's operations injected,
  is bit-identical to the plain one; on symbols (its numbers SX inputs, the symbolic min / max /
  floor) it gives the numeric rate to 1e-13 relative, the step limit and the joint-term floor
  active.
- The symbolic model's momentum regressors are the numeric ones (the same central difference).
- Closed loops on ur5 (CasADi's interpreter: the very expressions the C code is generated from)
  agree with the Python path on every compared signal to 1e-9 relative and on every metric to
  1e-6: physical (continuous RK4 and sampled), composite, composite + physical, ABTTC and AJAC;
  the Lyapunov log too (its log-det divergence added in numpy on the logged states, all of
  them in one call: the same numbers as one call per sample).
- The OnlineController's compiled step with the physical law (and composite) gives the Python
  torques to 1e-9; the MuJoCo plant's Python loop around the compiled step agrees as well.
- The law's numbers are inputs (one compiled loop for two laws of one structure), its
  branches (leakage, T > 0) and the regrouping are structure; the C export refuses both laws.
"""

from __future__ import annotations

import numpy as np
import pytest

casadi = pytest.importorskip("casadi")

import adaptive_tracking as at
from adaptive_tracking.compiled import loop as compiled_loop
from adaptive_tracking.compiled.laws import gain_vector, symbolic_controller
from adaptive_tracking.compiled.models import SymbolicControlModel
from adaptive_tracking.compiled.symbolic import as_objects, as_sx
from adaptive_tracking.exceptions import CompiledBackendUnsupported
from adaptive_tracking.scenario import ScenarioConfig, build_scenario
from adaptive_tracking.simulation import simulate
from equivalence_helpers import assert_metrics_agree, relative_difference

SIGNALS = ("t", "q", "dq", "x", "dx", "x_d", "tau", "theta_k_hat", "theta_d_hat", "lyapunov")
SIGNAL_TOLERANCE = 1e-9
METRIC_TOLERANCE = 1e-6
RATE = 1000.0


@pytest.fixture(scope="module")
def interpreted():
    """CasADi's interpreter, a short chunk and a private cache for the whole module: the loops
    built by one test are reused by the next (this process's memory)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("ADAPTIVE_TRACKING_COMPILER", "none")
        patch.setattr(compiled_loop, "CHUNK", 40)
        patch.setattr(compiled_loop, "_LOADED", {})
        yield patch


@pytest.fixture(autouse=True)
def private_cache(monkeypatch, tmp_path_factory):
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR",
                       str(tmp_path_factory.getbasetemp() / "laws-cache"))


_SCENARIOS: dict = {}


def scenario_of(controller="abttc", law="physical", composite=None, rate=None, robot="ur5"):
    """`run`'s scenario for an arm (the model's joint terms, the truth's friction, the
    projection, the null-space posture) with a payload and 20 % parameter error, built once."""
    key = (controller, law, composite, rate, robot)
    if key not in _SCENARIOS:
        _SCENARIOS[key] = build_scenario(ScenarioConfig.for_arm(
            robot, controller=controller, duration=0.25, rate=rate, payload=0.3,
            param_error=0.2, adaptation=law, composite=composite))
    return _SCENARIOS[key]


# ------------------------------------------------------------------ the law on symbols


def symbolic_rate(controller):
    """rate(pi, base gradient, gains) of the controller's law as the compiled backend builds it."""
    law = controller.physical
    clone, gains, _ = symbolic_controller(controller, SymbolicControlModel(controller.model))
    pi, gradient = casadi.SX.sym("pi", law.n_full), casadi.SX.sym("g", law.n_base)
    rate = clone.physical.rate(as_objects(pi), as_objects(gradient))
    return casadi.Function("rate", [pi, gradient, gains], [as_sx(rate)])


@pytest.mark.parametrize("rate", [None, RATE], ids=["continuous", "sampled"])
def test_the_law_on_its_inputs_and_on_symbols_is_the_numeric_one(rate):
    controller = scenario_of("abttc", "physical", rate=rate).controller
    law = controller.physical
    assert law.step == (0.0 if rate is None else 1.0 / rate) and law.n_terms > 0
    same = law.with_law_inputs(law.law_inputs()).with_operations(
        np.minimum, np.maximum, type(law).stop_at_floor)
    function = symbolic_rate(controller)
    gains = gain_vector(controller)
    rng = np.random.default_rng(3)
    split = 10 * law.links
    limited = floored = 0
    for scale in (1.0, 1e2, 1e4, 1e6):
        pi = law.pi0.copy()
        pi[:split] *= rng.uniform(0.8, 1.2, split)  # away from the prior: the leakage acts
        pi[split:] *= rng.uniform(0.0, 2.0, law.n_terms)
        pi[split::4] = 0.0  # joint terms on their floor
        gradient = scale * rng.standard_normal(law.n_base)
        expected = law.rate(pi, gradient)
        np.testing.assert_array_equal(same.rate(pi, gradient), expected)
        got = np.array(function(pi, gradient, gains)).ravel()
        assert relative_difference(expected, got) <= 1e-13
        terms = expected[split:]
        floored += int(np.sum((pi[split:] == 0.0) & (terms == 0.0)))
        if rate is not None:  # the step limit scaled the rate down: rate / gradient shrinks
            limited += int(np.max(np.abs(law.rate(pi, 10 * gradient)[:split]))
                           < 5 * np.max(np.abs(expected[:split])))
    assert floored > 0  # the floor (continuous) or max(x + T r, 0) (sampled) acted
    assert rate is None or limited > 0


def test_the_divergence_of_a_stack_is_that_of_each_estimate():
    """The compiled loop adds V's divergence for all logged samples in one call: the same
    numbers as one call per sample (the Python log's), NaN where a link is not physical."""
    scenario = scenario_of("abttc", "physical")
    law, truth = scenario.controller.physical, scenario.truth.theta_d_full
    rng = np.random.default_rng(2)
    estimates = law.pi0 * rng.uniform(0.995, 1.005, (40, law.n_full))
    estimates[3, 0] = -1.0  # a negative mass
    one_by_one = np.array([law.divergence(truth, pi) for pi in estimates])
    np.testing.assert_array_equal(law.divergence(truth, estimates), one_by_one)
    assert np.isnan(one_by_one[3]) and np.isfinite(one_by_one).sum() > 20


def test_symbolic_momentum_regressors_are_the_numeric_ones():
    """Y_p and Y_r of the symbolic model: the numeric formula (dynamics.momentum_regressors_of)
    with its central difference, on ur5's regressor and panda's (joint terms in the columns)."""
    for robot in ("ur5", "panda"):
        control_model = scenario_of(robot=robot, law="box").control_model
        symbolic = SymbolicControlModel(control_model)
        n = control_model.n
        q, dq = casadi.SX.sym("q", control_model.nq), casadi.SX.sym("dq", n)
        Y_p, Y_r = symbolic.momentum_regressors(as_objects(q), as_objects(dq))
        function = casadi.Function("momentum", [q, dq], [as_sx(Y_p), as_sx(Y_r)])
        rng = np.random.default_rng(5)
        for configuration in control_model.coordinates.random_configurations(3, seed=5):
            velocity = rng.standard_normal(n)
            expected = control_model.dynamic.momentum_regressors(configuration, velocity)
            got = [np.array(v) for v in function(configuration, velocity)]
            assert relative_difference(expected[0], got[0]) <= 1e-13
            # the central difference over 1e-5 s divides rounding by 2e-5
            assert relative_difference(expected[1], got[1]) <= 1e-9


# ------------------------------------------------------------------ closed loops


def run_both(scenario):
    c = scenario.config
    arguments = dict(dt=c.dt, mode="sampled" if c.rate else "continuous", rate=c.rate,
                     disturbance=scenario.disturbance, truth=scenario.truth,
                     q0=scenario.placement.q0, dq0=scenario.placement.dq0,
                     log_every=c.log_every)
    return tuple(simulate(scenario.plant, scenario.controller, scenario.placement.reference,
                          c.duration, backend=backend, **arguments)
                 for backend in ("python", "compiled"))


def assert_agree(python, compiled, controller) -> None:
    for key in SIGNALS:
        assert relative_difference(getattr(python, key), getattr(compiled, key)) \
            <= SIGNAL_TOLERANCE, key
    assert python.diverged == compiled.diverged
    assert_metrics_agree(python, compiled, controller, METRIC_TOLERANCE)


@pytest.mark.slow
@pytest.mark.parametrize("controller, law, composite, rate", [
    ("abttc", "physical", None, None),
    ("ajac", "physical", None, RATE),
    ("abttc", "box", 5.0, RATE),
    ("ajac", "plain", 5.0, None),
    ("abttc", "physical", 5.0, RATE),
    ("ajac", "physical", 5.0, None),
], ids=["abttc-physical-rk4", "ajac-physical-sampled", "abttc-composite-sampled",
        "ajac-composite-rk4", "abttc-both-sampled", "ajac-both-rk4"])
def test_closed_loops_agree(interpreted, controller, law, composite, rate):
    scenario = scenario_of(controller, law, composite, rate)
    python, compiled = run_both(scenario)
    assert compiled.meta["backend"]["backend"] == "compiled"
    assert "loop" not in compiled.meta["backend"]  # the whole loop compiled, not the step
    assert_agree(python, compiled, scenario.controller)
    # the other estimates (ABTTC's mu and nu, the physical law's full estimate)
    assert python.extras.keys() == compiled.extras.keys()
    for key, value in python.extras.items():
        assert relative_difference(value, compiled.extras[key]) <= SIGNAL_TOLERANCE, key
    if law == "physical":
        # V = the compiled common part + the divergence against the full truth (numpy)
        assert np.all(np.isfinite(python.lyapunov))
        assert python.extras["full_dynamic_hat"].shape[1] == scenario.controller.physical.n_full
    assert np.max(np.abs(python.theta_d_hat[-1] - python.theta_d_hat[0])) > 1e-6  # it adapted


def test_the_law_numbers_are_inputs_and_its_branches_structure():
    from adaptive_tracking.controllers.physical import PhysicalAdaptation

    scenario = scenario_of("abttc", "physical", rate=RATE)
    controller = scenario.controller
    law = controller.physical

    def rebuilt(**changes):
        arguments = dict(regrouping=law.E, links=law.links, pi0=law.pi0,
                         gamma_links=law.gamma_links, gamma_terms=law.gamma_terms,
                         leakage=law.kappa, leakage_terms=law.kappa_terms, step=law.step,
                         names=law.names)
        arguments.update(changes)
        other = PhysicalAdaptation(**arguments)
        return at.ABTTC(controller.model, controller.gains, controller.theta_k0, None,
                        physical=other, posture=controller.posture,
                        kinematic_bounds=controller.kinematic_bounds)

    def key(built, mode="sampled"):
        return compiled_loop.structure_key(compiled_loop.structure_of(
            scenario.plant, built, mode, 1))

    base = key(rebuilt())
    assert key(rebuilt(gamma_links=2 * law.gamma_links, step=2e-3,
                       pi0=law.pi0 * 1.01, leakage=2 * law.kappa)) == base
    assert not np.array_equal(gain_vector(rebuilt(step=2e-3)), gain_vector(rebuilt()))
    assert key(rebuilt(leakage=0.0)) != base  # no leakage term compiled
    assert key(rebuilt(step=0.0)) != base  # the continuous law
    assert key(controller) != key(scenario_of("abttc", "box", rate=RATE).controller)


def test_the_c_export_refuses_both_laws(tmp_path):
    from adaptive_tracking.compiled.export import export_c

    for law, composite, feature in (("physical", None, "physically consistent"),
                                    ("box", 5.0, "composite adaptation")):
        controller = scenario_of("abttc", law, composite, RATE).controller
        with pytest.raises(CompiledBackendUnsupported, match=f"{feature}.*C export"):
            export_c(controller, tmp_path / law)
        assert not (tmp_path / law).exists()


# ------------------------------------------------------------------ the per-tick step


def closed_loop(scenario, onlines, ticks):
    plant = scenario.plant
    stepper = at.PlantStepper(plant)
    q, dq = scenario.placement.q0.copy(), scenario.placement.dq0.copy()
    torques = [[] for _ in onlines]
    for tick in range(ticks):
        t = tick / RATE
        measurement = at.Measurement(q, dq, *plant.measure(q, dq))
        reference = scenario.placement.reference.sample(t)
        for online, record in zip(onlines, torques):
            record.append(online.step(t, measurement, reference))
        q, dq = stepper.advance(t, q, dq, torques[0][-1], 1.0 / RATE)
    return [np.array(record) for record in torques]


@pytest.mark.parametrize("controller, composite", [("abttc", None), ("ajac", 5.0)])
def test_online_compiled_step_with_the_physical_law(interpreted, controller, composite):
    """150 ticks at 1 kHz (the law's discrete step T = the period), the torques and the states."""
    scenario = scenario_of(controller, "physical", composite, RATE)
    python = at.OnlineController(scenario.controller, RATE)
    compiled = at.OnlineController(scenario.controller, RATE, backend="compiled")
    assert compiled.backend == "compiled"
    tau_python, tau_compiled = closed_loop(scenario, [python, compiled], 150)
    assert np.max(np.abs(tau_python - tau_compiled) / np.maximum(1.0, np.abs(tau_python))) \
        <= 1e-9
    assert np.max(np.abs(tau_python)) > 0.1
    np.testing.assert_allclose(compiled.state, python.state, rtol=0,
                               atol=1e-9 * np.abs(python.state).max())


@pytest.mark.slow
def test_mujoco_plant_around_the_compiled_step_with_both_laws(interpreted):
    pytest.importorskip("mujoco")
    runs = []
    for backend in ("python", "compiled"):
        scenario = build_scenario(ScenarioConfig(
            robot="space_robot_2link", duration=0.2, payload=0.2, param_error=0.2, rate=500.0,
            plant="mujoco", adaptation="physical", composite=5.0, backend=backend))
        runs.append(scenario.simulate())
    python, compiled = runs
    assert compiled.meta["backend"]["loop"] == "python, the controller step compiled"
    for key in ("q", "dq", "tau", "theta_d_hat"):
        assert relative_difference(getattr(python, key), getattr(compiled, key)) \
            <= SIGNAL_TOLERANCE, key
