"""The compiled backend (adaptive_tracking.compiled) against the Python path and Pinocchio.

- The symbolic rebuild of kinematics, the torque regressor, M(q) and forward dynamics agrees with
  Pinocchio on every registered robot, and the symbolic control model with the URDF model.
- Equivalence: every registered robot, both controllers, both loop modes, short runs, the same
  torques, states, estimates, Lyapunov values and metrics to 1e-9 relative. These run on
  CasADi's interpreter (the very functions the C code is generated from) with a short chunk, so
  many structures are checked in seconds; the paper's two cases run through gcc and the cache.
- The truth's soft Coulomb friction (stiction): the compiled plant's bounded solve (Newton
  steps stopped once settled) equals the Python plant's exact minimizer over random states
  (xarm7, z1, panda), and closed loops with it (xarm7's URDF friction, panda --friction
  1,0.5, the space robot) agree to 1e-9 on the log and 1e-6 on every metric.
- Refusals name the feature; the cache hits on a second build; gains are inputs (one compiled
  function, two gain sets, both equal to the Python path).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

casadi = pytest.importorskip("casadi")

from adaptive_tracking.model import robots
from adaptive_tracking.compiled import loop as compiled_loop
from adaptive_tracking.controllers import registry
from adaptive_tracking.exceptions import CompiledBackendUnsupported
from adaptive_tracking.simulation import simulate
from equivalence_helpers import assert_metrics_agree, relative_difference

ROBOTS = tuple(robots.registered_robots())
# the 5-DOF fixture: a continuous elbow ((cos, sin), nq = n + 1), a prismatic forearm
CONTINUOUS_ARM = str(Path(__file__).parent / "fixtures" / "arm5_continuous_prismatic.urdf")


# a 6-DOF arm with three continuous joints (issue 19's light wrist): a square pose task
POSE_ARM = str(Path(__file__).parent / "fixtures" / "arm6_offset_wrist.urdf")


def load_robot(robot, task=None):
    frame = {CONTINUOUS_ARM: "tool", POSE_ARM: "hand"}.get(robot)
    return robots.load(robot, frame=frame, task=task) if frame else robots.load(robot, task=task)
TOLERANCE = 1e-9
COMPARED = ("t", "q", "dq", "x", "dx", "x_d", "tau", "theta_k_hat", "theta_d_hat", "lyapunov")


@pytest.fixture
def interpreted(monkeypatch, tmp_path):
    """CasADi's interpreter, a short chunk (so the chunk path, the tail and several chunks all
    run in a fraction of a second) and a private cache."""
    monkeypatch.setenv("ADAPTIVE_TRACKING_COMPILER", "none")
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(compiled_loop, "CHUNK", 40)
    monkeypatch.setattr(compiled_loop, "_LOADED", {})


def _use_compiler(monkeypatch, directory):
    monkeypatch.delenv("ADAPTIVE_TRACKING_COMPILER", raising=False)
    if compiled_loop.find_compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(directory))
    monkeypatch.setattr(compiled_loop, "_LOADED", {})
    return directory


@pytest.fixture
def compiled_cache(monkeypatch, tmp_path_factory):
    """gcc (skipped without a compiler) and a cache shared by this module's tests (the paper's
    two cases share their structures: compiled once)."""
    return _use_compiler(monkeypatch, tmp_path_factory.getbasetemp() / "compiled-cache")


@pytest.fixture
def fresh_compiled_cache(monkeypatch, tmp_path):
    """gcc and an empty cache of this test's own."""
    return _use_compiler(monkeypatch, tmp_path / "cache")


def assert_equivalent(python, compiled) -> None:
    for key in COMPARED:
        assert relative_difference(getattr(python, key), getattr(compiled, key)) <= TOLERANCE, key
    assert relative_difference(python.ise, compiled.ise) <= TOLERANCE
    assert relative_difference(python.max_abs_tau, compiled.max_abs_tau) <= TOLERANCE
    assert python.diverged == compiled.diverged
    assert python.divergence_reason == compiled.divergence_reason
    assert python.diverged_at == compiled.diverged_at


def plain_scenario(robot: str, controller: str, rate=None, disturbance="none", duration=0.3):
    """A scenario of `robot` (payload, parameter error, effort limits) whose controller has no
    null-space posture (so the laws themselves are compared; the posture has its own test)."""
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    scenario = build_scenario(ScenarioConfig(
        robot=robot, controller=controller, duration=duration, rate=rate, payload=0.3,
        param_error=0.2, disturbance=disturbance))
    built = registry.get(controller).build(scenario.control_model, scenario.controller.gains,
                                           scenario.theta_k0, scenario.theta_d0)
    return dataclasses.replace(scenario, controller=built)


def run_both(scenario, **overrides):
    c = scenario.config
    arguments = {"dt": c.dt, "mode": "sampled" if c.rate else "continuous", "rate": c.rate,
                     "disturbance": scenario.disturbance, "truth": scenario.truth,
                     "q0": scenario.placement.q0, "dq0": scenario.placement.dq0,
                     "log_every": c.log_every}
    arguments.update(overrides)
    duration = arguments.pop("duration", c.duration)
    return tuple(simulate(scenario.plant, scenario.controller, scenario.placement.reference,
                          duration, backend=backend, **arguments)
                 for backend in ("python", "compiled"))


# ------------------------------------------------------------------ the symbolic rebuild


