"""Any URDF arm end to end from the command line, with the defaults (no --size, no --plane):
the 5-DOF fixture (continuous elbow, prismatic forearm, rotated wrist frame, mimic fingers off
the chain) runs, tracks and replays (keyframes = forward kinematics of the logged angles, a
continuous joint crossing +-pi drawn the short way); pybullet_data's KUKA iiwa, xArm6 and
Franka panda (fingers locked, replay drawn with the same joints) run; --rest-posture,
--keep-joints, --gravity and --waypoints work or refuse in one line.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from adaptive_tracking.simulation.plant import PinocchioPlant
from adaptive_tracking.model import robots
from adaptive_tracking.cli import main
from adaptive_tracking.model.joint_coordinates import JointCoordinates
from adaptive_tracking.viz.replay import ReplayRun, read_replay, write_replay

FIXTURE = Path(__file__).parent / "fixtures" / "arm5_continuous_prismatic.urdf"


def _run(argv, capsys):
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _pybullet(relative: str) -> Path:
    data = pytest.importorskip("pybullet_data", reason="pybullet is not installed")
    return Path(data.getDataPath()) / relative


def _clips(path):
    _, commands = read_replay(path)
    (animation,) = [c for c in commands if c["type"] == "set_animation"]
    return {a["path"].rsplit("/", 1)[1]: a["clip"] for a in animation["animations"]}


def _positions(clip):
    (track,) = [t for t in clip["tracks"] if t["name"] == ".position"]
    return np.asarray(track["values"], dtype=float).reshape(len(track["times"]), 3)


def test_fixture_arm_runs_with_defaults_tracks_and_replays(tmp_path, capsys):
    out = tmp_path / "arm5"
    code, stdout, stderr = _run(["run", str(FIXTURE), "--frame", "tool", "--payload", "1",
                                 "--tool-offset", "0,0,0.1", "--param-error", "0.3",
                                 "--duration", "2", "--no-figures", "--out", str(out)], capsys)
    assert code == 0, stderr
    assert ("locked 2 joints off the task chain: finger_left_joint, finger_right_joint "
            "(use --keep-joints to control them)") in stdout
    assert "warning" not in stderr
    entry = json.loads((out / "metrics.json").read_text())["abttc"]
    assert entry["diverged"] is False and entry["within_effort_limits"] is True
    assert entry["max_error_tail"] < 5e-3  # measured 0.95 mm over 1-2 s
    meta = entry["meta"]
    assert meta["joint_names"] == ["shoulder_yaw", "shoulder_pitch", "elbow",
                                   "forearm_extension", "wrist_roll"]
    assert len(meta["q_rest"]) == 5 and len(meta["q0"]) == 5  # readable angles, not cos/sin
    with np.load(out / "log_abttc.npz") as log:
        t, q = log["t"], log["q"]
    assert q.shape[1] == 5
    # the replay (true robot: same joints) draws forward kinematics of the logged angles
    model = robots.load(str(FIXTURE), frame="tool").model
    data = model.createData()
    coordinates = JointCoordinates(model)
    clips = _clips(out / "replay.html")
    assert "elbow" in clips and "finger_left_joint" not in clips
    for frame in (0, 30, 60):  # 30 fps: t = 0, 1, 2 s, which the 10 ms log holds exactly
        row = int(np.argmin(np.abs(t - frame / 30)))
        pin.forwardKinematics(model, data, coordinates.configuration(q[row]))
        for joint in ("shoulder_pitch", "elbow", "forearm_extension", "wrist_roll"):
            expected = data.oMi[model.getJointId(joint)].translation
            np.testing.assert_allclose(_positions(clips[joint])[frame], expected, atol=2e-5)


def test_a_continuous_joint_crossing_pi_is_replayed_the_short_way(tmp_path):
    """Logged angles wrap from +pi to -pi; the replay interpolates between its samples on the
    circle (through pi), never back through 0."""
    spec = robots.resolve_robot(str(FIXTURE), frame="tool")
    model = robots.load(str(FIXTURE), frame="tool").model
    t = np.array([0.0, 1.0])
    q = np.array([[0.0, 0.5, 3.0, 0.05, 0.0], [0.0, 0.5, -3.0, 0.05, 0.0]])  # 0.28 rad apart
    x = np.zeros((2, 3))
    path = write_replay(tmp_path / "seam.html", [ReplayRun("seam", spec, t, q, x, x)], fps=10)
    wrist = _positions(_clips(path)["wrist_roll"])
    data = model.createData()
    halfway = np.array([0.0, 0.5, np.pi, 0.05, 0.0])
    pin.forwardKinematics(model, data, JointCoordinates(model).configuration(halfway))
    np.testing.assert_allclose(wrist[5], data.oMi[model.getJointId("wrist_roll")].translation,
                               atol=1e-5)


@pytest.mark.parametrize("relative, frame, joints", [
    ("kuka_iiwa/model.urdf", "lbr_iiwa_link_7", 7),
    ("xarm/xarm6_robot.urdf", "link6", 6),
    ("franka_panda/panda.urdf", "panda_grasptarget", 7),
])
def test_pybullet_arms_run_with_defaults(tmp_path, capsys, relative, frame, joints):
    out = tmp_path / "arm"
    replay = relative.startswith("franka")  # its fingers are locked: the replay must lock them too
    code, stdout, stderr = _run(["run", str(_pybullet(relative)), "--frame", frame,
                                 "--payload", "1", "--tool-offset", "0,0,0.1", "--param-error",
                                 "0.3", "--duration", "2", "--no-figures", "--out", str(out)]
                                + ([] if replay else ["--no-replay"]), capsys)
    assert code == 0, stderr
    entry = json.loads((out / "metrics.json").read_text())["abttc"]
    assert entry["diverged"] is False and entry["within_effort_limits"] is True
    # 2 s is mid-transient at 30 % parameter error (measured 1-2 s maxima: iiwa and panda below
    # 2 mm, xArm6 9.9 mm); the 20 s figures are in the README
    assert entry["max_error_tail"] < 1.5e-2
    assert len(entry["meta"]["q_rest"]) == joints
    if replay:
        assert "replay" not in stderr  # no "replay ... not written" warning
        clips = _clips(out / "replay.html")
        assert {f"panda_joint{i}" for i in range(1, 8)} <= set(clips)
        assert "locked 2 joints off the task chain: panda_finger_joint1, panda_finger_joint2" in stdout


def test_rest_posture_gravity_and_waypoints_from_the_command_line(tmp_path, capsys):
    rest = "0.2,0.5,-1.0,0.05,0.1"
    points = "t,x,y,z,qw,qx,qy,qz\n"
    from adaptive_tracking import scenario

    loaded = robots.load(str(FIXTURE), frame="tool")
    true = scenario.build_true_plant(loaded)
    kinematics = scenario.TaskKinematics(PinocchioPlant.from_truth(true))
    x = kinematics.position(kinematics.configuration([0.2, 0.5, -1.0, 0.05, 0.1]))
    waypoints = [(1.0, x), (2.0, x + [0.04, 0, 0]), (3.0, x + [0.04, 0.04, 0]), (3.5, x)]
    for t, p in waypoints:
        points += f"{t},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},1,0,0,0\n"
    csv = tmp_path / "path.csv"
    csv.write_text(points)
    out = tmp_path / "wp"
    code, stdout, stderr = _run(["run", str(FIXTURE), "--frame", "tool", "--trajectory",
                                 "waypoints", "--waypoints", str(csv), "--rest-posture", rest,
                                 "--gravity", "0,0,-3.71", "--duration", "4", "--no-replay",
                                 "--no-figures", "--out", str(out)], capsys)
    assert code == 0, stderr
    assert "orientation columns qw,qx,qy,qz ignored" in stdout
    entry = json.loads((out / "metrics.json").read_text())["abttc"]
    np.testing.assert_allclose(entry["meta"]["q_rest"], [0.2, 0.5, -1.0, 0.05, 0.1], atol=1e-12)
    assert entry["meta"]["scenario"]["gravity"] == [0.0, 0.0, -3.71]
    with np.load(out / "log_abttc.npz") as log:
        t, x_d, x_log = log["t"], log["x_d"], log["x"]
    for time, point in waypoints:
        row = int(np.argmin(np.abs(t - time)))
        np.testing.assert_allclose(x_d[row], np.round(point, 6), atol=1e-9)
    assert np.abs(x_log - x_d)[t >= 2.0].max() < 2e-3


@pytest.mark.parametrize("argv, message", [
    (["--rest-posture", "0.1,0.2"], "rest posture has 2 values, the robot has 5 joints"),
    (["--rest-posture", "0,0,0,0.5,0"], "joint 'forearm_extension' is 0.5 m, outside its limits"),
    (["--keep-joints", "nosuch"], "nosuch"),
    (["--trajectory", "waypoints"], "--trajectory waypoints needs --waypoints FILE.csv"),
    (["--trajectory", "waypoints", "--waypoints", "/nonexistent/p.csv"],
     "waypoint file /nonexistent/p.csv not found"),
    (["--gravity", "0,0"], "--gravity '0,0': expected 3 numbers"),
    (["--size", "2"], "the largest that fits is"),
])
def test_bad_any_arm_inputs_give_one_line(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) if argv[0] == "--gravity" else _no_exit():
        code, _, stderr = _run(["run", str(FIXTURE), "--frame", "tool", "--duration", "1",
                                "--out", str(tmp_path / "bad"), *argv], capsys)
        assert code == 2
        lines = [line for line in stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and message in lines[0], stderr
        assert "0.0 mm" not in stderr
        assert not (tmp_path / "bad" / "metrics.json").exists()
    if argv[0] == "--gravity":
        assert message in capsys.readouterr().err


class _no_exit:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_the_drawn_model_takes_logged_angles_and_live_configurations():
    """The display model locks what the loaded robot locks (the fingers here), converts logged
    angles (n) to its configurations (nq), and passes a live observer's configurations through."""
    from adaptive_tracking.viz import scene

    spec = robots.resolve_robot(str(FIXTURE), frame="tool")
    drawn = scene.display_robot(spec)
    assert (drawn.model.nq, drawn.model.nv) == (6, 5)
    assert not drawn.model.existJointName("finger_left_joint")
    angles = np.array([[0.1, 0.2, 2.5, 0.05, -0.3], [0.1, 0.2, -2.9, 0.1, 0.3]])
    configurations = drawn.configurations(angles)
    np.testing.assert_allclose(configurations, JointCoordinates(drawn.model).configuration(angles))
    np.testing.assert_array_equal(drawn.configurations(configurations), configurations)
    with pytest.raises(ValueError, match="q has 7 columns, the drawn robot has 5 joints"):
        drawn.configurations(np.zeros((1, 7)))
