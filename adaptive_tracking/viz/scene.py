"""Scene helpers shared by replays and the live view: the robot's visual model (its meshes as
compact meshcat geometry come from `viz.meshes`), body poses over time, path lines, text labels, the camera, and a
meshcat "window" that records commands with no server at all.

Design:
- A robot is drawn as one scene node per *moving body* (a joint that carries visual geometry);
  its visual geometries are static children placed relative to the joint frame. Animating a
  robot therefore means animating one transform per moving body, nothing else.
- Visual geometry only (never collision). Meshes come from Pinocchio's loaded geometry (coal
  BVH, already scaled) and are sent as float32/uint32 buffers, optionally simplified by vertex
  clustering (`mesh_resolution`, metres), which keeps replays light.
- The space robot (a spec with `display_urdf_path`) is drawn as the physical free-floating
  robot: models and configurations come from `adaptive_tracking.space_robot`.

This module is long because the scene helpers are shared by the replay and the live
view and are only used together; meshes live in `viz.meshes`, the replay format in
`viz.replay_html`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from adaptive_tracking.exceptions import RobotLoadError
from adaptive_tracking.model.robots import AXIS_INDEX, RobotSpec
from adaptive_tracking.viz.meshes import (
    _geometry_classes,
    color_int,
    meshcat_geometry,
    simplify_mesh,
)

# Distinguishable colours (0xRRGGBB) for runs shown together; the desired path is green.
RUN_COLORS = (0xD62728, 0x1F77B4, 0x9467BD, 0xFF7F0E, 0x8C564B, 0xE377C2)
DESIRED_COLOR = 0x2CA02C
DEFAULT_MESH_RESOLUTION = 0.002  # m: vertex-clustering cell for visual meshes (None: full)


# --------------------------------------------------------------------------- recorder


class SceneRecorder:
    """A meshcat window that records commands instead of sending them to a server.

    `meshcat.Visualizer(window=SceneRecorder())` accepts the usual calls (set_object,
    set_transform, set_property, delete); the last state per path is kept in a
    `meshcat.servers.tree.SceneTree` exactly like meshcat's own server does, and
    `commands()` returns the msgpack-encoded commands that rebuild the scene.
    """

    def __init__(self) -> None:
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self.animation: bytes | None = None
        self.web_url = None
        self.server_proc = None

    def send(self, command) -> None:
        self.send_lowered(command.lower())

    def send_lowered(self, data: dict) -> None:
        """Record an already lowered command (a dict with `type` and `path`)."""
        import umsgpack
        from meshcat.servers.tree import SceneTree, find_node

        packed = umsgpack.packb(data)
        kind = data["type"]
        path = [p for p in str(data.get("path", "")).split("/") if p]
        if kind == "set_animation":
            self.animation = packed
            return
        if kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = SceneTree()
            return
        node = find_node(self.tree, path)
        if kind == "set_object":
            node.object = packed
            node.properties = []
        elif kind == "set_transform":
            node.transform = packed
        elif kind == "set_property":
            node.properties.append(packed)
        else:
            raise ValueError(f"unsupported meshcat command {kind!r}")

    def commands(self) -> list[bytes]:
        """Commands in scene-tree order (objects, properties, transforms), animation last."""
        from meshcat.servers.tree import walk

        out: list[bytes] = []
        for node in walk(self.tree):
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
        if self.animation is not None:
            out.append(self.animation)
        return out


def import_meshcat():
    """`import meshcat`, without the DeprecationWarning its server module raises on import
    (pyzmq's `zmq.eventloop.ioloop`), which would otherwise reach every command's output."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import meshcat
        import meshcat.visualizer  # noqa: F401  (imports meshcat.servers.zmqserver)
    return meshcat


def recording_visualizer():
    """(meshcat.Visualizer, SceneRecorder): a visualizer that needs no server."""
    meshcat = import_meshcat()

    recorder = SceneRecorder()
    return meshcat.Visualizer(window=recorder), recorder


# --------------------------------------------------------------------------- display robot


@dataclass
class DisplayRobot:
    """The model drawn for a robot: a Pinocchio model with its VISUAL geometry model, the
    moving bodies (joint ids carrying geometry) and how to map the control model's
    configuration q (n,) to this model's configuration (nq,)."""

    spec: RobotSpec
    model: object  # pin.Model
    visual: object  # pin.GeometryModel (VISUAL)
    moving_joints: list[int]
    floating: bool = False
    data: object = field(default=None, repr=False)
    _coordinates: object = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.data is None:
            self.data = self.model.createData()

    def configurations(self, q: np.ndarray) -> np.ndarray:
        """Logged joint coordinates (T, n: readable angles, rad or m, as the simulator logs
        them) -> display configurations (T, nq): a continuous joint becomes (cos, sin) through
        `JointCoordinates(display model).configuration`. Rows that already are configurations
        (T, nq with nq != n: what a live observer receives from the plant) pass through."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if self.floating:
            from adaptive_tracking import space_robot

            return np.atleast_2d(np.asarray(space_robot.floating_configuration(q), dtype=float))
        if q.shape[1] == self.model.nq and self.model.nq != self.model.nv:
            return q.copy()
        if q.shape[1] != self.model.nv:
            raise ValueError(
                f"{self.spec.name}: q has {q.shape[1]} columns, the drawn robot has "
                f"{self.model.nv} joints ({', '.join(self.coordinates.joint_names)})"
            )
        return self.coordinates.configuration(q)

    @property
    def coordinates(self):
        """`JointCoordinates` of the drawn model (built once)."""
        if self._coordinates is None:
            from adaptive_tracking.model.joint_coordinates import JointCoordinates

            self._coordinates = JointCoordinates(self.model)
        return self._coordinates

    def unwrapped(self, q: np.ndarray) -> np.ndarray:
        """Logged angles (T, n) with each continuous joint's angle unwrapped (logs hold it in
        (-pi, pi]), so resampling between frames never spins the joint the long way round."""
        q = np.array(np.atleast_2d(q), dtype=float)
        if self.floating or q.shape[1] != self.model.nv:
            return q
        mask = self.coordinates.continuous
        if mask.any() and len(q) > 1:
            q[:, mask] = np.unwrap(q[:, mask], axis=0)
        return q

    def body_poses(self, q_display: np.ndarray) -> np.ndarray:
        """World placements (T, B, 4, 4) of the moving bodies for display configurations."""
        import pinocchio as pin

        q_display = np.atleast_2d(q_display)
        poses = np.empty((len(q_display), len(self.moving_joints), 4, 4))
        for k, qk in enumerate(q_display):
            pin.forwardKinematics(self.model, self.data, qk)
            for b, joint in enumerate(self.moving_joints):
                poses[k, b] = self.data.oMi[joint].homogeneous
        return poses

    def joint_name(self, joint: int) -> str:
        return str(self.model.names[joint])


def _floating_models(urdf_path):
    try:
        from adaptive_tracking import space_robot

        return space_robot.floating_robot_models(urdf_path)
    except (ImportError, AttributeError) as error:
        raise RobotLoadError(
            "drawing the space robot needs adaptive_tracking.space_robot.floating_robot_models "
            f"and floating_configuration ({error})"
        ) from error


def stick_figure(model) -> object:
    """A visual GeometryModel for a URDF whose meshes cannot be loaded: a sphere at every
    joint and a rod from each joint to its children, sized by the robot's link lengths."""
    import coal
    import pinocchio as pin

    visual = pin.GeometryModel()
    offsets = [np.asarray(model.jointPlacements[j].translation) for j in range(1, model.njoints)]
    offsets += [np.asarray(f.placement.translation) for f in model.frames
                if f.type == pin.FrameType.BODY]
    longest = max((float(np.linalg.norm(o)) for o in offsets), default=0.1)
    radius = max(0.005, 0.06 * longest)
    color = np.array([0.55, 0.6, 0.7, 1.0])

    def joint_frame(joint: int) -> int:
        # buildReducedModel re-maps each object's parentFrame: an unset one (the largest
        # unsigned integer) indexes past the frames and crashes it
        if joint == 0:
            return 0
        return int(model.getFrameId(model.names[joint], pin.FrameType.JOINT))

    def add(name, parent, placement, shape):
        geometry = pin.GeometryObject(name, parent, placement, shape, "", np.ones(3), False,
                                      color)
        geometry.parentFrame = joint_frame(parent)
        visual.addGeometryObject(geometry)

    def rod(name, parent, start, end):
        vector = np.asarray(end) - np.asarray(start)
        length = float(np.linalg.norm(vector))
        if length < 1e-6:
            return
        z = vector / length
        helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        rotation = np.column_stack([x, np.cross(z, x), z])
        placement = pin.SE3(rotation, (np.asarray(start) + np.asarray(end)) / 2.0)
        add(name, parent, placement, coal.Cylinder(0.6 * radius, length))

    for j in range(1, model.njoints):
        add(f"joint_{model.names[j]}", j, pin.SE3.Identity(), coal.Sphere(radius))
        rod(f"rod_{model.names[j]}", int(model.parents[j]), np.zeros(3),
            model.jointPlacements[j].translation)
    for frame in model.frames:
        if frame.type == pin.FrameType.BODY and frame.parentJoint > 0:
            rod(f"rod_{frame.name}", int(frame.parentJoint), np.zeros(3), frame.placement.translation)
    return visual