@pytest.mark.parametrize("robot", ROBOTS + (CONTINUOUS_ARM,))
def test_symbolic_dynamics_and_kinematics_match_pinocchio(robot):
    import pinocchio as pin

    from adaptive_tracking.compiled.symbolic import (
        JointChain,
        cholesky_solve,
        dynamic_parameters,
    )

    loaded = load_robot(robot)
    model, data = loaded.model, loaded.model.createData()
    chain = JointChain(model)
    n = model.nv
    q, v, a = casadi.SX.sym("q", model.nq), casadi.SX.sym("v", n), casadi.SX.sym("a", n)
    parameters = casadi.SX.sym("pi", 10 * (model.njoints - 1))
    gravity = np.array(model.gravity.linear)
    regressor = casadi.Function("Y", [q, v, a], [casadi.jacobian(
        chain.rnea(q, v, a, parameters, gravity), parameters)])
    numeric = dynamic_parameters(model)
    M = casadi.jacobian(chain.rnea(q, casadi.SX.zeros(n), a, numeric, None), a)
    tau = casadi.SX.sym("tau", n)
    forward = casadi.Function("f", [q, v, a, tau], [
        M, cholesky_solve(M, tau - chain.rnea(q, v, casadi.SX.zeros(n), numeric, gravity)),
        chain.frame_position(q, loaded.frame_id)])
    rng = np.random.default_rng(3)
    for q0 in loaded_configurations(loaded, rng):
        v0, a0, t0 = rng.standard_normal((3, n))
        expected_Y = pin.computeJointTorqueRegressor(model, data, q0, v0, a0)
        assert np.abs(np.array(regressor(q0, v0, a0)) - expected_Y).max() <= 1e-12 * max(
            1.0, np.abs(expected_Y).max())
        M0, qdd, position = (np.array(x) for x in forward(q0, v0, a0, t0))
        crba = pin.crba(model, data, q0)
        crba = np.triu(crba) + np.triu(crba, 1).T
        assert np.abs(M0 - crba).max() <= 1e-12 * np.abs(crba).max()
        aba = pin.aba(model, data, q0, v0, t0)
        assert np.abs(qdd.ravel() - aba).max() <= 1e-10 * max(1.0, np.abs(aba).max())
        pin.framesForwardKinematics(model, data, q0)
        assert np.abs(position.ravel() - data.oMf[loaded.frame_id].translation).max() <= 1e-14


def test_configuration_maps_of_a_continuous_joint_are_pinocchios():
    """JointChain's configuration_rate, integrate and difference against Pinocchio on the
    continuous fixture, with (cos, sin) pairs off the unit circle (as RK4 stages leave them):
    the rotation uses the pair as it is, as Pinocchio's does."""
    import pinocchio as pin

    from adaptive_tracking.compiled.symbolic import JointChain

    loaded = load_robot(CONTINUOUS_ARM)
    model, data = loaded.model, loaded.model.createData()
    assert model.nq == model.nv + 1
    chain = JointChain(model)
    q, q1 = casadi.SX.sym("q", model.nq), casadi.SX.sym("q1", model.nq)
    v = casadi.SX.sym("v", model.nv)
    maps = casadi.Function("maps", [q, v, q1], [
        chain.frame_position(q, loaded.frame_id), chain.configuration_rate(q, v),
        chain.integrate(q, v), chain.difference(q, q1)])
    rng = np.random.default_rng(4)
    elbow = int(model.joints[model.getJointId("elbow")].idx_q)
    for q0, target in zip(loaded_configurations(loaded, rng), loaded_configurations(loaded, rng)):
        q0[elbow:elbow + 2] *= 1.0 + 1e-3 * rng.standard_normal()
        velocity = rng.standard_normal(model.nv)
        position, _, moved, _ = (np.array(x).ravel() for x in maps(q0, velocity, target))
        pin.framesForwardKinematics(model, data, q0)
        assert np.abs(position - data.oMf[loaded.frame_id].translation).max() <= 1e-15
        assert np.abs(moved - pin.integrate(model, q0, velocity)).max() <= 1e-15
        # on the circle (where the state lives): the rate is d/dh integrate(q, h v) at h = 0,
        # and the difference Pinocchio's
        unit = pin.integrate(model, pin.neutral(model), pin.difference(
            model, pin.neutral(model), q0))
        _, rate, _, difference = (np.array(x).ravel() for x in maps(unit, velocity, target))
        h = 1e-6
        expected_rate = (pin.integrate(model, unit, h * velocity)
                         - pin.integrate(model, unit, -h * velocity)) / (2 * h)
        assert np.abs(rate - expected_rate).max() <= 1e-9
        assert np.abs(difference - pin.difference(model, unit, target)).max() <= 1e-10


def test_symbolic_pose_measurement_is_the_plants():
    """SymbolicPlant's measure and measure_pose against PinocchioPlant.measure on a pose task
    of the continuous 6-DOF arm, its tool moved: position rows, [v; omega] and R."""
    from adaptive_tracking.compiled.models import SymbolicPlant
    from adaptive_tracking.simulation.plant import PinocchioPlant

    loaded = load_robot(POSE_ARM, "pose")
    plant = PinocchioPlant.from_loaded(loaded)
    plant.model.frames[plant.frame_id].placement.translation = np.array([0.01, -0.02, 0.05])
    symbolic = SymbolicPlant(plant)
    parameters = SymbolicPlant.parameter_vector(plant)
    rng = np.random.default_rng(6)
    for q in loaded_configurations(loaded, rng):
        dq = rng.standard_normal(plant.n)
        x, dx, R = plant.measure(q, dq)
        sx, sdx = (np.array(v).ravel() for v in symbolic.measure(q, dq, parameters))
        omega, rows = (np.array(v).ravel() for v in symbolic.measure_pose(q, dq))
        assert np.abs(sx - x).max() <= 1e-15
        assert np.abs(np.concatenate((sdx, omega)) - dx).max() <= 1e-13 * np.abs(dx).max()
        assert np.abs(rows.reshape(3, 3) - R).max() <= 1e-15


def loaded_configurations(loaded, rng, count=3):
    from adaptive_tracking.model.joint_coordinates import JointCoordinates

    return JointCoordinates(loaded.model).random_configurations(count, seed=int(rng.integers(100)))


@pytest.mark.parametrize("robot, task", [(robot, None) for robot in ROBOTS] + [
    (CONTINUOUS_ARM, None), ("panda", "pose"), (POSE_ARM, "pose")])
