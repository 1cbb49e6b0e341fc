"""Scenarios on any arm: the TRUE plant versus what the controller KNOWS, and where to track.

A scenario is the experiment a control engineer sets up on a real arm:

- **Truth** (`build_true_plant`): the nominal URDF's Pinocchio model plus a payload (a solid
  sphere of `payload_mass` kg) rigidly held at a tool tip `tool_offset` (m, in the task frame)
  beyond the task frame, optionally with seeded perturbations of the link lengths (a stress test
  of unmodelled dynamics: the dynamic regressor has the nominal geometry built in, so V2 is then
  only approximately a Lyapunov function). Its task point is the tool tip. The plant is edited
  through Pinocchio's model API (a deep copy of the nominal `pin.Model`: payload inertia added
  to the parent joint's inertia, a new frame for the tool tip, joint placements scaled), not by
  rewriting the URDF with yourdfpy: the nominal model already has its fixed
  links merged and its locked joints removed, so editing it keeps the joint tree identical to the
  controller's model by construction (the base-parameter maps apply unchanged), is exact (no
  float formatting round trip), and costs microseconds. `adaptive_tracking.urdf_edit` writes
  the same truth as a URDF with yourdfpy (tool tip, payload, scaled lengths): `run` saves it as
  DIR/true_robot.urdf and its replay draws it; tests/test_urdf_edit.py checks that this edit
  and that URDF give the same dynamics and tool tip.
- **Knowledge** (`nominal_estimates`): the controller is built from the nominal `LoadedRobot`
  only; its initial estimates are the nominal parameters off by `param_error` (seeded,
  multiplicative, physically valid: masses, centre-of-mass offsets and rotational inertias scaled
  by factors in [1 - e, 1 + e]; lengths by [1 - e/3, 1 + e/3] unless told otherwise) and carry no
  payload and no tool: the tool offset is an unknown kinematic parameter
  (`PinocchioControlModel(..., unknown_tool_offset=True)`).
- **Truth for the Lyapunov function**: the true model mapped through the controller model's
  `true_dynamic_parameters` / `true_kinematic_parameters` (only the simulator sees it).
- **Placement** (`place_trajectory`): a comfortable rest posture, a trajectory centred on its
  tool point, a check along the whole path (inverse kinematics of the TRUE arm at every sample:
  in reach, within joint limits, smallest singular value of the task Jacobian above a threshold),
  and a start at rest a few centimetres off the path with a smooth blend onto it. A path the arm
  cannot follow raises `TrajectoryError` naming the time, the point and the reason, before any
  simulation.
- **Disturbances** (`make_disturbance`): the paper's eq. 57 (exactly, on the space robot; on
  other arms rescaled joint by joint by effective inertia), constant or sinusoidal.

`build_scenario(ScenarioConfig(...))` assembles all of it with the default gains of
`adaptive_tracking.default_gains`; `Scenario.simulate()` and `Scenario.metrics(result)` run it.

Units: SI throughout (m, kg, kg m^2, rad, s).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from adaptive_tracking.exceptions import ParameterError, TrajectoryError

# A solid sphere of this radius models the payload (inertia 2/5 m r^2 about its centre).
PAYLOAD_RADIUS = 0.04  # m
TOOL_TIP_FRAME = "true_tool_tip"
# Comfortable, well-conditioned postures of the registered arms (rad), away from joint limits.
READY_POSES: dict[str, tuple[float, ...]] = {
    "panda": (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785),
    "ur5": (0.0, -1.2, 1.6, -1.97, -1.571, 0.0),
    "xarm7": (0.0, -0.3, 0.0, 1.2, 0.0, 1.5, 0.0),
    "z1": (0.0, 1.2, -1.2, 0.0, 0.0, 0.0),
    "space_robot_2link": (0.0, np.pi / 3, -2 * np.pi / 3),
}
# Refuse paths where the task Jacobian's smallest singular value falls below this fraction
# of the arm's reach (m/rad per m of reach): near there the damped inverse distorts tracking.
SINGULARITY_FRACTION = 0.02
IK_TOLERANCE = 1e-6  # m
TRAJECTORY_KINDS = ("circle", "figure8", "ptp")


# --------------------------------------------------------------------------- true plant


@dataclass
class TruePlant:
    """The truth: a Pinocchio model (payload merged) and its task point (the tool tip)."""

    model: Any  # pinocchio.Model
    frame_id: int  # the tool-tip frame in `model`
    task_rows: np.ndarray
    payload_mass: float  # kg
    tool_offset: np.ndarray  # (3,) m, in the nominal task frame
    length_factors: np.ndarray  # multiplicative factors of the support's joint placements
    effort_limit: np.ndarray  # (n,) N m (or N), from the URDF

    @property
    def n(self) -> int:
        return int(self.model.nv)


def parse_vector3(text: str | tuple | list | np.ndarray, what: str) -> np.ndarray:
    """'x,y,z' (or a 3-sequence) as a finite (3,) array; ParameterError naming `what`."""
    values = text.split(",") if isinstance(text, str) else list(np.asarray(text).ravel())
    try:
        vector = np.array([float(v) for v in values], dtype=float)
    except ValueError as error:
        raise ParameterError(f"bad {what} {text!r}: expected three numbers x,y,z") from error
    if vector.shape != (3,) or not np.all(np.isfinite(vector)):
        raise ParameterError(f"bad {what} {text!r}: expected three finite numbers x,y,z")
    return vector


def support_joints(model, frame_id: int) -> list[int]:
    """Joints from the root to the task frame's parent (universe excluded), root first."""
    parent = model.frames[frame_id].parentJoint
    return [int(j) for j in model.supports[parent]][1:]


