"""Where a scenario tracks: a comfortable rest posture, a trajectory centred on its tool point,
a check along the whole path (inverse kinematics of the TRUE arm at every sample: in reach,
within joint limits, smallest singular value of the task Jacobian above a threshold), and a start
at rest a few centimetres off the path with a smooth blend onto it. A path the arm cannot follow
raises `TrajectoryError` naming the time, the point and the reason, before any simulation.

The inverse kinematics measure the task point through the true plant's own `measure` (the
same computation the closed loop uses), so the two cannot disagree.

Units: SI (m, rad, s).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from adaptive_tracking.choices import TRAJECTORY_KINDS
from adaptive_tracking.exceptions import TrajectoryError
from adaptive_tracking.scenario.truth import support_joints

# Refuse paths where the task Jacobian's smallest singular value falls below this fraction
# of the arm's reach (m/rad per m of reach): near there the damped inverse distorts tracking.
SINGULARITY_FRACTION = 0.02
IK_TOLERANCE = 1e-6  # m


class TaskKinematics:
    """Position of the true task point along the task axes and its Jacobian, for placement and
    inverse kinematics: the position is the plant's own `measure`, the Jacobian Pinocchio's
    frame Jacobian on the plant's model (a `PinocchioPlant`: model, frame_id, task_rows)."""

    def __init__(self, plant) -> None:
        import pinocchio as pin

        self._pin = pin
        self.plant = plant
        self.model = plant.model
        self.data = plant.model.createData()
        self.frame_id = int(plant.frame_id)
        self.rows = np.asarray(plant.task_rows, dtype=int)
        self._no_velocity = np.zeros(plant.n)
        self.lower = np.array(self.model.lowerPositionLimit, dtype=float)
        self.upper = np.array(self.model.upperPositionLimit, dtype=float)
        bad = ~np.isfinite(self.lower) | ~np.isfinite(self.upper) | (self.upper <= self.lower)
        self.lower[bad], self.upper[bad] = -np.pi, np.pi

    def position(self, q: np.ndarray) -> np.ndarray:
        """x (m) of the true task point at configuration q."""
        return self.plant.measure(q, self._no_velocity)[0]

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
    kinematics: TaskKinematics, ready_pose=None, seed: int = 0, candidates: int = 64
) -> np.ndarray:
    """A rest posture: the robot's ready pose (`RobotSpec.ready_pose`, registered robots), or
    else the best of `candidates` seeded samples (20% away from the joint limits) by the smallest
    singular value of the task Jacobian (distance from singularity) minus a penalty for the
    distance from mid-range."""
    if ready_pose is not None and len(ready_pose) == kinematics.model.nq:
        return np.array(ready_pose, dtype=float)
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
    ready_pose=None,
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
        q_rest = comfortable_configuration(kinematics, ready_pose, seed)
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