def test_symbolic_control_model_matches_the_urdf_model(robot, task):
    """Y_k, J_hat, its rate and Y_d; on a pose task with the angular rows of J_hat and the
    zero orientation rows of Y_k."""
    from adaptive_tracking.compiled.models import SymbolicControlModel
    from adaptive_tracking.model.dynamics import JointTerms
    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel

    loaded = load_robot(robot, task)
    model = PinocchioControlModel(loaded, unknown_tool_offset=True, joint_terms=JointTerms())
    symbolic = SymbolicControlModel(model)
    rng = np.random.default_rng(5)
    theta = model.nominal_kinematic_parameters() + 0.01 * rng.standard_normal(model.n_kinematic)
    for q in loaded_configurations(loaded, rng):
        dq, v, a = rng.standard_normal((3, model.n))
        dtheta = rng.standard_normal(model.n_kinematic)
        pairs = [
            (model.kinematic_regressor(q, dq), symbolic._Y_k(q, dq)),
            (model.jacobian(q, theta), symbolic._J(q, theta)),
            (model.jacobian_and_rate(q, dq, theta, dtheta)[1],
             symbolic._J_and_rate(q, dq, theta, dtheta)[1]),
            (model.dynamic_regressor(q, dq, v, a), symbolic._Y_d(q, dq, v, a)),
        ]
        for expected, got in pairs:
            got = np.array(got).reshape(np.shape(expected))
            assert np.abs(got - expected).max() <= 1e-11 * max(1.0, np.abs(expected).max())


# ------------------------------------------------------------------ equivalence


@pytest.mark.parametrize("mode_rate", [None, 1000.0], ids=["continuous", "sampled"])
@pytest.mark.parametrize("controller", registry.names())
@pytest.mark.parametrize("robot", ROBOTS)
def test_both_backends_agree(interpreted, robot, controller, mode_rate):
    scenario = plain_scenario(robot, controller, rate=mode_rate, disturbance="paper")
    # 0.33 s: several chunks of 40 ticks and a tail of fewer
    python, compiled = run_both(scenario, duration=0.33)
    assert not python.diverged
    assert compiled.meta["backend"]["mechanism"] == "interpreted"
    assert_equivalent(python, compiled)


@pytest.mark.parametrize("mode_rate", [None, 1000.0], ids=["continuous", "sampled"])
@pytest.mark.parametrize("controller", registry.names())
def test_null_space_posture_agrees(interpreted, controller, mode_rate):
    """The default gains of a redundant arm: with the null-space posture term."""
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    scenario = build_scenario(ScenarioConfig(robot="panda", controller=controller,
                                             duration=0.25, rate=mode_rate, payload=0.3))
    assert scenario.controller.posture is not None
    python, compiled = run_both(scenario)
    assert_equivalent(python, compiled)


@pytest.mark.parametrize("controller, mode_rate", [("abttc", None), ("ajac", 1000.0)],
                         ids=["abttc-continuous", "ajac-sampled"])
def test_continuous_joints_agree(interpreted, controller, mode_rate):
    """The continuous fixture as `run` sets it up (null-space posture pulling the elbow the
    short way, joint-limit term): the loop integrates (cos, sin) on the circle and logs
    readable angles, as the Python path does."""
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    scenario = build_scenario(ScenarioConfig.for_arm(
        CONTINUOUS_ARM, frame="tool", controller=controller, duration=0.33, rate=mode_rate,
        payload=0.3, param_error=0.2, disturbance="paper"))
    assert scenario.plant.nq == scenario.plant.n + 1 and scenario.controller.posture is not None
    python, compiled = run_both(scenario)
    assert not python.diverged and python.q.shape[1] == scenario.plant.n
    assert_equivalent(python, compiled)


POSE_CASES = [
    # a square pose task with three continuous joints: the LU of a 6 x 6 J_hat
    pytest.param(POSE_ARM, "pose", "abttc", None, id="arm6-pose-abttc-continuous"),
    pytest.param(str(Path(POSE_ARM).with_name("arm6_spherical_wrist.urdf")), "pose", "ajac",
                 1000.0, id="arm6-spherical-pose-ajac-sampled"),
    # one rotation axis (the planar arm's yaw, its twist angle): a square 3 x 3 task
    pytest.param("space_robot_2link", "xyrz", "ajac", 1000.0, id="planar-xyrz-ajac-sampled"),
    # two rotation axes on a redundant arm with its null-space posture: a 5 x 5 J J^T
    pytest.param("panda", "xyzrxry", "ajac", 1000.0, id="panda-xyzrxry-ajac-sampled",
                 marks=pytest.mark.slow),  # 4-7 s
    pytest.param("panda", "pose", "abttc", None, id="panda-pose-abttc-continuous",
                 marks=pytest.mark.slow),  # 7 s: a 6 x 6 J J^T by Cholesky
]


@pytest.mark.parametrize("robot, task, controller, mode_rate", POSE_CASES)
def test_pose_tasks_agree(interpreted, robot, task, controller, mode_rate):
    """Pose tasks with a turning desired orientation (0.2 rad/s, blended from the rest pose):
    the orientation rows of both laws, R_d sampled in Python, the logged rotations and
    orientation error."""
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    frame = {POSE_ARM: "hand"}.get(robot, "hand" if robot.endswith(".urdf") else None)
    scenario = build_scenario(ScenarioConfig.for_arm(
        robot, frame=frame, task=task, controller=controller, duration=0.33, rate=mode_rate,
        payload=0.3, param_error=0.2, disturbance="paper", orientation_rate=0.2,
        truth_friction="none"))
    assert scenario.controller.task.orientation
    python, compiled = run_both(scenario)
    assert not python.diverged
    assert_equivalent(python, compiled)
    for key in ("rotation", "rotation_d", "orientation_error"):
        assert relative_difference(python.extras[key], compiled.extras[key]) <= TOLERANCE, key
    assert python.extras["orientation_error"].max() > 1e-3  # an orientation error to track


def _with_inverse(scenario, inverse):
    built = registry.get(scenario.config.controller).build(
        scenario.control_model, scenario.controller.gains, scenario.theta_k0, scenario.theta_d0,
        inverse=inverse, posture=scenario.controller.posture)
    return dataclasses.replace(scenario, controller=built)


@pytest.mark.parametrize("robot, controller, mode_rate, w0", [
    ("ur5", "abttc", None, 0.2), ("space_robot_2link", "ajac", 1000.0, 1.5)])