def _locked_joint_names(spec: RobotSpec) -> tuple[str, ...]:
    """The joints `robots.load` removes for `spec` (its own and the automatic off-chain ones);
    the spec's own list when the URDF does not load as a controlled robot (drawing still works)."""
    from adaptive_tracking.model import robots
    from adaptive_tracking.exceptions import AdaptiveTrackingError

    try:
        return tuple(robots.locked_joint_names(spec))
    except AdaptiveTrackingError:
        return tuple(spec.locked_joints)


def display_robot(spec: RobotSpec) -> DisplayRobot:
    """Build the visual model drawn for `spec` (its geometry from `viz.visual_cache` when the
    URDF was drawn before; reading panda's meshes again costs ~0.6 s).
    A URDF whose visual meshes cannot be found is drawn as a stick figure (with a warning)."""
    import sys

    import pinocchio as pin

    from adaptive_tracking.viz import visual_cache

    floating = spec.display_urdf_path is not None
    if floating:
        model, visual = _floating_models(spec.display_urdf_path)
    else:
        urdf = Path(spec.urdf_path)
        if not urdf.is_file():
            raise RobotLoadError(f"URDF file not found: {urdf}")
        try:
            model = pin.buildModelFromUrdf(str(urdf))
        except (ValueError, RuntimeError, OSError) as error:
            first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            raise RobotLoadError(f"{urdf}: not a valid URDF ({first})") from error
        try:
            visual = visual_cache.visual_geometry(model, urdf, spec.package_dirs)
        except (ValueError, RuntimeError, OSError) as error:
            first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            print(f"warning: {urdf}: visual geometry unavailable ({first}); drawing a stick "
                  "figure", file=sys.stderr)
            visual = stick_figure(model)
        # a URDF that gives some moving links no visual geometry (hand-written or kinematic-only
        # files) would be drawn with those links invisible: give them stick-figure parts
        drawn = {int(g.parentJoint) for g in visual.geometryObjects}
        bare = set(range(1, model.njoints)) - drawn
        if bare:
            # keep the figure alive while reading it (`.geometryObjects` is a view into it)
            figure = stick_figure(model)
            for k in range(len(figure.geometryObjects)):
                part = figure.geometryObjects[k]
                if int(part.parentJoint) in bare:
                    visual.addGeometryObject(part)
        # lock what the loaded robot locks: the spec's joints AND those off the task chain
        # (fingers, mimic joints), so the drawn model has the logged joints, in their order
        locked = _locked_joint_names(spec)
        if locked:
            ids = [model.getJointId(j) for j in locked if model.existJointName(j)]
            model, visuals = pin.buildReducedModel(model, [visual], ids, pin.neutral(model))
            visual = visuals[0]
    carrying = sorted({int(g.parentJoint) for g in visual.geometryObjects})
    moving = [j for j in carrying if j > 0]
    return DisplayRobot(spec=spec, model=model, visual=visual, moving_joints=moving,
                        floating=floating)


