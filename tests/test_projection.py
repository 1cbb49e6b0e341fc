"""Drift protection (controllers.projection): the smooth box projection's properties (inner box
untouched, Lipschitz, invariance, the sign-definite Lyapunov cross term) and, on closed loops of
ABTTC and AJAC whose bounds become active, that V2 / V never increase and the estimates never
leave their bounds; a projection with the wrong sign breaks both. Default bounds hold every
scenario's truth and initial estimate."""

from __future__ import annotations

import numpy as np
import pytest

from adaptive_tracking.controllers import ABTTC, AJAC
from adaptive_tracking.controllers.projection import BoxBounds, interval_image
from adaptive_tracking.exceptions import ParameterError


def _box(n=6, seed=0):
    rng = np.random.default_rng(seed)
    center = rng.normal(size=n)
    return BoxBounds.around(center, rng.uniform(0.5, 2.0, n), 0.2)


def test_inside_the_inner_box_the_rate_is_untouched_and_outward_rates_vanish_at_the_bound():
    box = _box()
    rng = np.random.default_rng(1)
    inner = box.lower + box.layer + rng.uniform(0, 1, box.size) * (box.upper - box.lower - 2 * box.layer)
    rate = rng.normal(size=box.size)
    assert np.array_equal(box.project(inner, rate), rate)
    at_upper = box.project(box.upper, np.ones(box.size))
    at_lower = box.project(box.lower, -np.ones(box.size))
    assert np.all(at_upper == 0) and np.all(at_lower == 0)
    # inward rates at the bound pass unchanged
    assert np.array_equal(box.project(box.upper, -np.ones(box.size)), -np.ones(box.size))
    # halfway through the layer, half the outward rate is left
    middle = box.upper - 0.5 * box.layer
    assert np.allclose(box.project(middle, np.full(box.size, 2.0)), 1.0)


def test_projection_is_lipschitz_in_theta_and_rate():
    box = _box()
    rng = np.random.default_rng(2)
    for _ in range(200):
        theta = box.lower + rng.uniform(-0.1, 1.1, box.size) * (box.upper - box.lower)
        rate = rng.normal(size=box.size)
        dtheta, drate = 1e-7 * rng.normal(size=(2, box.size))
        change = box.project(theta + dtheta, rate + drate) - box.project(theta, rate)
        bound = np.abs(drate) + np.abs(rate) * np.abs(dtheta) / box.layer
        assert np.all(np.abs(change) <= bound * (1 + 1e-9) + 1e-18)


def test_cross_term_is_never_positive_for_a_truth_in_the_inner_box():
    """th~^T Gamma^-1 (r - Proj r) <= 0: what keeps V' at or below the unprojected bound."""
    box = _box(8, seed=3)
    rng = np.random.default_rng(4)
    gamma = rng.uniform(0.01, 10, box.size)
    worst = -np.inf
    for _ in range(2000):
        truth = box.lower + box.layer + rng.uniform(0, 1, box.size) * (box.upper - box.lower - 2 * box.layer)
        theta = box.lower + rng.uniform(0, 1, box.size) * (box.upper - box.lower)
        rate = rng.normal(size=box.size)
        removed = rate - box.project(theta, rate)
        worst = max(worst, float((truth - theta) @ (removed / gamma)))
    assert worst <= 0.0


def test_rk4_of_adversarial_rates_never_leaves_the_box():
    box = _box(5, seed=5)
    theta = box.lower + 0.5 * (box.upper - box.lower)
    rng = np.random.default_rng(6)
    push = rng.normal(size=box.size) * 50
    h = 1e-3
    for k in range(4000):
        r = push * np.sin(0.003 * k + np.arange(box.size))

        def f(th):
            return box.project(th, r)

        k1 = f(theta)
        k2 = f(theta + h / 2 * k1)
        k3 = f(theta + h / 2 * k2)
        k4 = f(theta + h * k3)
        theta = theta + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        assert box.contains(theta)


def test_bounds_refuse_bad_input_and_initial_estimates_outside():
    with pytest.raises(ParameterError, match="layer"):
        BoxBounds(np.zeros(2), np.ones(2), np.full(2, 0.6))
    with pytest.raises(ParameterError, match="radii"):
        BoxBounds.around(np.zeros(2), [1.0, 0.0])
    lower, upper = interval_image(np.array([[1.0, -2.0]]), [0, 0], [1, 1])
    assert lower.tolist() == [-2.0] and upper.tolist() == [1.0]


# --------------------------------------------------------------------------- closed loops

