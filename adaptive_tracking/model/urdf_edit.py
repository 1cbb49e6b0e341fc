"""URDF of the TRUE robot of a scenario, written with yourdfpy: the nominal URDF plus the tool and
the payload (and the perturbed link lengths), for users to inspect and reuse, for replays that
draw the tool and the payload, and as an independent cross-check of the Pinocchio edit that
`adaptive_tracking.model.truth.build_true_plant` makes (the plant itself stays that edit).

`write_true_robot_urdf(nominal_spec, out_path, payload_mass, tool_offset, ...)` loads the nominal
URDF with yourdfpy (no scene graph, no meshes) and adds

- a link `tool_tip` (the new task frame), fixed to the URDF link that carries the nominal task
  frame (a link, a fixed joint's child, or a moving joint's child: resolved from the Pinocchio
  frame; its nearest fixed ancestor when the link's name is also a joint's, see
  `_attachment_link`), at the tool offset expressed in the task frame, with a thin cylinder
  visual from the task frame to the tip;
- a link `payload` fixed to `tool_tip` with the payload's inertial (a solid sphere of
  `payload_radius`, exactly `scenario.payload_inertia`) and a sphere visual (only when the
  payload has mass).

Loaded by Pinocchio, the payload link is merged into the task frame's parent joint exactly as
`build_true_plant` merges it, so the two models agree to rounding (tests/test_urdf_edit.py).

Length perturbations (`length_factors`, as `scenario.scale_lengths` applies them: the
translation of each support joint's placement, and of the task frame's offset, times a factor)
are written exactly: a Pinocchio joint placement M = P O is the composition of the static path
P from the parent joint (fixed joints, locked joints at their reference) and the moving joint's
URDF origin O, so the origin becomes O' = (O.R, P.R^T (f M.t - P.t)), which gives M' = (M.R,
f M.t) while leaving every link, inertia and visual upstream untouched. The task frame's offset
is scaled by moving the tool tip instead of the task link (whose inertia Pinocchio keeps in
place): tip origin = F^-1 F_scaled (I, offset), with F the task frame's placement.

Mesh filenames are rewritten to absolute paths (resolved with the nominal spec's package dirs or
relative to the nominal URDF), so the file is readable from anywhere by any tool; a mesh that
cannot be found keeps its URI (the spec keeps the package dirs). Joint sub-elements yourdfpy does
not write back (mimic, calibration, safety_controller) and top-level elements it does not parse
(transmission, gazebo) are copied verbatim from the nominal file.

`yourdfpy` is imported lazily (about 1.3 s). Units: SI (kg, m, kg m^2).
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from adaptive_tracking.exceptions import ParameterError, RobotLoadError
from adaptive_tracking.model.robots import RobotSpec

TOOL_TIP_LINK = "tool_tip"
PAYLOAD_LINK = "payload"
TRUE_ROBOT_FILENAME = "true_robot.urdf"
TOOL_RGBA = (0.25, 0.27, 0.30, 1.0)
PAYLOAD_RGBA = (0.95, 0.55, 0.10, 0.55)  # see-through: the tool tip and paths show
# Joint sub-elements and top-level elements yourdfpy 0.0.60 drops when writing.
_JOINT_EXTRAS = ("mimic", "calibration", "safety_controller")
_WRITTEN_TOP_LEVEL = ("link", "joint", "material")


# --------------------------------------------------------------------------- helpers


def _se3(matrix: np.ndarray):
    import pinocchio as pin

    matrix = np.asarray(matrix, dtype=float)
    return pin.SE3(matrix[:3, :3].copy(), matrix[:3, 3].copy())


def _homogeneous(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out


def _frame_link(model, frame_id: int, joint_map: dict, link_map: dict) -> str:
    """The URDF link whose frame coincides with Pinocchio frame `frame_id` (a link's BODY frame,
    or a fixed / moving joint's frame, which sits on its child link)."""
    import pinocchio as pin

    frame = model.frames[frame_id]
    if frame.type == pin.FrameType.BODY and frame.name in link_map:
        return frame.name
    if frame.type in (pin.FrameType.FIXED_JOINT, pin.FrameType.JOINT) and frame.name in joint_map:
        return joint_map[frame.name].child
    raise ParameterError(
        f"task frame {frame.name!r} is not a link or joint of the URDF (a {frame.type.name} "
        "frame): the true-robot URDF export needs a task frame the URDF defines"
    )


def resolve_mesh_filename(filename: str, urdf_path: Path, package_dirs) -> str:
    """An absolute path for a mesh URI of `urdf_path` (package://, file://, relative or
    absolute), or the URI unchanged when no file is found."""
    candidates: list[Path] = []
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        candidates += [Path(d) / rest for d in package_dirs]
        # ROS layout: package://<package>/<path>, <package> being one of the URDF's ancestors
        package, _, inside = rest.partition("/")
        for parent in Path(urdf_path).resolve().parents:
            if parent.name == package:
                candidates.append(parent / inside)
    elif filename.startswith("file://"):
        candidates.append(Path(filename[len("file://"):]))
    elif os.path.isabs(filename):
        candidates.append(Path(filename))
    else:
        candidates.append(Path(urdf_path).resolve().parent / filename)
        candidates += [Path(d) / filename for d in package_dirs]
    for candidate in candidates:
        if candidate.is_file():
            return str(candidate.resolve())
    return filename


def _attachment_link(task_link: str, joints: list, joint_map: dict):
    """(link to fix the tool tip to, placement of `task_link` in it). The task link itself,
    unless its name is also a joint's (z1's gripperStator): Pinocchio's buildReducedModel then
    cannot tell the parent frame of a new child frame ("Several frames match"), so the tip
    hangs from the nearest ancestor through fixed joints with an unambiguous name (the same
    rigid body: identical model)."""
    import pinocchio as pin

    parent_joint = {joint.child: joint for joint in joints}
    link, placement = task_link, pin.SE3.Identity()
    while link in joint_map:
        joint = parent_joint.get(link)
        if joint is None or joint.type != "fixed":
            raise ParameterError(
                f"task link {task_link!r} shares its name with a joint and hangs from a moving "
                "joint: the true-robot URDF export cannot attach the tool unambiguously")
        origin = np.eye(4) if joint.origin is None else joint.origin
        link, placement = joint.parent, _se3(origin) * placement
    return link, placement


def _tool_visual(start: np.ndarray, end: np.ndarray, yourdfpy) -> Any | None:
    """A thin cylinder from `start` to `end` (m, in the tool tip's link), None for a null tool."""
    vector = np.asarray(end, dtype=float) - np.asarray(start, dtype=float)
    length = float(np.linalg.norm(vector))
    if length < 1e-9:
        return None
    z = vector / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    rotation = np.column_stack([x, np.cross(z, x), z])
    radius = float(np.clip(0.05 * length, 0.002, 0.008))
    return yourdfpy.Visual(
        name="tool",
        origin=_homogeneous(rotation, (np.asarray(start) + np.asarray(end)) / 2.0),
        geometry=yourdfpy.Geometry(cylinder=yourdfpy.Cylinder(radius=radius, length=length)),
        material=yourdfpy.Material(name="tool_grey", color=yourdfpy.Color(np.array(TOOL_RGBA))),
    )


def _scaled_joint_origins(model, frame_id: int, factors: np.ndarray, joint_map: dict) -> dict:
    """New URDF origins (4x4) of the support joints whose placement translation is scaled."""
    from adaptive_tracking.model.truth import support_joints

    joints = support_joints(model, frame_id)
    if factors.shape != (len(joints) + 1,):
        raise ParameterError(
            f"length factors need {len(joints) + 1} values (support joints + task frame), "
            f"got {factors.size}"
        )
    origins = {}
    for joint, factor in zip(joints, factors[:-1]):
        if factor == 1.0:
            continue
        name = str(model.names[joint])
        if name not in joint_map:
            raise ParameterError(f"joint {name!r} of the model is not in the URDF: cannot "
                                 "export its length perturbation")
        origin = joint_map[name].origin
        origin = np.eye(4) if origin is None else np.asarray(origin, dtype=float)
        placement = model.jointPlacements[joint]
        prefix = placement * _se3(origin).inverse()  # static path from the parent joint
        translation = prefix.rotation.T @ (factor * placement.translation - prefix.translation)
        origins[name] = _homogeneous(origin[:3, :3], translation)
    return origins


def _copy_unwritten_elements(source_path: Path, written) -> None:
    """Copy from the nominal file what yourdfpy does not write back (see module docstring)."""
    import copy

    from lxml import etree

    source = etree.parse(str(source_path), etree.XMLParser(remove_blank_text=True)).getroot()
    root = written.getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    for joint in source.findall("joint"):
        target = joints.get(joint.get("name"))
        if target is None:
            continue
        for tag in _JOINT_EXTRAS:
            for element in joint.findall(tag):
                target.append(copy.deepcopy(element))
    for element in source:
        if isinstance(element.tag, str) and element.tag not in _WRITTEN_TOP_LEVEL:
            root.append(copy.deepcopy(element))


# --------------------------------------------------------------------------- public API


def import_yourdfpy():
    """yourdfpy, imported with interrupts guarded: its import (through trimesh) takes a second
    or more and swallows a Ctrl-C that lands in it, and the run would go on; SIGINT is held for
    the import, SIGTERM raised at once and again after it (`outputs.import_guarded`). `run`
    calls this before it turns SIGTERM into an exception, while a SIGTERM still ends the
    process at once, so that no SIGTERM has to wait for this import."""
    from adaptive_tracking.io.outputs import import_guarded

    with import_guarded():
        import yourdfpy
    return yourdfpy


def write_true_robot_urdf(
    nominal_spec: RobotSpec,
    out_path: str | os.PathLike,
    payload_mass: float = 0.0,
    tool_offset: np.ndarray | tuple = (0.0, 0.0, 0.0),
    payload_radius: float | None = None,
    length_factors: np.ndarray | None = None,
    nominal=None,
) -> Path:
    """Write the URDF of the true robot (nominal + tool tip + payload + scaled lengths).

    payload_mass in kg (a solid sphere of payload_radius m, default scenario.PAYLOAD_RADIUS,
    centred on the tool tip); tool_offset (3,) in m, expressed in the nominal task frame;
    length_factors as `TruePlant.length_factors` (support joints, then the task frame offset),
    None for the nominal lengths. `nominal`: the LoadedRobot of `nominal_spec` if already built.
    The written robot's task frame is the link `tool_tip` (see `true_robot_spec`).
    Raises ParameterError for bad values or a task frame the URDF does not define,
    RobotLoadError when the nominal URDF cannot be read.
    """
    import pinocchio as pin

    from adaptive_tracking.model import truth
    from adaptive_tracking.model import robots

    if not np.isfinite(payload_mass) or payload_mass < 0:
        raise ParameterError(f"payload mass must be >= 0 kg, got {payload_mass}")
    radius = truth.PAYLOAD_RADIUS if payload_radius is None else float(payload_radius)
    if not np.isfinite(radius) or radius <= 0:
        raise ParameterError(f"payload radius must be > 0 m, got {payload_radius}")
    offset = truth.parse_vector3(tool_offset, "tool offset")
    if nominal is None:
        nominal = robots.load_robot(nominal_spec)
    model, frame_id = nominal.model, nominal.frame_id
    factors = None
    if length_factors is not None:
        factors = np.asarray(length_factors, dtype=float).reshape(-1)
        if not np.all(np.isfinite(factors)) or np.any(factors <= 0):
            raise ParameterError(f"length factors must be finite and > 0, got {factors}")

    yourdfpy = import_yourdfpy()

    source = Path(nominal_spec.urdf_path)
    try:
        urdf = yourdfpy.URDF.load(str(source), build_scene_graph=False, load_meshes=False,
                                  build_collision_scene_graph=False,
                                  load_collision_meshes=False)
    except Exception as error:  # noqa: BLE001 - yourdfpy raises many kinds on bad files
        raise RobotLoadError(f"{source}: yourdfpy cannot read it ({error})") from error
    robot = urdf.robot
    link_map = {link.name: link for link in robot.links}
    joint_map = {joint.name: joint for joint in robot.joints}
    for taken in (TOOL_TIP_LINK, PAYLOAD_LINK, TOOL_TIP_LINK + "_joint", PAYLOAD_LINK + "_joint"):
        if taken in link_map or taken in joint_map:
            raise ParameterError(f"{source} already has a link or joint named {taken!r}: "
                                 "cannot add the true robot's tool and payload")
    task_link = _frame_link(model, frame_id, joint_map, link_map)

    # Lengths: support joint origins, then the task frame's offset through the tool tip.
    frame_placement = model.frames[frame_id].placement
    tip_in_frame = pin.SE3(np.eye(3), offset)
    if factors is not None:
        for name, origin in _scaled_joint_origins(model, frame_id, factors, joint_map).items():
            joint_map[name].origin = origin
        scaled = pin.SE3(frame_placement.rotation, factors[-1] * frame_placement.translation)
        tip_in_link = frame_placement.inverse() * scaled * tip_in_frame
    else:
        tip_in_link = tip_in_frame
    task_point_in_tip = tip_in_frame.inverse().translation  # the (scaled) task frame
    attach_link, link_in_attach = _attachment_link(task_link, robot.joints, joint_map)

    # Tool tip (carrying the tool's visual) and payload.
    tool = _tool_visual(task_point_in_tip, np.zeros(3), yourdfpy)
    robot.links.append(yourdfpy.Link(name=TOOL_TIP_LINK, visuals=[tool] if tool else []))
    robot.joints.append(yourdfpy.Joint(
        name=TOOL_TIP_LINK + "_joint", type="fixed", parent=attach_link, child=TOOL_TIP_LINK,
        origin=(link_in_attach * tip_in_link).homogeneous))
    if payload_mass > 0:
        inertia = truth.payload_inertia(payload_mass, radius)
        robot.links.append(yourdfpy.Link(
            name=PAYLOAD_LINK,
            inertial=yourdfpy.Inertial(origin=np.eye(4), mass=float(payload_mass),
                                       inertia=np.array(inertia.inertia, dtype=float)),
            visuals=[yourdfpy.Visual(
                name="payload", origin=np.eye(4),
                geometry=yourdfpy.Geometry(sphere=yourdfpy.Sphere(radius=radius)),
                material=yourdfpy.Material(name="payload_orange",
                                           color=yourdfpy.Color(np.array(PAYLOAD_RGBA))))],
        ))
        robot.joints.append(yourdfpy.Joint(
            name=PAYLOAD_LINK + "_joint", type="fixed", parent=TOOL_TIP_LINK, child=PAYLOAD_LINK,
            origin=np.eye(4)))

    # yourdfpy gives every joint the default axis (1 0 0): meaningless on fixed joints.
    for joint in robot.joints:
        if joint.type == "fixed":
            joint.axis = None
    # Meshes by absolute path.
    for link in robot.links:
        for element in list(link.visuals) + list(link.collisions):
            mesh = element.geometry.mesh if element.geometry is not None else None
            if mesh is not None and mesh.filename:
                mesh.filename = resolve_mesh_filename(mesh.filename, source,
                                                      nominal_spec.package_dirs)

    writer = yourdfpy.URDF(robot=robot, build_scene_graph=False, load_meshes=False,
                           filename_handler=yourdfpy.filename_handler_null)
    document = writer.write_xml()
    _copy_unwritten_elements(source, document)
    from lxml import etree

    factors_text = "nominal" if factors is None else " ".join(f"{v:.6g}" for v in factors)
    note = (f" True robot written by adaptive_tracking.model.urdf_edit from {source}: payload "
            f"{payload_mass:g} kg (solid sphere, radius {radius:g} m) at tool offset "
            f"{' '.join(repr(float(v)) for v in offset)} m in {nominal_spec.task_frame!r}; "
            f"length factors {factors_text}; task frame {TOOL_TIP_LINK!r}. ")
    document.getroot().addprevious(etree.Comment(note.replace("--", "- -")))
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    document.write(str(out), xml_declaration=True, pretty_print=True, encoding="utf-8")
    return out


def true_robot_spec(nominal_spec: RobotSpec, urdf_path: str | os.PathLike) -> RobotSpec:
    """The RobotSpec of a written true robot: same joints locked, axes, gravity and package
    dirs, task frame `tool_tip`; drawn as itself (no display URDF: it carries the tool)."""
    return replace(
        nominal_spec,
        urdf_path=Path(urdf_path).resolve(),
        task_frame=TOOL_TIP_LINK,
        display_urdf_path=None,
        description=f"true robot of {nominal_spec.name} (tool and payload added)",
    )


def write_true_plant_urdf(loaded, true_plant, out_path: str | os.PathLike,
                          payload_radius: float | None = None) -> RobotSpec:
    """Write the URDF of a scenario's `TruePlant` (built from the nominal `loaded`) and return
    its RobotSpec. Raises as `write_true_robot_urdf`."""
    factors = np.asarray(true_plant.length_factors, dtype=float)
    path = write_true_robot_urdf(
        loaded.spec, out_path, payload_mass=true_plant.payload_mass,
        tool_offset=true_plant.tool_offset, payload_radius=payload_radius,
        length_factors=None if np.all(factors == 1.0) else factors, nominal=loaded)
    return true_robot_spec(loaded.spec, path)


__all__ = ["write_true_robot_urdf", "write_true_plant_urdf", "true_robot_spec",
           "resolve_mesh_filename", "TOOL_TIP_LINK", "PAYLOAD_LINK", "TRUE_ROBOT_FILENAME"]
