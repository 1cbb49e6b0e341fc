"""URDF of the TRUE robot of a scenario, written with lxml: the nominal URDF plus the tool and
the payload (and the perturbed link lengths), for users to inspect and reuse, for replays that
draw the tool and the payload, and as an independent cross-check of the Pinocchio edit that
`adaptive_tracking.model.truth.build_true_plant` makes (the plant itself stays that edit).

`write_true_robot_urdf(nominal_spec, out_path, payload_mass, tool_offset, ...)` loads the nominal
URDF's XML tree with lxml (every element kept as written: mimic, safety_controller, transmission,
gazebo...) and adds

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
cannot be found keeps its URI (the spec keeps the package dirs). A scaled joint's origin gets a
new xyz (its rpy text is kept); new numbers are written as Python's repr (exact round trip).

Why lxml and not yourdfpy (which wrote this file before): yourdfpy imports trimesh, 1-2 s of
every `run` for a file the run itself never reads; lxml costs ~45 ms and edits the tree in place,
so nothing the nominal file says is dropped. Units: SI (kg, m, kg m^2).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from adaptive_tracking.exceptions import ParameterError, RobotLoadError
from adaptive_tracking.model.robots import RobotSpec

TOOL_TIP_LINK = "tool_tip"
PAYLOAD_LINK = "payload"
TRUE_ROBOT_FILENAME = "true_robot.urdf"
TOOL_RGBA = (0.25, 0.27, 0.30, 1.0)
PAYLOAD_RGBA = (0.95, 0.55, 0.10, 0.55)  # see-through: the tool tip and paths show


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
        link, placement = joint.parent, _se3(joint.origin) * placement
    return link, placement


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
        origin = np.asarray(joint_map[name].origin, dtype=float)
        placement = model.jointPlacements[joint]
        prefix = placement * _se3(origin).inverse()  # static path from the parent joint
        translation = prefix.rotation.T @ (factor * placement.translation - prefix.translation)
        origins[name] = _homogeneous(origin[:3, :3], translation)
    return origins


def _numbers(text: str | None, count: int) -> np.ndarray:
    values = np.zeros(count) if text is None else np.array(text.split(), dtype=float)
    if values.shape != (count,):
        raise ValueError(f"expected {count} numbers, got {text!r}")
    return values


def _text(values) -> str:
    """Numbers as URDF attribute text, each as repr (exact round trip)."""
    return " ".join(repr(float(v)) for v in np.ravel(values))


def _origin_matrix(element) -> np.ndarray:
    """The 4x4 of an element's <origin xyz rpy> (identity when absent)."""
    import pinocchio as pin

    origin = element.find("origin")
    if origin is None:
        return np.eye(4)
    rpy = _numbers(origin.get("rpy"), 3)
    return _homogeneous(pin.rpy.rpyToMatrix(*rpy), _numbers(origin.get("xyz"), 3))


def _origin_element(matrix: np.ndarray):
    import pinocchio as pin
    from lxml import etree

    matrix = np.asarray(matrix, dtype=float)
    return etree.Element("origin", xyz=_text(matrix[:3, 3]),
                         rpy=_text(pin.rpy.matrixToRpy(matrix[:3, :3])))


@dataclass(frozen=True)
class _Joint:
    """What the export reads of a URDF <joint>: name, type, parent and child links, origin."""

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray


def _read_joint(element) -> _Joint:
    parent, child = element.find("parent"), element.find("child")
    return _Joint(name=element.get("name"), type=element.get("type", ""),
                  parent=None if parent is None else parent.get("link"),
                  child=None if child is None else child.get("link"),
                  origin=_origin_matrix(element))


def _tool_visual(start: np.ndarray, end: np.ndarray):
    """A <visual>: a thin cylinder from `start` to `end` (m, in the tool tip's link), None for
    a null tool."""
    from lxml import etree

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
    visual = etree.Element("visual", name="tool")
    visual.append(_origin_element(
        _homogeneous(rotation, (np.asarray(start) + np.asarray(end)) / 2.0)))
    geometry = etree.SubElement(visual, "geometry")
    etree.SubElement(geometry, "cylinder", radius=repr(radius), length=repr(length))
    material = etree.SubElement(visual, "material", name="tool_grey")
    etree.SubElement(material, "color", rgba=_text(TOOL_RGBA))
    return visual