def _node_name(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text) or "_"


def draw_robot(vis, robot: DisplayRobot, resolution: float | None = DEFAULT_MESH_RESOLUTION,
               opacity: float = 1.0) -> dict[int, object]:
    """Add the robot's visual geometry under `vis` (one child node per body). Returns
    {joint id: visualizer of the body node}; joint 0 (the fixed world) is included when it
    carries geometry."""
    import meshcat.geometry as mg

    nodes: dict[int, object] = {}
    used_names: set[str] = set()
    for index, geometry_object in enumerate(robot.visual.geometryObjects):
        joint = int(geometry_object.parentJoint)
        if joint not in nodes:
            nodes[joint] = vis[_node_name(robot.joint_name(joint))]
        converted = meshcat_geometry(geometry_object, resolution)
        if converted is None:
            continue
        geometry, intrinsic = converted
        name = _node_name(geometry_object.name)
        while name in used_names:
            name += f"_{index}"
        used_names.add(name)
        rgba = np.asarray(geometry_object.meshColor, dtype=float)
        alpha = float(rgba[3]) * opacity if rgba.size == 4 else opacity
        material = mg.MeshLambertMaterial(color=color_int(rgba), opacity=alpha)
        child = nodes[joint][name]
        child.set_object(geometry, material)
        child.set_transform(geometry_object.placement.homogeneous @ intrinsic)
    return nodes


