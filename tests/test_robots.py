"""Robot registry and loading: every registered robot loads with its task frame, and every
kind of bad input gives a specific, one-line error that names the problem."""

from __future__ import annotations

import numpy as np
import pytest

from adaptive_tracking.model import robots
from adaptive_tracking.exceptions import FrameNotFoundError, RobotLoadError, TaskSpecError

EXPECTED_JOINTS = {"space_robot_2link": 3, "panda": 7, "ur5": 6, "xarm7": 7, "z1": 6}


@pytest.mark.parametrize("name", sorted(robots.registered_robots()))
def test_registered_robot_loads_with_its_task_frame(name):
    loaded = robots.load(name)
    assert loaded.n == EXPECTED_JOINTS[name]
    assert loaded.model.frames[loaded.frame_id].name == loaded.spec.task_frame
    assert loaded.m == len(loaded.spec.task_axes)
    np.testing.assert_array_equal(loaded.model.gravity.linear, loaded.spec.gravity)
    assert loaded.spec.urdf_path.is_file()


def test_space_robot_is_planar_without_gravity():
    loaded = robots.load("space_robot_2link")
    assert loaded.spec.task_axes == "xy"
    assert not np.any(loaded.model.gravity.linear)
    assert loaded.spec.display_urdf_path is not None and loaded.spec.display_urdf_path.is_file()


def test_example_robot_data_found_through_package_metadata():
    share = robots.example_robot_data_share()
    assert share.name == "share"
    assert (share / "example-robot-data" / "robots" / "panda_description").is_dir()


def test_panda_fingers_are_locked():
    model = robots.load("panda").model
    assert not any("finger" in name for name in model.names)


def test_overrides_of_frame_axes_and_gravity():
    loaded = robots.load("ur5", frame="wrist_3_link", task="xz", gravity="0,0,-1.62")
    assert loaded.model.frames[loaded.frame_id].name == "wrist_3_link"
    np.testing.assert_array_equal(loaded.task_rows, [0, 2])
    np.testing.assert_allclose(loaded.model.gravity.linear, [0, 0, -1.62])


def test_urdf_by_path_needs_and_uses_frame(tmp_path):
    path = robots.resolve_robot("ur5").urdf_path
    with pytest.raises(FrameNotFoundError, match="needs --frame"):
        robots.resolve_robot(str(path))
    loaded = robots.load(str(path), frame="tool0")
    assert loaded.n == 6


def test_unknown_robot_lists_registered_names():
    with pytest.raises(RobotLoadError, match="registered robots are .*panda.*ur5"):
        robots.resolve_robot("pandaa")


def test_missing_file_is_named(tmp_path):
    missing = tmp_path / "nothing.urdf"
    with pytest.raises(RobotLoadError, match="not found: .*nothing.urdf"):
        robots.load(str(missing), frame="tool0")


def test_malformed_urdf_is_named(tmp_path):
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'></robot")
    with pytest.raises(RobotLoadError, match="broken.urdf: not a valid URDF"):
        robots.load(str(broken), frame="a")


def test_unknown_frame_lists_frames():
    with pytest.raises(FrameNotFoundError, match="no frame 'flange'.*tool0"):
        robots.load("ur5", frame="flange")


def test_shared_frame_name_prefers_the_body():
    import pinocchio as pin

    loaded = robots.load("z1")
    assert loaded.model.frames[loaded.frame_id].type == pin.FrameType.BODY


@pytest.mark.parametrize("axes", ["", "xq", "xx", "w"])
def test_bad_task_axes(axes):
    with pytest.raises(TaskSpecError, match="bad task axes"):
        robots.load("ur5", task=axes)


@pytest.mark.parametrize("gravity", ["0,0", "a,b,c", "0,0,inf"])
def test_bad_gravity(gravity):
    with pytest.raises(TaskSpecError, match="bad gravity"):
        robots.load("ur5", gravity=gravity)


def test_samples_stay_within_limits_and_are_finite_for_infinite_limits():
    model = robots.load("ur5").model
    samples = robots.sample_configurations(model, 200, seed=3, margin=0.1)
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    finite = np.isfinite(lower) & np.isfinite(upper) & (upper - lower < 1e6)
    assert np.all(np.isfinite(samples))
    span = np.where(finite, upper - lower, 2 * np.pi)
    low = np.where(finite, lower, -np.pi) + 0.1 * span
    assert np.all(samples >= low - 1e-12)
    assert np.all(samples <= low + 0.8 * span + 1e-12)
    # Deterministic for a seed.
    np.testing.assert_array_equal(samples, robots.sample_configurations(model, 200, seed=3, margin=0.1))


def test_urdf_with_unparsable_inertial_is_refused_not_loaded_massless(tmp_path):
    # urdfdom only warns and builds the link with zero inertia: that robot must not be used.
    path = tmp_path / "bad_inertial.urdf"
    path.write_text(
        "<robot name='r'><link name='a'/><link name='b'><inertial><mass value='abc'/>"
        "<inertia ixx='1' iyy='1' izz='1' ixy='0' ixz='0' iyz='0'/></inertial></link>"
        "<joint name='j' type='revolute'><parent link='a'/><child link='b'/><axis xyz='0 0 1'/>"
        "<limit lower='-1' upper='1' effort='1' velocity='1'/></joint></robot>"
    )
    with pytest.raises(RobotLoadError, match="bad_inertial.urdf: not a valid URDF .*mass"):
        robots.load(str(path), frame="b")


def test_cli_survives_a_closed_pipe():
    import subprocess
    import sys

    process = subprocess.run(
        f"{sys.executable} -m adaptive_tracking check-model ur5 --states 2 | head -1",
        shell=True, capture_output=True, text=True, timeout=120,
    )
    assert "Traceback" not in process.stderr
    assert process.stdout.startswith("check-model ur5")


@pytest.mark.parametrize("value, expected", [
    (None, ()), ("", ()), ("all", "all"), ("ALL", "all"), ("a, b,a", ("a", "b")),
    (["x", " y "], ("x", "y")), (("all",), "all"),
])
def test_parse_keep_joints(value, expected):
    assert robots.parse_keep_joints(value) == expected


def test_keep_joints_on_a_registered_robot_overrides_its_explicit_lock():
    kept = robots.load("z1", keep_joints="jointGripper")
    assert kept.n == 7 and kept.locked_joints == ()
    import dataclasses

    spec = dataclasses.replace(robots.resolve_robot("z1"), keep_joints="jointGripper")  # a plain string
    assert robots.load_robot(spec).n == 7