def test_damped_inverse_agrees_inside_and_outside_its_zone(interpreted, robot, controller,
                                                           mode_rate, w0):
    """The damped inverse with w0 chosen so that det(J_hat J_hat^T) crosses w0^2 during the run
    (ur5 from 0.029 to 0.043 against 0.04, with the default null-space posture; the space robot
    from 1.8 to 4.5 against 2.25): damped ticks, undamped ticks and the ramp's rate."""
    from adaptive_tracking.controllers.inverse import DampedRightInverse
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    scenario = build_scenario(ScenarioConfig(
        robot=robot, controller=controller, duration=0.33, rate=mode_rate, payload=0.3,
        param_error=0.2, disturbance="paper"))
    scenario = _with_inverse(scenario, DampedRightInverse(w0=w0, lambda_max=0.1))
    python, compiled = run_both(scenario)
    model = scenario.control_model
    d = [np.linalg.det(J @ J.T) for J in (model.jacobian(q, theta) for q, theta in
                                          zip(python.q, python.theta_k_hat))]
    assert min(d) < w0**2 < max(d)
    assert_equivalent(python, compiled)


@pytest.mark.parametrize("mode_rate", [None, 1000.0], ids=["continuous", "sampled"])
def test_square_task_jacobian_agrees(interpreted, tmp_path, mode_rate):
    """A 3-joint arm on a 3-axis position task: J_hat is square, the right inverse its LU
    (partial pivoting written in SX on the compiled side)."""
    from random_chains import TOOL_FRAME, write_random_chain

    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    path = write_random_chain(tmp_path, 2, joints=3, prismatic_probability=0.0)
    scenario = build_scenario(ScenarioConfig(
        robot=str(path), frame=TOOL_FRAME, controller="ajac" if mode_rate else "abttc",
        duration=0.33, rate=mode_rate, payload=0.3, param_error=0.2, disturbance="paper",
        size=0.03))
    assert scenario.controller.m == scenario.controller.n == 3
    python, compiled = run_both(scenario)
    assert not python.diverged
    assert_equivalent(python, compiled)


def test_symbolic_lu_is_lapacks_with_its_singularity_test():
    """`symbolic.lu_solver` against `controllers.inverse.lu_solver`: the same solution and the
    same refusal, on random, badly scaled, permuted-triangular (ties and zero pivots) and
    rank-deficient matrices of 1 to 7 rows."""
    from adaptive_tracking.compiled.laws import SingularityRecorder
    from adaptive_tracking.compiled.linear_algebra import lu_solver
    from adaptive_tracking.compiled.symbolic import as_objects, as_sx
    from adaptive_tracking.controllers.inverse import lu_solver as lapack_solver
    from adaptive_tracking.exceptions import SingularJacobianError

    rng = np.random.default_rng(8)
    refusals = 0
    for n in range(1, 8):
        J, b = casadi.SX.sym("J", n, n), casadi.SX.sym("b", n)
        recorder = SingularityRecorder()
        entries = np.empty((n, n), dtype=object)  # as_objects makes a 1 x 1 matrix 1-D
        for i in range(n):
            for j in range(n):
                entries[i, j] = J[i, j]
        solution = as_sx(lu_solver(entries, 1e-12, recorder)(as_objects(b)))
        solve = casadi.Function("solve", [J, b], [solution, recorder.take()])
        for kind in range(4):
            A = rng.standard_normal((n, n)) * np.exp(rng.uniform(-3, 3, (n, 1)))
            if kind == 1:
                A = np.triu(np.round(A))[rng.permutation(n)]
            elif kind == 2 and n > 1:
                A[:, -1] = A[:, :-1] @ rng.standard_normal(n - 1)
            rhs = rng.standard_normal(n)
            got, singular = (np.array(v).ravel() for v in solve(A, rhs))
            try:
                expected = lapack_solver(A, 1e-12)(rhs)
            except SingularJacobianError:
                assert singular[0] == 1.0
                refusals += 1
                continue
            assert singular[0] == 0.0
            assert np.abs(got - expected).max() <= 1e-10 * max(1.0, np.abs(expected).max())
    assert refusals >= 6


def test_symbolic_spd_inverse_is_lapacks_with_its_singularity_test():
    """`symbolic.spd_inverse` (Cholesky in SX beyond 3 rows) against
    `controllers.inverse.spd_inverse` (LAPACK's potrf/potri there) on J J^T of 4 to 6 rows,
    well posed, nearly rank-deficient and rank-deficient: the same inverse, the same refusal."""
    from adaptive_tracking.compiled.laws import SingularityRecorder
    from adaptive_tracking.compiled.linear_algebra import spd_inverse
    from adaptive_tracking.compiled.symbolic import as_objects, as_sx
    from adaptive_tracking.controllers.inverse import spd_inverse as lapack_inverse
    from adaptive_tracking.exceptions import SingularJacobianError

    rng = np.random.default_rng(9)
    refusals = 0
    for m in (4, 5, 6):
        A = casadi.SX.sym("A", m, m)
        recorder = SingularityRecorder()
        inverse = as_sx(spd_inverse(as_objects(A), 1e-12, recorder))
        function = casadi.Function("inverse", [A], [inverse, recorder.take()])
        for kind in range(4):
            J = rng.standard_normal((m, m + 1))
            if kind == 1:
                J[-1] = J[0] + 1e-5 * rng.standard_normal(m + 1)
            elif kind == 2:
                J[-1] = J[0] - J[1]
            a = J @ J.T
            got, singular = (np.array(v) for v in function(a))
            try:
                expected = lapack_inverse(a, 1e-12)
            except SingularJacobianError:
                assert singular.item() == 1.0
                refusals += 1
                continue
            assert singular.item() == 0.0
            # two backward-stable inverses agree to cond(A) times the rounding unit
            bound = 1e-14 * np.linalg.cond(a) * np.abs(expected).max()
            assert np.abs(got - expected).max() <= bound
    assert refusals >= 3


def test_projection_formula_for_symbols_is_the_numeric_one():
    from adaptive_tracking.controllers.projection import BoxBounds

    rng = np.random.default_rng(2)
    bounds = BoxBounds.around(rng.standard_normal(40), rng.uniform(0.1, 1.0, 40))
    for _ in range(20):
        theta = bounds.lower + (bounds.upper - bounds.lower) * rng.uniform(-0.1, 1.1, 40)
        theta[:3] = bounds.upper[:3]  # on the bound: exactly 0 outward
        rate = rng.standard_normal(40)
        rate[5] = np.nan
        expected = bounds.project(theta, rate)
        got = bounds.project_with(theta, rate)
        assert np.array_equal(expected, got, equal_nan=True)


