"""The path check of a square task with orientation (as many task rows as joints: a 6-DOF arm
on `--task pose`, a planar 3R arm on `--task xyrz`): the joint path of the TRUE arm along the
whole pose reference, refused before the run when it comes near a singularity or leaves the
joint limits.

Why a second check: the placement (scenario.placement) follows the position rows only, where a
6-DOF arm still has three spare joints, so a path it accepts can still ask the wrist to pass a
singularity once the orientation is held too (or, on a planar arm, the turning yaw can fold the
elbow: `space_robot_2link --task xyrz --rotation-rate 0.2` reaches a singular value of 0.013 at
3 s and diverged at 3.3 s with the torques at their 1000 N m limit). On a square task the
reference fixes the joint path (no null space), so inverse kinematics of the pose along the
reference IS the path the closed loop must follow.

The inverse kinematics: Gauss-Newton on the task error z1 of `controllers.task` (position rows
and the tracked orientation rows), from q0 at rest, every `step` s, each solve started at the
previous point. The singular value is that of the task Jacobian with the orientation rows
weighted by the arm's reach (so one radian weighs as much as moving the tool by the reach, and
the position check's threshold, `SINGULARITY_FRACTION` of the reach, applies to every row).
On redundant tasks the null-space posture chooses the path; this check is then not run.

Units: SI (m, rad, s).
"""

from __future__ import annotations

import numpy as np

from adaptive_tracking.controllers.base import Measurement
from adaptive_tracking.controllers.task import PoseTask, SubsetPoseTask
from adaptive_tracking.exceptions import TrajectoryError
from adaptive_tracking.scenario.placement import SINGULARITY_FRACTION, _format_point

IK_ITERATIONS = 30
IK_TOLERANCE = 1e-9  # of |z1|, m (orientation rows weighted as in the task)


def _task_for(m: int, rotation_axes: str):
    return PoseTask(m) if len(rotation_axes) == 3 else SubsetPoseTask(m, rotation_axes)


def check_pose_path(kinematics, reference, duration: float, q_start: np.ndarray,
                    rotation_axes: str, robot_name: str = "the robot", step: float = 0.02) -> dict:
    """Follow the pose `reference` (a PoseTrajectory) by inverse kinematics of the true arm
    (`kinematics`: scenario.placement.TaskKinematics) from `q_start` over [0, duration];
    TrajectoryError at the first point near a singularity, out of the joint limits or not
    reached. Returns {"min_singular_value", "min_singular_time", "threshold"} (weighted as the
    module docstring says)."""
    import pinocchio as pin

    model, data, frame_id = kinematics.model, kinematics.data, kinematics.frame_id
    plant = kinematics.plant
    position_rows = np.asarray(plant.position_rows, dtype=int)
    m = position_rows.size + 3
    task = _task_for(m, rotation_axes)
    selected = ["xyz".index(a) for a in task.rotation_axes]
    reach = kinematics.reach()
    threshold = SINGULARITY_FRACTION * reach
    coordinates = kinematics.coordinates
    at_rest = np.zeros(plant.n)
    q = np.array(q_start, dtype=float)
    smallest, smallest_at = np.inf, 0.0
    for t in np.arange(0.0, duration + 0.5 * step, step):
        desired = reference.sample(float(t))
        for _ in range(IK_ITERATIONS):
            x, dx, R = plant.measure(q, at_rest)
            measurement = Measurement(q, at_rest, x, dx, R)
            z1 = task.errors(measurement, desired)[0]
            J_full = pin.computeFrameJacobian(model, data, q, frame_id,
                                              pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            J = np.concatenate((J_full[position_rows], J_full[3:]))
            J_task = task.jacobian_only(J, measurement, desired)
            if np.linalg.norm(z1) < IK_TOLERANCE:
                break
            correction = np.linalg.lstsq(J_task, z1, rcond=None)[0]
            largest = np.max(np.abs(correction))
            if largest > 0.3:  # keep the steps local: the path, not another branch
                correction *= 0.3 / largest
            q = coordinates.integrate(q, -correction)
        if np.linalg.norm(z1) > 1e3 * IK_TOLERANCE:
            raise TrajectoryError(
                f"the pose trajectory leaves what {robot_name} can follow at t={t:.2f} s: point "
                f"{_format_point(desired.x)} with its orientation not reached (task error "
                f"{np.linalg.norm(z1):.2g})")
        weighted = np.concatenate((J_full[position_rows], reach * J_full[3:][selected]))
        sigma = float(np.linalg.svd(weighted, compute_uv=False)[-1])
        if sigma < threshold:
            raise TrajectoryError(
                f"the pose trajectory brings {robot_name} near a singularity at t={t:.2f} s, "
                f"point {_format_point(desired.x)}: smallest singular value of the task "
                f"Jacobian {sigma:.4f} < {threshold:.4f} (orientation rows weighted by the reach "
                f"{reach:.3f} m); choose a slower --rotation-rate, a shorter --duration, "
                "another --center or another --rest-posture")
        angles = kinematics.angles(q)
        outside = kinematics.bounded & ((angles < kinematics.lower) | (angles > kinematics.upper))
        if outside.any():
            names = [coordinates.joint_names[v] for v in np.flatnonzero(outside)]
            raise TrajectoryError(
                f"the pose trajectory takes {robot_name} beyond the limits of "
                f"{', '.join(names)} at t={t:.2f} s (point {_format_point(desired.x)})")
        if sigma < smallest:
            smallest, smallest_at = sigma, float(t)
    return {"min_singular_value": smallest, "min_singular_time": smallest_at,
            "threshold": threshold}
