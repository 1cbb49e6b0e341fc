"""The Pinocchio implementation of the plant seam (`simulation.protocol.Plant`): forward dynamics
by `aba` and the true task-frame measurement.

The plant holds the TRUTH (true inertias, payload, tool, true lengths, friction, armature) as a
constant `pin.Model` and one reused `Data`. Controllers never see it; they receive only what
`measure` returns.

    (M(q) + diag(A)) q'' + C(q, q') q' + g(q) = sat(tau) + tau_d - D q' + f_c
    q'' = aba(q, q', sat(tau) + tau_d - D q') + M^-1 f_c                (armature A in the model)
    x = task rows of the frame's world position,  x' = task rows of its world linear velocity

`effort_limit` (N m per joint, or "urdf" for the model's effortLimit) saturates the actuator
torque; the disturbance is external and is not saturated. `friction` (a
`simulation.friction.JointFriction`) sets viscous damping D, armature A and Coulomb friction:
f_c is MuJoCo's frictionloss soft constraint solved exactly ("soft", stiction, the default) or
-F_c tanh(q'/w) ("tanh"); see that module for both models and the step-size bound. None keeps the
frictionless truth of earlier releases (the model's own armature, no damping, no friction), and
`JointFriction()` takes the URDF's `<dynamics damping friction>`, which Pinocchio parses but
`aba` ignores. `PinocchioPlant.from_truth(true_plant, ...)` builds the plant of a scenario's
`TruePlant` and says in `describe()` what it contains (payload, tool, lengths, friction);
`simulation.engines.make_plant(engine, loaded, true_plant, ...)` builds either engine's plant
from the same truth.
"""

from __future__ import annotations

import numpy as np

from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.simulation.friction import (
    JointFriction,
    soft_coulomb_acceleration,
    soft_regularization,
)

# Passing friction=None: the frictionless truth of earlier releases (armature: the model's own).
FRICTIONLESS = JointFriction(coulomb=0.0, viscous=0.0)


def truth_description(true_plant) -> dict:
    """What a scenario's `TruePlant` adds to the nominal robot (JSON-safe), for describe()."""
    return {
        "payload_kg": float(true_plant.payload_mass),
        "tool_offset_m": np.asarray(true_plant.tool_offset, dtype=float).tolist(),
        "length_factors": np.asarray(true_plant.length_factors, dtype=float).tolist(),
    }


