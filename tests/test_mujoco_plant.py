"""The MuJoCo plant against the Pinocchio plant on the same truth (panda and ur5, 1 kg payload on
a 0.1 m tool, perturbed lengths): M, bias, gravity, q'' and the measurement per state; one closed
loop on both plants, without friction and with viscous friction and armature; MuJoCo's Coulomb
friction (frictionloss) held and saturated as documented; a continuous joint and a joint locked
away from zero converted; the refusals. Skipped when `mujoco` is not installed."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

mujoco = pytest.importorskip("mujoco", reason="the MuJoCo plant needs the optional 'mujoco' package")

from adaptive_tracking import scenario
from adaptive_tracking.model import robots
from adaptive_tracking.exceptions import ParameterError, RobotLoadError
from adaptive_tracking.scenario import ScenarioConfig, build_scenario
from adaptive_tracking.simulation import PinocchioPlant, Plant
from adaptive_tracking.simulation.friction import JointFriction
from adaptive_tracking.simulation.mujoco_plant import (
    MujocoPlant,
    mujoco_bias_residual,
    mujoco_mass_matrix_residual,
    mujoco_model_from_urdf,
)

VISCOUS_ARMATURE = JointFriction(coulomb=0.0, viscous=0.5, armature=0.1)


@pytest.fixture(scope="module")
def truths():
    built = {}
    for name in ("panda", "ur5"):
        loaded = robots.load(name)
        built[name] = (loaded, scenario.build_true_plant(loaded, 1.0, (0.0, 0.0, 0.1), 0.05, seed=2))
    return built


def _plants(truths, name, friction=None):
    loaded, true = truths[name]
    return (MujocoPlant.from_truth(loaded, true, friction=friction),
            PinocchioPlant.from_truth(true, friction=friction))


@pytest.mark.parametrize("name", ["panda", "ur5"])
@pytest.mark.parametrize("friction", [None, VISCOUS_ARMATURE], ids=["frictionless", "viscous+armature"])
def test_same_physics_per_state(truths, name, friction):
    loaded, true = truths[name]
    mj, reference = _plants(truths, name, friction)
    assert isinstance(mj, Plant) and mj.engine == "mujoco"
    assert (mj.n, mj.nq, mj.m) == (reference.n, reference.nq, reference.m)
    model, data = reference.model, reference.model.createData()
    rng = np.random.default_rng(8)
    for q in robots.sample_configurations(true.model, 6, seed=9):
        dq, tau = rng.uniform(-1.5, 1.5, mj.n), rng.uniform(-20, 20, mj.n)
        M = reference.mass_matrix(q)
        np.testing.assert_allclose(mj.mass_matrix(q), M, rtol=0, atol=1e-13 * np.abs(M).max())
        bias = pin.rnea(model, data, q, dq, np.zeros(mj.n))
        np.testing.assert_allclose(mj.bias(q, dq), bias, rtol=0, atol=1e-12 * np.abs(bias).max())
        gravity = pin.computeGeneralizedGravity(model, data, q)
        np.testing.assert_allclose(mj.bias(q, 0 * dq), gravity, rtol=0, atol=1e-12 * np.abs(gravity).max())
        a = reference.acceleration(q, dq, tau)
        np.testing.assert_allclose(mj.acceleration(q, dq, tau), a, rtol=0, atol=1e-12 * np.abs(a).max())
        for got, want in zip(mj.measure(q, dq), reference.measure(q, dq)):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    if friction is not None:  # armature reaches MuJoCo's M: it is 0.1 on the diagonal more
        q = robots.sample_configurations(true.model, 1, seed=1)[0]
        frictionless = MujocoPlant.from_truth(loaded, true)
        np.testing.assert_allclose(np.diag(mj.mass_matrix(q) - frictionless.mass_matrix(q)),
                                   0.1, atol=1e-14)


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_check_model_residuals(truths, name):
    mj, _ = _plants(truths, name, VISCOUS_ARMATURE)
    assert mujoco_mass_matrix_residual(mj) < 1e-13
    assert mujoco_bias_residual(mj) < 1e-13


def test_residuals_see_a_wrong_truth(truths):
    """The residual functions would catch a different robot: MuJoCo of the 1 kg truth against
    Pinocchio of a 1.2 kg one."""
    loaded, true = truths["panda"]
    mj = MujocoPlant.from_truth(loaded, true)
    heavier = scenario.build_true_plant(loaded, 1.2, (0.0, 0.0, 0.1), 0.05, seed=2)
    mj.pin_model = heavier.model
    assert mujoco_mass_matrix_residual(mj, samples=3) > 1e-4
    assert mujoco_bias_residual(mj, samples=3) > 1e-3


def test_describe_and_the_urdf_dynamics(truths):
    """JointFriction() takes the URDF's damping (0.003 on the panda) on MuJoCo as on Pinocchio;
    friction None removes what MuJoCo's importer had kept."""
    loaded, true = truths["panda"]
    urdf = MujocoPlant.from_truth(loaded, true, friction=JointFriction(coulomb=1.0, armature=0.1))
    np.testing.assert_array_equal(urdf.mj_model.dof_damping, np.full(7, 0.003))
    np.testing.assert_array_equal(urdf.mj_model.dof_frictionloss, np.full(7, 1.0))
    np.testing.assert_array_equal(urdf.mj_model.dof_armature, np.full(7, 0.1))
    np.testing.assert_array_equal(MujocoPlant.from_truth(loaded, true).mj_model.dof_damping, 0.0)
    described = urdf.describe()
    reference = PinocchioPlant.from_truth(true, friction=JointFriction(coulomb=1.0, armature=0.1)).describe()
    assert described["engine"] == "mujoco" and described["mujoco_version"] == mujoco.__version__
    for key in ("payload_kg", "tool_offset_m", "length_factors", "n", "task_rows", "effort_limit"):
        assert described[key] == reference[key], key
    assert described["mass_kg"] == pytest.approx(reference["mass_kg"], rel=1e-12)
    for key in ("coulomb_Nm", "viscous_Nms_per_rad", "armature_kgm2", "sources"):
        assert described["friction"][key] == reference["friction"][key]
    assert "frictionloss" in described["friction"]["coulomb_model"]