def _payload_link(mass: float, radius: float, inertia: np.ndarray):
    """The <link> of the payload: a solid sphere's inertial at its origin, a sphere visual."""
    from lxml import etree

    link = etree.Element("link", name=PAYLOAD_LINK)
    inertial = etree.SubElement(link, "inertial")
    inertial.append(_origin_element(np.eye(4)))
    etree.SubElement(inertial, "mass", value=repr(float(mass)))
    etree.SubElement(inertial, "inertia", **{
        name: repr(float(inertia[i, j])) for name, (i, j) in (
            ("ixx", (0, 0)), ("ixy", (0, 1)), ("ixz", (0, 2)), ("iyy", (1, 1)),
            ("iyz", (1, 2)), ("izz", (2, 2)))})
    visual = etree.SubElement(link, "visual", name="payload")
    visual.append(_origin_element(np.eye(4)))
    etree.SubElement(etree.SubElement(visual, "geometry"), "sphere", radius=repr(float(radius)))
    material = etree.SubElement(visual, "material", name="payload_orange")
    etree.SubElement(material, "color", rgba=_text(PAYLOAD_RGBA))
    return link


def _fixed_joint(name: str, parent: str, child: str, origin: np.ndarray):
    from lxml import etree

    joint = etree.Element("joint", name=name, type="fixed")
    joint.append(_origin_element(origin))
    etree.SubElement(joint, "parent", link=parent)
    etree.SubElement(joint, "child", link=child)
    return joint


# --------------------------------------------------------------------------- public API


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
    from lxml import etree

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

    source = Path(nominal_spec.urdf_path)
    try:
        document = etree.parse(str(source), etree.XMLParser(remove_blank_text=True))
        root = document.getroot()
        joint_elements = {j.get("name"): j for j in root.findall("joint")}
        joints = [_read_joint(j) for j in joint_elements.values()]
    except (OSError, etree.XMLSyntaxError, ValueError) as error:
        raise RobotLoadError(f"{source}: cannot read it as a URDF ({error})") from error
    link_map = {link.get("name"): link for link in root.findall("link")}
    joint_map = {joint.name: joint for joint in joints}
    for taken in (TOOL_TIP_LINK, PAYLOAD_LINK, TOOL_TIP_LINK + "_joint", PAYLOAD_LINK + "_joint"):
        if taken in link_map or taken in joint_map:
            raise ParameterError(f"{source} already has a link or joint named {taken!r}: "
                                 "cannot add the true robot's tool and payload")
    task_link = _frame_link(model, frame_id, joint_map, link_map)

    # Lengths: support joint origins (their rotation text kept), then the task frame's offset
    # through the tool tip.
    frame_placement = model.frames[frame_id].placement
    tip_in_frame = pin.SE3(np.eye(3), offset)
    if factors is not None:
        for name, origin in _scaled_joint_origins(model, frame_id, factors, joint_map).items():
            element = joint_elements[name].find("origin")
            if element is None:
                element = etree.SubElement(joint_elements[name], "origin")
            element.set("xyz", _text(origin[:3, 3]))
        scaled = pin.SE3(frame_placement.rotation, factors[-1] * frame_placement.translation)
        tip_in_link = frame_placement.inverse() * scaled * tip_in_frame
    else:
        tip_in_link = tip_in_frame
    task_point_in_tip = tip_in_frame.inverse().translation  # the (scaled) task frame
    attach_link, link_in_attach = _attachment_link(task_link, joints, joint_map)

    # Tool tip (carrying the tool's visual) and payload.
    tool_tip = etree.SubElement(root, "link", name=TOOL_TIP_LINK)
    tool = _tool_visual(task_point_in_tip, np.zeros(3))
    if tool is not None:
        tool_tip.append(tool)
    root.append(_fixed_joint(TOOL_TIP_LINK + "_joint", attach_link, TOOL_TIP_LINK,
                             (link_in_attach * tip_in_link).homogeneous))
    if payload_mass > 0:
        inertia = np.array(truth.payload_inertia(payload_mass, radius).inertia, dtype=float)
        root.append(_payload_link(payload_mass, radius, inertia))
        root.append(_fixed_joint(PAYLOAD_LINK + "_joint", TOOL_TIP_LINK, PAYLOAD_LINK,
                                 np.eye(4)))

    # Meshes by absolute path.
    for mesh in root.iterfind("link/*/geometry/mesh"):
        if mesh.get("filename"):
            mesh.set("filename", resolve_mesh_filename(mesh.get("filename"), source,
                                                       nominal_spec.package_dirs))

    factors_text = "nominal" if factors is None else " ".join(f"{v:.6g}" for v in factors)
    note = (f" True robot written by adaptive_tracking.model.urdf_edit from {source}: payload "
            f"{payload_mass:g} kg (solid sphere, radius {radius:g} m) at tool offset "
            f"{' '.join(repr(float(v)) for v in offset)} m in {nominal_spec.task_frame!r}; "
            f"length factors {factors_text}; task frame {TOOL_TIP_LINK!r}. ")
    root.addprevious(etree.Comment(note.replace("--", "- -")))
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
