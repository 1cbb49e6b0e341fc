"""Robots: a URDF plus a task frame, task axes and gravity, loaded as a Pinocchio model.

A `RobotSpec` says *what* the robot is (file, frame, axes, gravity, joints held fixed);
`load_robot` turns it into a `LoadedRobot` holding the constant Pinocchio `Model` (built once)
and the index of the task frame. The registry names the paper's space robot and a few arms of
`example-robot-data`; any other URDF is loaded by path with `--frame` (and `--task`).

What gets controlled: the joints on the support of the task frame (the chain from the root to
it). Every other joint (gripper fingers, a second arm, a camera mount) cannot move the task point,
so it is locked at its neutral position unless the spec's `keep_joints` names it (or is "all");
`LoadedRobot.auto_locked_joints` and `LoadedRobot.notice` say which. A spec's explicit
`locked_joints` are locked wherever they are. Mimic joints follow the same rule; one on the task
chain is refused. Revolute, continuous (q as cos, sin) and prismatic joints are supported; a
spherical, planar or floating joint left in the model is refused with a line naming it.

Physical validity is checked on the URDF text before Pinocchio reads it, so the messages name the
link or joint: a negative mass, an inertia with a negative principal moment, a lower limit above
the upper one; and after loading, a joint that moves no mass at all (a singular mass matrix). A
massless link that only carries a frame is fine. An inertia that breaks the triangle inequality
(common in vendor URDFs, harmless to the dynamics) gives a warning in `LoadedRobot.warnings`.

example-robot-data 6.x on PyPI ships data only (no Python loader): its robots are found through
the package's installed-file metadata, never through a hard-coded path.

This module is long because turning a user's URDF into a controllable model is one
concern whose steps (registry, task grammar, loading, locking joints off the task chain,
refusals) all read and write the same RobotSpec; the URDF validity checks live in
`urdf_checks`.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import os
import sys
import tempfile
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np

from adaptive_tracking.exceptions import (
    FrameNotFoundError,
    RobotLoadError,
    TaskSpecError,
)
from adaptive_tracking.model.urdf_checks import (
    UrdfFacts,
    check_every_joint_moves_mass,
    read_urdf_facts,
    repaired_urdf_text,
)

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
EARTH_GRAVITY = (0.0, 0.0, -9.81)
# `keep_joints` value that keeps every joint off the task chain controlled.
KEEP_ALL_JOINTS = "all"


@dataclass(frozen=True)
class RobotSpec:
    """What a robot is, before loading. Units: gravity in m/s^2 (world frame)."""

    name: str
    urdf_path: Path
    task_frame: str
    task_axes: str = "xyz"  # the position axes of the task
    gravity: tuple[float, float, float] = EARTH_GRAVITY
    # A pose task: the task frame's orientation (rx, ry, rz rows) is tracked too.
    orientation: bool = False
    # The world rotation axes tracked on a pose task ("xyz"; "z" for a yaw, "xy" ...; empty
    # with orientation=True means all three).
    rotation_axes: str = ""
    locked_joints: tuple[str, ...] = ()
    # Joints off the task chain to control anyway (else they are locked at neutral), or
    # KEEP_ALL_JOINTS. A name here also overrides `locked_joints`.
    keep_joints: tuple[str, ...] | str = ()
    package_dirs: tuple[Path, ...] = ()
    # A URDF of the physical robot to draw in replays when `urdf_path` is an equivalent model
    # (the space robot's fixed-base equivalent arm vs. its free-floating base and links).
    display_urdf_path: Path | None = None
    description: str = ""
    # A comfortable, well-conditioned posture away from the joint limits (rad or m), where the
    # default trajectory is centred; None: the placement searches for one.
    ready_pose: tuple[float, ...] | None = None
    # Raise the smallest principal moment of every link inertia that breaks the triangle
    # inequality until it holds (urdf_checks.repair_link_inertias), in every model of the robot
    # (Pinocchio's and MuJoCo's, which refuses such inertias); off: used as given, with a warning.
    repair_inertia: bool = False

    def with_overrides(
        self,
        task_frame: str | None = None,
        task_axes: str | None = None,
        gravity: tuple[float, float, float] | None = None,
        keep_joints: tuple[str, ...] | str | None = None,
        orientation: bool | str | None = None,
        repair_inertia: bool | None = None,
    ) -> "RobotSpec":
        """A copy with some fields replaced; `orientation` may be the rotation axes ("xyz",
        "z", ...; '' for none) or a bool (True: all three)."""
        if orientation is None:
            rotation_axes = self.rotation_axes
        elif isinstance(orientation, str):
            rotation_axes = orientation
        else:
            rotation_axes = "xyz" if orientation else ""
        return replace(
            self,
            repair_inertia=self.repair_inertia if repair_inertia is None else bool(repair_inertia),
            task_frame=task_frame if task_frame is not None else self.task_frame,
            task_axes=task_axes if task_axes is not None else self.task_axes,
            orientation=bool(rotation_axes) if orientation is not None else self.orientation,
            rotation_axes=rotation_axes,
            gravity=tuple(gravity) if gravity is not None else self.gravity,
            keep_joints=parse_keep_joints(keep_joints) if keep_joints is not None else self.keep_joints,
        )


@dataclass
class LoadedRobot:
    """A loaded robot: the constant Pinocchio model plus where the task lives in it.

    `model` has the locked joints removed and the spec's gravity set. `task_rows` selects the
    task rows of the frame's world-aligned 6-D velocity (linear 0-2, angular 3-5): the position
    axes, then 3, 4, 5 on a pose task.
    `locked_joints`: every joint of the URDF removed from the model (locked at
    `q_locked_reference`, the full model's neutral configuration), in URDF model order;
    `auto_locked_joints`: those of them locked because they are off the task chain (not asked
    for by the spec's `locked_joints`).
    """

    spec: RobotSpec
    model: "object"  # pinocchio.Model (typed loosely to keep this module importable cheaply)
    frame_id: int
    task_rows: np.ndarray
    q_locked_reference: np.ndarray = field(default_factory=lambda: np.zeros(0))
    locked_joints: tuple[str, ...] = ()
    auto_locked_joints: tuple[str, ...] = ()
    # One-line warnings about the URDF that did not stop loading (inertias that break the
    # triangle inequality): the CLI prints them.
    warnings: tuple[str, ...] = ()

    @property
    def n(self) -> int:
        return int(self.model.nv)

    @property
    def nq(self) -> int:
        """Configuration size (n plus one per continuous joint)."""
        return int(self.model.nq)

    @property
    def m(self) -> int:
        """Velocity rows of the task (the rows of J and of x'): position rows, then all three
        angular rows on any task with orientation."""
        return int(self.task_rows.size)

    @property
    def rotation_axes(self) -> str:
        """The world rotation axes the task tracks ('' on a position task, 'xyz' on a pose
        task, 'z' for a yaw ...)."""
        return spec_rotation_axes(self.spec)

    @property
    def m_task(self) -> int:
        """Rows of the task error z1: position rows plus one per tracked rotation axis."""
        return int(np.count_nonzero(self.task_rows < 3)) + len(self.rotation_axes)

    @cached_property
    def coordinates(self):
        """The model's `joint_coordinates.JointCoordinates` (built once)."""
        from adaptive_tracking.model.joint_coordinates import JointCoordinates

        return JointCoordinates(self.model)

    @property
    def notice(self) -> str:
        """One line for the user about joints locked because they are off the task chain, or ''."""
        return locked_joints_notice(self.auto_locked_joints)

    def frame_names(self) -> list[str]:
        return [frame.name for frame in self.model.frames]


def locked_joints_notice(names) -> str:
    """'locked 2 joints off the task chain: a, b (use --keep-joints to control them)', or ''."""
    names = list(names)
    if not names:
        return ""
    noun = "joint" if len(names) == 1 else "joints"
    return (
        f"locked {len(names)} {noun} off the task chain: {', '.join(names)} "
        "(use --keep-joints to control them)"
    )


def parse_keep_joints(value) -> tuple[str, ...] | str:
    """`keep_joints` from 'all', 'a,b', a sequence of names or None/'' (none) -> KEEP_ALL_JOINTS
    or a tuple of names."""
    if value is None:
        return ()
    if isinstance(value, str):
        if value.strip().lower() == KEEP_ALL_JOINTS:
            return KEEP_ALL_JOINTS
        names = [name.strip() for name in value.split(",")]
    else:
        names = [str(name).strip() for name in value]
    names = [name for name in names if name]
    if KEEP_ALL_JOINTS in names and len(names) == 1:
        return KEEP_ALL_JOINTS
    return tuple(dict.fromkeys(names))


# --------------------------------------------------------------------------- locations


def project_urdf_dir() -> Path:
    """The project's own `urdf/` folder: ADAPTIVE_TRACKING_URDF_DIR, else the source checkout's
    top-level `urdf/`, else the copy a regular install puts under <prefix>/share."""
    override = os.environ.get("ADAPTIVE_TRACKING_URDF_DIR")
    candidates = [Path(override)] if override else []
    candidates += [
        Path(__file__).resolve().parents[2] / "urdf",
        Path(sys.prefix) / "share" / "adaptive_tracking" / "urdf",
    ]
    for candidate in candidates:
        if candidate.is_dir():
            return candidate
    raise RobotLoadError(
        "cannot find the project's urdf/ folder (looked in "
        + ", ".join(str(c) for c in candidates)
        + "); set ADAPTIVE_TRACKING_URDF_DIR"
    )


@lru_cache(maxsize=1)
def example_robot_data_share() -> Path:
    """`.../cmeel.prefix/share`, the package dir under which example-robot-data's
    `package://` mesh URIs resolve. Found through the distribution's file list."""
    try:
        distribution = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as error:
        raise RobotLoadError(
            "example-robot-data is not installed (pip install example-robot-data)"
        ) from error
    marker = "share/example-robot-data/robots/"
    for file in distribution.files or ():
        text = file.as_posix()
        if marker in text:
            located = Path(distribution.locate_file(file))
            share = located
            while share.name != "share":
                share = share.parent
            return share
    raise RobotLoadError("example-robot-data is installed but ships no robots/ folder")


def example_robot_urdf(relative: str) -> Path:
    """Path of `robots/<relative>` inside example-robot-data."""
    return example_robot_data_share() / "example-robot-data" / "robots" / relative


# --------------------------------------------------------------------------- registry


def _registry() -> dict[str, RobotSpec]:
    def erd(name, relative, frame, locked=(), description="", ready_pose=None):
        return RobotSpec(
            name=name,
            urdf_path=Path("@example-robot-data") / relative,
            task_frame=frame,
            task_axes="xyz",
            gravity=EARTH_GRAVITY,
            locked_joints=tuple(locked),
            description=description,
            ready_pose=ready_pose,
        )

    return {
        "space_robot_2link": RobotSpec(
            name="space_robot_2link",
            urdf_path=Path("@project") / "space_robot_2link.urdf",
            task_frame="end_effector",
            task_axes="xy",
            gravity=(0.0, 0.0, 0.0),
            display_urdf_path=Path("@project") / "space_robot_2link_floating.urdf",
            description="the paper's 2-link free-floating space robot as its dynamically "
            "equivalent fixed-base planar 3R arm (q0 = base attitude)",
            ready_pose=(0.0, np.pi / 3, -2 * np.pi / 3),  # the paper's q(0)
        ),
        "panda": erd(
            "panda",
            "panda_description/urdf/panda.urdf",
            "panda_hand_tcp",
            locked=("panda_finger_joint1", "panda_finger_joint2"),
            description="Franka Emika Panda, 7 arm joints, fingers locked",
            ready_pose=(0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785),
        ),
        "ur5": erd("ur5", "ur_description/urdf/ur5_robot.urdf", "tool0",
                   description="Universal Robots UR5, 6 joints",
                   ready_pose=(0.0, -1.2, 1.6, -1.97, -1.571, 0.0)),
        "xarm7": erd("xarm7", "xarm_description/urdf/xarm7.urdf", "link_eef",
                     description="UFactory xArm7, 7 joints",
                     ready_pose=(0.0, -0.3, 0.0, 1.2, 0.0, 1.5, 0.0)),
        "z1": erd("z1", "z1_description/urdf/z1.urdf", "gripperStator",
                  locked=("jointGripper",),
                  description="Unitree Z1, 6 arm joints, gripper locked",
                  ready_pose=(0.0, 1.2, -1.2, 0.0, 0.0, 0.0)),
    }


def registered_robots() -> dict[str, RobotSpec]:
    """Registered robots by name (paths still symbolic: resolved by `resolve_robot`)."""
    return _registry()


def _resolve_path(symbolic: Path) -> Path:
    parts = symbolic.parts
    if parts and parts[0] == "@project":
        return project_urdf_dir().joinpath(*parts[1:])
    if parts and parts[0] == "@example-robot-data":
        return example_robot_urdf("/".join(parts[1:]))
    return symbolic


def _package_dirs_for(spec: RobotSpec) -> tuple[Path, ...]:
    if spec.urdf_path.parts and spec.urdf_path.parts[0] == "@example-robot-data":
        return (example_robot_data_share(),)
    return ()


def spec_rotation_axes(spec: RobotSpec) -> str:
    """The rotation axes a spec tracks: its `rotation_axes`, all three when it only says
    `orientation`, '' on a position task."""
    if not spec.orientation:
        return ""
    return spec.rotation_axes or "xyz"


def parse_task(text: str) -> tuple[str, str]:
    """A task: (position axes, rotation axes) from 'xy', 'xyz', 'pose' (= 'xyzrxryrz') or
    position letters followed by any of rx, ry, rz ('xyrz': x, y and the rotation about the
    world z axis; 'xyzrz', 'xy,rx,ry,rz', 'rxryrz' for orientation only). The rotation axes
    come back as letters in x, y, z order ('' for none, 'xyz' for a pose task); the orientation
    error of a subset is defined in controllers.task."""
    cleaned = "".join(text.strip().lower().replace(",", " ").split())
    if cleaned == "pose":
        return "xyz", "xyz"
    rotations = [axis for axis in ("rx", "ry", "rz") if axis in cleaned]
    position = cleaned
    for axis in rotations:
        position = position.replace(axis, "", 1)
    if (not position and not rotations) or any(c not in AXIS_INDEX for c in position) \
            or len(set(position)) != len(position):
        raise TaskSpecError(
            f"bad task axes {text!r}: use distinct letters from x, y, z such as 'xy' or 'xyz', "
            "optionally followed by rotation axes rx, ry, rz (e.g. 'xyrz'), or 'pose'")
    return position, "".join(axis[1] for axis in rotations)


def parse_task_axes(text: str) -> str:
    """Validate position task axes: distinct letters from x, y, z ('xy', 'xyz')."""
    axes, orientation = parse_task(text)
    if orientation:
        raise TaskSpecError(f"bad task axes {text!r}: position axes only here (x, y, z)")
    return axes


def parse_gravity(text: str | tuple | list) -> tuple[float, float, float]:
    """Gravity 'gx,gy,gz' in m/s^2 (or a 3-sequence): three finite numbers."""
    values = text.split(",") if isinstance(text, str) else list(text)
    try:
        vector = tuple(float(v) for v in values)
    except ValueError as error:
        raise TaskSpecError(f"bad gravity {text!r}: expected three numbers gx,gy,gz") from error
    if len(vector) != 3 or not all(np.isfinite(vector)):
        raise TaskSpecError(f"bad gravity {text!r}: expected three finite numbers gx,gy,gz")
    return vector  # type: ignore[return-value]


def resolve_robot(
    name_or_path: str | os.PathLike,
    frame: str | None = None,
    task: str | None = None,
    gravity: str | tuple | None = None,
    keep_joints: str | tuple | list | None = None,
    repair_inertia: bool | None = None,
) -> RobotSpec:
    """A registered name, or a URDF path (then `frame` is required), with optional overrides.

    `keep_joints`: joints off the task chain to control anyway, as names ('a,b' or a sequence)
    or 'all' (see `parse_keep_joints`); default none (they are locked at neutral).
    `repair_inertia`: see `RobotSpec.repair_inertia` (None: the spec's, off).
    Raises RobotLoadError for an unknown name or missing file, TaskSpecError for bad axes or
    gravity. The returned spec has concrete file paths.
    """
    registry = _registry()
    text = os.fspath(name_or_path)
    task_axes, orientation = parse_task(task) if task is not None else (None, None)
    gravity_vector = parse_gravity(gravity) if gravity is not None else None
    if text in registry:
        spec = registry[text]
        spec = replace(
            spec,
            urdf_path=_resolve_path(spec.urdf_path),
            package_dirs=_package_dirs_for(spec),
            display_urdf_path=(
                _resolve_path(spec.display_urdf_path) if spec.display_urdf_path else None
            ),
        )
        return spec.with_overrides(frame, task_axes, gravity_vector, keep_joints, orientation,
                                   repair_inertia)
    path = Path(text)
    looks_like_path = path.suffix.lower() in (".urdf", ".xml") or os.sep in text
    if not looks_like_path:
        raise RobotLoadError(
            f"unknown robot {text!r}: registered robots are {', '.join(sorted(registry))}; "
            "or give a URDF path with --frame"
        )
    if not path.is_file():
        raise RobotLoadError(f"URDF file not found: {path}")
    if frame is None:
        raise FrameNotFoundError(f"{path}: a URDF given by path needs --frame (the task frame)")
    return RobotSpec(
        name=path.stem,
        urdf_path=path.resolve(),
        task_frame=frame,
        task_axes=task_axes if task_axes is not None else "xyz",
        orientation=bool(orientation),
        rotation_axes=orientation or "",
        gravity=gravity_vector or EARTH_GRAVITY,
        keep_joints=parse_keep_joints(keep_joints),
        package_dirs=(path.resolve().parent,),
        repair_inertia=bool(repair_inertia),
    )


# --------------------------------------------------------------------------- loading


@contextlib.contextmanager
def _native_stderr_captured(sink: list[str]):
    """Capture what C++ libraries (urdfdom) write to file descriptor 2 while loading, so a
    malformed file gives one line of ours instead of a page of theirs; the text is appended to
    `sink` for the caller to judge."""
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no usable fd 2 (embedded interpreters): nothing to capture
        yield
        return
    with tempfile.TemporaryFile(mode="w+b") as held:
        os.dup2(held.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            held.seek(0)
            sink.append(held.read().decode(errors="replace"))


def build_pinocchio_model(urdf_path: Path, repair_inertia: bool = False):
    """The whole Pinocchio model of a URDF (no joint locked), RobotLoadError naming the file
    when it cannot be read; `load_robot` and the MuJoCo plant's joint check start from it.
    `repair_inertia`: built from the text with `urdf_checks.repair_link_inertias` applied."""
    import pinocchio as pin

    if not urdf_path.is_file():
        raise RobotLoadError(f"URDF file not found: {urdf_path}")
    text = None
    if repair_inertia:
        try:
            text, _ = repaired_urdf_text(urdf_path)
        except Exception:  # unparsable XML: urdfdom names the problem below
            text = None
    native_messages: list[str] = []
    try:
        with _native_stderr_captured(native_messages):
            model = (pin.buildModelFromUrdf(str(urdf_path)) if text is None
                     else pin.buildModelFromXML(text))
    except (ValueError, RuntimeError, OSError) as error:
        detail = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        if str(urdf_path) in detail:  # Pinocchio's message repeats the path: keep ours only
            detail = "urdfdom could not parse it"
        raise RobotLoadError(f"{urdf_path}: not a valid URDF ({detail})") from error
    native = "".join(native_messages).strip()
    # urdfdom accepts some broken elements (an unparsable <inertial> becomes a zero inertia)
    # and only says so on stderr: a model silently missing a link's mass must not be used.
    if "Could not parse" in native or "Error" in native:
        first = next(line.strip() for line in native.splitlines() if line.strip())
        raise RobotLoadError(f"{urdf_path}: not a valid URDF ({first})")
    if native:
        print(native, file=sys.stderr)
    return model


def find_frame(model, name: str) -> int:
    """Index of frame `name`; when a link and the fixed joint to it share the name (z1's
    gripperStator), the BODY frame wins."""
    import pinocchio as pin

    matches = [i for i, frame in enumerate(model.frames) if frame.name == name]
    if not matches:
        names = sorted({f.name for f in model.frames if f.name != "universe"})
        raise FrameNotFoundError(f"no frame {name!r}; frames are: {', '.join(names)}")
    bodies = [i for i in matches if model.frames[i].type == pin.FrameType.BODY]
    return (bodies or matches)[0]


# --------------------------------------------------------------------------- locking


def _joints_to_lock(full_model, spec: RobotSpec, frame_id: int, facts: UrdfFacts | None):
    """(explicit, automatic) joint names to lock, each in model order.

    Explicit: the spec's `locked_joints`. Automatic: every moving joint off the task frame's
    support, and every mimic joint off it. Names in `keep_joints` (or every non-mimic joint, for
    KEEP_ALL_JOINTS) are removed from both; a mimic joint named in `keep_joints` or on the task
    chain is refused (not supported)."""
    names = [full_model.names[k] for k in range(1, full_model.njoints)]
    unknown = [j for j in spec.locked_joints if j not in names]
    if unknown:
        raise RobotLoadError(f"{spec.urdf_path}: no joint(s) {unknown} to lock")
    mimic = facts.mimic if facts is not None else {}
    requested = parse_keep_joints(spec.keep_joints)  # also a hand-made spec's "a,b" string
    # "all" keeps every joint that can be controlled: mimic joints stay locked (unsupported).
    keep = {n for n in names if n not in mimic} if requested == KEEP_ALL_JOINTS else set(requested)
    unknown = sorted(keep - set(names))
    if unknown:
        moving = [full_model.names[k] for k in range(1, full_model.njoints) if full_model.joints[k].nv]
        raise RobotLoadError(
            f"{spec.urdf_path}: no joint(s) {', '.join(unknown)} to keep; "
            f"its moving joints are: {', '.join(moving)}"
        )
    explicit = set(spec.locked_joints) - keep
    support = {int(j) for j in full_model.supports[int(full_model.frames[frame_id].parentJoint)]}
    automatic = []
    for k in range(1, full_model.njoints):
        name = full_model.names[k]
        if name in explicit or full_model.joints[k].nv == 0:
            continue
        if name in mimic:
            if k in support or name in keep:
                where = "is on the task chain" if k in support else "is kept by --keep-joints"
                raise RobotLoadError(
                    f"{spec.urdf_path}: joint {name!r} mimics {mimic[name]!r} and {where}: "
                    "mimic joints are not supported yet (make it fixed, or an independent joint, "
                    "in the URDF)"
                )
            automatic.append(name)
        elif k not in support and name not in keep:
            automatic.append(name)
    explicit_ordered = [n for n in names if n in explicit]
    return tuple(explicit_ordered), tuple(automatic)


def load_robot(spec: RobotSpec) -> LoadedRobot:
    """Build the constant Pinocchio model of `spec`: check the URDF's physical validity, lock the
    spec's joints and those off the task chain, set gravity, find the frame.

    Raises PhysicallyInvalidModelError (a RobotLoadError) naming a bad link or joint,
    RobotLoadError for an unsupported joint type or a mimic joint on the chain,
    FrameNotFoundError listing the frames."""
    import pinocchio as pin

    from adaptive_tracking.model.joint_coordinates import joint_kind, unsupported_joints

    urdf_path = Path(spec.urdf_path)
    facts = read_urdf_facts(urdf_path) if urdf_path.is_file() else None
    full_model = build_pinocchio_model(urdf_path, spec.repair_inertia)
    warnings = facts.warnings if facts is not None else ()
    if spec.repair_inertia and facts is not None:  # the triangle warning becomes what was done
        warnings = repaired_urdf_text(urdf_path)[1]
    axes = spec.task_axes if spec.orientation and not spec.task_axes else parse_task_axes(spec.task_axes)
    if not full_model.existFrame(spec.task_frame):
        names = sorted({f.name for f in full_model.frames if f.name != "universe"})
        raise FrameNotFoundError(
            f"{spec.urdf_path}: no frame {spec.task_frame!r}; frames are: {', '.join(names)}"
        )
    q_reference = pin.neutral(full_model)
    explicit, automatic = _joints_to_lock(full_model, spec, find_frame(full_model, spec.task_frame), facts)
    locked = [full_model.names[k] for k in range(1, full_model.njoints)
              if full_model.names[k] in set(explicit) | set(automatic)]
    if locked:
        ids = [full_model.getJointId(j) for j in locked]
        model = pin.buildReducedModel(full_model, ids, q_reference)
    else:
        model = full_model
    bad = unsupported_joints(model)
    if bad:
        name, kind = bad[0]
        urdf_kind = facts.joint_types.get(name) if facts is not None else None
        described = f"a {urdf_kind} joint" if urdf_kind else f"a {joint_kind(kind)} joint"
        raise RobotLoadError(
            f"{spec.urdf_path}: joint {name!r} is {described} ({kind}): only revolute, continuous "
            "and prismatic joints are supported on the task chain"
        )
    if model.nv == 0:
        raise RobotLoadError(f"{spec.urdf_path}: the robot has no movable joint")
    check_every_joint_moves_mass(model, urdf_path)
    model.gravity.linear = np.asarray(spec.gravity, dtype=float)
    frame_id = find_frame(model, spec.task_frame)
    task_rows = np.array([AXIS_INDEX[c] for c in axes] + ([3, 4, 5] if spec.orientation else []),
                         dtype=int)
    return LoadedRobot(spec=spec, model=model, frame_id=frame_id, task_rows=task_rows,
                       q_locked_reference=q_reference, locked_joints=tuple(locked),
                       auto_locked_joints=automatic,
                       warnings=warnings)


def locked_joint_names(spec: RobotSpec) -> tuple[str, ...]:
    """Every joint `load_robot(spec)` locks (explicit and off the task chain), in model order:
    what a display model of the same URDF must lock to match the loaded robot's q."""
    return load_robot(spec).locked_joints


def load(
    name_or_path: str | os.PathLike,
    frame: str | None = None,
    task: str | None = None,
    gravity: str | tuple | None = None,
    keep_joints: str | tuple | list | None = None,
    repair_inertia: bool | None = None,
) -> LoadedRobot:
    """`resolve_robot` then `load_robot`: the one call most users need. `keep_joints`: joints
    off the task chain to control anyway ('all', 'a,b' or a sequence of names);
    `repair_inertia`: see `RobotSpec.repair_inertia`."""
    return load_robot(
        resolve_robot(name_or_path, frame=frame, task=task, gravity=gravity, keep_joints=keep_joints,
                      repair_inertia=repair_inertia)
    )


def sample_configurations(model, count: int, seed: int, margin: float = 0.0) -> np.ndarray:
    """`count` valid configurations (count, nq), uniform in the readable joint coordinates
    within the joint limits (rad or m): `JointCoordinates(model).random_configurations`.

    Infinite, absent or empty limits, and continuous joints, use [-pi, pi]; a continuous joint's
    (cos, sin) is always on the unit circle. `margin` shrinks each range by that fraction at both
    ends. For a model without continuous joints the draws are the same as they always were.
    """
    from adaptive_tracking.model.joint_coordinates import JointCoordinates

    return JointCoordinates(model).random_configurations(count, seed, margin)