def test_frictionloss_holds_below_and_slides_at_the_coulomb_torque(truths):
    """MuJoCo's Coulomb friction (see simulation.friction): at rest a torque below F_c is mostly
    held (a soft constraint: a fraction leaks through); above it, and while sliding fast, the
    friction torque is F_c exactly (to the solver's tolerance)."""
    loaded, true = truths["panda"]
    # on the last joint only: elsewhere frictionloss would also hold the other joints at rest
    friction = JointFriction(coulomb=(0.0,) * 6 + (1.0,), viscous=0.0, armature=0.1)
    mj = MujocoPlant.from_truth(loaded, true, friction=friction)
    free = PinocchioPlant.from_truth(true, friction=JointFriction(coulomb=0.0, viscous=0.0, armature=0.1))
    q = np.array(robots.load("panda").spec.ready_pose)
    rest = np.zeros(7)
    gravity = pin.computeGeneralizedGravity(free.model, free.model.createData(), q)
    push = np.zeros(7)
    push[6] = 0.5
    held = mj.acceleration(q, rest, gravity + push)
    assert np.abs(held).max() < 0.2 * np.abs(free.acceleration(q, rest, gravity + push)).max()
    push[6] = 3.0
    np.testing.assert_allclose(mj.acceleration(q, rest, gravity + push),
                               free.acceleration(q, rest, gravity + push - np.eye(7)[6]),
                               rtol=0, atol=1e-6)
    dq = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0])
    np.testing.assert_allclose(mj.acceleration(q, dq, gravity),
                               free.acceleration(q, dq, gravity - np.eye(7)[6]), rtol=0, atol=1e-6)