def payload_inertia(mass: float, radius: float = PAYLOAD_RADIUS):
    """Spatial inertia of a solid sphere (kg, m) about its own centre."""
    import pinocchio as pin

    return pin.Inertia(mass, np.zeros(3), np.eye(3) * 0.4 * mass * radius**2)


def _scale_lengths(model, frame_id: int, factors: np.ndarray) -> None:
    """Scale the translations of the support's joint placements (factors[:-1]) and of the task
    frame's offset (factors[-1]) in place."""
    joints = support_joints(model, frame_id)
    for joint, factor in zip(joints, factors[:-1]):
        placement = model.jointPlacements[joint].copy()
        placement.translation = placement.translation * factor
        model.jointPlacements[joint] = placement
    frame = model.frames[frame_id]
    placement = frame.placement.copy()
    placement.translation = placement.translation * factors[-1]
    frame.placement = placement
    model.frames[frame_id] = frame


def default_tool_direction(loaded) -> np.ndarray:
    """Unit vector (in the task frame) pointing away from the task frame's parent joint: the
    natural axis of a tool held by the task frame (z for panda and ur5, x for z1 and the space
    robot); z when the frame sits on its joint's origin."""
    placement = loaded.model.frames[loaded.frame_id].placement
    outward = placement.rotation.T @ placement.translation
    norm = float(np.linalg.norm(outward))
    return outward / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])


def build_true_plant(
    loaded,
    payload_mass: float = 0.0,
    tool_offset: np.ndarray | tuple = (0.0, 0.0, 0.0),
    length_perturbation: float = 0.0,
    seed: int = 0,
) -> TruePlant:
    """The true robot: nominal model + payload sphere at the tool tip + perturbed lengths.

    `payload_mass` kg at `tool_offset` (m, expressed in the nominal task frame) beyond the task
    frame; `length_perturbation` f scales each support joint placement (and the task frame's
    offset) by a seeded factor in [1 - f, 1 + f]. The payload's spatial inertia, expressed in the
    parent joint's frame (`Inertia.se3Action` of the tool-tip placement), is added to that
    joint's inertia, exactly as a rigidly held body would be merged by the URDF parser.
    """
    import pinocchio as pin

    if not np.isfinite(payload_mass) or payload_mass < 0:
        raise ParameterError(f"payload mass must be >= 0 kg, got {payload_mass}")
    if not 0 <= length_perturbation < 1:
        raise ParameterError(f"length perturbation must be in [0, 1), got {length_perturbation}")
    offset = parse_vector3(tool_offset, "tool offset")
    model = pin.Model(loaded.model)  # deep copy: the nominal model stays untouched
    rng = np.random.default_rng([seed, 0x7A0E])
    joints = support_joints(model, loaded.frame_id)
    factors = 1.0 + rng.uniform(-length_perturbation, length_perturbation, len(joints) + 1)
    _scale_lengths(model, loaded.frame_id, factors)
    task_frame = model.frames[loaded.frame_id]
    parent = task_frame.parentJoint
    tip_in_parent = task_frame.placement * pin.SE3(np.eye(3), offset)
    tip_frame = pin.Frame(TOOL_TIP_FRAME, parent, loaded.frame_id, tip_in_parent,
                          pin.FrameType.OP_FRAME)
    tip_id = model.addFrame(tip_frame, False)
    if payload_mass > 0:
        model.inertias[parent] = model.inertias[parent] + payload_inertia(payload_mass).se3Action(
            tip_in_parent
        )
    return TruePlant(
        model=model,
        frame_id=int(tip_id),
        task_rows=np.asarray(loaded.task_rows, dtype=int).copy(),
        payload_mass=float(payload_mass),
        tool_offset=offset,
        length_factors=factors,
        effort_limit=np.array(model.effortLimit, dtype=float).copy(),
    )


