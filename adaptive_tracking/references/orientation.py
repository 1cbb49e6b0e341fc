"""Desired orientations for pose tasks, with analytic angular velocity and acceleration, and the
pose trajectory that joins one to a position trajectory.

    OrientationReference(R0)                              a constant orientation
    OrientationReference(R0, axis=(0, 0, 1), rate=0.2)    a slow rotation about a world axis
    OrientationReference(R0, ..., start=R_start, blend_time=1.0)
                                                          starting at R_start (the robot's
                                                          orientation at rest) and blending
                                                          onto the profile above

The profile is R_d(t) = A(t) R0 Exp(c(t) xi): A(t) = Rot(axis, rate t) turns about the world
axis; xi = Log(R0^T R_start) is the start's offset from R0 (body frame) and c(t) = 1 - sigma(t)
fades it with the minimum-jerk quintic sigma over `blend_time`. Because Exp(c xi) turns about
the fixed axis xi, its body angular velocity is c' xi, so the world angular velocity and
acceleration are

    omega_d  = rate axis + c' A R0 xi
    omega_d' = c'' A R0 xi + c' (rate axis) x (A R0 xi)

`PoseTrajectory(position, orientation).sample(t)` gives the `Reference` of a pose task
(`controllers.task`): x = position, dx = [x_d'; omega_d], ddx = [x_d''; omega_d'],
rotation = R_d.

Units: rad, rad/s, rad/s^2; rotations are 3 x 3 matrices (world frame).
"""

from __future__ import annotations

import math

import numpy as np

from adaptive_tracking.controllers.base import Reference
from adaptive_tracking.exceptions import TrajectoryError
from adaptive_tracking.references.trajectories import (
    Trajectory,
    _quintic,
    _quintic_many,
    defining_class,
)


def _rotation(name: str, value) -> np.ndarray:
    try:
        R = np.array(value, dtype=float).reshape(3, 3)
    except (TypeError, ValueError) as error:
        raise TrajectoryError(f"{name} is not a 3 x 3 rotation matrix") from error
    if not np.all(np.isfinite(R)) or np.abs(R @ R.T - np.eye(3)).max() > 1e-9 \
            or np.linalg.det(R) < 0:
        raise TrajectoryError(f"{name} is not a rotation matrix (orthonormal, det +1)")
    return R


