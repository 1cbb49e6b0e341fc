"""URDFs nobody here wrote, and the rules `robots.load` applies to any URDF.

- pybullet_data's KUKA iiwa, xArm6 and Franka panda load with defaults (only --frame), pass
  check-model (residuals < 1e-9) with panda-like counts; the panda's prismatic fingers are locked
  automatically (7 joints, 70 / 43 parameters), and `keep_joints` brings them back.
- The 5-DOF fixture arm (continuous elbow, prismatic forearm, mimic fingers) loads and passes.
- Results do not depend on how an equivalent joint is written: a continuous joint and the same
  joint as a wide-limit revolute give the same M, g, Y_d theta, J at corresponding configurations.
- Joints off the task chain are locked (and a mimic joint on it refused); spherical, planar and
  floating joints on the chain are refused; physically invalid links and joints are refused with
  one line naming them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from random_chains import TOOL_FRAME, random_chain_urdf

from adaptive_tracking import cli
from adaptive_tracking.model import robots
from adaptive_tracking.exceptions import PhysicallyInvalidModelError, RobotLoadError
from adaptive_tracking.model.pinocchio_model import PinocchioControlModel

FIXTURES = Path(__file__).parent / "fixtures"
ARM5 = FIXTURES / "arm5_continuous_prismatic.urdf"


def pybullet_data_path() -> Path:
    pybullet_data = pytest.importorskip(
        "pybullet_data", reason="pybullet is not installed (pip install pybullet): its URDFs are the test data"
    )
    return Path(pybullet_data.getDataPath())


def check_model_json(capfd, *argv) -> dict:
    code = cli.main(["check-model", *argv, "--json", "--states", "10"])
    out, err = capfd.readouterr()
    assert code == 0, err
    report = json.loads(out)
    for key in ("regressor_residual", "kinematic_residual", "jacobian_residual"):
        assert report[key] < 1e-9, (key, report[key])
    assert report["passed"] is True
    return report


# --------------------------------------------------------------------------- pybullet_data arms

PYBULLET_ARMS = [
    # file, task frame, joints, dynamic full / base, kinematic structured full / base, auto-locked
    ("kuka_iiwa/model.urdf", "lbr_iiwa_link_7", 7, 70, 43, 7, 5, []),
    ("xarm/xarm6_robot.urdf", "link6", 6, 60, 36, 7, 6, []),
    ("franka_panda/panda.urdf", "panda_grasptarget", 7, 70, 43, 7, 6,
     ["panda_finger_joint1", "panda_finger_joint2"]),
]


@pytest.mark.parametrize("relative, frame, joints, dyn_full, dyn_base, kin_full, kin_base, locked",
                         PYBULLET_ARMS, ids=[a[0].split("/")[0] for a in PYBULLET_ARMS])
def test_pybullet_arm_passes_check_model_with_defaults(
    capfd, relative, frame, joints, dyn_full, dyn_base, kin_full, kin_base, locked
):
    path = pybullet_data_path() / relative
    report = check_model_json(capfd, str(path), "--frame", frame)
    assert report["joints"] == joints and report["nq"] == joints
    assert (report["dynamic_full_parameters"], report["dynamic_base_parameters"]) == (dyn_full, dyn_base)
    assert (report["kinematic_full_parameters"], report["kinematic_base_parameters"]) == (kin_full, kin_base)
    assert report["auto_locked_joints"] == locked
    assert report["locked_joints"] == locked


def test_pybullet_panda_fingers_are_locked_with_a_notice_and_can_be_kept():
    path = pybullet_data_path() / "franka_panda/panda.urdf"
    loaded = robots.load(str(path), frame="panda_grasptarget")
    assert loaded.n == 7 and not any("finger" in name for name in loaded.model.names)
    assert loaded.notice == (
        "locked 2 joints off the task chain: panda_finger_joint1, panda_finger_joint2 "
        "(use --keep-joints to control them)"
    )
    kept = robots.load(str(path), frame="panda_grasptarget", keep_joints="panda_finger_joint1")
    assert kept.n == 8 and kept.auto_locked_joints == ("panda_finger_joint2",)
    # the second finger mimics the first: it cannot be controlled on its own
    with pytest.raises(RobotLoadError, match="'panda_finger_joint2' mimics 'panda_finger_joint1'"):
        robots.load(str(path), frame="panda_grasptarget", keep_joints="panda_finger_joint2")
    everything = robots.load(str(path), frame="panda_grasptarget", keep_joints="all")
    assert everything.n == 8 and everything.auto_locked_joints == ("panda_finger_joint2",)


def test_pybullet_xarm6_warns_about_its_inertias_but_loads():
    path = pybullet_data_path() / "xarm/xarm6_robot.urdf"
    loaded = robots.load(str(path), frame="link6")
    assert len(loaded.warnings) == 1
    assert "link2, link3" in loaded.warnings[0] and "triangle inequality" in loaded.warnings[0]


# --------------------------------------------------------------------------- registered robots


@pytest.mark.parametrize("name, joints, locked", [
    ("panda", 7, ("panda_finger_joint1", "panda_finger_joint2")),
    ("z1", 6, ("jointGripper",)),
    ("ur5", 6, ()),
])
def test_registered_robots_keep_their_explicit_locks_and_lock_nothing_more(name, joints, locked):
    loaded = robots.load(name)
    assert loaded.n == joints
    assert loaded.locked_joints == locked
    assert loaded.auto_locked_joints == () and loaded.notice == ""


# --------------------------------------------------------------------------- the fixture arm


def test_five_dof_arm_with_a_continuous_elbow_and_a_prismatic_joint(capfd):
    report = check_model_json(capfd, str(ARM5), "--frame", "tool")
    assert report["joints"] == 5 and report["nq"] == 6
    assert report["joint_kinds"] == ["revolute", "revolute", "continuous", "prismatic", "revolute"]
    assert report["auto_locked_joints"] == ["finger_left_joint", "finger_right_joint"]
    assert report["dynamic_full_parameters"] == 50
    assert cli.main(["check-model", str(ARM5), "--frame", "tool", "--states", "3"]) == 0
    out, _ = capfd.readouterr()
    assert "locked 2 joints off the task chain: finger_left_joint, finger_right_joint" in out
    assert "1 continuous, 1 prismatic (q has 6 entries)" in out
    kept = check_model_json(capfd, str(ARM5), "--frame", "tool", "--keep-joints", "finger_left_joint")
    assert kept["joints"] == 6 and kept["auto_locked_joints"] == ["finger_right_joint"]


def test_fixture_arm_control_model_works_on_configurations():
    loaded = robots.load(str(ARM5), frame="tool")
    control = PinocchioControlModel(loaded, samples=100)
    assert (control.n, control.nq) == (5, 6)
    coordinates = control.coordinates
    q0, q1 = coordinates.random_configurations(2, seed=3)
    step = control.difference(q0, q1)
    np.testing.assert_allclose(pin.integrate(loaded.model, q0, step), q1, atol=1e-14)
    assert step.shape == (5,)


# --------------------------------------------------------------------------- equivalent joints


@pytest.mark.parametrize("seed", [11, 13, 18])
def test_continuous_and_wide_revolute_joints_give_the_same_robot(tmp_path, seed):
    """The same random chain written with its continuous joints as revolute joints (limits +-pi):
    at corresponding configurations M, g, Y_d theta and J agree, and so do the base counts."""
    options = dict(joints=6, continuous_probability=0.4)
    continuous_path = tmp_path / "continuous.urdf"
    revolute_path = tmp_path / "revolute.urdf"
    continuous_path.write_text(random_chain_urdf(seed, **options))
    revolute_path.write_text(random_chain_urdf(seed, continuous_as_revolute=True, **options))
    with_continuous = robots.load(str(continuous_path), frame=TOOL_FRAME)
    with_revolute = robots.load(str(revolute_path), frame=TOOL_FRAME)
    assert with_continuous.nq > with_revolute.nq == with_revolute.n == with_continuous.n
    a = PinocchioControlModel(with_continuous, samples=120)
    b = PinocchioControlModel(with_revolute, samples=120)
    assert (a.n_dynamic, a.n_kinematic) == (b.n_dynamic, b.n_kinematic)
    theta_a, theta_b = a.nominal_dynamic_parameters(), b.nominal_dynamic_parameters()
    theta_ka, theta_kb = a.nominal_kinematic_parameters(), b.nominal_kinematic_parameters()
    model_a, model_b = with_continuous.model, with_revolute.model
    data_a, data_b = model_a.createData(), model_b.createData()
    rng = np.random.default_rng(seed)
    for angles in b.coordinates.angles(b.coordinates.random_configurations(8, seed=4)):
        q_a, q_b = a.coordinates.configuration(angles), b.coordinates.configuration(angles)
        dq, v, acc = rng.standard_normal((3, a.n))
        np.testing.assert_allclose(pin.crba(model_a, data_a, q_a), pin.crba(model_b, data_b, q_b), atol=1e-12)
        np.testing.assert_allclose(pin.computeGeneralizedGravity(model_a, data_a, q_a),
                                   pin.computeGeneralizedGravity(model_b, data_b, q_b), atol=1e-12)
        np.testing.assert_allclose(a.dynamic_regressor(q_a, dq, v, acc) @ theta_a,
                                   b.dynamic_regressor(q_b, dq, v, acc) @ theta_b, atol=1e-10)
        np.testing.assert_allclose(a.jacobian(q_a, theta_ka), b.jacobian(q_b, theta_kb), atol=1e-12)
        np.testing.assert_allclose(a.kinematic_regressor(q_a, dq) @ theta_ka,
                                   b.kinematic_regressor(q_b, dq) @ theta_kb, atol=1e-12)


# --------------------------------------------------------------------------- small URDFs


def link(name: str, mass: float = 1.0, inertia=(0.01, 0.0, 0.0, 0.01, 0.0, 0.01)) -> str:
    ixx, ixy, ixz, iyy, iyz, izz = inertia
    return (f'<link name="{name}"><inertial><origin xyz="0.1 0 0"/><mass value="{mass}"/>'
            f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/>'
            "</inertial></link>")


def joint(name: str, parent: str, child: str, kind: str = "revolute", lower: float = -1.0,
          upper: float = 1.0, extra: str = "", axis: str = "0 0 1") -> str:
    limit = (f'<limit lower="{lower}" upper="{upper}" effort="10" velocity="1"/>'
             if kind in ("revolute", "prismatic") else "")
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0.3 0 0"/><axis xyz="{axis}"/>{limit}{extra}</joint>')


def write(tmp_path, name: str, *parts: str) -> str:
    path = tmp_path / f"{name}.urdf"
    path.write_text(f'<robot name="{name}"><link name="base"/>' + "".join(parts) + "</robot>")
    return str(path)


def two_link(tmp_path, name="arm", second_link=None, second_joint=None, tool=True):
    parts = [link("l1"), joint("j1", "base", "l1"),
             second_link or link("l2"), second_joint or joint("j2", "l1", "l2")]
    if tool:
        parts += ['<link name="tip"/>', joint("tip_joint", "l2", "tip", kind="fixed")]
    return write(tmp_path, name, *parts)


def single_error_line(capfd, path: str, frame: str = "tip") -> str:
    code = cli.main(["check-model", path, "--frame", frame])
    out, err = capfd.readouterr()
    assert code == 2 and "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    return lines[0]


def test_negative_principal_inertia_is_named_not_a_traceback(tmp_path, capfd):
    path = two_link(tmp_path, second_link=link("l2", inertia=(0.01, 0, 0, -0.02, 0, 0.01)))
    with pytest.raises(PhysicallyInvalidModelError, match="link 'l2' has an inertia that is not positive definite"):
        robots.load(path, frame="tip")
    assert "link 'l2'" in single_error_line(capfd, path)


def test_negative_mass_is_refused(tmp_path, capfd):
    path = two_link(tmp_path, second_link=link("l2", mass=-2.0))
    with pytest.raises(PhysicallyInvalidModelError, match="link 'l2' has a negative mass"):
        robots.load(path, frame="tip")
    assert "negative mass" in single_error_line(capfd, path)


def test_lower_limit_above_upper_is_refused(tmp_path, capfd):
    path = two_link(tmp_path, second_joint=joint("j2", "l1", "l2", lower=1.0, upper=-1.0))
    with pytest.raises(PhysicallyInvalidModelError, match="joint 'j2' has its lower limit above its upper one"):
        robots.load(path, frame="tip")
    assert "joint 'j2'" in single_error_line(capfd, path)


def test_a_joint_that_moves_no_mass_is_refused(tmp_path):
    massless = '<link name="l2"/>'
    path = two_link(tmp_path, second_link=massless)
    with pytest.raises(PhysicallyInvalidModelError, match="joint 'j2' moves no mass"):
        robots.load(path, frame="tip")
    prismatic_massless = two_link(tmp_path, name="slide", second_link=link("l2", mass=0.0, inertia=(0,) * 6),
                                  second_joint=joint("j2", "l1", "l2", kind="prismatic"))
    with pytest.raises(PhysicallyInvalidModelError, match="joint 'j2' moves no mass"):
        robots.load(prismatic_massless, frame="tip")


def test_massless_frame_links_are_fine(tmp_path):
    """A zero-mass link that only carries a frame (fixed, leaf), with or without <inertial>."""
    path = write(
        tmp_path, "frames", link("l1"), joint("j1", "base", "l1"), link("l2"), joint("j2", "l1", "l2"),
        '<link name="flange"><inertial><mass value="0"/>'
        '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>',
        joint("flange_joint", "l2", "flange", kind="fixed"),
        '<link name="tip"/>', joint("tip_joint", "flange", "tip", kind="fixed"),
    )
    assert robots.load(path, frame="tip").n == 2


def test_triangle_inequality_breaks_give_a_warning(tmp_path):
    path = two_link(tmp_path, second_link=link("l2", inertia=(0.01, 0, 0, 0.01, 0, 0.05)))
    loaded = robots.load(path, frame="tip")
    assert len(loaded.warnings) == 1 and "link(s) l2 breaks the triangle inequality" in loaded.warnings[0]
    assert robots.load(two_link(tmp_path, name="fine"), frame="tip").warnings == ()


def test_joints_off_the_task_chain_are_locked(tmp_path):
    """A second branch (a camera mount with two joints) does not move the tip: locked."""
    path = write(
        tmp_path, "branch", link("l1"), joint("j1", "base", "l1"), link("l2"), joint("j2", "l1", "l2"),
        '<link name="tip"/>', joint("tip_joint", "l2", "tip", kind="fixed"),
        link("pan"), joint("camera_pan", "l1", "pan"), link("tilt"),
        joint("camera_tilt", "pan", "tilt", axis="0 1 0"),
    )
    loaded = robots.load(path, frame="tip")
    assert loaded.n == 2 and loaded.auto_locked_joints == ("camera_pan", "camera_tilt")
    assert loaded.notice.startswith("locked 2 joints off the task chain: camera_pan, camera_tilt")
    assert robots.load(path, frame="tip", keep_joints=["camera_pan"]).n == 3
    assert robots.load(path, frame="tip", keep_joints="all").n == 4
    # the frame decides the chain: the camera's own frame keeps the camera joints, locks j2
    camera = robots.load(path, frame="tilt")
    assert camera.auto_locked_joints == ("j2",)
    with pytest.raises(RobotLoadError, match="no joint\\(s\\) camera_zoom to keep.*camera_pan"):
        robots.load(path, frame="tip", keep_joints="camera_zoom")
    # the locked model is the full one at neutral for the locked joints
    full = pin.buildModelFromUrdf(path)
    q_full = pin.neutral(full)
    q_full[:2] = [0.3, -0.4]
    data_full, data = full.createData(), loaded.model.createData()
    np.testing.assert_allclose(
        pin.computeGeneralizedGravity(loaded.model, data, np.array([0.3, -0.4])),
        pin.computeGeneralizedGravity(full, data_full, q_full)[:2], atol=1e-12)


def test_mimic_joint_on_the_task_chain_is_refused(tmp_path, capfd):
    path = two_link(tmp_path, second_joint=joint("j2", "l1", "l2", extra='<mimic joint="j1" multiplier="2"/>'))
    with pytest.raises(RobotLoadError, match="joint 'j2' mimics 'j1' and is on the task chain"):
        robots.load(path, frame="tip")
    assert "mimic" in single_error_line(capfd, path)


@pytest.mark.parametrize("kind", ["planar", "floating"])
def test_planar_and_floating_joints_on_the_chain_are_refused(tmp_path, capfd, kind):
    path = two_link(tmp_path, name=kind, second_joint=joint("j2", "l1", "l2", kind=kind))
    with pytest.raises(RobotLoadError, match=f"joint 'j2' is a {kind} joint"):
        robots.load(path, frame="tip")
    assert f"joint 'j2' is a {kind} joint" in single_error_line(capfd, path)


def test_a_floating_joint_off_the_chain_is_locked(tmp_path):
    path = write(tmp_path, "loose", link("l1"), joint("j1", "base", "l1"), '<link name="tip"/>',
                 joint("tip_joint", "l1", "tip", kind="fixed"), link("box"),
                 joint("box_joint", "base", "box", kind="floating"))
    loaded = robots.load(path, frame="tip")
    assert loaded.n == 1 and loaded.auto_locked_joints == ("box_joint",)


def test_continuous_joints_load_through_robots_load(tmp_path):
    path = two_link(tmp_path, second_joint=joint("j2", "l1", "l2", kind="continuous"))
    loaded = robots.load(path, frame="tip")
    assert (loaded.n, loaded.nq) == (2, 3)
    assert loaded.coordinates.kinds == ("revolute", "continuous")


def test_floating_space_robot_keeps_its_planar_root():
    from adaptive_tracking.space_robot import floating_robot_models

    model, _ = floating_robot_models()
    assert model.joints[1].shortname() == "JointModelPlanar" and (model.nq, model.nv) == (6, 5)
