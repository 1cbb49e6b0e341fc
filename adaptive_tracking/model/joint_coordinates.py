"""Joint coordinates of a Pinocchio model: configurations q (nq) versus readable angles (n).

Everywhere in the library q is the Pinocchio configuration of the model: nq entries, in which a
continuous joint (Pinocchio's unbounded revolute, JointModelRUBX/RUBY/RUBZ or
RevoluteUnboundedUnaligned) is the pair (cos, sin). Velocities, torques and displacements have
nv = n entries, one per joint. People, logs, limits and user-given postures use the n readable
coordinates instead (rad for revolute and continuous joints, m for prismatic ones).

`JointCoordinates(model)` is built once per constant model and converts between the two, moves on
the configuration manifold (`integrate`, `difference`: Pinocchio's, plain addition and
subtraction when every joint is 1-dimensional) and draws valid random configurations within
finite bounds. Only 1-DoF joints are supported (revolute, continuous, prismatic); a spherical,
planar, free or composite joint is refused with a line naming it.
"""

from __future__ import annotations

import numpy as np

from adaptive_tracking.exceptions import ParameterError

REVOLUTE_JOINTS = frozenset({"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"})
CONTINUOUS_JOINTS = frozenset(
    {"JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned"}
)
PRISMATIC_JOINTS = frozenset({"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"})
SUPPORTED_JOINTS = REVOLUTE_JOINTS | CONTINUOUS_JOINTS | PRISMATIC_JOINTS

# A limit span wider than this (m or rad) is a placeholder for "no limit" (URDF writers use 1e10,
# Pinocchio uses the largest double), so it is replaced by [-pi, pi] like an absent one.
_UNBOUNDED_SPAN = 1e6


def joint_kind(shortname: str) -> str:
    """'revolute', 'continuous' or 'prismatic' for a supported Pinocchio joint short name, else
    the short name itself."""
    if shortname in REVOLUTE_JOINTS:
        return "revolute"
    if shortname in CONTINUOUS_JOINTS:
        return "continuous"
    if shortname in PRISMATIC_JOINTS:
        return "prismatic"
    return shortname


def unsupported_joints(model) -> list[tuple[str, str]]:
    """(name, Pinocchio short name) of every joint of `model` that is not revolute, continuous or
    prismatic (spherical, planar, free-flyer, composite, mimic...)."""
    return [
        (model.names[j], model.joints[j].shortname())
        for j in range(1, model.njoints)
        if model.joints[j].shortname() not in SUPPORTED_JOINTS
    ]


