"""Arms nobody here wrote, on every plant (issue 19): pybullet's panda (fingers locked off the
task chain) on the MuJoCo plant, pybullet's xArm6 whose inertias break the triangle inequality
(refused by MuJoCo in one line, or repaired by `repair_inertia` identically in both plants)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from adaptive_tracking.exceptions import RobotLoadError
from adaptive_tracking.model import robots
from adaptive_tracking.model.urdf_checks import triangle_repair


def pybullet_data_path() -> Path:
    pybullet_data = pytest.importorskip(
        "pybullet_data", reason="pybullet is not installed (pip install pybullet): its URDFs are the test data")
    return Path(pybullet_data.getDataPath())


# --------------------------------------------------------------------------- item 3: MuJoCo


def test_triangle_repair_raises_only_the_smallest_moment():
    rng = np.random.default_rng(3)
    axes, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    broken = axes @ np.diag([0.1, 0.3, 0.5]) @ axes.T  # 0.1 + 0.3 < 0.5
    repaired = triangle_repair(broken)
    moments = np.linalg.eigvalsh(repaired)
    np.testing.assert_allclose(np.sort(moments), [0.2, 0.3, 0.5], atol=1e-14)
    # same principal axes: the repair is a change of the smallest moment along its own axis
    np.testing.assert_allclose(repaired - broken, 0.1 * np.outer(axes[:, 0], axes[:, 0]), atol=1e-14)
    assert triangle_repair(axes @ np.diag([0.2, 0.3, 0.5]) @ axes.T) is None


def test_pybullet_panda_runs_on_mujoco_with_its_fingers_locked_as_in_pinocchio():
    pytest.importorskip("mujoco")
    from adaptive_tracking.simulation import PinocchioPlant
    from adaptive_tracking.simulation.mujoco_plant import (
        MujocoPlant,
        mujoco_bias_residual,
        mujoco_mass_matrix_residual,
    )

    loaded = robots.load(pybullet_data_path() / "franka_panda/panda.urdf", frame="panda_grasptarget")
    assert set(loaded.auto_locked_joints) == {"panda_finger_joint1", "panda_finger_joint2"}
    plant = MujocoPlant.from_loaded(loaded)
    assert (plant.mj_model.nv, plant.n) == (7, 7)
    assert mujoco_mass_matrix_residual(plant, samples=4) < 1e-12
    assert mujoco_bias_residual(plant, samples=4) < 1e-12
    reference = PinocchioPlant.from_loaded(loaded)
    q = robots.sample_configurations(loaded.model, 1, seed=4)[0]
    dq, tau = np.full(7, 0.3), np.linspace(-5.0, 5.0, 7)
    np.testing.assert_allclose(plant.acceleration(q, dq, tau), reference.acceleration(q, dq, tau),
                               atol=1e-9)
    np.testing.assert_allclose(plant.measure(q, dq)[0], reference.measure(q, dq)[0], atol=1e-12)


def test_pybullet_panda_closed_loop_on_mujoco_tracks_as_on_pinocchio():
    pytest.importorskip("mujoco")
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    path = str(pybullet_data_path() / "franka_panda/panda.urdf")
    runs = {}
    for plant in ("mujoco", "pinocchio"):
        scenario = build_scenario(ScenarioConfig.for_arm(path, frame="panda_grasptarget",
                                                         plant=plant, duration=0.3))
        result = scenario.simulate()
        assert not result.diverged and scenario.plant.engine == plant
        runs[plant] = result
    # the same truth on two engines: the same run, to the engines' rounding
    np.testing.assert_allclose(runs["mujoco"].q, runs["pinocchio"].q, atol=1e-9)


def test_xarm6_inertia_refused_by_mujoco_in_one_line_naming_the_links():
    pytest.importorskip("mujoco")
    from adaptive_tracking.simulation.mujoco_plant import MujocoPlant

    loaded = robots.load(pybullet_data_path() / "xarm/xarm6_robot.urdf", frame="link6")
    with pytest.raises(RobotLoadError) as refused:
        MujocoPlant.from_loaded(loaded)
    message = str(refused.value)
    assert "\n" not in message
    assert message.startswith("xarm6_robot.urdf: MuJoCo refuses the inertia of link(s) link2")
    assert "link3 (13.5 %)" in message and "--repair-inertia" in message


def test_xarm6_repaired_inertia_is_the_same_in_pinocchio_and_mujoco():
    pytest.importorskip("mujoco")
    from adaptive_tracking.simulation.mujoco_plant import (
        MujocoPlant,
        mujoco_bias_residual,
        mujoco_mass_matrix_residual,
    )

    path = pybullet_data_path() / "xarm/xarm6_robot.urdf"
    as_given = robots.load(path, frame="link6")
    loaded = robots.load(path, frame="link6", repair_inertia=True)
    assert len(loaded.warnings) == 1 and "link3 0.002023 -> 0.003006" in loaded.warnings[0]
    # Pinocchio's model changed by the repair only (the link's inertia about its COM grew)
    changed = [k for k in range(1, loaded.model.njoints)
               if not np.allclose(loaded.model.inertias[k].inertia,
                                  as_given.model.inertias[k].inertia, atol=1e-12)]
    assert changed == [loaded.model.getJointId("joint2"), loaded.model.getJointId("joint3")]
    for k in changed:
        assert loaded.model.inertias[k].mass == as_given.model.inertias[k].mass
    plant = MujocoPlant.from_loaded(loaded)
    assert mujoco_mass_matrix_residual(plant, samples=4) < 1e-12
    assert mujoco_bias_residual(plant, samples=4) < 1e-12


def test_run_repair_inertia_flag_reaches_the_robot():
    from adaptive_tracking.cli import build_parser
    from adaptive_tracking.commands.run import config_from_args

    args = build_parser().parse_args(["run", "x.urdf", "--frame", "f", "--repair-inertia", "--out", "o"])
    assert config_from_args(args).repair_inertia is True


# --------------------------------------------------------------------------- stiff damping (xarm7)


def test_rk4_real_axis_limit_is_where_it_stops_damping():
    from adaptive_tracking.simulation.integrator import RK4_REAL_AXIS_LIMIT

    def amplification(z):  # RK4's stability polynomial on y' = lambda y, z = h lambda
        return 1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24

    assert abs(amplification(-RK4_REAL_AXIS_LIMIT)) == pytest.approx(1.0, abs=2e-3)
    assert abs(amplification(-RK4_REAL_AXIS_LIMIT - 0.05)) > 1.0 > abs(amplification(-2.0))


def test_damping_rate_and_substeps_by_hand():
    from adaptive_tracking.exceptions import ParameterError
    from adaptive_tracking.simulation.friction import ResolvedFriction
    from adaptive_tracking.simulation.integrator import damping_rate, stiff_substeps

    class TwoJoints:  # M = diag(2, 0.5) kg m^2, D = diag(1, 3) N m s/rad: rates 0.5 and 6 /s
        friction = ResolvedFriction(np.zeros(2), np.array([1.0, 3.0]), np.zeros(2), 0.01, "soft", {})

        def mass_matrix(self, q):
            return np.diag([2.0, 0.5])

    assert damping_rate(TwoJoints(), np.zeros(2)) == (pytest.approx(6.0), 1)
    assert stiff_substeps(TwoJoints(), np.zeros(2), 0.3) == 1  # 0.3 * 6 = 1.8 <= 2
    assert stiff_substeps(TwoJoints(), np.zeros(2), 1.0) == 3  # 6 / 3 = 2
    with pytest.raises(ParameterError, match=r"joint 1 decay at 6 /s: RK4 needs steps below 0.33 s"):
        stiff_substeps(TwoJoints(), np.zeros(2), 100.0)


@pytest.fixture(scope="module")
def xarm7_without_coulomb():
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    return build_scenario(ScenarioConfig(robot="xarm7", friction="0", truth_friction="urdf",
                                         duration=0.02))


def test_xarm7_without_coulomb_friction_is_sub_stepped_and_stays_finite(xarm7_without_coulomb):
    result = xarm7_without_coulomb.simulate()
    assert not result.diverged
    assert result.meta["stiff_substeps"] == 8  # joint7: 2 N m s/rad on 1.4e-4 kg m^2
    assert np.all(np.abs(result.q[-1] - result.q[0]) < 0.05)


def test_xarm7_without_coulomb_friction_diverges_at_dt_without_the_sub_steps(
        xarm7_without_coulomb, monkeypatch):
    import adaptive_tracking.simulation.simulator as simulator

    monkeypatch.setattr(simulator, "stiff_substeps", lambda plant, q, dt: 1)
    result = xarm7_without_coulomb.simulate()
    assert result.diverged and result.diverged_at < 0.01  # the 3 ms


@pytest.mark.parametrize("guard", [True, False])
def test_a_users_plant_stepper_sub_steps_a_stiff_plant_too(xarm7_without_coulomb, guard):
    from adaptive_tracking.simulation import PinocchioPlant
    from adaptive_tracking.simulation.integrator import PlantStepper

    plant = xarm7_without_coulomb.plant
    assert isinstance(plant, PinocchioPlant)
    stepper = PlantStepper(plant, guard_stiffness=guard)
    q, dq = xarm7_without_coulomb.placement.q0, np.zeros(plant.n)
    tau = np.zeros(plant.n)
    tau[6] = 0.5  # N m on the light last joint: it slides, its damping acts
    with np.errstate(all="ignore"):
        for k in range(10):
            q, dq = stepper.advance(k * 1e-3, q, dq, tau, 1e-3)
    if guard:  # terminal speed tau / D = 0.25 rad/s, reached within a few ms
        assert dq[6] == pytest.approx(0.25, rel=0.05)
    else:
        assert not np.all(np.abs(dq) < 1e3)


def test_damping_no_sub_step_can_reach_is_refused_before_the_run(tmp_path, capsys):
    from adaptive_tracking.cli import main

    code = main(["run", "xarm7", "--friction", "1,2:2:2:2:2:2:500", "--duration", "0.01",
                 "--no-replay", "--no-figures", "--out", str(tmp_path / "run")])
    error = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and not (tmp_path / "run").exists()
    assert error[-1].endswith("the truth's damping makes joint 'joint7' decay at 3.61e+06 /s: RK4 "
                              "needs steps below 5.5e-07 s, 1805x finer than 0.001 s; lower its "
                              "viscous friction (--friction C,V) or give a finer --dt")


# --------------------------------------------------------------------------- one set of defaults


def _cli_config(*flags):
    from adaptive_tracking.cli import build_parser
    from adaptive_tracking.commands.run import config_from_args

    return config_from_args(build_parser().parse_args(["run", *flags, "--out", "o"]))


def test_for_arm_is_what_run_runs():
    import dataclasses

    from adaptive_tracking.scenario import ScenarioConfig

    assert ScenarioConfig.for_arm("panda") == _cli_config("panda")
    assert (ScenarioConfig.for_arm("ur5", payload=1.0, projection=False)
            == _cli_config("ur5", "--payload", "1", "--no-projection"))
    # the library's plain defaults stay the paper's rigid world, and differ in these fields only
    plain, arm = ScenarioConfig(robot="panda"), ScenarioConfig.for_arm("panda")
    differing = {f.name for f in dataclasses.fields(plain)
                 if getattr(plain, f.name) != getattr(arm, f.name)}
    assert differing == {"truth_friction", "model_friction", "projection"}


def test_for_arm_builds_the_physics_run_builds():
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    built = build_scenario(ScenarioConfig.for_arm("panda", duration=0.1))
    physics = built.meta["physics"]
    assert physics["projection"] is not None and physics["model_terms"] is not None
    assert built.plant.friction.sources["viscous"] == "urdf"


@pytest.mark.parametrize("flags, message", [
    (("space_robot_2link", "--plane", "xz"),
     "plane 'xz' is not used: the task's position axes are 'xy', so the path lies in them; "
     "drop --plane"),
    (("panda", "--rotation-rate", "0.5"),
     "--rotation-rate and --rotation-axis turn a pose task's orientation: the task of panda has "
     "no orientation axes (give --task pose)"),
    (("panda", "--bounds", "length_fraction=0.2", "--no-projection"),
     "--bounds sets the projection's bounds, which --no-projection turns off: drop one of them"),
    (("panda", "--coulomb-width", "0.1", "--no-model-friction"),
     "--coulomb-width 0.1 shapes the model's Coulomb column, which --no-model-friction leaves "
     "out: drop one of them"),
])
def test_flags_that_cannot_apply_are_refused_in_one_line(flags, message):
    from adaptive_tracking.exceptions import ParameterError
    from adaptive_tracking.scenario import build_scenario

    with pytest.raises(ParameterError) as refused:  # by the command line, or by the scenario
        build_scenario(_cli_config(*flags, "--duration", "0.1"))
    assert str(refused.value) == message


def test_no_effort_limits_lifts_the_path_checks_effort_refusal():
    from adaptive_tracking.exceptions import TrajectoryError
    from adaptive_tracking.scenario import build_scenario

    demanding = ("z1", "--payload", "6", "--duration", "0.1")  # joint3: 31.2 N m > 30 N m
    with pytest.raises(TrajectoryError, match="above its effort limit"):
        build_scenario(_cli_config(*demanding))
    built = build_scenario(_cli_config(*demanding, "--no-effort-limits"))
    assert built.plant.effort_limit is None
    assert built.meta["path_dynamics"]["effort_ratio"] > 1.0


# --------------------------------------------------------------------------- joint limits


def test_joint_limit_margin_by_hand_continuous_joints_excluded():
    from adaptive_tracking.model.joint_coordinates import JointCoordinates
    from adaptive_tracking.simulation.metrics import joint_limit_margin

    loaded = robots.load(Path(__file__).parent / "fixtures/arm5_continuous_prismatic.urdf",
                         frame="tool")
    coordinates = JointCoordinates(loaded.model)
    assert coordinates.kinds[2] == "continuous" and not coordinates.limited[2]
    lower, upper = np.array(coordinates.lower), np.array(coordinates.upper)
    middle = 0.5 * (lower + upper)
    samples = np.tile(middle, (3, 1))
    samples[0, 1] = upper[1] - 0.05  # 0.05 from joint 2's upper limit
    samples[1, 3] = lower[3] - 0.01  # the prismatic joint 1 cm past its lower limit
    samples[2, 2] = 1e3  # a continuous joint has no limit to come close to
    names = coordinates.joint_names
    assert joint_limit_margin(samples, coordinates) == (pytest.approx(-0.01), names[3])
    assert joint_limit_margin(samples[[0, 2]], coordinates) == (pytest.approx(0.05), names[1])
    spans = (upper - lower)[coordinates.limited]
    assert joint_limit_margin(samples[[2]], coordinates) == (pytest.approx(0.5 * spans.min()),
                                                             np.asarray(names)[coordinates.limited][np.argmin(spans)])


def test_joint_limit_term_rate_is_its_time_derivative():
    from adaptive_tracking.controllers import JointLimitTerm
    from adaptive_tracking.model.joint_coordinates import JointCoordinates

    term = JointLimitTerm.of_coordinates(JointCoordinates(robots.load("panda").model))
    rng = np.random.default_rng(5)
    q = term.lower + (term.upper - term.lower) * np.array([0.5, 0.02, 0.95, 0.85, 0.07, 0.99, 0.5])
    dq = rng.normal(size=7)
    velocity, rate = term.velocity_with_rate(q, dq)
    step = 1e-6
    numeric = (term.velocity_with_rate(q + step * dq, dq)[0]
               - term.velocity_with_rate(q - step * dq, dq)[0]) / (2 * step)
    np.testing.assert_allclose(rate, numeric, atol=1e-7)
    assert velocity[0] == velocity[6] == 0.0  # the middle of the range: no push
    assert velocity[1] > 0 > velocity[2]  # pushed back inside from both ends
    half = 0.5 * (term.upper[5] - term.lower[5])  # near a limit: gain * half * ((s - 0.8) / 0.2)^2
    s = (q[5] - 0.5 * (term.upper[5] + term.lower[5])) / half
    assert velocity[5] == pytest.approx(-half * ((s - 0.8) / 0.2) ** 2)


@pytest.fixture(scope="module")
def panda_pulled_past_joint7():
    """A panda run whose rest posture sits 0.5 rad past joint 7's upper limit: joint 7 turns the
    tool about its own axis, so on a position task it is pure self-motion, which the posture
    term drives toward that limit."""
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    scenario = build_scenario(ScenarioConfig(robot="panda", duration=3.0))
    posture = scenario.controller.posture
    q_rest = posture.q_rest.copy()
    q_rest[6] = posture.limits.upper[6] + 0.5
    return scenario, q_rest


@pytest.mark.slow
@pytest.mark.parametrize("with_limits", [True, False], ids=["limit term", "no limit term"])
def test_limit_term_keeps_a_driven_joint_off_its_limit(panda_pulled_past_joint7, with_limits):
    import dataclasses

    from adaptive_tracking.controllers import NullSpacePosture, registry

    scenario, q_rest = panda_pulled_past_joint7
    default = scenario.controller.posture
    assert default.limits is not None  # on by default on a redundant arm
    posture = NullSpacePosture(q_rest=q_rest, k0=default.k0,
                               limits=default.limits if with_limits else None)
    controller = registry.get("abttc").build(scenario.control_model, scenario.controller.gains,
                                             scenario.theta_k0, scenario.theta_d0, posture=posture)
    run = dataclasses.replace(scenario, controller=controller)
    result = run.simulate()
    metrics = run.metrics(result)
    assert not result.diverged and metrics["lyapunov_max_increase"] == 0.0
    assert metrics["rms_error_tail"] < 1e-4  # the task is unaffected either way
    assert metrics["closest_joint_limit_joint"] == "panda_joint7"
    upper, half = default.limits.upper[6], 0.5 * (default.limits.upper[6] - default.limits.lower[6])
    if with_limits:
        # settles where the posture's pull k0 (q_rest - q) meets the push half ((s - 0.8) / 0.2)^2
        from scipy.optimize import brentq

        balance = brentq(lambda q: (q_rest[6] - q) - half * ((q / half - 0.8) / 0.2) ** 2,
                         0.8 * half, upper)
        assert result.q[-1, 6] == pytest.approx(balance, abs=0.01)
        assert metrics["min_joint_limit_margin"] == pytest.approx(upper - result.q[:, 6].max())
        assert metrics["min_joint_limit_margin"] > 0.25
    else:
        assert metrics["min_joint_limit_margin"] < -0.3  # crossed it, heading for q_rest


def test_run_says_when_it_sub_steps_a_stiff_plant(tmp_path, capsys):
    from adaptive_tracking.cli import main

    code = main(["run", "xarm7", "--friction", "0", "--duration", "0.01", "--no-replay",
                 "--no-figures", "--out", str(tmp_path / "run")])
    out = capsys.readouterr().out
    assert code == 0
    assert ("integrating at 0.000125 s (8 RK4 sub-steps of 0.001 s): the truth's damping makes "
            "joint 'joint7' decay at 1.44e+04 /s") in out