# --------------------------------------------------------------------------- knowledge


def perturbed_nominal_model(
    loaded, inertial_error: float, length_error: float, seed: int
):
    """A copy of the nominal model with seeded multiplicative errors, still physically valid.

    Per body: mass, centre-of-mass offset and rotational inertia about the centre of mass each
    scaled by a factor in [1 - inertial_error, 1 + inertial_error] (a positive scaling of a
    valid rotational inertia keeps it positive definite and the triangle inequalities); per
    support joint placement and the task frame offset: a factor in [1 - length_error,
    1 + length_error]. No payload, no tool.
    """
    import pinocchio as pin

    for value, what in ((inertial_error, "inertial error"), (length_error, "length error")):
        if not np.isfinite(value) or not 0 <= value < 1:
            raise ParameterError(f"{what} must be in [0, 1), got {value}")
    model = pin.Model(loaded.model)
    rng = np.random.default_rng([seed, 0xE57])
    for k in range(1, model.njoints):
        inertia = model.inertias[k]
        f_mass, f_com, f_rot = 1.0 + rng.uniform(-inertial_error, inertial_error, 3)
        model.inertias[k] = pin.Inertia(
            inertia.mass * f_mass, inertia.lever * f_com, inertia.inertia * f_rot
        )
    joints = support_joints(model, loaded.frame_id)
    factors = 1.0 + rng.uniform(-length_error, length_error, len(joints) + 1)
    _scale_lengths(model, loaded.frame_id, factors)
    return model