@pytest.mark.parametrize("model", ["soft", "tanh"])
def test_same_coulomb_friction_per_state(truths, model):
    """Both Coulomb models give the same q'' on both plants, at rest, slow and fast."""
    _, true = truths["panda"]
    friction = JointFriction(coulomb=(1.0, 2.0, 1.0, 0.0, 0.5, 0.5, 0.5), viscous=0.5,
                             armature=0.1, coulomb_model=model)
    mj, reference = _plants(truths, "panda", friction)
    rng = np.random.default_rng(21)
    for k, q in enumerate(robots.sample_configurations(true.model, 24, seed=22)):
        dq = rng.uniform(-1, 1, 7) * (0.0, 0.005, 0.1, 2.0)[k % 4]
        tau = rng.uniform(-6, 6, 7)
        a = reference.acceleration(q, dq, tau)
        np.testing.assert_allclose(mj.acceleration(q, dq, tau), a, rtol=0, atol=1e-12 * np.abs(a).max())
    expected = 0.0 if model == "tanh" else np.array([1.0, 2.0, 1.0, 0.0, 0.5, 0.5, 0.5])
    np.testing.assert_array_equal(mj.mj_model.dof_frictionloss, expected)


def test_soft_model_is_mujocos_default_softness(truths):
    """The constants the Pinocchio plant's soft model uses are MuJoCo's defaults for a URDF
    joint (so `frictionloss` means the same thing whether or not the plant states them)."""
    from adaptive_tracking.simulation import friction as module

    loaded, true = truths["ur5"]
    imported = mujoco_model_from_urdf(loaded.spec.urdf_path, [0, 0, -9.81])
    np.testing.assert_array_equal(imported.dof_solref, [[module.SOFT_TIME_CONSTANT, 1.0]] * 6)
    np.testing.assert_array_equal(imported.dof_solimp[:, :2], [[module.SOFT_DMIN, module.SOFT_DMAX]] * 6)
    mj = MujocoPlant.from_truth(loaded, true, friction=JointFriction(coulomb=1.0, armature=0.1))
    q = robots.sample_configurations(true.model, 1, seed=4)[0]
    mj.acceleration(q, np.full(6, 0.01), np.zeros(6))
    M0 = mj.reference.mass_matrix(pin.neutral(true.model))
    np.testing.assert_allclose(mj.mj_data.efc_R[:6], (1 - 0.9) / 0.9 * np.diag(np.linalg.inv(M0)),
                               rtol=1e-12)


def _scenario(rate, duration):
    return build_scenario(ScenarioConfig(robot="panda", payload=1.0, tool_offset=(0.0, 0.0, 0.1),
                                         param_error=0.3, rate=rate, duration=duration))


@pytest.mark.parametrize("friction", [None, VISCOUS_ARMATURE], ids=["frictionless", "viscous+armature"])
def test_one_closed_loop_on_both_plants(friction):
    """ABTTC at 1 kHz, 2 s: the same trajectory on MuJoCo and on Pinocchio to 1e-9 m."""
    built = _scenario(1000.0, 2.0)
    limit = built.plant.effort_limit
    built.plant = PinocchioPlant.from_truth(built.true_plant, limit, friction=friction)
    reference = built.simulate()
    built = _scenario(1000.0, 2.0)  # a fresh controller, whatever state it might keep
    built.plant = MujocoPlant.from_truth(built.loaded, built.true_plant, limit, friction=friction)
    result = built.simulate()
    assert not reference.diverged and not result.diverged
    assert np.abs(reference.x - reference.x_d).max() > 1e-3  # a real transient was simulated
    np.testing.assert_allclose(result.x, reference.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.q, reference.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.lyapunov, reference.lyapunov, rtol=1e-9)


def test_closed_loop_with_coulomb_friction_on_both_plants():
    """With 1 N m of (soft) Coulomb friction too the plants give the same closed loop to 1e-9 m
    (1e-15 m seen: with MuJoCo's default solver tolerance it was 3e-9 m after 1.5 s)."""
    friction = JointFriction(coulomb=1.0, viscous=0.5, armature=0.1)
    built = _scenario(1000.0, 1.5)
    limit = built.plant.effort_limit
    built.plant = PinocchioPlant.from_truth(built.true_plant, limit, friction=friction)
    reference = built.simulate()
    built = _scenario(1000.0, 1.5)
    built.plant = MujocoPlant.from_truth(built.loaded, built.true_plant, limit, friction=friction)
    result = built.simulate()
    np.testing.assert_allclose(result.x, reference.x, rtol=0, atol=1e-9)


def test_continuous_mode_runs_on_the_mujoco_plant():
    built = _scenario(None, 0.3)
    reference = built.simulate()
    built.plant = MujocoPlant.from_truth(built.loaded, built.true_plant, built.plant.effort_limit)
    result = built.simulate()
    np.testing.assert_allclose(result.x, reference.x, rtol=0, atol=1e-10)


