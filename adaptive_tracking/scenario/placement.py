"""Where a scenario tracks: a rest posture, a trajectory centred on its tool point, a check
along the whole path (inverse kinematics of the TRUE arm at every sample: in reach, within joint
limits, smallest singular value of the task Jacobian above a threshold), and a start at rest a
few centimetres off the path with a smooth blend onto it. A path the arm cannot follow raises
`TrajectoryError` naming the time, the point and the reason, before any simulation.

The rest posture is the robot's ready pose (registered robots: tried first and checked as
always, so their results never move), a posture the user gives, or found by a seeded search
(`place_trajectory`): the mid-range posture and 64 samples 20% inside the limits, best score
(distance from singularity, centring) first, each tried until one fits its whole path with
margins (singular value 1.5x the threshold, joints 2% of their span inside their limits, the path
5% of the reach above the mounting plane where gravity says "down"). When none fits, the refusal
says the largest size that does (bisection on the size over the best postures, verified). About
0.3-0.8 s on the 5- to 7-DOF arms tried; a refusal with the largest size 1-3 s.

Configurations q have the model's nq entries (a continuous joint is (cos, sin)); the IK steps in
the tangent space and moves on the manifold (`JointCoordinates.integrate`, `difference` for
posture moves, `clip`), never q + step in cos/sin slots; limits are the readable ones (rad, m).
The inverse kinematics measure the task point through the true plant's own `measure` (the
same computation the closed loop uses), so the two cannot disagree.

Units: SI (m, rad, s).

This module is long because placing a path on an unknown arm is one search (inverse
kinematics on the manifold, the rest-posture candidates, the path check and the largest size
that fits) whose parts share the same kinematics and margins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from adaptive_tracking.io.choices import TRAJECTORY_KINDS
from adaptive_tracking.exceptions import TrajectoryError
from adaptive_tracking.model.truth import support_joints
from adaptive_tracking.references.trajectories import Trajectory

# Refuse paths where the task Jacobian's smallest singular value falls below this fraction
# of the arm's reach (m/rad per m of reach): near there the damped inverse distorts tracking.
SINGULARITY_FRACTION = 0.02
IK_TOLERANCE = 1e-6  # m


def _norm(vector: np.ndarray) -> float:
    """np.linalg.norm of a real vector (the same sqrt(x . x)) without its per-call overhead."""
    return math.sqrt(float(vector.dot(vector)))


class OutOfReach(TrajectoryError):
    """A reference point beyond the arm's reach bound: no rest posture can help."""