# --------------------------------------------------------------------------- paths, labels


def task_points_3d(robot: DisplayRobot | None, spec: RobotSpec, points: np.ndarray,
                   fill: np.ndarray | None = None) -> np.ndarray:
    """Task-space points (T, m) on the spec's task axes -> (T, 3) world points; the axes the
    task leaves out are taken from `fill` (T, 3) when given, else 0."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    out = np.zeros((len(points), 3)) if fill is None else np.array(fill, dtype=float, copy=True)
    for column, axis in enumerate(spec.task_axes):
        out[:, AXIS_INDEX[axis]] = points[:, column]
    return out


def frame_positions(robot: DisplayRobot, q_display: np.ndarray) -> np.ndarray | None:
    """World position (T, 3) in m of the spec's task frame in the drawn model, for display
    configurations (T, nq); None when the drawn model lacks the frame. Used for the axes a
    planar task leaves out when paths are drawn in 3D."""
    import pinocchio as pin

    from adaptive_tracking.model.robots import find_frame

    name = robot.spec.task_frame
    if not robot.model.existFrame(name):
        return None
    frame = find_frame(robot.model, name)
    q_display = np.atleast_2d(q_display)
    out = np.empty((len(q_display), 3))
    for k, qk in enumerate(q_display):
        pin.forwardKinematics(robot.model, robot.data, qk)
        out[k] = pin.updateFramePlacement(robot.model, robot.data, frame).translation
    return out


def draw_line(vis, points: np.ndarray, color: int) -> None:
    """A polyline through points (T, 3) in m."""
    import meshcat.geometry as mg

    finite = np.asarray(points, dtype=float)
    finite = finite[np.all(np.isfinite(finite), axis=1)]
    if len(finite) < 2:
        return
    vis.set_object(mg.Line(mg.PointsGeometry(finite.T.astype(np.float32)),
                           mg.LineBasicMaterial(color=color)))


def draw_label(vis, text: str, position, size: float, top_view: bool) -> None:
    """A text plane at `position` (m): lying flat for top views, else upright facing +x."""
    import meshcat.geometry as mg

    TextTexture, Plane = _geometry_classes()
    material = mg.MeshBasicMaterial(map=TextTexture(text), transparent=True, opacity=1.0,
                                    color=0xFFFFFF)
    vis.set_object(mg.Mesh(Plane(size, size), material))
    placement = np.eye(4)
    if not top_view:
        # local x (text's right) -> world +y, local y (text's up) -> world +z, normal -> +x
        placement[:3, :3] = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])
    placement[:3, 3] = position
    vis.set_transform(placement)


def frame_scene(vis, root, center, extent: float, top_view: bool, floor: bool) -> None:
    """Frame the scene: shift `root` (the node holding all runs) so `center` (m) sits at the
    world origin, where meshcat's orbit controls look (they always aim at the world origin;
    moving the camera's parent does not move their target), and place the camera at a
    distance that shows `extent` (m). meshcat's own grid and axes are hidden (they would cut
    through the shifted scene); `floor` draws a grid on the true floor (z = 0) instead."""
    import meshcat.geometry as mg

    center = np.asarray(center, dtype=float)
    shift = np.eye(4)
    shift[:3, 3] = -center
    root.set_transform(shift)
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    # meshcat's gradient background renders wrongly once its colours change; the page's CSS
    # background shows through the transparent canvas instead.
    vis["/Background"].set_property("visible", False)
    # meshcat's camera has a 75 degree vertical field of view: at distance d it shows about
    # 1.5 d vertically and 2 d across a landscape window.
    # The extent spans body origins and paths; the bodies' geometry reaches further: pad it.
    distance = 0.65 * extent + 0.5 if top_view else 1.1 * extent + 0.3
    world = np.array([0.0, -0.3, 1.0]) if top_view else np.array([1.0, 0.3, 0.5])
    world = distance * world / np.linalg.norm(world)
    # The camera sits in meshcat's y-up "rotated" frame: world (X, Y, Z) -> (X, Z, -Y).
    vis["/Cameras/default/rotated/<object>"].set_property(
        "position", [float(world[0]), float(world[2]), float(-world[1])])
    if floor:
        half = 0.75 * extent + 0.2
        step = next(s for s in (0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 5.0) if 2 * half / s <= 24)
        ticks = np.arange(-np.ceil(half / step), np.ceil(half / step) + 1) * step
        xs = np.round(center[0] / step) * step + ticks
        ys = np.round(center[1] / step) * step + ticks
        segments = []
        for x in xs:
            segments += [[x, ys[0], 0.0], [x, ys[-1], 0.0]]
        for y in ys:
            segments += [[xs[0], y, 0.0], [xs[-1], y, 0.0]]
        root["floor"].set_object(mg.LineSegments(
            mg.PointsGeometry(np.asarray(segments, dtype=np.float32).T),
            mg.LineBasicMaterial(color=0x9AA4B2)))


def is_planar_top_view(spec: RobotSpec) -> bool:
    """Planar tasks (no z axis) are seen best from above."""
    return "z" not in spec.task_axes


def quaternions_xyzw(rotations: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) as (x, y, z, w), with the
    sign kept continuous along the first axis so interpolation never takes the long way."""
    import pinocchio as pin

    flat = rotations.reshape(-1, 3, 3)
    quats = np.array([pin.Quaternion(R).coeffs() for R in flat]).reshape(rotations.shape[:-2] + (4,))
    if quats.ndim >= 2 and len(quats) > 1:
        # Frame k is flipped when it points away from frame k-1 as kept: with d_k the dot
        # product of the quaternions as computed, its flip is the previous flip XOR d_k < 0,
        # except that d_k == 0 (never away) keeps it unflipped. So the flips are the parity of
        # the d < 0 counts since the last d == 0, in one pass instead of a loop over frames.
        dots = np.sum(quats[1:] * quats[:-1], axis=-1)
        negative = np.concatenate([np.zeros_like(dots[:1], dtype=bool), dots < 0])
        zero = np.concatenate([np.ones_like(dots[:1], dtype=bool), dots == 0])
        counts = np.cumsum(negative, axis=0)
        frames = np.arange(len(quats)).reshape((-1,) + (1,) * (counts.ndim - 1))
        last_zero = np.maximum.accumulate(np.where(zero, frames, 0), axis=0)
        since = counts - np.take_along_axis(counts, last_zero, axis=0)
        quats[since % 2 == 1] *= -1.0
    return quats


def reach_extent(points: np.ndarray) -> float:
    """Diameter-like size (m) of a cloud of points (N, 3)."""
    points = np.asarray(points, dtype=float)
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) == 0:
        return 1.0
    return float(max(np.max(np.ptp(points, axis=0)), 0.1))


def sanitize(text: str) -> str:
    """A scene-path-safe name for a label."""
    return _node_name(text)


__all__ = [
    "SceneRecorder", "recording_visualizer", "DisplayRobot", "display_robot", "draw_robot",
    "draw_line", "draw_label", "frame_scene", "frame_positions", "task_points_3d", "simplify_mesh",
    "quaternions_xyzw", "RUN_COLORS", "DESIRED_COLOR", "DEFAULT_MESH_RESOLUTION",
]