# --------------------------------------------------------------------------- conversion


URDF = """<?xml version="1.0"?>
<robot name="probe">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.1 0.02 0" rpy="0.3 0 0.1"/><mass value="2"/>
    <inertia ixx="0.02" iyy="0.03" izz="0.025" ixy="0.001" ixz="-0.002" iyz="0.0005"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.15 0 0.01"/><mass value="1"/>
    <inertia ixx="0.01" iyy="0.012" izz="0.011" ixy="0" ixz="0.001" iyz="0"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0.05 0 0"/><mass value="0.5"/>
    <inertia ixx="0.001" iyy="0.002" izz="0.002" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="package://nowhere/mesh.stl"/></geometry></visual></link>
  <link name="tool_tip"/>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.2"/><axis xyz="0 0 1"/><dynamics damping="0.2" friction="0.4"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.3 0 0" rpy="0.2 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="50" velocity="3"/></joint>
  <joint name="j3" type="prismatic"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.3 0 0" rpy="0 0.4 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.1" effort="50" velocity="3"/></joint>
  <joint name="tip" type="fixed"><parent link="l3"/><child link="tool_tip"/>
    <origin xyz="0.1 0.02 0"/></joint>
</robot>
"""


def test_continuous_joint_and_a_joint_locked_away_from_zero(tmp_path):
    """Pinocchio's (cos, sin) of a continuous joint becomes MuJoCo's hinge angle, and a joint
    locked at 0.02 m is fixed there (against Pinocchio's buildReducedModel at that reference);
    the URDF's damping and friction enter with JointFriction()."""
    path = tmp_path / "probe.urdf"
    path.write_text(URDF)
    full = pin.buildModelFromUrdf(str(path))
    reference_q = pin.neutral(full)
    reference_q[full.joints[full.getJointId("j3")].idx_q] = 0.02
    model = pin.buildReducedModel(full, [full.getJointId("j3")], reference_q)
    model.gravity.linear = np.array([0.0, -3.0, -9.81])
    frame = model.getFrameId("tool_tip")
    mj_model = mujoco_model_from_urdf(path, model.gravity.linear, ["j3"], {"j3": 0.02})
    friction = JointFriction(coulomb=0.0)  # URDF damping, no Coulomb: the plants agree exactly
    mj = MujocoPlant(mj_model, model, frame, [0, 1, 2], friction=friction)
    reference = PinocchioPlant(model, frame, [0, 1, 2], friction=friction)
    assert (mj.nq, mj.n) == (3, 2) and mj.friction.viscous.tolist() == [0.2, 0.0]
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = pin.integrate(model, pin.neutral(model), rng.uniform(-3, 3, 2))
        dq, tau = rng.uniform(-2, 2, 2), rng.uniform(-5, 5, 2)
        a = reference.acceleration(q, dq, tau)
        np.testing.assert_allclose(mj.acceleration(q, dq, tau), a, rtol=0, atol=1e-12 * np.abs(a).max())
        for got, want in zip(mj.measure(q, dq), reference.measure(q, dq)):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
        np.testing.assert_allclose(mj.mass_matrix(q), reference.mass_matrix(q), atol=1e-14)
    q = pin.integrate(model, pin.neutral(model), np.array([2.5, 0.3]))
    np.testing.assert_allclose(mj.joint_angles(q), [2.5, 0.3], atol=1e-15)
    np.testing.assert_allclose(mj.integrate(q, np.array([1.0, 0.1])),
                               pin.integrate(model, q, np.array([1.0, 0.1])))
    assert mujoco_mass_matrix_residual(mj) < 1e-13 and mujoco_bias_residual(mj) < 1e-13


