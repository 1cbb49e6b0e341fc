"""The Pinocchio implementation of the plant seam (`simulation.protocol.Plant`): forward dynamics
by `aba` and the true task-frame measurement.

The plant holds the TRUTH (true inertias, payload, tool, true lengths) as a constant `pin.Model`
and one reused `Data`. Controllers never see it; they receive only what `measure` returns.

    M(q) q'' + C(q, q') q' + g(q) = sat(tau) + tau_d         q'' = aba(q, q', sat(tau) + tau_d)
    x = task rows of the frame's world position,  x' = task rows of its world linear velocity

`effort_limit` (N m per joint, or "urdf" for the model's effortLimit) saturates the actuator
torque; the disturbance is external and is not saturated.
"""

from __future__ import annotations

import numpy as np

from adaptive_tracking.exceptions import ParameterError


class PinocchioPlant:
    """Truth of a closed loop. model: pin.Model (gravity set), frame_id: task frame index,
    task_rows: which world axes form x (e.g. [0, 1] for xy)."""

    engine = "pinocchio"

    def __init__(self, model, frame_id: int, task_rows, effort_limit=None) -> None:
        import pinocchio as pin

        self._pin = pin
        self.model = model
        self.data = model.createData()
        self.n = int(model.nv)
        self.nq = int(model.nq)
        # Vector-space configurations (no continuous joint) integrate by addition, which is
        # what pin.integrate computes there, at a fraction of the call's cost.
        self._flat = self.nq == self.n
        if not 0 <= int(frame_id) < model.nframes:
            raise ParameterError(f"frame id {frame_id} is not in the plant model")
        self.frame_id = int(frame_id)
        self.task_rows = np.asarray(task_rows, dtype=int).ravel()
        if self.task_rows.size == 0 or np.any((self.task_rows < 0) | (self.task_rows > 2)):
            raise ParameterError(f"task rows {task_rows!r} must be a subset of 0, 1, 2")
        self.m = int(self.task_rows.size)
        self.effort_limit = self._effort_limit(effort_limit)
        self._reference_frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        self._aba = pin.aba
        self._forward_kinematics = pin.forwardKinematics
        self._update_frame = pin.updateFramePlacement
        self._frame_velocity = pin.getFrameVelocity
        lower = np.tril_indices(self.n, -1)
        self._lower, self._lower_mirror = lower, (lower[1], lower[0])

    @classmethod
    def from_loaded(cls, loaded, effort_limit=None) -> "PinocchioPlant":
        """Plant of a `robots.LoadedRobot` (its model, frame and task rows)."""
        return cls(loaded.model, loaded.frame_id, loaded.task_rows, effort_limit=effort_limit)

    def _effort_limit(self, effort_limit):
        if effort_limit is None:
            return None
        if isinstance(effort_limit, str):
            if effort_limit != "urdf":
                raise ParameterError(f"effort_limit={effort_limit!r}: give numbers or 'urdf'")
            limit = np.array(self.model.effortLimit, dtype=float)
        else:
            limit = np.array(effort_limit, dtype=float).ravel()
            if limit.size == 1:
                limit = np.full(self.n, float(limit[0]))
        if limit.size != self.n:
            raise ParameterError(f"effort_limit has {limit.size} entries, the robot has {self.n} joints")
        if np.any(np.isnan(limit)) or np.any(limit <= 0):
            raise ParameterError(f"effort_limit {limit.tolist()} must be positive (inf = no limit)")
        return limit

    def measure(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x, x') of the true task frame, m and m/s, task axes only (fresh arrays)."""
        model, data, frame_id, rows = self.model, self.data, self.frame_id, self.task_rows
        self._forward_kinematics(model, data, q, dq)
        # updateFramePlacement returns the placement (cheaper than indexing data.oMf); fancy
        # indexing copies out of Pinocchio's buffers, which the next call overwrites.
        x = self._update_frame(model, data, frame_id).translation[rows]
        dx = self._frame_velocity(model, data, frame_id, self._reference_frame).linear[rows]
        return x, dx

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """Actuator torque after the effort limits (the input unchanged when there are none)."""
        if self.effort_limit is None:
            return tau
        return np.clip(tau, -self.effort_limit, self.effort_limit)

    def acceleration(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q'' = aba(q, q', tau) for the total joint torque tau (actuator + disturbance)."""
        return self._aba(self.model, self.data, q, dq, tau)

    def integrate(self, q: np.ndarray, displacement: np.ndarray) -> np.ndarray:
        """Configuration reached from q along the tangent displacement (n,): pin.integrate."""
        if self._flat:
            return q + displacement
        return self._pin.integrate(self.model, q, displacement)

    def joint_angles(self, q: np.ndarray) -> np.ndarray:
        """Readable joint coordinates (n,): the angle atan2(sin, cos) of a continuous joint."""
        if self._flat:
            return np.array(q, dtype=float)
        return self._pin.difference(self.model, self._pin.neutral(self.model), q)

    def describe(self) -> dict:
        """What this truth contains (JSON-safe)."""
        return {
            "engine": self.engine,
            "n": self.n,
            "nq": self.nq,
            "task_frame": self.model.frames[self.frame_id].name,
            "task_rows": self.task_rows.tolist(),
            "mass_kg": float(sum(self.model.inertias[k].mass for k in range(1, self.model.njoints))),
            "effort_limit": None if self.effort_limit is None else self.effort_limit.tolist(),
        }

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """True M(q) (kg m^2), symmetric (crba fills the upper triangle only)."""
        M = self._pin.crba(self.model, self.data, q)  # a fresh array
        M[self._lower] = M[self._lower_mirror]  # what triu(M) + triu(M, 1).T gives, 7x faster
        return M