class PinocchioPlant:
    """Truth of a closed loop. model: pin.Model (gravity set), frame_id: task frame index,
    task_rows: which world axes form x (e.g. [0, 1] for xy); effort_limit: see the module;
    friction: a JointFriction, or None for none; description: extra describe() entries (JSON-safe:
    what the truth contains that the model does not say, e.g. the payload).

    `soft_coulomb` says whether the truth's Coulomb friction is the "soft" model (some F > 0),
    `soft_regularization` (n,) its R_i per joint (ones when it is not)."""

    engine = "pinocchio"

    @classmethod
    def from_truth(cls, true_plant, effort_limit=None, **options) -> PinocchioPlant:
        """The plant of a scenario's `model.truth.TruePlant` (task point: the tool tip)."""
        return cls(true_plant.model, true_plant.frame_id, true_plant.task_rows,
                   effort_limit=effort_limit, **options)

    def __init__(self, model, frame_id: int, task_rows, effort_limit=None, *,
                 friction: JointFriction | None = None, description: dict | None = None) -> None:
        import pinocchio as pin

        self._pin = pin
        if friction is None:
            friction = FRICTIONLESS
        if not isinstance(friction, JointFriction):
            raise ParameterError(f"friction must be a JointFriction or None, got {type(friction).__name__}")
        self.friction = friction.resolve(model)
        if not np.array_equal(self.friction.armature, np.asarray(model.armature)):
            # aba / crba / rnea read the armature from the model: a copy carries the truth's,
            # and the caller's model stays untouched.
            model = pin.Model(model)
            model.armature = self.friction.armature.copy()
        self.model = model
        self.data = model.createData()
        self._description = dict(description or {})
        self.n = int(model.nv)
        self.nq = int(model.nq)
        # Vector-space configurations (no continuous joint) integrate by addition, which is
        # what pin.integrate computes there, at a fraction of the call's cost.
        self._flat = self.nq == self.n
        if not 0 <= int(frame_id) < model.nframes:
            raise ParameterError(f"frame id {frame_id} is not in the plant model")
        self.frame_id = int(frame_id)
        self.task_rows = np.asarray(task_rows, dtype=int).ravel()
        rows = self.task_rows
        if rows.size == 0 or np.any((rows < 0) | (rows > 5)) or len(set(rows.tolist())) != rows.size:
            raise ParameterError(f"task rows {task_rows!r} must be distinct entries of 0-5")
        # position rows, then all three angular rows on a pose task (controllers.task)
        self.position_rows = rows[rows < 3]
        self.orientation = bool(np.any(rows >= 3))
        if self.orientation and rows[self.position_rows.size:].tolist() != [3, 4, 5]:
            raise ParameterError(f"task rows {task_rows!r}: a pose task ends with 3, 4, 5")
        self.m = int(rows.size)
        self.m_position = int(self.position_rows.size)
        self.effort_limit = self._effort_limit(effort_limit)
        self._reference_frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        lower = np.tril_indices(self.n, -1)
        self._lower, self._lower_mirror = lower, (lower[1], lower[0])
        # `_aba(model, data, q, v, tau)` is q'' with the plant's friction: pin.aba itself when
        # there is none (the per-step path stays one call), chosen once here.
        friction = self.friction
        self._viscous = friction.viscous if friction.has_viscous else None
        soft = friction.has_coulomb and friction.coulomb_model == "soft"
        self._coulomb = friction.coulomb if friction.has_coulomb and not soft else None
        self._inverse_width = 1.0 / friction.coulomb_width
        self.soft_coulomb = bool(soft)
        # R_i of the soft model for every joint, from M^-1 at the neutral configuration
        # (MuJoCo's dof_invweight0 at qpos0); the compiled plant takes it as an input
        self.soft_regularization = (soft_regularization(np.diag(self._inverse_mass(
            pin.neutral(model)))) if soft else np.ones(self.n))
        if soft:
            # MuJoCo's frictionloss rows: joints with F > 0
            self._soft_rows = np.flatnonzero(friction.coulomb > 0)
            self._soft_R = self.soft_regularization[self._soft_rows]
            self._soft_limit = friction.coulomb[self._soft_rows]
            # the last call's zone pattern, the first guess of the next (see the friction module)
            self._soft_zones = np.zeros(self._soft_rows.size)
            self._aba = self._aba_soft
        elif self._viscous is None and self._coulomb is None:
            self._aba = pin.aba
        else:
            self._aba = self._aba_friction
        self._forward_kinematics = pin.forwardKinematics
        self._update_frame = pin.updateFramePlacement
        self._frame_velocity = pin.getFrameVelocity

    @classmethod
    def from_loaded(cls, loaded, effort_limit=None, *, friction: JointFriction | None = None
                    ) -> PinocchioPlant:
        """Plant of a `robots.LoadedRobot` (its model, frame and task rows)."""
        return cls(loaded.model, loaded.frame_id, loaded.task_rows, effort_limit=effort_limit,
                   friction=friction)

    @classmethod
    def from_truth(cls, true_plant, effort_limit=None, *, friction: JointFriction | None = None
                   ) -> PinocchioPlant:
        """Plant of a `scenario.TruePlant` (model, tool-tip frame, task rows); describe() names
        its payload, tool offset and length factors."""
        return cls(true_plant.model, true_plant.frame_id, true_plant.task_rows,
                   effort_limit=effort_limit, friction=friction,
                   description=truth_description(true_plant))

    def _aba_friction(self, model, data, q, dq, tau):
        """aba under tau minus the plant's viscous and (smooth) Coulomb friction torques."""
        if self._viscous is not None:
            tau = tau - self._viscous * dq
        if self._coulomb is not None:
            tau = tau - self._coulomb * np.tanh(dq * self._inverse_width)
        return self._pin.aba(model, data, q, dq, tau)

    def _inverse_mass(self, q: np.ndarray) -> np.ndarray:
        """M(q)^-1, symmetric (computeMinverse fills the upper triangle)."""
        inverse = self._pin.computeMinverse(self.model, self.data, q).copy()
        inverse[self._lower] = inverse[self._lower_mirror]
        return inverse

    def _aba_soft(self, model, data, q, dq, tau):
        """q'' with MuJoCo's frictionloss on the rows with Coulomb friction (friction module)."""
        if self._viscous is not None:
            tau = tau - self._viscous * dq
        free = self._pin.aba(model, data, q, dq, tau).copy()
        M = self._pin.crba(model, data, q).copy()
        M[self._lower] = M[self._lower_mirror]
        return soft_coulomb_acceleration(M, free, dq, self._soft_rows, self._soft_R,
                                         self._soft_limit, zones=self._soft_zones)

    def friction_torque(self, dq: np.ndarray) -> np.ndarray:
        """The joint torque the viscous and "tanh" Coulomb friction add at velocity dq (N m,
        <= 0 along dq). The "soft" model's force depends on q and tau too: ParameterError."""
        if self.friction.has_coulomb and self.friction.coulomb_model == "soft":
            raise ParameterError("the soft Coulomb model's torque depends on the state and the "
                                 "torque, not on q' alone")
        tau = np.zeros(self.n)
        if self._viscous is not None:
            tau -= self._viscous * dq
        if self._coulomb is not None:
            tau -= self._coulomb * np.tanh(np.asarray(dq) * self._inverse_width)
        return tau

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

    def measure(self, q: np.ndarray, dq: np.ndarray) -> tuple:
        """(x, x') of the true task frame, m and m/s, task axes only (fresh arrays); on a pose
        task (x, [x'; omega], R): the world angular velocity omega (rad/s) ends x', and the
        frame's world rotation R (3, 3) comes third (the `Measurement` fields)."""
        model, data, frame_id = self.model, self.data, self.frame_id
        self._forward_kinematics(model, data, q, dq)
        # updateFramePlacement returns the placement (cheaper than indexing data.oMf); fancy
        # indexing copies out of Pinocchio's buffers, which the next call overwrites.
        placement = self._update_frame(model, data, frame_id)
        velocity = self._frame_velocity(model, data, frame_id, self._reference_frame)
        if not self.orientation:
            rows = self.task_rows
            return placement.translation[rows], velocity.linear[rows]
        rows = self.position_rows
        return (placement.translation[rows],
                np.concatenate((velocity.linear[rows], velocity.angular)),
                placement.rotation.copy())

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """Actuator torque after the effort limits (the input unchanged when there are none)."""
        if self.effort_limit is None:
            return tau
        return np.clip(tau, -self.effort_limit, self.effort_limit)

    def acceleration(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q'' for the total joint torque tau (actuator + disturbance): aba, armature included,
        under tau plus the plant's friction torque."""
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
        """What this truth contains (JSON-safe): engine, joints, task frame, total mass, effort
        limits, friction (per-joint Coulomb, viscous, armature, their sources, the Coulomb
        model), and the description given (payload, tool offset, length factors)."""
        return {
            **self._description,
            "engine": self.engine,
            "n": self.n,
            "nq": self.nq,
            "task_frame": self.model.frames[self.frame_id].name,
            "task_rows": self.task_rows.tolist(),
            "mass_kg": float(sum(self.model.inertias[k].mass for k in range(1, self.model.njoints))),
            "effort_limit": None if self.effort_limit is None else self.effort_limit.tolist(),
            "friction": self.friction.describe(),
        }

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """True M(q) (kg m^2), symmetric (crba fills the upper triangle only)."""
        M = self._pin.crba(self.model, self.data, q)  # a fresh array
        M[self._lower] = M[self._lower_mirror]  # what triu(M) + triu(M, 1).T gives, 7x faster
        return M