def _exp3(v: np.ndarray) -> np.ndarray:
    """Rodrigues' formula."""
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    K = np.array(((0.0, -k[2], k[1]), (k[2], 0.0, -k[0]), (-k[1], k[0], 0.0)))
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def _exp3_many(v: np.ndarray) -> np.ndarray:
    """`_exp3` of each row of v (T, 3): (T, 3, 3), the same formula (identity below 1e-12)."""
    angle = np.sqrt(np.einsum("ij,ij->i", v, v))
    small = angle < 1e-12
    k = v / np.where(small, 1.0, angle)[:, None]
    K = np.zeros((len(v), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    R = (np.eye(3) + np.sin(angle)[:, None, None] * K
         + (1.0 - np.cos(angle))[:, None, None] * (K @ K))
    R[small] = np.eye(3)
    return R


def _log3(R: np.ndarray) -> np.ndarray:
    """The rotation vector of R (angle below pi)."""
    cosine = max(-1.0, min(1.0, 0.5 * (np.trace(R) - 1.0)))
    angle = math.acos(cosine)
    axis_sin = 0.5 * np.array((R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]))
    if angle < 1e-12:
        return axis_sin
    if math.pi - angle < 1e-6:
        raise TrajectoryError("the start orientation is half a turn from the desired one")
    return axis_sin * (angle / math.sin(angle))


class OrientationReference:
    """A desired orientation (see the module docstring). R0: the orientation at t = 0 of the
    steady profile; axis: world rotation axis (normalized); rate: rad/s about it; start and
    blend_time: the robot's orientation at rest and how long (s) the blend onto the profile
    takes."""

    def __init__(self, R0, axis=(0.0, 0.0, 1.0), rate: float = 0.0, start=None,
                 blend_time: float = 0.0) -> None:
        self.R0 = _rotation("R0", R0)
        axis = np.asarray(axis, dtype=float).ravel()
        if axis.shape != (3,) or not np.all(np.isfinite(axis)) or np.linalg.norm(axis) < 1e-12:
            raise TrajectoryError(f"rotation axis {axis.tolist()} must be a non-zero 3-vector")
        self.axis = axis / np.linalg.norm(axis)
        if not math.isfinite(rate):
            raise TrajectoryError(f"rotation rate {rate!r} must be finite (rad/s)")
        self.rate = float(rate)
        if not (math.isfinite(blend_time) and blend_time >= 0):
            raise TrajectoryError(f"blend time must be >= 0 s, got {blend_time!r}")
        self.blend_time = float(blend_time)
        self.start = None if start is None else _rotation("start orientation", start)
        self.xi = np.zeros(3) if self.start is None else _log3(self.R0.T @ self.start)
        if self.blend_time == 0.0 and np.linalg.norm(self.xi) > 0:
            raise TrajectoryError("a start orientation other than R0 needs a blend time > 0")

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(R_d, omega_d, omega_d') at time t (s)."""
        angular_velocity = self.rate * self.axis
        A = _exp3(self.rate * t * self.axis)
        if self.blend_time > 0 and t < self.blend_time:
            T = self.blend_time
            sigma, dsigma, ddsigma = _quintic(t / T)
            c, dc, ddc = 1.0 - sigma, -dsigma / T, -ddsigma / (T * T)
        else:
            c, dc, ddc = 0.0, 0.0, 0.0
        A_R0 = A @ self.R0
        R = A_R0 @ _exp3(c * self.xi) if c else A_R0
        offset = A_R0 @ self.xi
        omega = angular_velocity + dc * offset
        domega = ddc * offset + dc * np.cross(angular_velocity, offset)
        return R, omega, domega

    def sample_many(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(R_d (T, 3, 3), omega_d (T, 3), omega_d' (T, 3)) at each time of `times` (s):
        `sample`'s formulas on the vector of times (the same to rounding); a subclass that
        redefines `sample` is sampled one time at a time."""
        t = np.atleast_1d(np.asarray(times, dtype=float))
        if defining_class(type(self), "sample") is not OrientationReference:
            samples = [self.sample(float(time)) for time in t]
            return (np.array([s[0] for s in samples]).reshape(t.size, 3, 3),
                    np.array([s[1] for s in samples]).reshape(t.size, 3),
                    np.array([s[2] for s in samples]).reshape(t.size, 3))
        angular_velocity = self.rate * self.axis
        A = _exp3_many((self.rate * t)[:, None] * self.axis)
        c, dc, ddc = np.zeros(t.size), np.zeros(t.size), np.zeros(t.size)
        if self.blend_time > 0:
            T = self.blend_time
            inside = t < T
            sigma, dsigma, ddsigma = _quintic_many(t[inside] / T)
            c[inside], dc[inside], ddc[inside] = 1.0 - sigma, -dsigma / T, -ddsigma / (T * T)
        A_R0 = A @ self.R0
        R = A_R0 @ _exp3_many(c[:, None] * self.xi)  # the identity where c = 0
        offset = A_R0 @ self.xi
        omega = angular_velocity + dc[:, None] * offset
        domega = ddc[:, None] * offset + dc[:, None] * np.cross(angular_velocity, offset)
        return R, omega, domega

    def describe(self) -> dict:
        return {"orientation": "constant" if self.rate == 0 else "rotation about a world axis",
                "R0": self.R0.tolist(), "axis": self.axis.tolist(), "rate": self.rate,
                "blend_time": self.blend_time,
                "start_offset_rad": float(np.linalg.norm(self.xi))}


class PoseTrajectory(Trajectory):
    """A position trajectory (m_p axes) and an `OrientationReference`: the reference of a pose
    task (`m` is the number of position entries; `orientation` is True)."""

    orientation = True

    def __init__(self, position: Trajectory, orientation: OrientationReference) -> None:
        if not isinstance(position, Trajectory):
            raise TrajectoryError(f"a pose trajectory needs a position trajectory, got "
                                  f"{type(position).__name__}")
        if not isinstance(orientation, OrientationReference):
            raise TrajectoryError("a pose trajectory needs an OrientationReference")
        self.position_trajectory = position
        self.orientation_reference = orientation
        self.m = position.m

    def sample(self, t: float) -> Reference:
        p = self.position_trajectory.sample(t)
        R, omega, domega = self.orientation_reference.sample(t)
        return Reference(p.x, np.concatenate((p.dx, omega)), np.concatenate((p.ddx, domega)), R)

    def describe(self) -> dict:
        return {"trajectory": "pose", "position": self.position_trajectory.describe(),
                "orientation": self.orientation_reference.describe()}