def nominal_estimates(
    control_model,
    loaded,
    param_error: float,
    seed: int = 0,
    length_error: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Initial estimates (theta_k0, theta_d0): the nominal model's base parameters, off by
    `param_error` on inertial parameters and `length_error` (default param_error / 3) on lengths.
    Built from the nominal `loaded` only: the controller never sees the payload or the tool."""
    if not np.isfinite(param_error) or not 0 <= param_error < 1:
        raise ParameterError(f"parameter error must be in [0, 1), got {param_error}")
    length_error = param_error / 3 if length_error is None else length_error
    model = perturbed_nominal_model(loaded, param_error, length_error, seed)
    theta_k0 = np.asarray(control_model.true_kinematic_parameters(model, loaded.frame_id), float)
    theta_d0 = np.asarray(control_model.true_dynamic_parameters(model), float)
    return theta_k0, theta_d0


# --------------------------------------------------------------------------- kinematics helpers


class TaskKinematics:
    """Position of a frame along the task axes and its Jacobian, on one (true) model."""

    def __init__(self, model, frame_id: int, task_rows: np.ndarray) -> None:
        import pinocchio as pin

        self._pin = pin
        self.model = model
        self.data = model.createData()
        self.frame_id = int(frame_id)
        self.rows = np.asarray(task_rows, dtype=int)
        self.lower = np.array(model.lowerPositionLimit, dtype=float)
        self.upper = np.array(model.upperPositionLimit, dtype=float)
        bad = ~np.isfinite(self.lower) | ~np.isfinite(self.upper) | (self.upper <= self.lower)
        self.lower[bad], self.upper[bad] = -np.pi, np.pi

    def position(self, q: np.ndarray) -> np.ndarray:
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame_id].translation[self.rows].copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        pin = self._pin
        J = pin.computeFrameJacobian(
            self.model, self.data, q, self.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return J[self.rows].copy()

    def reach(self) -> float:
        """Upper bound (m) on the distance from the first joint's origin to the task point."""
        joints = support_joints(self.model, self.frame_id)
        lengths = [np.linalg.norm(self.model.jointPlacements[j].translation) for j in joints[1:]]
        lengths.append(np.linalg.norm(self.model.frames[self.frame_id].placement.translation))
        return float(sum(lengths))

    def base_point(self) -> np.ndarray:
        """The first support joint's origin in the world (it does not move with q)."""
        first = support_joints(self.model, self.frame_id)[0]
        return np.array(self.model.jointPlacements[first].translation)[self.rows]

    def solve_ik(
        self,
        target: np.ndarray,
        q_start: np.ndarray,
        q_rest: np.ndarray | None = None,
        iterations: int = 200,
        tolerance: float = IK_TOLERANCE,
    ) -> tuple[np.ndarray, float]:
        """Position IK by Levenberg-Marquardt within the joint limits (a step is kept only if it
        reduces the error; the damping adapts), then, on redundant arms, a few null-space steps
        towards `q_rest` that keep the point. Returns (q, residual norm in m)."""
        target = np.asarray(target, dtype=float)
        q = np.clip(np.array(q_start, dtype=float), self.lower, self.upper)
        n = q.size
        error = target - self.position(q)
        residual = float(np.linalg.norm(error))
        damping = 1e-4
        for _ in range(iterations):
            if residual < tolerance:
                break
            J = self.jacobian(q)
            JJt = J @ J.T
            step = J.T @ np.linalg.solve(JJt + damping * np.eye(JJt.shape[0]), error)
            largest = np.max(np.abs(step))
            if largest > 0.5:  # keep steps local
                step *= 0.5 / largest
            candidate = np.clip(q + step, self.lower, self.upper)
            candidate_error = target - self.position(candidate)
            candidate_residual = float(np.linalg.norm(candidate_error))
            if candidate_residual < residual:
                q, error, residual = candidate, candidate_error, candidate_residual
                damping = max(damping * 0.3, 1e-12)
            else:
                damping = damping * 10.0
                if damping > 1e6:
                    break
        if q_rest is not None and n > self.rows.size and residual < tolerance:
            q = self._posture_steps(target, q, np.asarray(q_rest, dtype=float), tolerance)
            residual = float(np.linalg.norm(target - self.position(q)))
        return q, residual

    def _posture_steps(self, target, q, q_rest, tolerance, steps: int = 5):
        """Move towards q_rest in the Jacobian's null space, re-projecting onto the target;
        a step that loses the target is undone."""
        for _ in range(steps):
            J = self.jacobian(q)
            JJt = J @ J.T
            J_pinv = J.T @ np.linalg.solve(JJt + 1e-12 * np.eye(JJt.shape[0]), np.eye(J.shape[0]))
            move = (np.eye(q.size) - J_pinv @ J) @ (0.2 * (q_rest - q))
            candidate = np.clip(q + move, self.lower, self.upper)
            error = target - self.position(candidate)
            candidate = np.clip(candidate + J_pinv @ error, self.lower, self.upper)
            if np.linalg.norm(target - self.position(candidate)) < tolerance:
                q = candidate
            else:
                break
        return q


# --------------------------------------------------------------------------- placement


def comfortable_configuration(
    kinematics: TaskKinematics, robot_name: str, seed: int = 0, candidates: int = 64
) -> np.ndarray:
    """A rest posture: the registered robot's ready pose, or else the best of `candidates`
    seeded samples (20% away from the joint limits) by the smallest singular value of the task
    Jacobian (distance from singularity) minus a penalty for the distance from mid-range."""
    if robot_name in READY_POSES and len(READY_POSES[robot_name]) == kinematics.model.nq:
        return np.array(READY_POSES[robot_name], dtype=float)
    from adaptive_tracking.robots import sample_configurations

    lower, upper = kinematics.lower, kinematics.upper
    middle = 0.5 * (lower + upper)
    samples = np.vstack([middle, sample_configurations(kinematics.model, candidates, seed, 0.2)])
    reach = max(kinematics.reach(), 1e-3)
    best, best_score = samples[0], -np.inf
    for q in samples:
        sigma = np.linalg.svd(kinematics.jacobian(q), compute_uv=False)[-1] / reach
        centring = np.mean(((q - middle) / (upper - lower)) ** 2)
        score = sigma - 0.1 * centring
        if score > best_score:
            best, best_score = q, score
    return best.copy()


@dataclass
class PathCheck:
    """What the path check found: joint path of the true arm along the reference."""

    t: np.ndarray
    q: np.ndarray
    min_singular_value: float  # m/rad, smallest over the path
    min_singular_time: float  # s
    singular_threshold: float  # m/rad


def _format_point(x: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in x) + ") m"


def check_path(
    kinematics: TaskKinematics,
    reference,
    duration: float,
    q_start: np.ndarray,
    q_rest: np.ndarray | None = None,
    step: float = 0.02,
    robot_name: str = "the robot",
) -> PathCheck:
    """Follow `reference` by inverse kinematics of the (true) arm from `q_start`, every `step`
    s over [0, duration]; raise TrajectoryError at the first point out of reach (beyond the
    reach bound, or IK cannot meet it within the joint limits) or too close to a singularity."""
    reach = kinematics.reach()
    base = kinematics.base_point()
    threshold = SINGULARITY_FRACTION * reach
    times = np.arange(0.0, duration + 0.5 * step, step)
    q = np.asarray(q_start, dtype=float).copy()
    joint_path = np.empty((times.size, q.size))
    smallest, smallest_at = np.inf, 0.0
    for k, t in enumerate(times):
        x = np.asarray(reference.sample(float(t)).x, dtype=float)
        if not np.all(np.isfinite(x)):
            raise TrajectoryError(f"trajectory is not finite at t={t:.2f} s")
        distance = float(np.linalg.norm(x - base))
        if distance > reach:
            raise TrajectoryError(
                f"trajectory leaves the reachable workspace of {robot_name} at t={t:.2f} s: point "
                f"{_format_point(x)} is {distance:.3f} m from the base, beyond its reach "
                f"{reach:.3f} m"
            )
        q, residual = kinematics.solve_ik(x, q, q_rest)
        sigma = float(np.linalg.svd(kinematics.jacobian(q), compute_uv=False)[-1])
        if sigma < threshold:
            closest = "" if residual <= 10 * IK_TOLERANCE else (
                f"; closest reachable point {residual * 1000:.1f} mm away")
            raise TrajectoryError(
                f"trajectory passes near a singularity of {robot_name} at t={t:.2f} s, point "
                f"{_format_point(x)}: smallest singular value of the task Jacobian "
                f"{sigma:.4f} m/rad < {threshold:.4f} ({SINGULARITY_FRACTION:.0%} of the reach)"
                + closest
            )
        if residual > 10 * IK_TOLERANCE:
            raise TrajectoryError(
                f"trajectory leaves the reachable workspace of {robot_name} at t={t:.2f} s: point "
                f"{_format_point(x)} cannot be reached within the joint limits (closest "
                f"{residual * 1000:.1f} mm away)"
            )
        if sigma < smallest:
            smallest, smallest_at = sigma, float(t)
        joint_path[k] = q
    return PathCheck(times, joint_path, smallest, smallest_at, threshold)


def make_trajectory(
    kind: str,
    center: np.ndarray,
    size: float,
    task_axes: str,
    period: float,
    duration: float,
    plane: str = "xy",
):
    """A trajectory of `kind` centred at `center` (task coordinates, m) in the task-axis plane
    `plane` ('xy' by default), built from `adaptive_tracking.trajectories`:
    circle: radius `size`, one turn per `period` s; figure8: +-size along the first plane axis and
    +-size/2 along the second, one figure per `period`; ptp: a minimum-jerk stroke from
    center - size u to center + size u over min(period, duration / 2) s, then hold."""
    from adaptive_tracking import trajectories

    axes = task_axes
    if kind not in TRAJECTORY_KINDS:
        raise TrajectoryError(f"unknown trajectory {kind!r}: use {', '.join(TRAJECTORY_KINDS)}")
    if not np.isfinite(size) or size <= 0:
        raise TrajectoryError(f"trajectory size must be > 0 m, got {size}")
    if not np.isfinite(period) or period <= 0:
        raise TrajectoryError(f"trajectory period must be > 0 s, got {period}")
    if len(plane) != 2 or plane[0] == plane[1] or any(c not in axes for c in plane):
        raise TrajectoryError(f"trajectory plane {plane!r} must be two of the task axes {axes!r}")
    u = np.zeros(len(axes))
    v = np.zeros(len(axes))
    u[axes.index(plane[0])] = 1.0
    v[axes.index(plane[1])] = 1.0
    center = np.asarray(center, dtype=float)
    omega = 2 * np.pi / period
    if kind == "circle":
        return trajectories.Circle(center=center, radius=size, omega=omega, basis=(u, v))
    if kind == "figure8":
        return trajectories.FigureEight(center=center, width=size, height=size, omega=omega,
                                        basis=(u, v))
    stroke = min(period, 0.5 * duration) if duration > 0 else period
    return trajectories.MinimumJerk(center - size * u, center + size * u, stroke)


@dataclass
class Placement:
    """Where and how the arm tracks: rest posture, start state and the (blended) reference."""

    q_rest: np.ndarray
    q0: np.ndarray
    dq0: np.ndarray
    x0: np.ndarray
    center: np.ndarray
    base_trajectory: Any
    reference: Any
    path: PathCheck


def place_trajectory(
    kinematics: TaskKinematics,
    robot_name: str,
    kind: str = "circle",
    size: float = 0.1,
    period: float = 2 * np.pi,
    duration: float = 20.0,
    center: np.ndarray | None = None,
    plane: str = "xy",
    start_offset: float = 0.03,
    blend_time: float = 1.0,
    q_rest: np.ndarray | None = None,
    seed: int = 0,
) -> Placement:
    """Place a trajectory where the (true) arm can follow it and check the whole path.

    The trajectory is centred on the rest posture's tool point unless `center` is given; the
    robot starts at rest `start_offset` m off the trajectory's first point (towards the centre,
    or along the diagonal of the task axes when the path starts at its centre) and the reference
    blends from there onto the trajectory over `blend_time` s.
    Raises TrajectoryError (time, point, reason) when any reference point is out of reach or near
    a singularity.
    """
    from adaptive_tracking import trajectories

    axes = "".join("xyz"[r] for r in kinematics.rows)
    if q_rest is None:
        q_rest = comfortable_configuration(kinematics, robot_name, seed)
    q_rest = np.asarray(q_rest, dtype=float)
    if center is None:
        center = kinematics.position(q_rest)
    center = np.asarray(center, dtype=float)
    if center.shape != (len(axes),):
        raise TrajectoryError(
            f"trajectory centre needs {len(axes)} coordinates for task axes {axes!r}, "
            f"got {center.size}"
        )
    base = make_trajectory(kind, center, size, axes, period, duration, plane)
    x_first = np.asarray(base.sample(0.0).x, dtype=float)
    check_path(kinematics, base, 0.0, q_rest, q_rest, robot_name=robot_name)
    inward = center - x_first
    if np.linalg.norm(inward) > 1e-9:  # towards the centre: stays inside the reach
        direction = inward / np.linalg.norm(inward)
    else:
        direction = np.ones(len(axes)) / np.sqrt(len(axes))
    x_off = x_first + start_offset * direction
    q_first, _ = kinematics.solve_ik(x_first, q_rest, q_rest)
    q0, residual = kinematics.solve_ik(x_off, q_first, q_rest)
    if residual > 10 * IK_TOLERANCE:
        raise TrajectoryError(
            f"the start point {_format_point(x_off)}, {start_offset * 100:.0f} cm off the "
            f"trajectory, is out of reach of {robot_name}"
        )
    x0 = kinematics.position(q0)
    if not np.isfinite(blend_time) or blend_time < 0:
        raise TrajectoryError(f"blend time must be >= 0 s, got {blend_time}")
    reference = trajectories.Blend(base, x0, blend_time) if blend_time > 0 else base
    path = check_path(kinematics, reference, duration, q0, q_rest, robot_name=robot_name)
    return Placement(
        q_rest=q_rest,
        q0=q0,
        dq0=np.zeros_like(q0),
        x0=x0,
        center=center,
        base_trajectory=base,
        reference=reference,
        path=path,
    )


# --------------------------------------------------------------------------- disturbances

DISTURBANCE_KINDS = ("none", "paper", "constant", "sine")
# Effective inertias 1 / (M^-1)_ii (kg m^2) of the paper's space robot at its initial posture
# q = (0, pi/3, -2 pi/3): the yardstick that sizes the paper's disturbance on other arms.
PAPER_EFFECTIVE_INERTIA = np.array([7.55072746, 1.80132971, 0.92331238])
# Constant and sinusoidal disturbances as an equivalent joint acceleration (rad/s^2).
DISTURBANCE_ACCELERATION = 2.0
DISTURBANCE_FREQUENCY = 10.0  # rad/s


def effective_inertia(model, q: np.ndarray) -> np.ndarray:
    """1 / (M^-1)_ii (kg m^2): the inertia joint i feels with the other joints free."""
    import pinocchio as pin

    M = pin.crba(model, model.createData(), np.asarray(q, dtype=float))
    M = np.triu(M) + np.triu(M, 1).T
    return 1.0 / np.diag(np.linalg.inv(M))


class ScaledPaperDisturbance:
    """The paper's eq. 57 on an n-joint arm with the same severity as on the paper's robot:
    joint i gets component c = i mod 3 times I_eff,i / I_eff,paper,c (effective inertias), so it
    suffers the accelerations the paper's joint c suffered. N m."""

    def __init__(self, scale: np.ndarray) -> None:
        from adaptive_tracking.disturbances import PaperDisturbance

        self._paper = PaperDisturbance()
        self.scale = np.asarray(scale, dtype=float)
        self.n = int(self.scale.size)
        self._component = np.arange(self.n) % 3

    def __call__(self, t: float) -> np.ndarray:
        return self._paper(t)[self._component] * self.scale

    def describe(self) -> dict:
        return {"disturbance": "paper (scaled by effective inertia)", "scale": self.scale.tolist(),
                "formula": "eq. 57 component (i mod 3) x I_eff,i / I_eff,paper,(i mod 3)"}


def make_disturbance(kind: str, robot_name: str, true_model, q_rest: np.ndarray):
    """None, or tau_d(t) (N m per joint) of `kind`, sized by the TRUE arm's effective inertias at
    the rest posture (a disturbance of the same relative severity on a 7 kg m^2 shoulder and a
    1e-4 kg m^2 wrist; sizing by effort limits would spin light wrists at thousands of rad/s^2):
    'paper' is eq. 57 itself on the paper's space robot, and on other arms eq. 57 rescaled as in
    ScaledPaperDisturbance; 'constant' is DISTURBANCE_ACCELERATION x I_eff; 'sine' that
    amplitude at DISTURBANCE_FREQUENCY."""
    from adaptive_tracking import disturbances

    if kind not in DISTURBANCE_KINDS:
        raise ParameterError(f"unknown disturbance {kind!r}: use {', '.join(DISTURBANCE_KINDS)}")
    if kind == "none":
        return None
    if kind == "paper" and robot_name == "space_robot_2link" and true_model.nv == 3:
        return disturbances.PaperDisturbance()
    inertia = effective_inertia(true_model, q_rest)
    if kind == "paper":
        return ScaledPaperDisturbance(inertia / PAPER_EFFECTIVE_INERTIA[np.arange(inertia.size) % 3])
    size = DISTURBANCE_ACCELERATION * inertia
    if kind == "constant":
        return disturbances.ConstantDisturbance(size)
    return disturbances.SinusoidalDisturbance(size, DISTURBANCE_FREQUENCY)


# --------------------------------------------------------------------------- the whole scenario

CONTROLLERS = ("abttc", "ajac")


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything that defines a run (SI units). `robot` is a registered name or a URDF path
    (then `frame` is required); None for center means "at the rest posture's tool point"."""

    robot: str
    frame: str | None = None
    task: str | None = None
    controller: str = "abttc"
    trajectory: str = "circle"
    size: float = 0.1  # m: circle radius, figure-eight half-width, ptp half-stroke
    period: float = 2 * np.pi  # s per cycle (circle at 1 rad/s, like the paper's)
    center: tuple[float, ...] | None = None
    plane: str = "xy"
    duration: float = 20.0  # s
    payload: float = 0.0  # kg
    tool_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, in the task frame
    param_error: float = 0.0  # fraction, inertial parameters (lengths: a third of it)
    length_error: float | None = None  # fraction; default param_error / 3
    # fraction: true link lengths vs the URDF. The dynamic regressor is built on the nominal
    # geometry, so a true plant with other lengths is outside its span: unmodelled dynamics
    # (the Lyapunov "truth" is then only the inertias seen through the nominal geometry).
    length_perturbation: float = 0.0
    disturbance: str = "none"
    rate: float | None = None  # Hz: sampled-data controller; None: continuous
    dt: float = 1e-3  # s
    seed: int = 0
    blend_time: float = 1.0  # s
    start_offset: float = 0.03  # m
    effort_limits: bool = True  # saturate at the URDF's effortLimit
    log_every: float = 0.01  # s


@dataclass
class Scenario:
    """A ready-to-run scenario: nominal knowledge, controller, truth, trajectory, start."""

    config: ScenarioConfig
    loaded: Any  # nominal LoadedRobot (what the controller is built from)
    control_model: Any  # PinocchioControlModel of `loaded`
    true_plant: TruePlant
    plant: Any  # simulation.Plant of the truth
    truth: Any  # simulation.Truth (for the Lyapunov function only)
    theta_k0: np.ndarray
    theta_d0: np.ndarray
    controller: Any
    gain_details: dict
    placement: Placement
    disturbance: Any
    meta: dict = field(default_factory=dict)

    def simulate(self, observer=None):
        """Run the closed loop; returns simulation.SimulationResult (kept up to any divergence)."""
        from adaptive_tracking.simulation import simulate

        c = self.config
        return simulate(
            self.plant,
            self.controller,
            self.placement.reference,
            c.duration,
            dt=c.dt,
            mode="sampled" if c.rate else "continuous",
            rate=c.rate,
            disturbance=self.disturbance,
            truth=self.truth,
            q0=self.placement.q0,
            dq0=self.placement.dq0,
            log_every=c.log_every,
            observer=observer,
            meta=self.meta,
        )

    def metrics(self, result) -> dict:
        """compute_metrics' keys plus the effort-limit check (max |tau_i| / limit_i)."""
        from adaptive_tracking.metrics import compute_metrics

        metrics = compute_metrics(result, self.controller)
        limit = self.true_plant.effort_limit
        peak = np.asarray(result.max_abs_tau if result.max_abs_tau is not None else np.zeros(limit.size))
        finite = np.isfinite(limit) & (limit > 0)
        ratio = float(np.max(peak[finite] / limit[finite])) if finite.any() else None
        metrics.update(
            {
                "max_torque_per_joint": peak.tolist(),
                "effort_limit": [float(v) if np.isfinite(v) else None for v in limit],
                "max_torque_ratio": ratio,
                # applied torques are saturated at the limit: reaching it means it clipped
                "within_effort_limits": None if ratio is None else bool(ratio < 1.0 - 1e-9),
            }
        )
        return metrics


def _effort_limit_or_none(limit: np.ndarray):
    limit = np.asarray(limit, dtype=float)
    if limit.size == 0 or not np.all(np.isfinite(limit) & (limit > 0)):
        return None  # a URDF without usable limits: simulate unsaturated
    return limit


def build_scenario(config: ScenarioConfig, loaded=None, control_model=None) -> Scenario:
    """Assemble a scenario. The controller is built from the NOMINAL `loaded` robot and its
    control model only; the truth (payload, tool, lengths) lives in the plant and in `truth`.

    `loaded` / `control_model` may be passed to reuse models built once (bench workers)."""
    from adaptive_tracking import robots
    from adaptive_tracking.controllers import ABTTC, AJAC
    from adaptive_tracking.default_gains import abttc_default_gains, ajac_default_gains
    from adaptive_tracking.pinocchio_model import PinocchioControlModel
    from adaptive_tracking.simulation import PinocchioPlant, Truth

    c = config
    if c.controller not in CONTROLLERS:
        raise ParameterError(f"unknown controller {c.controller!r}: use {', '.join(CONTROLLERS)}")
    for name, value, low in (("duration", c.duration, 0.0), ("dt", c.dt, 0.0)):
        if not np.isfinite(value) or value <= low:
            raise ParameterError(f"{name} must be > 0 s, got {value}")
    if c.rate is not None and (not np.isfinite(c.rate) or c.rate <= 0):
        raise ParameterError(f"rate must be > 0 Hz, got {c.rate}")
    if loaded is None:
        loaded = robots.load(c.robot, frame=c.frame, task=c.task)
    if control_model is None:
        control_model = PinocchioControlModel(loaded, unknown_tool_offset=True)
    name = loaded.spec.name

    true_plant = build_true_plant(loaded, c.payload, c.tool_offset, c.length_perturbation, c.seed)
    truth = Truth(
        theta_k=np.asarray(
            control_model.true_kinematic_parameters(true_plant.model, true_plant.frame_id)),
        theta_d=np.asarray(control_model.true_dynamic_parameters(true_plant.model)),
    )
    theta_k0, theta_d0 = nominal_estimates(control_model, loaded, c.param_error, c.seed,
                                           c.length_error)

    kinematics = TaskKinematics(true_plant.model, true_plant.frame_id, true_plant.task_rows)
    axes = "".join("xyz"[r] for r in true_plant.task_rows)
    plane = c.plane if len(axes) > 2 else axes[:2]
    placement = place_trajectory(
        kinematics, name, kind=c.trajectory, size=c.size, period=c.period, duration=c.duration,
        center=None if c.center is None else np.asarray(c.center, dtype=float), plane=plane,
        start_offset=c.start_offset, blend_time=c.blend_time, seed=c.seed,
    )

    step = 1.0 / c.rate if c.rate else c.dt
    posture = None
    if c.controller == "abttc":
        gains, posture, details = abttc_default_gains(
            control_model, placement.q_rest, theta_k0, theta_d0, step)
        controller = ABTTC(control_model, gains, theta_k0, theta_d0, posture=posture)
    else:
        gains, posture, details = ajac_default_gains(
            control_model, placement.q_rest, theta_k0, theta_d0, step)
        controller = AJAC(control_model, gains, theta_k0, theta_d0, posture=posture)

    limit = _effort_limit_or_none(true_plant.effort_limit) if c.effort_limits else None
    plant = PinocchioPlant(true_plant.model, true_plant.frame_id, true_plant.task_rows, effort_limit=limit)
    disturbance = make_disturbance(c.disturbance, name, true_plant.model, placement.q_rest)
    meta = {
        "robot": name,
        "urdf_path": str(loaded.spec.urdf_path),
        "task_frame": loaded.spec.task_frame,
        "task_axes": axes,
        "case": "run",
        "dt": c.dt,
        "scenario": {
            k: (list(v) if isinstance(v, tuple) else v) for k, v in c.__dict__.items()
        },
        "payload_kg": c.payload,
        "payload_radius_m": PAYLOAD_RADIUS,
        "tool_offset_m": true_plant.tool_offset.tolist(),
        "length_factors": true_plant.length_factors.tolist(),
        "q_rest": placement.q_rest.tolist(),
        "q0": placement.q0.tolist(),
        "trajectory_center": placement.center.tolist(),
        "path_min_singular_value": placement.path.min_singular_value,
        "gain_rule": details,
        "kinematic_parameter_names": list(control_model.kinematic_parameter_names),
        "dynamic_parameter_names": list(control_model.dynamic_parameter_names),
        "theta_k0": theta_k0.tolist(),
        "theta_d0": theta_d0.tolist(),
    }
    return Scenario(
        config=c, loaded=loaded, control_model=control_model, true_plant=true_plant, plant=plant,
        truth=truth, theta_k0=theta_k0, theta_d0=theta_d0, controller=controller,
        gain_details=details, placement=placement, disturbance=disturbance, meta=meta,
    )