@pytest.mark.parametrize("mode_rate", [None, 1000.0], ids=["continuous", "sampled"])
def test_run_defaults_for_arms_agree(interpreted, mode_rate):
    """`run`'s physics for arms: the URDF's friction in the truth (panda: viscous), the model's
    joint terms, the projection on both laws, the null-space posture."""
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    scenario = build_scenario(ScenarioConfig(
        robot="panda", controller="abttc", duration=0.25, rate=mode_rate, payload=0.5,
        truth_friction="urdf", model_friction=True, projection=True))
    controller = scenario.controller
    assert controller.kinematic_bounds is not None and controller.posture is not None
    assert scenario.control_model.joint_terms.any
    python, compiled = run_both(scenario)
    assert_equivalent(python, compiled)


def test_sampled_mode_with_sub_steps_agrees(interpreted):
    scenario = plain_scenario("ur5", "abttc", rate=400.0, disturbance="sine")
    python, compiled = run_both(scenario, duration=0.3)  # 2.5 ms period, 3 sub-steps of 1 ms
    assert compiled.meta["substeps"] == 3
    assert_equivalent(python, compiled)


@pytest.mark.parametrize("mode_rate", [None, 500.0], ids=["continuous", "sampled"])
def test_divergence_is_found_where_the_python_path_finds_it(interpreted, mode_rate):
    scenario = plain_scenario("space_robot_2link", "abttc", rate=mode_rate)
    python, compiled = run_both(scenario, duration=0.5, velocity_limit=0.05)
    assert python.diverged and "joint speed" in python.divergence_reason
    assert_equivalent(python, compiled)
    start = np.abs(scenario.controller.initial_state()).max()
    python, _ = run_both(scenario, duration=0.5)
    peak = max(np.abs(python.theta_k_hat).max(), np.abs(python.theta_d_hat).max())
    assert peak > start  # an estimate grows: a limit in between stops the run on the way
    python, compiled = run_both(scenario, duration=0.5, state_limit=0.5 * (start + peak))
    assert python.diverged and "controller state" in python.divergence_reason
    assert_equivalent(python, compiled)


@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2])
def test_paper_cases_on_the_compiled_loop(compiled_cache, case):
    from adaptive_tracking.experiments.paper import paper_setup, run_controller

    setup = paper_setup(case)
    for name in registry.names():
        _, python = run_controller(setup, name, 1.5)
        _, compiled = run_controller(setup, name, 1.5, backend="compiled")
        assert compiled.meta["backend"]["mechanism"] == "compiled"
        assert_equivalent(python, compiled)
        from adaptive_tracking.simulation.metrics import compute_metrics

        for key, value in compute_metrics(python, setup.controller(name)).items():
            other = compute_metrics(compiled, setup.controller(name))[key]
            if isinstance(value, float) and key != "wall_time_s":
                assert relative_difference(value, other) <= TOLERANCE, key


# ------------------------------------------------------------------ cache and gains


@pytest.mark.slow
def test_second_build_is_a_cache_hit_and_gains_are_inputs(fresh_compiled_cache):
    compiled_cache = fresh_compiled_cache
    from adaptive_tracking.experiments.paper import paper_setup
    from adaptive_tracking.controllers.gains import AJACGains

    setup = paper_setup(1)
    first = setup.controller("ajac")
    other_gains = AJACGains(alpha=0.5, k_v=3.0, k_p=20.0, k=12.0, l_k=0.4, l_d=1.0)
    second = registry.get("ajac").build(setup.control_model, other_gains,
                                        setup.theta_k0 * 1.1, setup.theta_d0 * 0.9)
    runs = []
    for controller in (first, second):
        for backend in ("python", "compiled"):
            runs.append(simulate(setup.plant, controller, setup.trajectory, 1.2,
                                 truth=setup.truth, q0=setup.q0, dq0=setup.dq0,
                                 backend=backend))
    assert_equivalent(runs[0], runs[1])
    assert_equivalent(runs[2], runs[3])
    assert relative_difference(runs[0].tau, runs[2].tau) > 1e-3  # the gains did change the run
    built, reused = runs[1].meta["backend"], runs[3].meta["backend"]
    assert built["cache_key"] == reused["cache_key"]  # one compiled function, two gain sets
    assert not built["cache_hit"] and built["compile_s"] > 0
    # taken from this process's memory, saying how it was obtained (built, not a disk hit)
    assert reused["reused_in_process"] and not reused["cache_hit"]
    assert reused["compile_s"] == built["compile_s"]
    entry = compiled_cache / built["cache_key"]
    assert (entry / "loop.so").is_file() and (entry / "meta.json").is_file()
    # a fresh process finds it on disk; a deleted cache is rebuilt
    compiled_loop._LOADED.clear()
    again = compiled_loop.prepare(setup.plant, first, "continuous", 1)
    assert again.cache_hit and again.compile_s == 0.0
    leftovers = [p.name for p in compiled_cache.iterdir() if p.name.startswith(".")]
    assert leftovers == []  # no staging directory left behind
    # a damaged entry (library deleted) is rebuilt in place
    (entry / "loop.so").unlink()
    compiled_loop._LOADED.clear()
    rebuilt = compiled_loop.prepare(setup.plant, first, "continuous", 1)
    assert not rebuilt.cache_hit and (entry / "loop.so").is_file()