def test_make_plant_builds_either_engine_from_one_truth(truths):
    from adaptive_tracking.simulation.engines import make_plant

    loaded, true = truths["ur5"]
    friction = JointFriction(coulomb=0.5, viscous=0.2)
    plants = [make_plant(engine, loaded, true, true.effort_limit, friction=friction)
              for engine in ("pinocchio", "mujoco")]
    assert [p.engine for p in plants] == ["pinocchio", "mujoco"]
    q, dq, tau = np.full(6, 0.3), np.full(6, 0.05), np.full(6, 1.0)
    np.testing.assert_allclose(*(p.acceleration(q, dq, tau) for p in plants), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(*(p.saturate(np.full(6, 1e4)) for p in plants))
    with pytest.raises(ParameterError, match="unknown plant 'bullet': use pinocchio, mujoco"):
        make_plant("bullet", loaded, true)


def test_refusals(tmp_path, truths):
    path = tmp_path / "probe.urdf"
    path.write_text(URDF)
    model = pin.buildModelFromUrdf(str(path))  # j3 still moving: 3 joints
    mj_model = mujoco_model_from_urdf(path, [0, 0, -9.81], ["j3"])
    with pytest.raises(ParameterError, match="MuJoCo model has 2 joints / 2 dofs, the Pinocchio truth 3 / 3"):
        MujocoPlant(mj_model, model, model.getFrameId("tool_tip"), [0, 1, 2])
    reduced = pin.buildReducedModel(model, [model.getJointId("j3")], pin.neutral(model))
    with pytest.raises(ParameterError, match="no body 'hand'"):
        MujocoPlant(mj_model, reduced, reduced.getFrameId("tool_tip"), [0, 1, 2], task_body="hand")
    with pytest.raises(RobotLoadError, match="no joint 'j9' to lock"):
        mujoco_model_from_urdf(path, [0, 0, -9.81], ["j9"])
    (tmp_path / "bad.urdf").write_text("<robot name='x'><link name='a'/><joint")
    with pytest.raises(RobotLoadError, match="cannot read the URDF for MuJoCo"):
        mujoco_model_from_urdf(tmp_path / "bad.urdf", [0, 0, -9.81])


# --------------------------------------------------------------------------- pose tasks


@pytest.mark.parametrize("name, task", [("panda", "pose"), ("ur5", "xyzrz")])
def test_pose_measurements_agree_per_state(name, task):
    """Position, world angular velocity and world rotation of the task point: MuJoCo's
    xmat and rotational body Jacobian against Pinocchio's LOCAL_WORLD_ALIGNED frame velocity
    and placement, on the same truth (1 kg on a 0.1 m tool, perturbed lengths)."""
    loaded = robots.load(name, task=task)
    true = scenario.build_true_plant(loaded, 1.0, (0.0, 0.0, 0.1), 0.05, seed=2)
    mj, reference = MujocoPlant.from_truth(loaded, true), PinocchioPlant.from_truth(true)
    assert mj.orientation and (mj.m, mj.m_position) == (reference.m, reference.m_position) == (6, 3)
    rng = np.random.default_rng(4)
    for q in robots.sample_configurations(true.model, 6, seed=5):
        dq = rng.uniform(-1.5, 1.5, mj.n)
        got, want = mj.measure(q, dq), reference.measure(q, dq)
        assert len(got) == 3 and got[1].shape == (6,) and got[2].shape == (3, 3)
        for a, b in zip(got, want):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        assert np.abs(got[1][3:]).max() > 0.1  # a real angular velocity was compared


@pytest.mark.slow
def test_pose_closed_loop_agrees_on_both_plants():
    """ABTTC on a pose task at 1 kHz with friction and armature, 0.6 s: the same run on MuJoCo
    and on Pinocchio, position and orientation."""
    friction = JointFriction(coulomb=1.0, viscous=0.5, armature=0.1)

    def built():
        return build_scenario(ScenarioConfig(
            robot="panda", task="pose", payload=1.0, tool_offset=(0.0, 0.0, 0.1),
            param_error=0.3, rate=1000.0, duration=0.6))

    first = built()
    limit = first.plant.effort_limit
    first.plant = PinocchioPlant.from_truth(first.true_plant, limit, friction=friction)
    reference = first.simulate()
    second = built()
    second.plant = MujocoPlant.from_truth(second.loaded, second.true_plant, limit,
                                          friction=friction)
    result = second.simulate()
    assert not reference.diverged and not result.diverged
    assert reference.extras["orientation_error"].max() > 1e-3  # a real transient
    np.testing.assert_allclose(result.x, reference.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.extras["rotation"], reference.extras["rotation"],
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.lyapunov, reference.lyapunov, rtol=1e-8)
