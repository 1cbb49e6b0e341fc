"""Replay content: self-contained HTML (no external scripts), one animated clip per moving body
with the run's duration, keyframes equal to Pinocchio's forward kinematics, desired and traced
paths, side-by-side runs, the floating space robot obeying zero momentum, light files."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from adaptive_tracking import space_robot
from adaptive_tracking.model import robots
from adaptive_tracking.viz import scene
from adaptive_tracking.viz.replay import (ReplayRun, read_replay, replay_summary, side_by_side,
                                          write_replay)
from viz_fixtures import joint_motion, synthetic_run

FPS = 30


@pytest.fixture(scope="module")
def panda_replay(tmp_path_factory):
    run = synthetic_run("panda", "ABTTC on panda", duration=3.0)
    path = write_replay(tmp_path_factory.mktemp("panda") / "replay.html", [run], fps=FPS)
    return run, path


@pytest.fixture(scope="module")
def space_replay(tmp_path_factory):
    runs = side_by_side([
        synthetic_run("space_robot_2link", "ABTTC", duration=4.0, amplitude=0.5),
        synthetic_run("space_robot_2link", "AJAC", duration=4.0, amplitude=0.4, frequency=0.3),
    ])
    path = write_replay(tmp_path_factory.mktemp("space") / "replay.html", runs, fps=FPS)
    return runs, path


def _animations(path):
    _, commands = read_replay(path)
    (animation,) = [c for c in commands if c["type"] == "set_animation"]
    return {a["path"]: a["clip"] for a in animation["animations"]}


def _track(clip, name):
    (track,) = [t for t in clip["tracks"] if t["name"] == name]
    return np.asarray(track["values"], dtype=float).reshape(len(track["times"]), -1)


def test_panda_replay_has_one_clip_per_moving_body_and_the_run_duration(panda_replay):
    run, path = panda_replay
    summary = replay_summary(path)
    robot_clips = [p for p in summary["clips"] if "/robot/" in p]
    # Panda: links 1..7 each carry a mesh (hand and locked fingers ride on joint 7); link0 is fixed.
    assert sorted(p.rsplit("/", 1)[1] for p in robot_clips) == [f"panda_joint{i}" for i in range(1, 8)]
    assert [p for p in summary["clips"] if "/robot/" not in p] == ["/meshcat/replay/ABTTC_on_panda/target"]
    for clip in summary["clips"].values():
        assert clip["tracks"] == [".position", ".quaternion"]
        assert clip["keyframes"] == 3 * FPS + 1
    assert summary["fps"] == FPS
    assert summary["duration"] == pytest.approx(3.0, abs=1e-6)
    assert summary["meta"]["runs"][0]["label"] == "ABTTC on panda"


def test_panda_keyframes_are_forward_kinematics_of_the_run(panda_replay):
    run, path = panda_replay
    clips = _animations(path)
    loaded = robots.load("panda")
    data = loaded.model.createData()
    frames = np.array([0, 17, 45, 90])
    q = joint_motion("panda", frames / FPS)  # the motion at the keyframe times, analytically
    for joint in range(1, 8):
        clip = clips[f"/meshcat/replay/ABTTC_on_panda/robot/panda_joint{joint}"]
        positions, quats = _track(clip, ".position"), _track(clip, ".quaternion")
        for k, frame in enumerate(frames):
            pin.forwardKinematics(loaded.model, data, q[k])
            expected = data.oMi[joint]
            assert np.allclose(positions[frame], expected.translation, atol=2e-6)
            x, y, z, w = quats[frame]
            rotation = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
            assert np.allclose(rotation, expected.rotation, atol=2e-6)


def test_paths_and_first_frame_are_drawn(panda_replay):
    run, path = panda_replay
    _, commands = read_replay(path)
    objects = {c["path"]: c["object"] for c in commands if c["type"] == "set_object"}
    traced = objects["/meshcat/replay/ABTTC_on_panda/traced_path"]
    desired = objects["/meshcat/replay/ABTTC_on_panda/desired_path"]
    for line, reference in ((traced, run.x), (desired, run.x_d)):
        assert line["object"]["type"] == "Line"
        (geometry,) = line["geometries"]
        points = np.asarray(geometry["data"]["attributes"]["position"]["array"]).reshape(-1, 3)
        assert 100 < len(points) <= 2000
        assert np.allclose(points[0], reference[0], atol=1e-6)
        assert np.allclose(points[-1], reference[-1], atol=1e-6)
    # The static transforms show frame 0 before the animation starts (tracks carry no scale).
    transforms = {c["path"]: np.asarray(c["matrix"]).reshape(4, 4).T
                  for c in commands if c["type"] == "set_transform"}
    loaded = robots.load("panda")
    data = loaded.model.createData()
    pin.forwardKinematics(loaded.model, data, run.q[0])
    assert np.allclose(transforms["/meshcat/replay/ABTTC_on_panda/robot/panda_joint4"],
                       data.oMi[4].homogeneous, atol=1e-6)
    # Visual meshes only: every robot object is a triangle mesh or a primitive, no collision.
    robot_objects = [o for p, o in objects.items() if "/robot/" in p]
    assert len(robot_objects) == 11  # panda's 11 visual geometries (link0..7, hand, 2 fingers)


def test_replay_is_self_contained_and_light(panda_replay, space_replay):
    _, panda_path = panda_replay
    _, space_path = space_replay
    for path in (panda_path, space_path):
        summary = replay_summary(path)
        text = path.read_text()
        assert summary["external_references"] == []
        assert summary["urls"] == []
        assert "<script src" not in text.lower()
        assert "DecompressionStream" in text and 'id="meshcat-viewer"' in text
    assert replay_summary(panda_path)["size_bytes"] < 2.5e6  # 1 panda (raw DAE meshes: 11 MB)
    assert replay_summary(space_path)["size_bytes"] < 0.8e6  # 2 floating space robots


def test_space_robot_is_drawn_floating_with_zero_momentum(space_replay):
    runs, path = space_replay
    clips = _animations(path)
    table = space_robot.TABLE1
    for run, name in zip(runs, ("ABTTC", "AJAC")):
        prefix = f"/meshcat/replay/{name}/robot/"
        base, link1, link2 = (clips[prefix + j] for j in ("root_joint", "joint1", "joint2"))
        assert set(p for p in clips if p.startswith(prefix)) == {prefix + j for j in
                                                               ("root_joint", "joint1", "joint2")}

        def frame(clip):
            p, qx = _track(clip, ".position"), _track(clip, ".quaternion")
            yaw = 2 * np.arctan2(qx[:, 2], qx[:, 3])  # planar: rotation about z only
            return p, yaw

        (p0, yaw0), (p1, yaw1), (p2, yaw2) = frame(base), frame(link1), frame(link2)
        assert np.allclose(p0[:, 2], 0) and np.allclose(p1[:, 2], 0)
        # Centres of mass from Table 1 (link CoMs at a1, a2 along their x axes): the system's
        # centre of mass stays at the origin, as zero momentum from rest dictates.
        c1 = p1[:, :2] + table.a1 * np.column_stack([np.cos(yaw1), np.sin(yaw1)])
        c2 = p2[:, :2] + table.a2 * np.column_stack([np.cos(yaw2), np.sin(yaw2)])
        com = (table.m0 * p0[:, :2] + table.m1 * c1 + table.m2 * c2) / table.total_mass
        assert np.max(np.abs(com)) < 1e-5
        assert np.ptp(p0[:, 0]) + np.ptp(p0[:, 1]) > 0.01  # and the base does drift
        # The drawn end effector (b2 beyond link 2's CoM) is the equivalent arm's x.
        tip = c2 + table.b2 * np.column_stack([np.cos(yaw2), np.sin(yaw2)])
        frames = np.arange(len(tip))
        x_at_frames = np.column_stack([np.interp(frames / FPS, run.t, run.x[:, j]) for j in range(2)])
        assert np.max(np.abs(tip - x_at_frames)) < 1e-4
        # The drawn base attitude is q0, the equivalent arm's first joint.
        q0_at_frames = np.interp(frames / FPS, run.t, run.q[:, 0])
        assert np.max(np.abs(np.angle(np.exp(1j * (yaw0 - q0_at_frames))))) < 1e-4
    # Side by side: planar runs are seen from above and spread along x.
    offsets = [r["offset"] for r in replay_summary(path)["meta"]["runs"]]
    assert offsets[0][0] < 0 < offsets[1][0] and offsets[0][1:] == offsets[1][1:] == [0.0, 0.0]


def test_runs_of_different_length_share_one_looping_duration(tmp_path):
    long_run = synthetic_run("space_robot_2link", "long", duration=2.0)
    short_run = synthetic_run("space_robot_2link", "diverged", duration=2.0)
    short_run.q = short_run.q.copy()
    short_run.q[1200:] = np.nan  # diverged at 1.2 s: the log keeps the samples before
    path = write_replay(tmp_path / "r.html", side_by_side([long_run, short_run]), fps=20)
    summary = replay_summary(path)
    assert summary["duration"] == pytest.approx(2.0)
    assert {c["keyframes"] for c in summary["clips"].values()} == {41}
    meta_runs = {r["label"]: r for r in summary["meta"]["runs"]}
    assert meta_runs["diverged"]["duration"] == pytest.approx(1.199)
    clips = _animations(path)
    held = _track(clips["/meshcat/replay/diverged/robot/joint2"], ".position")
    assert np.allclose(held[24:], held[24])  # frames after 1.2 s hold the last pose
    assert not np.allclose(_track(clips["/meshcat/replay/long/robot/joint2"], ".position")[24:],
                           _track(clips["/meshcat/replay/long/robot/joint2"], ".position")[24])


def test_bad_runs_are_refused(tmp_path):
    run = synthetic_run("space_robot_2link", "r", duration=0.5)
    with pytest.raises(ValueError, match="x has"):
        write_replay(tmp_path / "a.html", [ReplayRun("r", run.robot, run.t, run.q, run.x[:-1], run.x_d)])
    with pytest.raises(ValueError, match="fps"):
        write_replay(tmp_path / "b.html", [run], fps=0)
    with pytest.raises(ValueError, match="at least one run"):
        write_replay(tmp_path / "c.html", [])


def test_mesh_simplification_keeps_the_shape_within_the_resolution():
    # A finely tessellated unit sphere (radius 0.05 m): clustering at 5 mm drops most
    # triangles, and every kept vertex stays within one cell diagonal of the surface.
    u, v = np.meshgrid(np.linspace(0, np.pi, 80), np.linspace(0, 2 * np.pi, 160), indexing="ij")
    points = 0.05 * np.column_stack([(np.sin(u) * np.cos(v)).ravel(), (np.sin(u) * np.sin(v)).ravel(),
                                     np.cos(u).ravel()])
    index = np.arange(u.size).reshape(u.shape)
    a, b, c, d = index[:-1, :-1], index[1:, :-1], index[1:, 1:], index[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    vertices, kept = scene.simplify_mesh(points, faces, 0.005)
    assert len(kept) < 0.25 * len(faces) and len(kept) > 100
    radius = np.linalg.norm(vertices, axis=1)
    assert np.max(np.abs(radius - 0.05)) < 0.005 * np.sqrt(3)
    assert kept.max() < len(vertices)
    whole_vertices, whole_faces = scene.simplify_mesh(points, faces, None)
    assert len(whole_faces) == len(faces)


def test_paper_command_end_to_end_writes_a_replay_that_serve_lists(tmp_path, capsys):
    """`paper --case 1 --view` (1 s): the live view starts on loopback and is gone afterwards;
    DIR/replay.html shows both controllers' floating robots for the whole run; `serve` lists it."""
    import re
    import urllib.request

    from adaptive_tracking.cli import main
    from adaptive_tracking.viz.server import start_server

    out = tmp_path / "paper" / "case1"
    assert main(["paper", "--case", "1", "--duration", "1", "--view", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    live_port = int(re.search(r"http://127\.0\.0\.1:(\d+)/static/", printed).group(1))
    with pytest.raises(OSError):
        urllib.request.urlopen(f"http://127.0.0.1:{live_port}/static/", timeout=2)
    summary = replay_summary(out / "replay.html")
    assert [r["label"] for r in summary["meta"]["runs"]] == ["ABTTC", "AJAC"]
    assert summary["duration"] == pytest.approx(1.0, abs=1.0 / FPS)
    for label in ("ABTTC", "AJAC"):
        bodies = sorted(p.rsplit("/", 1)[1] for p in summary["clips"]
                        if p.startswith(f"/meshcat/replay/{label}/robot/"))
        assert bodies == ["joint1", "joint2", "root_joint"]  # the floating base moves too
    server, thread = start_server(tmp_path / "paper", port=0)
    try:
        with urllib.request.urlopen(server.url, timeout=10) as response:
            page = response.read().decode()
        assert 'href="/case1/replay.html"' in page and "<td>abttc</td>" in page
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)


def test_meshes_decode_to_the_visual_geometry(panda_replay):
    """Quantized int16 meshes, scaled back by their node's static transform, match the URDF's
    visual mesh (as Pinocchio loaded it) to the clustering resolution."""
    _, path = panda_replay
    _, commands = read_replay(path)
    objects = {c["path"]: c["object"] for c in commands if c["type"] == "set_object"}
    transforms = {c["path"]: np.asarray(c["matrix"]).reshape(4, 4).T
                  for c in commands if c["type"] == "set_transform"}
    spec = robots.resolve_robot("panda")
    _, visual = pin.buildModelsFromUrdf(str(spec.urdf_path), package_dirs=[str(p) for p in spec.package_dirs],
                                        geometry_types=pin.GeometryType.VISUAL)
    raw = {g.name: g for g in visual.geometryObjects}
    node = "/meshcat/replay/ABTTC_on_panda/robot/panda_joint4/panda_link4_0"
    (geometry,) = objects[node]["geometries"]
    position = geometry["data"]["attributes"]["position"]
    assert position["type"] == "Int16Array"
    local = np.asarray(position["array"], dtype=float).reshape(-1, 3)
    placed = local @ transforms[node][:3, :3].T + transforms[node][:3, 3]
    original = raw["panda_link4_0"]
    expected = (np.asarray(original.geometry.vertices()) @ original.placement.rotation.T
                + original.placement.translation)
    assert np.allclose(placed.min(axis=0), expected.min(axis=0), atol=2.5e-3)
    assert np.allclose(placed.max(axis=0), expected.max(axis=0), atol=2.5e-3)
    index = np.asarray(geometry["data"]["index"]["array"])
    assert index.max() < len(local) and len(index) % 3 == 0
    assert len(index) // 3 < original.geometry.num_tris  # simplified, lighter


def test_urdf_without_meshes_is_drawn_as_a_stick_figure(tmp_path, capsys):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(
        '<robot name="arm"><link name="base"><visual><geometry><mesh filename="missing.stl"/>'
        '</geometry></visual></link>'
        '<joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>'
        '<origin xyz="0 0 0.3"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="5" velocity="2"/></joint>'
        '<link name="upper"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        '<joint name="tip_joint" type="fixed"><parent link="upper"/><child link="tip"/><origin xyz="0.4 0 0"/></joint>'
        '<link name="tip"/></robot>')
    spec = robots.resolve_robot(str(urdf), frame="tip")
    t = np.linspace(0.0, 1.0, 101)
    q = 0.5 * np.sin(2 * np.pi * t)[:, None]
    x = np.column_stack([0.4 * np.cos(q[:, 0]), np.zeros_like(t), 0.3 - 0.4 * np.sin(q[:, 0])])
    summary = replay_summary(write_replay(tmp_path / "r.html", [ReplayRun("stick", spec, t, q, x, x)]))
    assert "missing.stl" in capsys.readouterr().err
    assert sorted(summary["clips"]) == ["/meshcat/replay/stick/robot/shoulder", "/meshcat/replay/stick/target"]
    assert "/meshcat/replay/stick/robot/shoulder/rod_tip" in summary["objects"]
    clip = _animations(tmp_path / "r.html")["/meshcat/replay/stick/robot/shoulder"]
    assert np.allclose(_track(clip, ".position"), [0.0, 0.0, 0.3], atol=1e-6)


def test_stick_figure_parts_name_valid_parent_frames():
    """buildReducedModel re-maps each geometry's parent frame; an unset one (2**64 - 1) made it
    read past the frames and crash intermittently when a URDF without visuals had joints locked."""
    from pathlib import Path

    model = pin.buildModelFromUrdf(str(Path(__file__).parent / "fixtures"
                                       / "arm5_continuous_prismatic.urdf"))
    figure = scene.stick_figure(model)
    assert len(figure.geometryObjects) > 0
    for k in range(len(figure.geometryObjects)):
        part = figure.geometryObjects[k]
        assert part.parentFrame < model.nframes
        assert model.frames[part.parentFrame].parentJoint == part.parentJoint


def _quaternions_frame_by_frame(rotations):
    """The sign-continuity rule one frame at a time (what quaternions_xyzw does in one pass)."""
    import pinocchio as pin

    flat = rotations.reshape(-1, 3, 3)
    quats = np.array([pin.Quaternion(R).coeffs() for R in flat]).reshape(rotations.shape[:-2] + (4,))
    for k in range(1, len(quats)):
        flip = np.sum(quats[k] * quats[k - 1], axis=-1) < 0
        quats[k][flip] *= -1.0
    return quats


def test_quaternion_signs_follow_the_previous_frame_as_the_loop_does():
    import pinocchio as pin

    from adaptive_tracking.viz.scene import quaternions_xyzw

    rng = np.random.default_rng(1)
    for shape in [(400,), (150, 5)]:
        rotations = np.array([pin.exp3(v) for v in 2.0 * rng.standard_normal(
            (int(np.prod(shape)), 3))]).reshape(shape + (3, 3))
        assert np.array_equal(quaternions_xyzw(rotations), _quaternions_frame_by_frame(rotations))
    # exactly orthogonal neighbours (dot 0: never flipped) between flipped runs
    half_turn, quarter = np.diag([1.0, -1.0, -1.0]), pin.exp3(np.array([0.0, 0.0, 3.0]))
    rotations = np.array([np.eye(3), quarter, half_turn, quarter, np.eye(3), half_turn] * 4)
    assert np.array_equal(quaternions_xyzw(rotations), _quaternions_frame_by_frame(rotations))