def test_cache_location_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(tmp_path / "here"))
    assert compiled_loop.cache_root() == tmp_path / "here"
    monkeypatch.delenv("ADAPTIVE_TRACKING_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compiled_loop.cache_root() == tmp_path / "xdg" / "adaptive_tracking" / "compiled"


def test_structure_key_ignores_gains_and_estimates_but_not_structure():
    from adaptive_tracking.experiments.paper import paper_setup
    from adaptive_tracking.controllers.gains import ABTTCGains

    setup = paper_setup(1)
    one = setup.controller("abttc")
    two = registry.get("abttc").build(setup.control_model, ABTTCGains(eta=50.0),
                                      setup.theta_k0 * 2, setup.theta_d0)
    key = compiled_loop.structure_key

    def structure(controller, mode="continuous", substeps=1):
        return key(compiled_loop.structure_of(setup.plant, controller, mode, substeps))

    assert structure(one) == structure(two)
    assert structure(one) != structure(setup.controller("ajac"))
    assert structure(one) != structure(one, "sampled")
    assert structure(one, "sampled", 1) != structure(one, "sampled", 2)


# ------------------------------------------------------------------ refusals


def refused(scenario_or_arguments) -> str:
    with pytest.raises(CompiledBackendUnsupported) as error:
        scenario_or_arguments()
    message = str(error.value)
    assert message.startswith("the compiled backend does not cover ")
    assert message.endswith("yet (use --backend python)")
    return message


def test_refusals_name_the_feature(interpreted):
    from adaptive_tracking.experiments.paper import paper_setup
    from adaptive_tracking.controllers.inverse import RightInverse

    setup = paper_setup(1)

    def run(controller, plant=setup.plant, **extra):
        return lambda: simulate(plant, controller, setup.trajectory, 0.01, q0=setup.q0,
                                backend="compiled", **extra)

    class TruncatedInverse(RightInverse):
        """An inverse the compiled laws do not know."""

    build = registry.get("abttc").build
    assert "TruncatedInverse" in refused(run(build(
        setup.control_model, setup.abttc_gains, setup.theta_k0, setup.theta_d0,
        inverse=TruncatedInverse())))
    analytic = paper_setup(1, "analytic")
    assert "SpaceRobotAnalyticModel" in refused(
        lambda: simulate(analytic.plant, analytic.controller("abttc"), analytic.trajectory, 0.01,
                         q0=analytic.q0, backend="compiled"))


# ------------------------------------------------------------------ soft Coulomb friction


@pytest.mark.parametrize("robot, friction", [("xarm7", None), ("z1", None),
                                             ("panda", "1,0.5"), ("panda", "2:0:1:0:0.5:0:1")])
def test_soft_coulomb_acceleration_matches_the_python_plant(robot, friction):
    """The compiled plant's soft Coulomb solve (Newton steps stopped once settled) against the
    Python plant's exact one (pattern iterations, then Newton to termination), over random
    states from rest (stiction) to fast sliding and torques from within the friction band to
    many times it; joints with F = 0 next to joints with friction."""
    import pinocchio as pin

    from adaptive_tracking.compiled.models import SymbolicPlant
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    scenario = build_scenario(ScenarioConfig.for_arm(robot, duration=0.1, friction=friction))
    plant = scenario.plant
    assert plant.soft_coulomb and plant.friction.has_coulomb
    symbolic = SymbolicPlant(plant)
    assert symbolic.soft
    parameters = SymbolicPlant.parameter_vector(plant)
    model, data, n = plant.model, plant.model.createData(), plant.n
    coulomb = plant.friction.coulomb
    rng = np.random.default_rng(11)
    held = 0
    for q in loaded_configurations(scenario.loaded, rng, count=12):
        for speed in (0.0, 1e-3, 0.1, 1.0):
            dq = speed * rng.standard_normal(n)
            gravity = pin.rnea(model, data, q, np.zeros(n), np.zeros(n))
            tau = gravity + rng.choice([0.3, 1.0, 3.0]) * coulomb * rng.standard_normal(n)
            expected = plant.acceleration(q, dq, tau)
            got = np.array(symbolic.acceleration(q, dq, tau, parameters)).ravel()
            assert np.abs(got - expected).max() <= 1e-11 * max(1.0, np.abs(expected).max())
            frictionless = pin.aba(model, data, q, dq, tau - plant.friction.viscous * dq)
            held += speed == 0.0 and np.abs(expected - frictionless).max() > 1e-3
    assert held  # friction did hold or slow some joints at rest: the solve was exercised


def friction_scenario(robot, controller, rate=None, friction=None, duration=0.12):
    """`run`'s physics for an arm (the URDF's friction in the truth unless `friction` is given:
    soft Coulomb, the default model), the model's joint terms, the projection."""
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    scenario = build_scenario(ScenarioConfig.for_arm(
        robot, controller=controller, duration=duration, rate=rate, friction=friction))
    assert scenario.plant.soft_coulomb
    return scenario


def test_the_coulomb_model_is_structure_and_its_values_are_inputs():
    """Two soft friction levels share one compiled loop (F and R are plant inputs); the tanh
    model and a frictionless truth are other structures."""
    from adaptive_tracking.compiled.models import SymbolicPlant
    from adaptive_tracking.simulation.friction import JointFriction
    from adaptive_tracking.simulation.plant import PinocchioPlant

    scenario = plain_scenario("space_robot_2link", "abttc")
    base = scenario.plant

    def plant(friction):
        return PinocchioPlant(base.model, base.frame_id, base.task_rows, friction=friction)

    def key(truth):
        return compiled_loop.structure_key(compiled_loop.structure_of(
            truth, scenario.controller, "continuous", 1))

    soft, stronger = (plant(JointFriction(coulomb=0.5)),
                      plant(JointFriction(coulomb=(1.0,) * (base.n - 1) + (0.0,))))
    tanh = plant(JointFriction(coulomb=0.5, coulomb_model="tanh"))
    assert soft.soft_coulomb and stronger.soft_coulomb and not tanh.soft_coulomb
    assert key(soft) == key(stronger) != key(tanh)
    assert key(tanh) == key(plant(None))  # no soft solve: the frictionless truth's loop
    one, two = SymbolicPlant.parameter_vector(soft), SymbolicPlant.parameter_vector(stronger)
    assert one.size == two.size and not np.array_equal(one, two)


@pytest.mark.parametrize("mode_rate", [None, 500.0], ids=["continuous", "sampled"])
def test_soft_coulomb_truth_agrees_on_the_space_robot(interpreted, mode_rate):
    """Stiction and sliding on two joints (--friction 0.5): cheap enough for every mode."""
    scenario = friction_scenario("space_robot_2link", "abttc", rate=mode_rate, friction="0.5",
                                 duration=0.3)
    python, compiled = run_both(scenario)
    assert compiled.meta["backend"]["mechanism"] == "interpreted"
    assert_equivalent(python, compiled)
    assert_metrics_agree(python, compiled, scenario.controller)


def test_preflight_builds_the_loop_a_stiff_sampled_run_uses(monkeypatch):
    """xarm7's URDF damping needs 8 RK4 sub-steps per 1 ms: `run`'s preflight asks for the
    sampled loop with those sub-steps (the one simulate runs), not a loop of 1 sub-step."""
    from adaptive_tracking import compiled

    scenario = friction_scenario("xarm7", "abttc", rate=1000.0)
    asked = []
    monkeypatch.setattr(compiled, "_require_casadi", lambda: None)
    monkeypatch.setattr(compiled, "prepare_run", lambda plant, controller, mode, substeps,
                        measurement_model=None: asked.append((mode, substeps)))
    compiled.preflight(scenario.plant, scenario.controller, 1e-3, 1000.0,
                       q0=scenario.placement.q0)
    python = simulate(scenario.plant, scenario.controller, scenario.placement.reference, 0.002,
                      mode="sampled", rate=1000.0, q0=scenario.placement.q0)
    assert python.meta["substeps"] > 1
    assert asked == [("sampled", python.meta["substeps"])]


@pytest.mark.slow
def test_soft_coulomb_loop_through_the_c_compiler(compiled_cache):
    """gcc on the never-inlined functions (the soft solve, the plant sub-step at 2 sub-steps
    per 500 Hz tick): the shared library equals the Python path."""
    scenario = friction_scenario("space_robot_2link", "ajac", rate=500.0, friction="0.5",
                                 duration=0.3)
    python, compiled = run_both(scenario)
    assert compiled.meta["backend"]["mechanism"] == "compiled"
    assert compiled.meta["substeps"] == 2
    assert_equivalent(python, compiled)
    assert_metrics_agree(python, compiled, scenario.controller)


@pytest.mark.slow
@pytest.mark.parametrize("robot, friction, controller, mode_rate", [
    ("xarm7", None, "abttc", None),        # the URDF's friction: 1 N m soft Coulomb per joint
    ("xarm7", None, "ajac", 1000.0),
    ("panda", "1,0.5", "ajac", None),      # --friction 1,0.5
    ("panda", "1,0.5", "abttc", 1000.0),
], ids=["xarm7-abttc-continuous", "xarm7-ajac-sampled", "panda-ajac-continuous",
        "panda-abttc-sampled"])
def test_soft_coulomb_truth_agrees_on_arms(interpreted, robot, friction, controller, mode_rate):
    scenario = friction_scenario(robot, controller, rate=mode_rate, friction=friction)
    python, compiled = run_both(scenario)
    assert not python.diverged
    assert_equivalent(python, compiled)
    assert_metrics_agree(python, compiled, scenario.controller)


def test_unknown_backend_is_refused():
    from adaptive_tracking.exceptions import ParameterError
    from adaptive_tracking.experiments.paper import paper_setup

    setup = paper_setup(1)
    with pytest.raises(ParameterError, match="backend='fortran'"):
        simulate(setup.plant, setup.controller("abttc"), setup.trajectory, 0.01, q0=setup.q0,
                 backend="fortran")


@pytest.mark.parametrize("mode_rate", [None, 1000.0], ids=["continuous", "sampled"])
def test_joint_terms_and_tanh_friction_agree(interpreted, mode_rate):
    """The model's armature, viscous and Coulomb columns against a truth with armature,
    viscous and tanh Coulomb friction."""
    from adaptive_tracking.model.dynamics import JointTerms
    from adaptive_tracking.scenario.physics import Physics, apply_physics
    from adaptive_tracking.simulation.friction import JointFriction

    base = plain_scenario("ur5", "ajac", rate=mode_rate)
    physics = Physics(friction=JointFriction(coulomb=0.3, viscous=0.2, armature=0.05,
                                             coulomb_model="tanh"),
                      model_terms=JointTerms())
    scenario = apply_physics(base, physics, controller="ajac")
    built = registry.get("ajac").build(scenario.control_model, scenario.controller.gains,
                                       scenario.theta_k0, scenario.theta_d0)
    scenario = dataclasses.replace(scenario, controller=built)
    assert scenario.control_model.n_dynamic > base.control_model.n_dynamic
    python, compiled = run_both(scenario, duration=0.25)
    assert_equivalent(python, compiled)


def test_without_casadi_a_compiled_run_says_so(monkeypatch):
    from adaptive_tracking import compiled
    from adaptive_tracking.experiments.paper import paper_setup

    setup = paper_setup(1)
    monkeypatch.setattr(compiled, "available", lambda: False)
    message = refused(lambda: simulate(setup.plant, setup.controller("abttc"), setup.trajectory,
                                       0.01, q0=setup.q0, backend="compiled"))
    assert "CasADi is missing" in message


def test_vectorized_sampling_matches_sample():
    from adaptive_tracking.references import disturbances, trajectories
    from adaptive_tracking.compiled.sampling import disturbance_rows, reference_rows
    from adaptive_tracking.scenario.disturbance import ScaledPaperDisturbance

    times = np.concatenate((np.linspace(0.0, 3.0, 301), [0.7 + 1e-12, 1.0, 2.5]))
    circle3 = trajectories.Circle(center=(0.1, 0.2, 0.3), radius=0.1, omega=-1.3, phase=0.4,
                                  basis=((1, 0, 0), (0, 0.6, 0.8)))
    cases = [trajectories.Circle(center=(0.0, 0.0), radius=1.8, omega=1.0), circle3,
             trajectories.FigureEight(center=(0.0, 0.1, 0.2), width=0.1, height=0.05,
                                      omega=2.0, basis=((1, 0, 0), (0, 1, 0))),
             trajectories.MinimumJerk((0.0, 0.0, 0.0), (0.1, -0.2, 0.05), 1.5, t0=0.5),
             trajectories.Blend(circle3, (0.05, 0.1, 0.2), 1.0),
             trajectories.Waypoints([0.0, 1.0, 2.0], [[0, 0], [0.1, 0.05], [0.0, 0.1]])]
    for trajectory in cases:
        expected = np.array([np.concatenate((r.x, r.dx, r.ddx))
                             for r in map(trajectory.sample, times)])
        got = reference_rows(trajectory, times.tolist())
        assert np.abs(got - expected).max() <= 1e-14 * max(1.0, np.abs(expected).max())
    # a pose trajectory: the position's sample_many, OrientationReference.sample_many's R_d,
    # omega_d, omega_d' (a turn about a tilted axis, blended from another start)
    from adaptive_tracking.references.orientation import OrientationReference, PoseTrajectory

    R0 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    start = np.array([[1.0, 0.0, 0.0], [0.0, 0.6, -0.8], [0.0, 0.8, 0.6]]) @ R0
    for orientation in (OrientationReference(R0),
                        OrientationReference(R0, axis=(0.2, -1.0, 0.4), rate=0.7, start=start,
                                             blend_time=1.0)):
        pose = PoseTrajectory(circle3, orientation)
        expected = np.array([np.concatenate((r.x, r.dx, r.ddx, r.rotation.ravel()))
                             for r in map(pose.sample, times)])
        got = reference_rows(pose, times.tolist())
        assert got.shape == (times.size, 3 + 6 + 6 + 9)
        assert np.abs(got - expected).max() <= 1e-14 * max(1.0, np.abs(expected).max())
    for disturbance in (disturbances.PaperDisturbance(), ScaledPaperDisturbance(np.arange(1, 8)),
                        disturbances.ConstantDisturbance(2.0, 4),
                        disturbances.SinusoidalDisturbance(1.5, 10.0, 3, offset=0.5, phase=0.2)):
        expected = np.array([disturbance(t) for t in times])
        got = disturbance_rows(disturbance, times.tolist(), disturbance.n)
        assert np.abs(got - expected).max() <= 1e-14 * max(1.0, np.abs(expected).max())


@pytest.mark.parametrize("argv, feature", [
    (["paper", "--case", "1", "--model", "analytic", "--duration", "0.5"],
     "SpaceRobotAnalyticModel"),
])
def test_commands_refuse_before_writing_anything(interpreted, tmp_path, capsys, argv, feature):
    from adaptive_tracking.cli import main

    out = tmp_path / "out"
    assert main([*argv, "--backend", "compiled", "--out", str(out)]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and feature in error[0] and "--backend python" in error[0]
    # no output and no compiled loop; the scenario built before the refusal may have kept its
    # model structure and placement (io.disk_cache: sub-folders of the same root)
    assert [p.name for p in tmp_path.iterdir()] in ([], ["cache"])
    model_caches = {"structure", "placement", "meshes"}
    assert [p.name for p in tmp_path.glob("cache/*") if p.name not in model_caches] == []


def test_run_command_on_the_compiled_backend(interpreted, tmp_path):
    """`run` end to end (interpreted): the outputs and the backend block in metrics.json."""
    import json

    from adaptive_tracking.cli import main

    out = tmp_path / "out"
    assert main(["run", "space_robot_2link", "--duration", "0.3", "--no-replay", "--no-figures",
                 "--backend", "compiled", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    run = next(iter(metrics.values()))
    assert run["ise"] > 0
    from adaptive_tracking.simulation.log import load_npz

    log = load_npz(next(out.glob("log_*.npz")))
    assert log.meta["backend"]["mechanism"] == "interpreted"


def test_observer_sees_the_same_ticks(interpreted):
    """The live view's observer: called at the same ticks with the same values (after each
    chunk on the compiled backend)."""
    scenario = plain_scenario("space_robot_2link", "ajac")
    seen = {"python": [], "compiled": []}
    for backend, calls in seen.items():
        c = scenario.config
        simulate(scenario.plant, scenario.controller, scenario.placement.reference, 0.2,
                 dt=c.dt, truth=scenario.truth, q0=scenario.placement.q0, backend=backend,
                 observer=lambda t, q, x, x_d, calls=calls: calls.append((t, q, x, x_d)),
                 observer_rate=60.0)
    assert len(seen["python"]) == len(seen["compiled"]) > 5
    for (t0, *a), (t1, *b) in zip(seen["python"], seen["compiled"]):
        assert t0 == t1
        for u, v in zip(a, b):
            assert np.abs(u - v).max() <= 1e-12 * max(1.0, np.abs(u).max())


def test_tool_payload_and_rest_posture_are_inputs_not_structure(interpreted):
    """A sweep over payloads, tools and rest postures is one compiled loop; the second scenario
    run on the first's loop still equals its Python run."""
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    one = build_scenario(ScenarioConfig(robot="ur5", duration=0.2, payload=0.2))
    two = build_scenario(ScenarioConfig(robot="ur5", duration=0.2, payload=1.0,
                                        tool_offset=(0.02, 0.0, 0.05),
                                        rest_posture=(0.1, -1.4, 1.5, -1.6, -1.5, 0.3)))
    assert not np.allclose(one.controller.posture.q_rest, two.controller.posture.q_rest)

    def key(scenario):
        return compiled_loop.structure_key(compiled_loop.structure_of(
            scenario.plant, scenario.controller, "continuous", 1))

    assert key(one) == key(two)
    run_both(one)
    python, compiled = run_both(two)
    assert compiled.meta["backend"]["reused_in_process"]  # the first scenario's loop
    assert_equivalent(python, compiled)


def test_threads_running_compiled_simulations_at_once_agree(interpreted):
    from concurrent.futures import ThreadPoolExecutor

    scenario = plain_scenario("space_robot_2link", "abttc")
    python, _ = run_both(scenario, duration=0.2)
    c = scenario.config

    def compiled_run(_):
        # the plant's measure is not called per tick on this backend (only the Python path's
        # Pinocchio Data would be shared between threads)
        return simulate(scenario.plant, scenario.controller, scenario.placement.reference, 0.2,
                        dt=c.dt, truth=scenario.truth, q0=scenario.placement.q0,
                        dq0=scenario.placement.dq0, backend="compiled")

    with ThreadPoolExecutor(3) as pool:
        runs = list(pool.map(compiled_run, range(6)))
    for compiled in runs:
        assert_equivalent(python, compiled)
