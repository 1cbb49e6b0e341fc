"""Robots: a URDF plus a task frame, task axes and gravity, loaded as a Pinocchio model.

A `RobotSpec` says *what* the robot is (file, frame, axes, gravity, joints held fixed);
`load_robot` turns it into a `LoadedRobot` holding the constant Pinocchio `Model` (built once)
and the index of the task frame. The registry names the paper's space robot and a few arms of
`example-robot-data`; any other URDF is loaded by path with `--frame` (and `--task`).

example-robot-data 6.x on PyPI ships data only (no Python loader): its robots are found through
the package's installed-file metadata, never through a hard-coded path.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import os
import sys
import tempfile
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from adaptive_tracking.exceptions import FrameNotFoundError, RobotLoadError, TaskSpecError

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
EARTH_GRAVITY = (0.0, 0.0, -9.81)


@dataclass(frozen=True)
class RobotSpec:
    """What a robot is, before loading. Units: gravity in m/s^2 (world frame)."""

    name: str
    urdf_path: Path
    task_frame: str
    task_axes: str = "xyz"
    gravity: tuple[float, float, float] = EARTH_GRAVITY
    locked_joints: tuple[str, ...] = ()
    package_dirs: tuple[Path, ...] = ()
    # A URDF of the physical robot to draw in replays when `urdf_path` is an equivalent model
    # (the space robot's fixed-base equivalent arm vs. its free-floating base and links).
    display_urdf_path: Path | None = None
    description: str = ""
    # A comfortable, well-conditioned posture away from the joint limits (rad or m), where the
    # default trajectory is centred; None: the placement searches for one.
    ready_pose: tuple[float, ...] | None = None

    def with_overrides(
        self,
        task_frame: str | None = None,
        task_axes: str | None = None,
        gravity: tuple[float, float, float] | None = None,
    ) -> "RobotSpec":
        return replace(
            self,
            task_frame=task_frame if task_frame is not None else self.task_frame,
            task_axes=task_axes if task_axes is not None else self.task_axes,
            gravity=tuple(gravity) if gravity is not None else self.gravity,
        )


@dataclass
class LoadedRobot:
    """A loaded robot: the constant Pinocchio model plus where the task lives in it.

    `model` has the locked joints removed and the spec's gravity set. `task_rows` selects the
    task axes from a world-frame position or linear velocity (3,) -> (m,).
    """

    spec: RobotSpec
    model: "object"  # pinocchio.Model (typed loosely to keep this module importable cheaply)
    frame_id: int
    task_rows: np.ndarray
    q_locked_reference: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def n(self) -> int:
        return int(self.model.nv)

    @property
    def m(self) -> int:
        return int(self.task_rows.size)

    def frame_names(self) -> list[str]:
        return [frame.name for frame in self.model.frames]


# --------------------------------------------------------------------------- locations


def project_urdf_dir() -> Path:
    """The project's own `urdf/` folder: ADAPTIVE_TRACKING_URDF_DIR, else the source checkout's
    top-level `urdf/`, else the copy a regular install puts under <prefix>/share."""
    override = os.environ.get("ADAPTIVE_TRACKING_URDF_DIR")
    candidates = [Path(override)] if override else []
    candidates += [
        Path(__file__).resolve().parent.parent / "urdf",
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


def parse_task_axes(text: str) -> str:
    """Validate task axes: a non-empty string of distinct letters from x, y, z ('xy', 'xyz')."""
    axes = text.strip().lower()
    if not axes or any(c not in AXIS_INDEX for c in axes) or len(set(axes)) != len(axes):
        raise TaskSpecError(
            f"bad task axes {text!r}: use distinct letters from x, y, z such as 'xy' or 'xyz'"
        )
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
) -> RobotSpec:
    """A registered name, or a URDF path (then `frame` is required), with optional overrides.

    Raises RobotLoadError for an unknown name or missing file, TaskSpecError for bad axes or
    gravity. The returned spec has concrete file paths.
    """
    registry = _registry()
    text = os.fspath(name_or_path)
    task_axes = parse_task_axes(task) if task is not None else None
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
        return spec.with_overrides(frame, task_axes, gravity_vector)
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
        task_axes=task_axes or "xyz",
        gravity=gravity_vector or EARTH_GRAVITY,
        package_dirs=(path.resolve().parent,),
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


def _build_pinocchio_model(urdf_path: Path):
    import pinocchio as pin

    if not urdf_path.is_file():
        raise RobotLoadError(f"URDF file not found: {urdf_path}")
    native_messages: list[str] = []
    try:
        with _native_stderr_captured(native_messages):
            model = pin.buildModelFromUrdf(str(urdf_path))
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


def load_robot(spec: RobotSpec) -> LoadedRobot:
    """Build the constant Pinocchio model of `spec`: lock joints, set gravity, find the frame."""
    import pinocchio as pin

    full_model = _build_pinocchio_model(Path(spec.urdf_path))
    q_reference = pin.neutral(full_model)
    if spec.locked_joints:
        unknown = [j for j in spec.locked_joints if not full_model.existJointName(j)]
        if unknown:
            raise RobotLoadError(f"{spec.urdf_path}: no joint(s) {unknown} to lock")
        ids = [full_model.getJointId(j) for j in spec.locked_joints]
        model = pin.buildReducedModel(full_model, ids, q_reference)
    else:
        model = full_model
    if model.nq != model.nv:
        raise RobotLoadError(
            f"{spec.urdf_path}: joints with nq != nv (continuous or spherical joints) are not "
            "supported; make them revolute with limits"
        )
    if model.nv == 0:
        raise RobotLoadError(f"{spec.urdf_path}: the robot has no movable joint")
    model.gravity.linear = np.asarray(spec.gravity, dtype=float)
    axes = parse_task_axes(spec.task_axes)
    if not model.existFrame(spec.task_frame):
        names = sorted({f.name for f in model.frames if f.name != "universe"})
        raise FrameNotFoundError(
            f"{spec.urdf_path}: no frame {spec.task_frame!r}; frames are: {', '.join(names)}"
        )
    frame_id = find_frame(model, spec.task_frame)
    task_rows = np.array([AXIS_INDEX[c] for c in axes], dtype=int)
    return LoadedRobot(spec=spec, model=model, frame_id=frame_id, task_rows=task_rows,
                       q_locked_reference=q_reference)


def load(
    name_or_path: str | os.PathLike,
    frame: str | None = None,
    task: str | None = None,
    gravity: str | tuple | None = None,
) -> LoadedRobot:
    """`resolve_robot` then `load_robot`: the one call most users need."""
    return load_robot(resolve_robot(name_or_path, frame=frame, task=task, gravity=gravity))


def sample_configurations(model, count: int, seed: int, margin: float = 0.0) -> np.ndarray:
    """`count` configurations uniformly within the joint limits (rad or m), shape (count, nq).

    Infinite or absent limits are replaced by [-pi, pi] (pin.randomConfiguration returns NaN on
    them). `margin` shrinks each range by that fraction at both ends.
    """
    lower = np.array(model.lowerPositionLimit, dtype=float)
    upper = np.array(model.upperPositionLimit, dtype=float)
    bad = ~np.isfinite(lower) | ~np.isfinite(upper) | (upper <= lower) | (np.abs(upper - lower) > 1e6)
    lower[bad], upper[bad] = -np.pi, np.pi
    span = upper - lower
    lower, upper = lower + margin * span, upper - margin * span
    rng = np.random.default_rng(seed)
    return lower + (upper - lower) * rng.random((count, model.nq))