def _paper_loop(controller_name, sign=1.0, duration=1.0, dt=2.5e-4):
    """The paper's case 1 on the URDF path with tight boxes around the truth and the initial
    estimate (both in the inner box), which the estimates reach during the run."""
    from adaptive_tracking.experiments.paper import paper_setup
    from adaptive_tracking.controllers.gains import ABTTCGains, AJACGains
    from adaptive_tracking.simulation import simulate

    setup = paper_setup(case=1, model_path="urdf")
    truth = setup.truth
    boxes = []
    for true, start in ((truth.theta_k, setup.theta_k0), (truth.theta_d, setup.theta_d0)):
        low, high = np.minimum(true, start), np.maximum(true, start)
        margin = 0.02 + 0.02 * np.abs(high)
        # The layer is half of each half-width: the paper's gains adapt fast in the first ms
        # (Gamma_d = 4 against a 486 N m start-up), and a thin layer lets one RK4 step move
        # through it (the discrete-time overshoot of the projection docstring, item 4). The
        # inner box is [low, high] widened by `margin`.
        half = (high - low) / 2 + margin / 0.5
        boxes.append(BoxBounds.around((low + high) / 2, half, 0.5))
    if sign < 0:  # a broken projection: scales the INWARD component instead
        class Broken(BoxBounds):
            def project(self, theta, rate):
                return -BoxBounds.project(self, theta, -rate)
        boxes = [Broken(b.lower, b.upper, b.layer) for b in boxes]
    if controller_name == "abttc":
        controller = ABTTC(setup.control_model, ABTTCGains(), setup.theta_k0, setup.theta_d0,
                           kinematic_bounds=boxes[0], dynamic_bounds=boxes[1])
    else:
        controller = AJAC(setup.control_model, AJACGains(), setup.theta_k0, setup.theta_d0,
                          kinematic_bounds=boxes[0], dynamic_bounds=boxes[1])
    # dt = 0.25 ms: ABTTC's start-up with Table 2's gains moves theta_d_hat by more than a
    # layer per 1 ms step, and the bound is the continuous-time law's (docstring, item 4)
    result = simulate(setup.plant, controller, setup.trajectory, duration, dt=dt,
                      q0=setup.q0, truth=truth, log_every=dt)
    return result, boxes


@pytest.mark.parametrize("controller_name", ["abttc", "ajac"])
def test_lyapunov_never_increases_and_estimates_stay_inside_with_the_projection_active(controller_name):
    result, (box_k, box_d) = _paper_loop(controller_name)
    assert not result.diverged
    V = result.lyapunov
    assert np.max(np.diff(V)) <= 1e-9 * V[0]
    assert all(box_k.contains(th) for th in result.theta_k_hat)
    assert all(box_d.contains(th) for th in result.theta_d_hat)
    # the projection did act: some estimate went beyond its inner box
    entered = [not box_k.contains(th, inner=True) for th in result.theta_k_hat] + [
        not box_d.contains(th, inner=True) for th in result.theta_d_hat]
    assert any(entered)


def test_a_projection_with_the_wrong_sign_breaks_the_bounds():
    result, (box_k, box_d) = _paper_loop("abttc", sign=-1.0)
    left = [not box_k.contains(th) for th in result.theta_k_hat] + [
        not box_d.contains(th) for th in result.theta_d_hat]
    assert any(left)


@pytest.mark.parametrize("name", ["panda", "ur5", "xarm7", "z1", "space_robot_2link"])
def test_default_bounds_hold_every_scenarios_truth_and_initial_estimates(name):
    """1 kg on a 0.15 m tool, the URDF's own friction, 30 % parameter error (three seeds): the
    truth in the inner box (where the proof holds), the initial estimates in the box."""
    from adaptive_tracking.model import robots
    from adaptive_tracking.controllers.default_gains import default_bounds
    from adaptive_tracking.model.dynamics import JointTerms
    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel
    from adaptive_tracking.scenario import build_true_plant, default_tool_direction, nominal_estimates
    from adaptive_tracking.simulation.friction import JointFriction

    loaded = robots.load(name)
    model = PinocchioControlModel(loaded, unknown_tool_offset=True, samples=120,
                                  joint_terms=JointTerms())
    kinematic, dynamic = default_bounds(model)
    truth = build_true_plant(loaded, 1.0, 0.15 * default_tool_direction(loaded))
    for friction in (JointFriction(), JointFriction.none(),
                     JointFriction(coulomb=2.0, viscous=0.5, armature=0.1)):
        theta_d = model.true_dynamic_parameters(truth.model, friction)
        dynamic.check(f"{name}'s true dynamic parameters", theta_d, inner=True)
    kinematic.check(f"{name}'s true kinematic parameters",
                    model.true_kinematic_parameters(truth.model, truth.frame_id), inner=True)
    for seed in range(3):
        theta_k0, theta_d0 = nominal_estimates(model, loaded, 0.3, seed)
        kinematic.check("theta_k0", theta_k0)
        dynamic.check("theta_d0", theta_d0)