class TaskKinematics:
    """Position of the true task point along the task axes and its Jacobian, for placement and
    inverse kinematics: the position is the plant's `measure` (the same Pinocchio forward
    kinematics and frame placement, without the velocities it also computes: half the cost,
    the same floats), the Jacobian Pinocchio's frame Jacobian on the plant's model (a
    `PinocchioPlant`: model, frame_id, task_rows).

    Configurations q are the model's (nq entries: a continuous joint is (cos, sin)); steps,
    posture moves and limits live in the tangent / readable coordinates of `coordinates`
    (`JointCoordinates`): an IK step is `integrate(q, step)`, a move towards a posture
    `difference(q, q_rest)`, and `lower` / `upper` are the n readable limits (rad or m;
    [-pi, pi] for continuous joints, which `clip` never bounds)."""

    def __init__(self, plant) -> None:
        import pinocchio as pin

        from adaptive_tracking.model.joint_coordinates import JointCoordinates

        self._pin = pin
        self.plant = plant
        self.model = plant.model
        self.data = plant.model.createData()
        self.frame_id = int(plant.frame_id)
        # position IK: the task's position rows (a pose task's orientation is set by the
        # scenario's orientation reference, see scenario.build)
        self.rows = np.asarray(plant.position_rows, dtype=int)
        self.coordinates = JointCoordinates(self.model)
        self.lower = np.array(self.coordinates.lower)
        self.upper = np.array(self.coordinates.upper)
        self.bounded = ~self.coordinates.continuous
        # constants of the inverse kinematics' every step (np.eye costs more than the algebra)
        self._eye_task = np.eye(self.rows.size)
        self._eye_joints = np.eye(self.lower.size)
        self._pinv_damping = 1e-12 * self._eye_task

    def position(self, q: np.ndarray) -> np.ndarray:
        """x (m) of the true task point at configuration q (a fresh array)."""
        pin, model, data = self._pin, self.model, self.data
        pin.forwardKinematics(model, data, q)
        return pin.updateFramePlacement(model, data, self.frame_id).translation[self.rows]

    def position_3d(self, q: np.ndarray) -> np.ndarray:
        """World position (3,) of the true task point (all three axes, whatever the task's)."""
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, q)
        return np.array(pin.updateFramePlacement(self.model, self.data, self.frame_id).translation)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        pin = self._pin
        J = pin.computeFrameJacobian(
            self.model, self.data, q, self.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return J[self.rows].copy()

    def reach(self) -> float:
        """Upper bound (m) on the distance from the first joint's origin to the task point
        (prismatic joints counted at their full upper travel)."""
        joints = support_joints(self.model, self.frame_id)
        lengths = [np.linalg.norm(self.model.jointPlacements[j].translation) for j in joints[1:]]
        lengths.append(np.linalg.norm(self.model.frames[self.frame_id].placement.translation))
        for j in joints:
            if self.coordinates.kinds[j - 1] == "prismatic":
                v = self.model.joints[j].idx_v
                lengths.append(max(abs(self.lower[v]), abs(self.upper[v])))
        return float(sum(lengths))

    def base_point_3d(self) -> np.ndarray:
        """The first support joint's origin in the world (3,) (it does not move with q)."""
        first = support_joints(self.model, self.frame_id)[0]
        return np.array(self.model.jointPlacements[first].translation)

    def base_point(self) -> np.ndarray:
        """The first support joint's origin in the world along the task axes."""
        return self.base_point_3d()[self.rows]

    def down(self) -> np.ndarray | None:
        """Unit vector along gravity, or None without gravity (a space robot has no floor)."""
        g = np.asarray(self.model.gravity.linear, dtype=float)
        norm = float(np.linalg.norm(g))
        return g / norm if norm > 1e-9 else None

    def angles(self, q: np.ndarray) -> np.ndarray:
        """Readable joint coordinates (n,) of q (rad or m)."""
        return self.coordinates.angles(q)

    def configuration(self, angles) -> np.ndarray:
        """Configuration (nq,) of readable joint coordinates (n,)."""
        return self.coordinates.configuration(np.asarray(angles, dtype=float))

    def joints_at_limits(self, q: np.ndarray, fraction: float = 1e-3) -> list[str]:
        """'name at its lower limit -1.80 rad' for every bounded joint within `fraction` of its
        span of a limit (what stops an IK that cannot meet its target)."""
        angles = self.angles(q)
        span = self.upper - self.lower
        found = []
        for v in np.flatnonzero(self.bounded):
            unit = "m" if self.coordinates.kinds[v] == "prismatic" else "rad"
            for side, limit in (("lower", self.lower[v]), ("upper", self.upper[v])):
                if abs(angles[v] - limit) <= fraction * span[v]:
                    found.append(f"{self.coordinates.joint_names[v]!r} at its {side} limit "
                                 f"{limit:.3g} {unit}")
        return found

    def limit_clearance(self, q: np.ndarray) -> float:
        """Smallest distance of a bounded joint from its limits, as a fraction of its span
        (0.5: every joint mid-range; 1.0 with no bounded joint)."""
        if not self.bounded.any():
            return 1.0
        angles = self.angles(q)[self.bounded]
        lower, upper = self.lower[self.bounded], self.upper[self.bounded]
        return float(np.min(np.minimum(angles - lower, upper - angles) / (upper - lower)))

    def clip(self, q: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """q inside the joint limits shrunk by `margin` (a fraction of each bounded joint's span,
        at both ends); continuous joints back on the unit circle. A fresh array."""
        if margin <= 0:
            return self.coordinates.clip(q)
        angles = self.angles(q)
        shrink = margin * (self.upper - self.lower)
        bounded = self.bounded
        angles[bounded] = np.clip(angles[bounded], (self.lower + shrink)[bounded],
                                  (self.upper - shrink)[bounded])
        return self.configuration(angles)

    def solve_ik(
        self,
        target: np.ndarray,
        q_start: np.ndarray,
        q_rest: np.ndarray | None = None,
        iterations: int = 200,
        tolerance: float = IK_TOLERANCE,
        margin: float = 0.0,
    ) -> tuple[np.ndarray, float]:
        """Position IK by Levenberg-Marquardt within the joint limits (shrunk by `margin`, a
        fraction of each span: the placement search keeps joints off their limits that way; a
        step is kept only if it reduces the error; the damping adapts), then, on redundant
        arms, a few null-space steps towards `q_rest` that keep the point. Steps are tangent
        vectors integrated on the configuration manifold and clipped to the limits. Returns
        (q, residual norm in m)."""
        coordinates = self.coordinates
        target = np.asarray(target, dtype=float)
        clip = (lambda q: self.clip(q, margin)) if margin > 0 else coordinates.clip
        q = clip(np.array(q_start, dtype=float))
        n = self.lower.size
        error = target - self.position(q)
        residual = _norm(error)
        damping = 1e-4
        stalled = 0
        shrink = max(margin, 0.0) * (self.upper - self.lower)
        low, high = self.lower + shrink, self.upper - shrink
        check_limits = bool(self.bounded.any())
        for _ in range(iterations):
            if residual < tolerance:
                break
            J = self.jacobian(q)
            JJt = J @ J.T
            step = J.T @ np.linalg.solve(JJt + damping * self._eye_task, error)
            if check_limits:
                # joints held at a limit that the step pushes further out: solve without them
                # (clipping their share of the step away leaves a poor step, and the solver
                # would crawl along the limit for hundreds of iterations)
                angles = self.angles(q)
                blocked = self.bounded & (((angles <= low + 1e-12) & (step < 0))
                                          | ((angles >= high - 1e-12) & (step > 0)))
                if blocked.any():
                    J = J.copy()
                    J[:, blocked] = 0.0
                    JJt = J @ J.T
                    step = J.T @ np.linalg.solve(JJt + damping * self._eye_task, error)
            largest = np.max(np.abs(step))
            if largest > 0.5:  # keep steps local
                step *= 0.5 / largest
            candidate = clip(coordinates.integrate(q, step))
            candidate_error = target - self.position(candidate)
            candidate_residual = _norm(candidate_error)
            if candidate_residual < residual:
                # 20 accepted steps in a row that each gain < 0.1%: blocked at a joint limit
                # (Levenberg-Marquardt converges far faster than that when it can converge)
                stalled = stalled + 1 if candidate_residual > 0.999 * residual else 0
                q, error, residual = candidate, candidate_error, candidate_residual
                damping = max(damping * 0.3, 1e-12)
                if stalled >= 20:
                    break
            else:
                damping = damping * 10.0
                if damping > 1e6:
                    break
        if q_rest is not None and n > self.rows.size and residual < tolerance:
            q = self._posture_steps(target, q, np.asarray(q_rest, dtype=float), tolerance, clip)
            residual = _norm(target - self.position(q))
        return q, residual

    def _posture_steps(self, target, q, q_rest, tolerance, clip, steps: int = 5):
        """Move towards q_rest in the Jacobian's null space (along `difference(q, q_rest)`),
        re-projecting onto the target; a step that loses the target is undone."""
        coordinates = self.coordinates
        for _ in range(steps):
            J = self.jacobian(q)
            JJt = J @ J.T
            J_pinv = J.T @ np.linalg.solve(JJt + self._pinv_damping, self._eye_task)
            move = (self._eye_joints - J_pinv @ J) @ (0.2 * coordinates.difference(q, q_rest))
            candidate = clip(coordinates.integrate(q, move))
            error = target - self.position(candidate)
            candidate = clip(coordinates.integrate(candidate, J_pinv @ error))
            if _norm(target - self.position(candidate)) < tolerance:
                q = candidate
            else:
                break
        return q


# --------------------------------------------------------------------------- placement


def _scored_samples(kinematics: TaskKinematics, seed: int, candidates: int):
    """The mid-range posture and `candidates` seeded samples (20% away from the joint limits;
    continuous joints anywhere on the circle), each with its score: the smallest singular value
    of the task Jacobian per m of reach (distance from singularity) minus a penalty for the
    distance of the bounded joints from mid-range. Returns (configurations, scores)."""
    from adaptive_tracking.model.robots import sample_configurations

    lower, upper = kinematics.lower, kinematics.upper
    middle = 0.5 * (lower + upper)
    samples = np.vstack([kinematics.configuration(middle),
                         sample_configurations(kinematics.model, candidates, seed, 0.2)])
    reach = max(kinematics.reach(), 1e-3)
    bounded = kinematics.bounded
    scores = np.empty(len(samples))
    for k, q in enumerate(samples):
        sigma = np.linalg.svd(kinematics.jacobian(q), compute_uv=False)[-1] / reach
        offset = ((kinematics.angles(q) - middle) / (upper - lower))[bounded]
        centring = float(np.mean(offset ** 2)) if offset.size else 0.0
        scores[k] = sigma - 0.1 * centring
    return samples, scores


def comfortable_configuration(
    kinematics: TaskKinematics, ready_pose=None, seed: int = 0, candidates: int = 64
) -> np.ndarray:
    """A rest posture (a configuration, nq entries): the robot's ready pose
    (`RobotSpec.ready_pose`, readable angles, registered robots), or else the best of the
    mid-range posture and `candidates` seeded samples (see `_scored_samples`)."""
    if ready_pose is not None and len(ready_pose) == kinematics.lower.size:
        return kinematics.configuration(ready_pose)
    samples, scores = _scored_samples(kinematics, seed, candidates)
    return samples[int(np.argmax(scores))].copy()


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


def _format_distance(metres: float) -> str:
    """A small distance readably: '12.3 mm', '0.042 mm', never '0.0 mm'."""
    millimetres = metres * 1000.0
    return f"{millimetres:.1f} mm" if millimetres >= 0.1 else f"{millimetres:.2g} mm"


def check_path(
    kinematics: TaskKinematics,
    reference,
    duration: float,
    q_start: np.ndarray,
    q_rest: np.ndarray | None = None,
    step: float = 0.02,
    robot_name: str = "the robot",
    threshold_factor: float = 1.0,
    limit_margin: float = 0.0,
    floor: float | None = None,
) -> PathCheck:
    """Follow `reference` by inverse kinematics of the (true) arm from `q_start`, every `step`
    s over [0, duration]; raise TrajectoryError at the first point out of reach (beyond the
    reach bound: `OutOfReach`; or IK cannot meet it within the joint limits) or too close to a
    singularity. The placement search asks for more (margins): a singular-value threshold
    `threshold_factor` times the refusal threshold, every bounded joint at least `limit_margin`
    (fraction of its span) inside its limits (the IK solves within the shrunk limits), and, when `floor` is given, the task point at
    least `floor` m above the base's mounting plane (the plane through the world origin normal
    to gravity: the root link is mounted at the world origin)."""
    reach = kinematics.reach()
    base = kinematics.base_point()
    threshold = SINGULARITY_FRACTION * reach
    demanded = threshold_factor * threshold
    down = kinematics.down() if floor is not None else None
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
            raise OutOfReach(
                f"trajectory leaves the reachable workspace of {robot_name} at t={t:.2f} s: point "
                f"{_format_point(x)} is {distance:.3f} m from the base, beyond its reach "
                f"{reach:.3f} m"
            )
        q, residual = kinematics.solve_ik(x, q, q_rest, margin=limit_margin)
        sigma = float(np.linalg.svd(kinematics.jacobian(q), compute_uv=False)[-1])
        if sigma < demanded:
            closest = "" if residual <= 10 * IK_TOLERANCE else (
                f"; closest reachable point {_format_distance(residual)} away")
            if sigma >= threshold:  # a search margin, not a refusal of the path itself
                raise TrajectoryError(
                    f"trajectory comes within {threshold_factor:g}x the singularity margin of "
                    f"{robot_name} at t={t:.2f} s (smallest singular value {sigma:.4f} m/rad)")
            raise TrajectoryError(
                f"trajectory passes near a singularity of {robot_name} at t={t:.2f} s, point "
                f"{_format_point(x)}: smallest singular value of the task Jacobian "
                f"{sigma:.4f} m/rad < {threshold:.4f} ({SINGULARITY_FRACTION:.0%} of the reach)"
                + closest
            )
        if residual > 10 * IK_TOLERANCE:
            blocking = kinematics.joints_at_limits(q)
            why = f"; stopped by {', '.join(blocking)}" if blocking else ""
            raise TrajectoryError(
                f"trajectory leaves the reachable workspace of {robot_name} at t={t:.2f} s: point "
                f"{_format_point(x)} cannot be reached within the joint limits (closest "
                f"{_format_distance(residual)} away{why})"
            )
        if limit_margin > 0 and kinematics.limit_clearance(q) < 0.999 * limit_margin:
            raise TrajectoryError(
                f"trajectory brings a joint of {robot_name} within {limit_margin:.0%} of its "
                f"limit at t={t:.2f} s")
        if down is not None:
            height = -float(down @ kinematics.position_3d(q))
            if height < floor:
                where = (f"{-height:.3f} m below" if height < 0
                         else f"only {height:.3f} m above")
                raise TrajectoryError(
                    f"trajectory goes {where} the mounting plane of {robot_name} at t={t:.2f} s "
                    f"(wanted at least {floor:.3f} m above)")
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
    `plane` ('xy' by default), built from `adaptive_tracking.references.trajectories`:
    circle: radius `size`, one turn per `period` s; figure8: +-size along the first plane axis and
    +-size/2 along the second, one figure per `period`; ptp: a minimum-jerk stroke from
    center - size u to center + size u over min(period, duration / 2) s, then hold."""
    from adaptive_tracking.references import trajectories

    axes = task_axes
    if kind not in TRAJECTORY_KINDS:
        raise TrajectoryError(f"unknown trajectory {kind!r}: use {', '.join(TRAJECTORY_KINDS)}")
    if kind == "waypoints":
        raise TrajectoryError("trajectory 'waypoints' is read from a file (--waypoints FILE.csv), "
                              "not generated")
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
    """Where and how the arm tracks: rest posture, start state and the (blended) reference.
    q_rest and q0 are configurations (nq entries); `search` says how the rest posture was found
    (which candidate, how many were tried, how long it took)."""

    q_rest: np.ndarray
    q0: np.ndarray
    dq0: np.ndarray
    x0: np.ndarray
    center: np.ndarray
    base_trajectory: Any
    reference: Any
    path: PathCheck
    search: dict = field(default_factory=dict)


# The placement search: rest postures tried after the ready pose, best score first (the
# mid-range posture and SEARCH_SAMPLES seeded samples). A searched posture must fit its path with margins (a singular value
# 1.5x the refusal threshold, joints 2% of their span inside their limits, the path 5% of the
# reach above the mounting plane) so that the tracking error transient has room too.
SEARCH_SAMPLES = 64
SEARCH_SINGULARITY_FACTOR = 1.5
SEARCH_LIMIT_MARGIN = 0.02
SEARCH_FLOOR_FRACTION = 0.05
SEARCH_SECONDS = 4.0  # s: stop trying new postures after this (a refusal then says so)
SEARCH_STEP = 0.05  # s between the samples of the quick check of a searched posture
SMALLEST_SIZE = 1e-3  # m: below this the bisection on the size gives up
LARGEST_SIZE_POSTURES = 8  # the best postures tried in the bisection on the size
BISECTION_STEP = 0.2  # s between the samples of the bisection's checks (the answer is verified)


def _rest_candidates(kinematics: TaskKinematics, ready_pose, seed: int):
    """(label, configuration, searched) in the order they are tried: the ready pose (kept
    first and checked as it always was, so a registered robot's results never move), then the
    mid-range posture and the seeded samples by score (`_scored_samples`), which must fit with
    the search's margins."""
    if ready_pose is not None and len(ready_pose) == kinematics.lower.size:
        yield "ready pose", kinematics.configuration(ready_pose), False
    samples, scores = _scored_samples(kinematics, seed, SEARCH_SAMPLES)
    for rank, k in enumerate(np.argsort(-scores, kind="stable"), start=1):
        yield f"search candidate {rank}", samples[k].copy(), True


def _check_horizon(kind: str, base, period: float, duration: float) -> float:
    """How long the quick check of a searched posture follows the base path: one cycle of a
    periodic curve covers all of it; a stroke or waypoints until they stop."""
    if kind in ("circle", "figure8"):
        return min(duration, period)
    end = getattr(base, "end_time", None)
    if end is None:
        end = getattr(base, "duration", period) + getattr(base, "t0", 0.0)
    return min(duration, float(end))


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
    trajectory=None,
    time_budget: float = SEARCH_SECONDS,
) -> Placement:
    """Place a trajectory where the (true) arm can follow it and check the whole path.

    Rest postures are tried in turn (`_rest_candidates`: the ready pose, then the mid-range
    posture and seeded samples by score, which must fit with margins; only `q_rest`, a
    configuration, when given), until `time_budget` s have gone. For each, the trajectory is centred on the rest posture's tool
    point unless `center` is given (or `trajectory`, an already placed path such as waypoints,
    is given); the robot starts at rest `start_offset` m off the trajectory's first point
    (towards the centre, or along the diagonal of the task axes when the path starts at its
    centre) and the reference blends from there onto the trajectory over `blend_time` s; the
    whole reference is then followed by inverse kinematics (`check_path`). The first posture
    that passes is kept.

    When none does, TrajectoryError names the first posture's reason (time, point, why) and, for
    a path centred by the search, the largest size that fits (bisection on the size over the
    best postures, verified by a full placement).
    """
    import time

    from adaptive_tracking.references import trajectories

    axes = "".join("xyz"[r] for r in kinematics.rows)
    if trajectory is None:
        # validate the kind and the size once, before any search
        make_trajectory(kind, np.zeros(len(axes)), size, axes, period, duration, plane)
    if center is not None:
        center = np.asarray(center, dtype=float)
        if center.shape != (len(axes),):
            raise TrajectoryError(
                f"trajectory centre needs {len(axes)} coordinates for task axes {axes!r}, "
                f"got {center.size}"
            )
    if not np.isfinite(blend_time) or blend_time < 0:
        raise TrajectoryError(f"blend time must be >= 0 s, got {blend_time}")
    fixed_path = center is not None or trajectory is not None
    # the mounting plane matters where the search centres the path; a path the user placed
    # (centre, waypoints) is where they want it
    floor = (SEARCH_FLOOR_FRACTION * kinematics.reach()
             if kinematics.down() is not None and not fixed_path else None)

    def attempt(q_candidate, searched: bool, path_size: float, quick: bool = False,
                step: float = SEARCH_STEP):
        where = kinematics.position(q_candidate) if center is None else center
        if trajectory is not None:
            base = trajectory
            where = getattr(trajectory, "center", where)
        else:
            base = make_trajectory(kind, where, path_size, axes, period, duration, plane)
        if searched or quick:  # cheap first: one cycle of the base path, coarsely
            margins = {"threshold_factor": SEARCH_SINGULARITY_FACTOR,
                       "limit_margin": SEARCH_LIMIT_MARGIN, "floor": floor} if searched else {}
            check_path(kinematics, base, _check_horizon(kind, base, period, duration),
                       q_candidate, q_candidate, step=step, robot_name=robot_name, **margins)
            if quick:
                return None
        x_first = np.asarray(base.sample(0.0).x, dtype=float)
        check_path(kinematics, base, 0.0, q_candidate, q_candidate, robot_name=robot_name)
        inward = np.asarray(where, dtype=float) - x_first
        if np.linalg.norm(inward) > 1e-9:  # towards the centre: stays inside the reach
            direction = inward / np.linalg.norm(inward)
        else:
            direction = np.ones(len(axes)) / np.sqrt(len(axes))
        x_off = x_first + start_offset * direction
        q_first, _ = kinematics.solve_ik(x_first, q_candidate, q_candidate)
        q0, residual = kinematics.solve_ik(x_off, q_first, q_candidate)
        if residual > 10 * IK_TOLERANCE:
            raise TrajectoryError(
                f"the start point {_format_point(x_off)}, {start_offset * 100:.0f} cm off the "
                f"trajectory, is out of reach of {robot_name}"
            )
        x0 = kinematics.position(q0)
        reference = trajectories.Blend(base, x0, blend_time) if blend_time > 0 else base
        # After the blend the reference repeats (circle, figure-eight) or holds (stroke,
        # waypoints): two cycles past the blend cover every posture the arm takes, however long
        # the run (a 1e5 s run would otherwise spend hours in IK before its memory check).
        horizon = min(duration, blend_time + 2.0 * _check_horizon(kind, base, period, duration))
        path = check_path(kinematics, reference, horizon, q0, q_candidate,
                          robot_name=robot_name)
        return Placement(q_rest=np.array(q_candidate, dtype=float), q0=q0,
                         dq0=np.zeros(kinematics.lower.size), x0=x0,
                         center=np.asarray(where, dtype=float), base_trajectory=base,
                         reference=reference, path=path)

    if q_rest is not None:
        candidates = iter([("given rest posture", np.asarray(q_rest, dtype=float), False)])
    else:
        candidates = _rest_candidates(kinematics, ready_pose, seed)
    started = time.perf_counter()
    failures: list[tuple[str, np.ndarray, bool, TrajectoryError]] = []
    for label, q_candidate, searched in candidates:
        if failures and time.perf_counter() - started > time_budget:
            break
        try:
            placement = attempt(q_candidate, searched, size)
        except OutOfReach as error:
            if fixed_path:  # the path does not move with the posture: no posture can help
                raise
            failures.append((label, q_candidate, searched, error))
            continue
        except TrajectoryError as error:
            failures.append((label, q_candidate, searched, error))
            continue
        placement.search = {"rest_posture": label, "tried": len(failures) + 1,
                            "seconds": round(time.perf_counter() - started, 3)}
        return placement

    # the margins are a preference: before refusing, the best postures try without them
    for label, q_candidate, searched, _ in failures[:LARGEST_SIZE_POSTURES]:
        if not searched:
            continue
        try:
            placement = attempt(q_candidate, False, size)
        except TrajectoryError:
            continue
        placement.search = {"rest_posture": f"{label} (without the search margins)",
                            "tried": len(failures),
                            "seconds": round(time.perf_counter() - started, 3)}
        return placement
    first = str(failures[0][3]) if failures else "no rest posture to try"
    seconds = time.perf_counter() - started
    tried = (f"{len(failures)} rest posture{'s' if len(failures) != 1 else ''} tried in "
             f"{seconds:.2f} s")
    if fixed_path:
        raise TrajectoryError(f"{first} ({tried})")
    postures = [(q, searched) for _, q, searched, _ in failures[:LARGEST_SIZE_POSTURES]]
    largest = _largest_size(attempt, size, postures, time_budget)
    if largest is None:
        raise TrajectoryError(
            f"no placement of {robot_name} fits a {kind} of size {size:g} m, nor one of "
            f"{SMALLEST_SIZE * 1000:g} mm ({tried}; with the first: {first})")
    raise TrajectoryError(
        f"no placement of {robot_name} fits a {kind} of size {size:g} m ({tried}; with the "
        f"first: {first}); the largest that fits is {largest:.3f} m (--size {largest:.3f})")


def _largest_size(attempt, size: float, postures, time_budget: float) -> float | None:
    """Largest size (m, rounded down to the mm) that some posture of `postures` ((q, searched)
    pairs, in search order) places: bisection on [SMALLEST_SIZE, size], where a size fits when
    the quick check (one cycle of the base path, margins for searched postures) passes from
    any posture (the last one that passed is tried first); the answer is then verified by a
    full placement from its posture, shrunk by 10% at a time if the quick check was
    optimistic. After `time_budget` s a size counts as not fitting (the answer stays a size
    that was verified, only smaller). None when not even SMALLEST_SIZE fits."""
    import time

    order = list(range(len(postures)))
    deadline = time.perf_counter() + time_budget

    def fits(s) -> int | None:
        for k in order:
            if time.perf_counter() > deadline and s > SMALLEST_SIZE:
                return None
            q, searched = postures[k]
            try:
                attempt(q, searched, s, quick=True, step=BISECTION_STEP)
            except TrajectoryError:
                continue
            order.remove(k)
            order.insert(0, k)
            return k
        return None

    low, high = SMALLEST_SIZE, size
    winner = fits(low)
    if winner is None:
        return None
    for _ in range(8):
        middle = 0.5 * (low + high)
        found = fits(middle)
        if found is not None:
            low, winner = middle, found
        else:
            high = middle
    best = np.floor(low * 1000) / 1000
    while best >= SMALLEST_SIZE:
        verified = 0
        for k in list(order):  # the bisection's winner first, then others that pass quickly
            q, searched = postures[k]
            try:
                attempt(q, searched, best, quick=k != winner)
                if k != winner:
                    attempt(q, searched, best)
                return float(best)
            except TrajectoryError:
                verified += 1
                if verified >= 3:
                    break
        best = np.floor(0.9 * best * 1000) / 1000
    return None


def check_path_dynamics(kinematics: TaskKinematics, reference, path: PathCheck,
                        robot_name: str = "the robot", effort_limits: bool = True) -> dict:
    """Refuse (TrajectoryError) a path whose speed or acceleration the TRUE arm cannot follow
    within its velocity and effort limits, at the samples of the path check: the joint velocity
    q' = J^+ x_d' and acceleration q'' = J^+ (x_d'' - J' q') along the IK path, and the torque
    rnea(q, q', q'') they need (gravity included). Limits that are absent, zero or infinite are
    not checked; `effort_limits=False` (a run without saturation, --no-effort-limits) records
    the effort ratio but does not refuse it. Returns the largest ratios found (JSON-safe), for
    the meta block."""
    import pinocchio as pin

    model, data, frame = kinematics.model, kinematics.model.createData(), kinematics.frame_id
    rows = kinematics.rows
    limits = {"velocity": np.array(model.velocityLimit, dtype=float),
              "effort": np.array(model.effortLimit, dtype=float)}
    needs = {"velocity": "rad/s (or m/s)", "effort": "N m (or N)"}
    worst = {"velocity_ratio": 0.0, "effort_ratio": 0.0}
    frame_type = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def ratios(kind: str, values: np.ndarray) -> np.ndarray | None:
        """|values| / limit per sample and joint (T, n), None when no limit applies."""
        limit = limits[kind]
        checked = np.isfinite(limit) & (limit > 0)
        if not checked.any():
            return None
        ratio = np.zeros(values.shape)
        ratio[:, checked] = np.abs(values[:, checked]) / limit[checked]
        return ratio

    def refuse(kind: str, values: np.ndarray, ratio: np.ndarray, t: float):
        joint = int(np.argmax(ratio))
        limit = limits[kind]
        raise TrajectoryError(
            f"the path is too demanding for {robot_name} at t={t:.2f} s: joint "
            f"{_joint_name(model, joint)} would need {abs(values[joint]):.3g} {needs[kind]}, "
            f"above its {kind} limit {limit[joint]:.3g}; slow it down (--period) or make it "
            "smaller (--size)" + (", or run without saturation (--no-effort-limits)"
                                  if kind == "effort" else ""))

    # The algebra batched over the samples (one stacked pseudo-inverse, the reference sampled
    # at once); Pinocchio's calls stay per sample. Refused at the first sample, in time order,
    # whose velocity (checked first) or effort exceeds its limit, as a per-sample loop would.
    times = np.asarray(path.t, dtype=float)
    count, m = times.size, rows.size
    if count == 0:
        return worst
    if isinstance(reference, Trajectory):
        _, dx, ddx = reference.sample_many(times)
    else:
        samples = [reference.sample(float(t)) for t in times]
        dx = np.array([np.asarray(r.dx, dtype=float) for r in samples])
        ddx = np.array([np.asarray(r.ddx, dtype=float) for r in samples])
    dx, ddx = dx[:, :m], ddx[:, :m]
    jacobians = np.empty((count, m, model.nv))
    for k, q in enumerate(path.q):
        pin.computeJointJacobians(model, data, q)  # joint placements and Jacobians
        pin.updateFramePlacement(model, data, frame)
        jacobians[k] = pin.getFrameJacobian(model, data, frame, frame_type)[rows]
    inverses = np.linalg.pinv(jacobians)
    dq = np.einsum("kij,kj->ki", inverses, dx)
    rates = np.empty((count, m))
    for k, q in enumerate(path.q):
        pin.computeJointJacobiansTimeVariation(model, data, q, dq[k])
        rates[k] = pin.getFrameJacobianTimeVariation(model, data, frame, frame_type)[rows] @ dq[k]
    ddq = np.einsum("kij,kj->ki", inverses, ddx - rates)
    torques = np.array([pin.rnea(model, data, q, dq[k], ddq[k]) for k, q in enumerate(path.q)])
    speed, effort = ratios("velocity", dq), ratios("effort", torques)
    over = np.zeros(count, dtype=bool)
    if speed is not None:
        worst["velocity_ratio"] = float(speed.max())
        over |= speed.max(axis=1) > 1.0
    if effort is not None:
        worst["effort_ratio"] = float(effort.max())
        if effort_limits:
            over |= effort.max(axis=1) > 1.0
    if over.any():
        k = int(np.argmax(over))
        if speed is not None and speed[k].max() > 1.0:
            refuse("velocity", dq[k], speed[k], times[k])
        refuse("effort", torques[k], effort[k], times[k])
    return worst


def _joint_name(model, velocity_index: int) -> str:
    """The name of the joint that owns tangent coordinate `velocity_index`."""
    for joint in range(1, model.njoints):
        start = model.idx_vs[joint]
        if start <= velocity_index < start + model.nvs[joint]:
            return repr(model.names[joint])
    return f"#{velocity_index}"
