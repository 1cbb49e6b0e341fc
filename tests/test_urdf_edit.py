"""The true robot's URDF (adaptive_tracking.model.urdf_edit, written with lxml) as an independent
cross-check of the Pinocchio edit that builds the true plant (scenario.build_true_plant): loaded
back by robots.load_robot, it must give the same mass matrix, gravity, inverse dynamics, tool-tip
placement and Jacobian on random configurations (panda, ur5, z1 and a random chain; payload,
tool and perturbed lengths). Also: the file is valid for yourdfpy and Pinocchio, its meshes
resolve with and without package dirs, the null payload / null tool cases, refusals, and
`adaptive-tracking run` writing DIR/true_robot.urdf and drawing it in the replay (or warning and
drawing the nominal robot when the export fails)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from random_chains import TOOL_FRAME, write_random_chain

from adaptive_tracking import scenario
from adaptive_tracking.model import robots, urdf_edit
from adaptive_tracking.exceptions import ParameterError

TOLERANCE = 1e-10
CROSS_CHECK = {  # robot -> (payload kg, tool offset m in the task frame, length perturbation)
    "panda": (1.3, (0.03, -0.02, 0.1), 0.05),
    "ur5": (0.8, (0.0, 0.04, 0.12), 0.05),
    "z1": (0.6, (0.1, 0.0, 0.02), 0.05),  # task link named like its fixed joint (gripperStator)
    "chain": (0.7, (0.05, 0.02, -0.03), 0.1),
}


@pytest.fixture(scope="module")
def nominal(tmp_path_factory):
    """Each nominal robot loaded once (the random chain from a seeded URDF file)."""
    chain = write_random_chain(tmp_path_factory.mktemp("chain"), seed=11)
    built = {name: robots.load(name) for name in ("panda", "ur5", "z1")}
    built["chain"] = robots.load(str(chain), frame=TOOL_FRAME)
    return built


def _exported(loaded, tmp_path: Path, payload, tool, perturbation, seed=4):
    """(true plant by the Pinocchio edit, LoadedRobot of the exported URDF)."""
    plant = scenario.build_true_plant(loaded, payload, tool, perturbation, seed=seed)
    spec = urdf_edit.write_true_plant_urdf(loaded, plant, tmp_path / "true_robot.urdf")
    return plant, robots.load_robot(spec)


def _residuals(plant, exported, count: int = 6, seed: int = 2) -> dict[str, float]:
    """Largest absolute differences between the two models over random states."""
    a, b = plant.model, exported.model
    data_a, data_b = a.createData(), b.createData()
    rng = np.random.default_rng(seed)
    worst = dict.fromkeys(("crba", "gravity", "rnea", "tip", "jacobian"), 0.0)
    for q in robots.sample_configurations(a, count, seed=seed, margin=0.05):
        v, acc = rng.standard_normal(a.nv), rng.standard_normal(a.nv)
        M_a, M_b = pin.crba(a, data_a, q), pin.crba(b, data_b, q)
        worst["crba"] = max(worst["crba"], np.max(np.abs(np.triu(M_a) - np.triu(M_b))))
        g_a = pin.computeGeneralizedGravity(a, data_a, q)
        g_b = pin.computeGeneralizedGravity(b, data_b, q)
        worst["gravity"] = max(worst["gravity"], np.max(np.abs(g_a - g_b)))
        tau_a, tau_b = pin.rnea(a, data_a, q, v, acc), pin.rnea(b, data_b, q, v, acc)
        worst["rnea"] = max(worst["rnea"], np.max(np.abs(tau_a - tau_b)))
        pin.framesForwardKinematics(a, data_a, q)
        pin.framesForwardKinematics(b, data_b, q)
        tip_a = data_a.oMf[plant.frame_id].homogeneous
        tip_b = data_b.oMf[exported.frame_id].homogeneous
        worst["tip"] = max(worst["tip"], np.max(np.abs(tip_a - tip_b)))
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        J_a = pin.computeFrameJacobian(a, data_a, q, plant.frame_id, frame)
        J_b = pin.computeFrameJacobian(b, data_b, q, exported.frame_id, frame)
        worst["jacobian"] = max(worst["jacobian"], np.max(np.abs(J_a - J_b)))
    return {k: float(v) for k, v in worst.items()}


# --------------------------------------------------------------------------- cross-check


@pytest.mark.parametrize("name", list(CROSS_CHECK))
def test_exported_urdf_reproduces_the_pinocchio_true_plant(nominal, tmp_path, name):
    loaded = nominal[name]
    payload, tool, perturbation = CROSS_CHECK[name]
    plant, exported = _exported(loaded, tmp_path, payload, tool, perturbation)
    assert list(exported.model.names) == list(plant.model.names)
    assert exported.spec.task_frame == urdf_edit.TOOL_TIP_LINK
    assert exported.spec.locked_joints == loaded.spec.locked_joints
    for limit in ("effortLimit", "velocityLimit", "lowerPositionLimit", "upperPositionLimit"):
        np.testing.assert_array_equal(getattr(exported.model, limit), getattr(plant.model, limit))
    residuals = _residuals(plant, exported)
    assert max(residuals.values()) < TOLERANCE, residuals

    # The comparison has teeth: the truth is far from the nominal robot on every quantity.
    q = robots.sample_configurations(loaded.model, 1, seed=9, margin=0.05)[0]
    nominal_data, true_data = loaded.model.createData(), plant.model.createData()
    assert np.max(np.abs(pin.crba(loaded.model, nominal_data, q)
                         - pin.crba(plant.model, true_data, q))) > 1e-3
    pin.framesForwardKinematics(loaded.model, nominal_data, q)
    pin.framesForwardKinematics(plant.model, true_data, q)
    moved = (nominal_data.oMf[loaded.frame_id].translation
             - true_data.oMf[plant.frame_id].translation)
    assert np.linalg.norm(moved) > 0.01
    assert np.any(np.abs(plant.length_factors - 1.0) > 1e-3)


def test_payload_and_tool_without_length_perturbation(nominal, tmp_path):
    plant, exported = _exported(nominal["panda"], tmp_path, 2.0, (0.0, 0.0, 0.15), 0.0)
    assert max(_residuals(plant, exported).values()) < TOLERANCE


def test_null_payload_and_null_tool_give_the_nominal_robot(nominal, tmp_path):
    loaded = nominal["ur5"]
    plant, exported = _exported(loaded, tmp_path, 0.0, (0.0, 0.0, 0.0), 0.0)
    assert max(_residuals(plant, exported).values()) < TOLERANCE
    data, nominal_data = exported.model.createData(), loaded.model.createData()
    for q in robots.sample_configurations(loaded.model, 3, seed=1):
        np.testing.assert_allclose(pin.crba(exported.model, data, q),
                                   pin.crba(loaded.model, nominal_data, q), rtol=0, atol=1e-14)
        pin.framesForwardKinematics(exported.model, data, q)
        pin.framesForwardKinematics(loaded.model, nominal_data, q)
        np.testing.assert_allclose(data.oMf[exported.frame_id].homogeneous,
                                   nominal_data.oMf[loaded.frame_id].homogeneous, atol=1e-14)
    text = exported.spec.urdf_path.read_text()
    assert f'link name="{urdf_edit.PAYLOAD_LINK}"' not in text  # no payload: no payload body
    assert "<cylinder" not in text  # no tool: nothing to draw


# --------------------------------------------------------------------------- the file itself


def test_written_file_is_valid_for_yourdfpy_and_pinocchio_and_its_meshes_resolve(nominal, tmp_path):
    import yourdfpy

    loaded = nominal["panda"]
    plant, exported = _exported(loaded, tmp_path, 1.0, (0.0, 0.0, 0.1), 0.05)
    path = exported.spec.urdf_path
    urdf = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    assert urdf.validate(), urdf.errors
    assert urdf.base_link == "panda_link0"
    payload = urdf.link_map[urdf_edit.PAYLOAD_LINK].inertial
    expected = scenario.payload_inertia(1.0)
    assert payload.mass == 1.0
    np.testing.assert_array_equal(payload.inertia, expected.inertia)
    assert urdf.joint_map[urdf_edit.TOOL_TIP_LINK + "_joint"].parent == "panda_hand_tcp"
    # what yourdfpy would drop on writing was carried over
    assert urdf.joint_map["panda_finger_joint2"].mimic.joint == "panda_finger_joint1"
    assert urdf.joint_map["panda_joint1"].safety_controller is not None

    meshes = [v.geometry.mesh.filename for link in urdf.robot.links
              for v in link.visuals + link.collisions if v.geometry.mesh is not None]
    assert meshes and all(Path(m).is_absolute() and Path(m).is_file() for m in meshes)
    model = pin.buildModelFromUrdf(str(path))
    for package_dirs in ([str(p) for p in exported.spec.package_dirs], []):
        visual = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.VISUAL,
                                       package_dirs=package_dirs)
        kinds = {g.name: type(g.geometry).__name__ for g in visual.geometryObjects}
        assert sum(kind.startswith("BVH") for kind in kinds.values()) == 11  # panda's meshes
    shapes = {g.name: g.geometry for g in visual.geometryObjects}
    assert shapes["payload_0"].radius == scenario.PAYLOAD_RADIUS
    assert abs(2 * shapes["tool_tip_0"].halfLength - 0.1 * plant.length_factors[-1]) < 0.02


def test_bad_exports_are_refused_with_the_reason(nominal, tmp_path):
    loaded = nominal["chain"]
    with pytest.raises(ParameterError, match="length factors need"):
        urdf_edit.write_true_robot_urdf(loaded.spec, tmp_path / "a.urdf", 1.0, (0, 0, 0.1),
                                        length_factors=np.ones(2), nominal=loaded)
    with pytest.raises(ParameterError, match="payload mass"):
        urdf_edit.write_true_robot_urdf(loaded.spec, tmp_path / "b.urdf", -1.0, (0, 0, 0.1))
    taken = tmp_path / "taken.urdf"
    taken.write_text(Path(loaded.spec.urdf_path).read_text().replace(
        '<link name="link1"', '<link name="tool_tip"').replace('link="link1"', 'link="tool_tip"'))
    spec = robots.resolve_robot(str(taken), frame=TOOL_FRAME)
    with pytest.raises(ParameterError, match="already has a link or joint named 'tool_tip'"):
        urdf_edit.write_true_robot_urdf(spec, tmp_path / "c.urdf", 1.0, (0, 0, 0.1))
    model = pin.Model(loaded.model)
    op = model.addFrame(pin.Frame("probe", 1, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    custom = robots.LoadedRobot(spec=loaded.spec, model=model, frame_id=op,
                                task_rows=loaded.task_rows)
    with pytest.raises(ParameterError, match="'probe' is not a link or joint of the URDF"):
        urdf_edit.write_true_robot_urdf(loaded.spec, tmp_path / "d.urdf", 1.0, (0, 0, 0.1),
                                        nominal=custom)


# --------------------------------------------------------------------------- `run` wiring


def test_run_writes_the_true_robot_and_its_replay_draws_tool_and_payload(tmp_path, capsys):
    from adaptive_tracking.commands.run import execute
    from adaptive_tracking.viz import scene
    from adaptive_tracking.viz.replay import replay_summary

    config = scenario.ScenarioConfig(robot="ur5", payload=0.5, tool_offset=(0.0, 0.0, 0.08),
                                     duration=0.6)
    out = tmp_path / "ur5"
    execute(config, out, figures=False, echo=lambda *_: None)
    assert "warning" not in capsys.readouterr().err
    urdf = out / urdf_edit.TRUE_ROBOT_FILENAME
    meta = json.loads((out / "metrics.json").read_text())["abttc"]["meta"]
    assert meta["true_robot_urdf"] == str(urdf.resolve())
    objects = replay_summary(out / "replay.html")["objects"]
    assert any(path.endswith("/tool_tip_0") for path in objects)
    assert any(path.endswith("/payload_0") for path in objects)

    # The drawn tool tip is the plant's task point: same joints, same q.
    with np.load(out / "log_abttc.npz") as log:
        q, x = log["q"], log["x"]
    spec = urdf_edit.true_robot_spec(robots.resolve_robot("ur5"), urdf)
    drawn = scene.display_robot(spec)
    np.testing.assert_allclose(scene.frame_positions(drawn, q[::10]), x[::10], atol=1e-9)


def test_run_warns_and_draws_the_nominal_robot_when_the_export_fails(tmp_path, capsys,
                                                                      monkeypatch):
    from adaptive_tracking.commands.run import execute
    from adaptive_tracking.viz.replay import replay_summary

    def broken(*args, **kwargs):
        raise ParameterError("no URDF today")

    monkeypatch.setattr(urdf_edit, "write_true_plant_urdf", broken)
    out = tmp_path / "nominal"
    execute(scenario.ScenarioConfig(robot="ur5", payload=0.5, duration=0.6), out,
            figures=False, echo=lambda *_: None)
    err = capsys.readouterr().err
    assert ("warning: true_robot.urdf not written (ParameterError: no URDF today); the replay "
            "draws the nominal robot") in err
    meta = json.loads((out / "metrics.json").read_text())["abttc"]["meta"]
    assert meta["true_robot_urdf"] is None
    objects = replay_summary(out / "replay.html")["objects"]
    assert not any("tool_tip" in path or "payload" in path for path in objects)
    assert not (out / urdf_edit.TRUE_ROBOT_FILENAME).exists()
