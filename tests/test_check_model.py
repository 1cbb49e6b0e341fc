"""`adaptive-tracking check-model`: parameter counts and residuals on registered robots and URDF
paths, the human-readable table, and one-line errors with a non-zero exit on bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from random_chains import TOOL_FRAME, write_random_chain

from adaptive_tracking import cli
from adaptive_tracking.model import robots

REQUIRED_KEYS = {
    "dynamic_full_parameters",
    "dynamic_base_parameters",
    "kinematic_full_parameters",
    "kinematic_base_parameters",
    "regressor_residual",
    "kinematic_residual",
    "jacobian_residual",
}


def run_json(capfd, *argv) -> dict:
    code = cli.main(["check-model", *argv, "--json", "--states", "10"])
    out, err = capfd.readouterr()
    assert code == 0, err
    report = json.loads(out)
    assert REQUIRED_KEYS <= set(report)
    for key in ("regressor_residual", "kinematic_residual", "jacobian_residual"):
        assert report[key] < 1e-9, (key, report[key])
    return report


@pytest.mark.parametrize(
    "name, dynamic_base, kinematic_full, kinematic_base",
    [("panda", 43, 7, 6), ("ur5", 36, 8, 5), ("space_robot_2link", 7, 3, 3)],
)
def test_registered_robot_counts_and_residuals(capfd, name, dynamic_base, kinematic_full, kinematic_base):
    report = run_json(capfd, name)
    assert report["dynamic_base_parameters"] == dynamic_base
    assert report["dynamic_full_parameters"] == 10 * robots.load(name).n
    assert report["kinematic_full_parameters"] == kinematic_full
    assert report["kinematic_base_parameters"] == kinematic_base
    assert report["passed"] is True


def test_full_kinematics_and_gravity_override(capfd):
    structured = run_json(capfd, "space_robot_2link")
    full = run_json(capfd, "space_robot_2link", "--kinematics", "full", "--gravity", "0,-9.81,0")
    assert full["kinematic_full_parameters"] == 12  # 3 placements + offset, 3 components each
    assert full["kinematic_base_parameters"] > structured["kinematic_base_parameters"]
    assert full["dynamic_base_parameters"] > structured["dynamic_base_parameters"]
    assert full["gravity"] == [0.0, -9.81, 0.0]


def test_urdf_path_with_frame_and_task(capfd, tmp_path):
    path = write_random_chain(tmp_path, seed=4, joints=5)
    report = run_json(capfd, str(path), "--frame", TOOL_FRAME, "--task", "xz")
    assert report["task_axes"] == "xz" and report["frame"] == TOOL_FRAME
    assert report["kinematic_base_parameters"] >= 1


def test_example_robot_urdf_by_path(capfd):
    path = robots.resolve_robot("ur5").urdf_path
    report = run_json(capfd, str(path), "--frame", "tool0")
    assert report["dynamic_base_parameters"] == 36


def test_human_readable_table(capfd):
    assert cli.main(["check-model", "space_robot_2link", "--states", "5"]) == 0
    out, _ = capfd.readouterr()
    assert "dynamic (inertial)" in out and "PASS" in out
    assert "joint1.placement_x" in out and "end_effector.offset_x" in out


def bad_input(capfd, *argv) -> str:
    code = cli.main(["check-model", *argv])
    out, err = capfd.readouterr()
    assert code == 2
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("adaptive-tracking check-model: error: ")
    return lines[0]


def test_missing_file(capfd, tmp_path):
    assert "URDF file not found" in bad_input(capfd, str(tmp_path / "nothere.urdf"), "--frame", "tool")


def test_malformed_urdf(capfd, tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text('<robot name="r"><link name="a"/><joint name="j" type="revolute">')
    line = bad_input(capfd, str(path), "--frame", "a")
    assert "broken.urdf" in line and "not a valid URDF" in line


def test_unknown_frame_lists_the_frames(capfd):
    line = bad_input(capfd, "panda", "--frame", "no_such_frame")
    assert "no_such_frame" in line and "panda_hand_tcp" in line and "panda_link3" in line


@pytest.mark.parametrize("axes", ["xq", "xx", ""])
def test_bad_task_axes(capfd, axes):
    assert "bad task axes" in bad_input(capfd, "panda", "--task", axes)


def test_bad_gravity_and_unknown_robot(capfd):
    assert "bad gravity" in bad_input(capfd, "ur5", "--gravity", "0,0")
    assert "registered robots are" in bad_input(capfd, "no_such_robot")
    assert "--states" in bad_input(capfd, "ur5", "--states", "0")


def test_command_line_exit_codes_and_single_line_error(tmp_path):
    """Through the installed console entry point: the URDF parser's own stderr is held back."""
    path = tmp_path / "broken.urdf"
    path.write_text("<robot><link")
    completed = subprocess.run(
        [sys.executable, "-m", "adaptive_tracking", "check-model", str(path), "--frame", "a"],
        capture_output=True, text=True, timeout=120,
    )
    assert completed.returncode == 2
    assert completed.stderr.strip().count("\n") == 0, completed.stderr
    assert "not a valid URDF" in completed.stderr and "Traceback" not in completed.stderr


def test_report_lists_locked_joints_and_configuration_size(capfd):
    report = run_json(capfd, "panda")
    assert report["nq"] == report["joints"] == 7
    assert report["locked_joints"] == ["panda_finger_joint1", "panda_finger_joint2"]
    assert report["auto_locked_joints"] == [] and report["notice"] == "" and report["warnings"] == []
    assert report["joint_kinds"] == ["revolute"] * 7


def test_keep_joints_names_must_exist(capfd):
    line = bad_input(capfd, "ur5", "--keep-joints", "no_such_joint")
    assert "no joint(s) no_such_joint to keep" in line and "shoulder_pan_joint" in line