class JointCoordinates:
    """Coordinates of one constant model (see the module docstring). Cheap per-step methods.

    Attributes: nq, nv (= n), flat (nq == nv: no continuous joint), continuous (bool mask over the
    n tangent coordinates), kinds (per joint: 'revolute', 'continuous', 'prismatic'), joint_names
    (per tangent coordinate), lower / upper (n,) finite readable limits (rad or m): the model's,
    with [-pi, pi] for continuous joints and for absent, infinite or empty limits; limited (n,)
    True where those limits are the model's own (not continuous, not absent); q_index (n,) the
    entry of q holding each readable coordinate (a continuous joint's cos: not readable alone).
    """

    def __init__(self, model) -> None:
        import pinocchio as pin

        bad = unsupported_joints(model)
        if bad:
            listed = ", ".join(f"{name!r} ({kind})" for name, kind in bad)
            raise ParameterError(
                f"unsupported joint(s) {listed}: only revolute, continuous and prismatic joints "
                "can be controlled"
            )
        self._pin = pin
        self.model = model
        self.nq = int(model.nq)
        self.nv = int(model.nv)
        self.n = self.nv
        self.flat = self.nq == self.nv
        kinds, names = [], []
        flat_q, flat_v, cos_q, continuous_v = [], [], [], []
        for j in range(1, model.njoints):
            joint = model.joints[j]
            kind = joint_kind(joint.shortname())
            kinds.append(kind)
            names.append(model.names[j])
            if kind == "continuous":
                cos_q.append(joint.idx_q)
                continuous_v.append(joint.idx_v)
            else:
                flat_q.append(joint.idx_q)
                flat_v.append(joint.idx_v)
        self.kinds: tuple[str, ...] = tuple(kinds)
        self.joint_names: tuple[str, ...] = tuple(names)
        self.continuous = np.zeros(self.nv, dtype=bool)
        self.continuous[continuous_v] = True
        self._flat_q = np.array(flat_q, dtype=int)
        self._flat_v = np.array(flat_v, dtype=int)
        self._cos_q = np.array(cos_q, dtype=int)
        self._sin_q = self._cos_q + 1
        self._continuous_v = np.array(continuous_v, dtype=int)

        lower = np.full(self.nv, -np.pi)
        upper = np.full(self.nv, np.pi)
        model_lower = np.asarray(model.lowerPositionLimit, dtype=float)
        model_upper = np.asarray(model.upperPositionLimit, dtype=float)
        if self._flat_q.size:
            low, high = model_lower[self._flat_q], model_upper[self._flat_q]
            with np.errstate(over="ignore", invalid="ignore"):  # +-max double: span overflows
                usable = (
                    np.isfinite(low) & np.isfinite(high) & (high > low)
                    & (high - low <= _UNBOUNDED_SPAN)
                )
            lower[self._flat_v[usable]] = low[usable]
            upper[self._flat_v[usable]] = high[usable]
        limited = np.zeros(self.nv, dtype=bool)
        if self._flat_q.size:
            limited[self._flat_v[usable]] = True
        limited.setflags(write=False)
        self.limited = limited
        q_index = np.empty(self.nv, dtype=int)
        q_index[self._flat_v] = self._flat_q
        q_index[self._continuous_v] = self._cos_q
        q_index.setflags(write=False)
        self.q_index = q_index
        lower.setflags(write=False)
        upper.setflags(write=False)
        self.lower, self.upper = lower, upper
        self._neutral = np.asarray(pin.neutral(model), dtype=float)
        self._neutral.setflags(write=False)

    # ------------------------------------------------------------------ conversions

    def configuration(self, angles) -> np.ndarray:
        """q (..., nq) of readable coordinates (..., n) (rad or m): (cos, sin) for continuous
        joints. A fresh array."""
        angles = np.asarray(angles, dtype=float)
        if angles.shape[-1:] != (self.nv,):
            raise ParameterError(f"expected {self.nv} joint coordinates, got shape {angles.shape}")
        if self.flat:
            return angles.copy()
        q = np.empty(angles.shape[:-1] + (self.nq,))
        q[..., self._flat_q] = angles[..., self._flat_v]
        theta = angles[..., self._continuous_v]
        q[..., self._cos_q] = np.cos(theta)
        q[..., self._sin_q] = np.sin(theta)
        return q

    def angles(self, q) -> np.ndarray:
        """Readable coordinates (..., n) of configurations (..., nq): atan2(sin, cos) in
        (-pi, pi] for continuous joints. A fresh array."""
        q = np.asarray(q, dtype=float)
        if q.shape[-1:] != (self.nq,):
            raise ParameterError(f"expected a configuration of {self.nq} entries, got shape {q.shape}")
        if self.flat:
            return q.copy()
        angles = np.empty(q.shape[:-1] + (self.nv,))
        angles[..., self._flat_v] = q[..., self._flat_q]
        angles[..., self._continuous_v] = np.arctan2(q[..., self._sin_q], q[..., self._cos_q])
        return angles

    def neutral(self) -> np.ndarray:
        """Pinocchio's neutral configuration (all angles zero), a fresh (nq,) array."""
        return self._neutral.copy()

    # ------------------------------------------------------------------ the manifold

    def integrate(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Configuration reached from q along the tangent displacement v (n,): pin.integrate
        (q + v when flat)."""
        if self.flat:
            return q + v
        return self._pin.integrate(self.model, q, v)

    def difference(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """Tangent displacement (n,) from q0 to q1: pin.difference (q1 - q0 when flat), so that
        integrate(q0, difference(q0, q1)) == q1. Continuous joints take the short way round."""
        if self.flat:
            return q1 - q0
        return self._pin.difference(self.model, q0, q1)

    # ------------------------------------------------------------------ sampling and limits

    def random_configurations(self, count: int, seed: int, margin: float = 0.0) -> np.ndarray:
        """`count` valid configurations (count, nq), uniform in the readable coordinates within
        [lower, upper] shrunk by `margin` (a fraction of each span) at both ends; a continuous
        joint has no limit to keep away from, so its angle always covers [-pi, pi].

        Angles are drawn, then mapped to the manifold, so a continuous joint's (cos, sin) is
        always a unit vector; with finite bounds this is the distribution of
        `pin.randomConfiguration(model, lower, upper)`, but seeded by numpy (reproducible and
        free of Pinocchio's global random state). For a model without continuous joints the
        draws are exactly `lower + (upper - lower) * rng.random((count, n))`.
        """
        shrink = np.where(self.continuous, 0.0, margin) * (self.upper - self.lower)
        lower = self.lower + shrink
        upper = self.upper - shrink
        rng = np.random.default_rng(seed)
        angles = lower + (upper - lower) * rng.random((count, self.nv))
        return self.configuration(angles)

    def clip(self, q: np.ndarray) -> np.ndarray:
        """q with every bounded coordinate clipped to [lower, upper] and every continuous joint's
        (cos, sin) put back on the unit circle (a continuous joint has no limit). Fresh array."""
        q = np.asarray(q, dtype=float)
        if self.flat:  # np.clip's definition, without its per-call overhead (IK calls it often)
            return np.minimum(np.maximum(q, self.lower), self.upper)
        clipped = q.copy()
        clipped[..., self._flat_q] = np.clip(
            q[..., self._flat_q], self.lower[self._flat_v], self.upper[self._flat_v]
        )
        theta = np.arctan2(q[..., self._sin_q], q[..., self._cos_q])
        clipped[..., self._cos_q] = np.cos(theta)
        clipped[..., self._sin_q] = np.sin(theta)
        return clipped

    def within_limits(self, q: np.ndarray, tolerance: float = 0.0) -> bool:
        """True when every readable coordinate of q lies in [lower - tol, upper + tol]."""
        angles = self.angles(q)
        return bool(np.all(angles >= self.lower - tolerance) and np.all(angles <= self.upper + tolerance))
