"""Joint friction and armature of a TRUE plant: one description that both plants (Pinocchio and
MuJoCo) apply, so a run states once what its truth contains.

Per joint (generalized velocity) i, the plant adds to the joint torque

    tau_i  -=  viscous_i q'_i  +  coulomb_i sgn(q'_i)          and M(q) += diag(armature)

- `viscous` (N m s/rad, N s/m for a prismatic joint): linear damping, identical on both plants.
- `armature` (kg m^2, kg): rotor inertia reflected through the gear, added to M's diagonal
  (Pinocchio's `model.armature`, which `aba`, `crba` and `rnea` include; MuJoCo's joint
  `armature`), identical on both plants.
- `coulomb` (N m, N): dry friction, in one of two models, the same on both plants:
  - "soft" (default): MuJoCo's `frictionloss`, a soft constraint per joint with MuJoCo's default
    softness (solref 0.02 s, damping ratio 1; solimp dmin 0.9, dmax 0.95). It is stiction: q''
    solves M (q'' - a0) = f with, per joint, f_i = clip(-(q''_i + b q'_i) / R_i, -F_i, F_i),
    a0 the frictionless q'', b = 2 / (dmax 0.02 s) and R_i = (1 - dmin) / dmin (M0^-1)_ii (M0
    at the neutral configuration, armature included): a joint at rest pushed below F_i is held
    (only 10 % of the push leaks through and its speed decays at ~95 /s), sliding fast it meets
    exactly -F_i sgn(q'_i). MuJoCo's solver computes it in `mj_forward`; the Pinocchio plant
    solves the same convex problem exactly (`soft_coulomb_acceleration`), so the two plants
    agree to rounding with Coulomb friction too (the compiled backend's plant by a fixed
    number of Newton steps, `adaptive_tracking.compiled.friction`, from these constants). It is
    mild for a fixed-step RK4 (rates ~100 /s).
  - "tanh": the smooth sign -F_i tanh(q'_i / coulomb_width), no stiction: exact sliding
    friction above a few widths, a steep linear damper (F / width) through zero. Its stiffness
    bounds the RK4 step: F / (width M_ii) dt must stay below ~2.8 (1 N m, width 0.01 rad/s,
    1 ms and 0.1 kg m^2 give 1.0). MuJoCo applies it as a joint torque, frictionloss off.

Where the numbers come from: a field left None takes the URDF's own value, which Pinocchio
parses into `model.damping` / `model.friction` (`<dynamics damping friction>`) and MuJoCo's URDF
importer into `damping` / `frictionloss`; armature None is the model's `armature` (0 from a
URDF). A field given explicitly REPLACES the URDF's value on every joint (it does not add to
it): `JointFriction(coulomb=1.0)` is 1 N m of dry friction plus the URDF's damping;
`JointFriction()` is the URDF's friction and damping; `JointFriction.none()` is a frictionless
truth, and so is `friction=None` on a plant (the model's own armature kept): what the Pinocchio
plant simulated before this module existed. A value is a scalar (every joint) or one entry per
joint. (Some URDFs carry a lot: xarm7 damping 10..2 N m s/rad and friction 1 N m, z1 damping
and friction 1..2.)

`JointFriction.from_text("1,0.5", "0.1")` parses the command line form `--friction C[,V]`
`--armature A`, where C, V and A are numbers or per-joint lists separated by ':'.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adaptive_tracking.exceptions import ParameterError

DEFAULT_COULOMB_WIDTH = 0.01  # rad/s (m/s): velocity scale of the "tanh" model's smooth sign
COULOMB_MODELS = ("soft", "tanh")
# MuJoCo's default softness of a joint's frictionloss constraint (dof_solref, dof_solimp), which
# the "soft" model reproduces on the Pinocchio plant (tests check the MjModel still has them).
SOFT_TIME_CONSTANT = 0.02  # s (solref[0]; damping ratio solref[1] = 1 only enters stiffness)
SOFT_DMIN = 0.9  # solimp[0]: impedance at zero violation, which a friction row always has
SOFT_DMAX = 0.95  # solimp[1]
SOFT_VELOCITY_GAIN = 2.0 / (SOFT_DMAX * SOFT_TIME_CONSTANT)  # 1/s: reference q'' = -b q'
FIELDS = ("coulomb", "viscous", "armature")
UNITS = {"coulomb": "N m", "viscous": "N m s/rad", "armature": "kg m^2"}


def _values(name: str, value) -> tuple[float, ...] | None:
    """None, or the finite, non-negative entries of a scalar or sequence (one-line errors)."""
    if value is None:
        return None
    try:
        array = np.array(value, dtype=float).ravel()
    except (TypeError, ValueError) as error:
        raise ParameterError(f"{name}={value!r} is not a number or a list of numbers") from error
    if array.size == 0:
        raise ParameterError(f"{name} is empty: give a number or one per joint")
    if not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ParameterError(f"{name}={array.tolist()} must be finite and >= 0 ({UNITS[name]})")
    return tuple(float(v) for v in array)


@dataclass(frozen=True)
class JointFriction:
    """Friction and armature of a true plant (see the module docstring). Each of coulomb (N m),
    viscous (N m s/rad) and armature (kg m^2) is None (the URDF's value), a scalar (every joint)
    or a sequence with one entry per joint; coulomb_model is "soft" (MuJoCo's frictionloss:
    stiction) or "tanh" (smooth sign of width coulomb_width, rad/s). Values are validated
    here, their count against the robot in `resolve`."""

    coulomb: float | tuple[float, ...] | None = None
    viscous: float | tuple[float, ...] | None = None
    armature: float | tuple[float, ...] | None = None
    coulomb_width: float = DEFAULT_COULOMB_WIDTH
    coulomb_model: str = "soft"

    def __post_init__(self) -> None:
        if self.coulomb_model not in COULOMB_MODELS:
            raise ParameterError(f"coulomb_model={self.coulomb_model!r}: use one of "
                                 f"{', '.join(COULOMB_MODELS)}")
        for name in FIELDS:
            values = _values(name, getattr(self, name))
            # stored as tuples: hashable, and a frozen dataclass compares them by value
            stored = None if values is None else (values[0] if len(values) == 1 else values)
            object.__setattr__(self, name, stored)
        width = self.coulomb_width
        try:
            width = float(width)
        except (TypeError, ValueError) as error:
            raise ParameterError(f"coulomb_width={self.coulomb_width!r} is not a number") from error
        if not (np.isfinite(width) and width > 0):
            raise ParameterError(f"coulomb_width={width!r} must be > 0 rad/s")
        object.__setattr__(self, "coulomb_width", width)

    @classmethod
    def none(cls) -> JointFriction:
        """A frictionless truth without armature, whatever the URDF says."""
        return cls(coulomb=0.0, viscous=0.0, armature=0.0)

    @classmethod
    def from_text(cls, friction: str | None = None, armature: str | None = None,
                  coulomb_width: float = DEFAULT_COULOMB_WIDTH, coulomb_model: str = "soft"
                  ) -> JointFriction:
        """`--friction C[,V]` and `--armature A` (None: the URDF's values). Each of C, V, A is
        a number or per-joint numbers separated by ':' (e.g. '2:2:2:2:1:1:1,0.5')."""

        def parse(text: str, what: str):
            try:
                values = [float(v) for v in text.split(":")]
            except ValueError as error:
                raise ParameterError(f"bad {what} {text!r}: expected a number or numbers "
                                     "separated by ':'") from error
            return values[0] if len(values) == 1 else tuple(values)

        coulomb = viscous = None
        if friction is not None:
            parts = str(friction).split(",")
            if len(parts) > 2 or not all(p.strip() for p in parts):
                raise ParameterError(f"bad --friction {friction!r}: expected C or C,V "
                                     "(Coulomb N m, viscous N m s/rad)")
            coulomb = parse(parts[0], "Coulomb friction")
            if len(parts) == 2:
                viscous = parse(parts[1], "viscous friction")
        arm = None if armature is None else parse(str(armature), "armature")
        return cls(coulomb=coulomb, viscous=viscous, armature=arm, coulomb_width=coulomb_width,
                   coulomb_model=coulomb_model)

    def resolve(self, model) -> ResolvedFriction:
        """Per-velocity arrays (nv,) for a Pinocchio model (the truth): explicit values, else
        the model's damping / friction / armature (from the URDF)."""
        nv = int(model.nv)
        defaults = {"coulomb": model.friction, "viscous": model.damping, "armature": model.armature}
        arrays, sources = {}, {}
        for name in FIELDS:
            value = getattr(self, name)
            if value is None:
                arrays[name] = np.array(defaults[name], dtype=float).copy()
                sources[name] = "urdf" if name != "armature" else "model"
                continue
            array = np.array(value, dtype=float).ravel()
            if array.size == 1:
                array = np.full(nv, float(array[0]))
            if array.size != nv:
                raise ParameterError(f"{name} has {array.size} entries, the robot has {nv} joints")
            arrays[name], sources[name] = array, "given"
        return ResolvedFriction(arrays["coulomb"], arrays["viscous"], arrays["armature"],
                                self.coulomb_width, self.coulomb_model, sources)


@dataclass(frozen=True)
class ResolvedFriction:
    """JointFriction made concrete for one robot: arrays (nv,) in the plant's velocity order."""

    coulomb: np.ndarray  # N m
    viscous: np.ndarray  # N m s/rad
    armature: np.ndarray  # kg m^2
    coulomb_width: float  # rad/s
    coulomb_model: str  # "soft" or "tanh"
    sources: dict  # field -> "given", "urdf" or "model"

    @property
    def has_coulomb(self) -> bool:
        return bool(np.any(self.coulomb > 0))

    @property
    def has_viscous(self) -> bool:
        return bool(np.any(self.viscous > 0))

    def describe(self) -> dict:
        """JSON-safe: per-joint values, where they came from, and how Coulomb is modelled."""
        if not self.has_coulomb:
            model = None
        elif self.coulomb_model == "soft":
            model = (f"soft (MuJoCo frictionloss: solref {SOFT_TIME_CONSTANT:g} s, solimp "
                     f"{SOFT_DMIN:g}/{SOFT_DMAX:g}; stiction)")
        else:
            model = f"tanh (smooth sign, width {self.coulomb_width:g} rad/s; no stiction)"
        return {
            "coulomb_Nm": self.coulomb.tolist(),
            "viscous_Nms_per_rad": self.viscous.tolist(),
            "armature_kgm2": self.armature.tolist(),
            "coulomb_model": model,
            "sources": dict(self.sources),
        }


def soft_regularization(inverse_mass_diagonal: np.ndarray) -> np.ndarray:
    """R_i of the "soft" model from (M0^-1)_ii at the neutral configuration (MuJoCo's
    dof_invweight0): (1 - dmin) / dmin times it."""
    return (1.0 - SOFT_DMIN) / SOFT_DMIN * np.asarray(inverse_mass_diagonal, dtype=float)


def _line_search(c0: float, curvature: float, r: np.ndarray, d: np.ndarray, R: np.ndarray,
                 limit: np.ndarray) -> float:
    """argmin over alpha >= 0 of the convex piecewise quadratic phi(alpha) = cost(a + alpha d),
    from phi'(alpha) = c0 + alpha curvature + sum_i d_i clip((r_i + alpha d_i) / R_i, -F_i, F_i)
    (nondecreasing, piecewise linear): exact, between the zone breakpoints that bracket the root."""
    moving = d != 0
    r, d, R, limit = r[moving], d[moving], R[moving], limit[moving]
    points = np.concatenate(((limit * R - r) / d, (-limit * R - r) / d))
    points = np.sort(points[points > 0])  # repeated points are harmless (see below)

    # phi' at 0 and at every breakpoint at once (one vectorised evaluation, not a loop)
    alphas = np.concatenate(([0.0], points))
    slopes = c0 + alphas * curvature + np.clip(
        (r + alphas[:, None] * d) / R, -limit, limit) @ d
    if slopes[0] >= 0:
        return 0.0
    above = np.flatnonzero(slopes >= 0)
    if above.size:  # the root is between two consecutive breakpoints, where phi' is linear
        j = int(above[0])
        left, right = alphas[j - 1], alphas[j]
        if right == left:  # a repeated breakpoint: phi' jumps to >= 0 there
            return float(right)
        return float(left + (right - left) * (-slopes[j - 1]) / (slopes[j] - slopes[j - 1]))
    # beyond the last breakpoint every row is saturated: phi' = slope + (alpha - last) curvature
    return float(alphas[-1] - slopes[-1] / curvature)


def soft_coulomb_acceleration(M: np.ndarray, free: np.ndarray, dq: np.ndarray,
                              rows: np.ndarray, regularization: np.ndarray, limit: np.ndarray,
                              iterations: int = 50, pattern_iterations: int = 4,
                              zones: np.ndarray | None = None) -> np.ndarray:
    """q'' of the "soft" model: the minimizer of MuJoCo's primal cost

        1/2 (a - a0)^T M (a - a0) + sum_i h_i(a_i - aref_i),   aref = -b q' on `rows`,
        h_i(x) = x^2 / (2 R_i) for |x| <= R_i F_i, else F_i |x| - R_i F_i^2 / 2,

    M: the true mass matrix (armature included), free: a0, the frictionless q''; rows: the joints
    with Coulomb friction F = `limit` and R = `regularization`. The cost is quadratic on each
    zone pattern (every row quadratic, or saturated at +F or -F), so a full Newton step lands on
    the minimizer of the current pattern: iterate patterns (exact), and should they not settle
    within `pattern_iterations` solves, continue by Newton's method with an exact line search
    (MuJoCo's solver). `zones` (k,), if given, is the first pattern tried and receives the final
    one: consecutive calls along a trajectory (RK4 stages) usually share it, so one solve
    suffices. The result does not depend on it: the minimizer is unique."""
    aref = -SOFT_VELOCITY_GAIN * dq[rows]
    band = regularization * limit

    def zones_of(a):  # +1 / -1: saturated at +F / -F, 0: quadratic
        r = a[rows] - aref
        return np.where(r > band, 1.0, np.where(r < -band, -1.0, 0.0))

    Ma0 = M @ free
    state = zones_of(free) if zones is None else zones.copy()
    a = free
    for _ in range(pattern_iterations):
        quadratic = state == 0
        hessian = M.copy()
        rhs = Ma0.copy()
        inside, outside = rows[quadratic], rows[~quadratic]
        hessian[inside, inside] += 1.0 / regularization[quadratic]
        rhs[inside] += aref[quadratic] / regularization[quadratic]
        rhs[outside] -= state[~quadratic] * limit[~quadratic]
        a = np.linalg.solve(hessian, rhs)
        new = zones_of(a)
        if np.array_equal(new, state):
            if zones is not None:
                zones[:] = state
            return a
        state = new
    for _ in range(iterations):
        r = a[rows] - aref
        quadratic = np.abs(r) <= band
        gradient = M @ (a - free)
        gradient[rows] += np.clip(r / regularization, -limit, limit)
        hessian = M.copy()
        inside = rows[quadratic]
        hessian[inside, inside] += 1.0 / regularization[quadratic]
        d = -np.linalg.solve(hessian, gradient)
        Md = M @ d
        alpha = _line_search(float(Md @ (a - free)), float(Md @ d), r, d[rows], regularization,
                             limit)
        step = alpha * d
        a = a + step
        if alpha == 1.0 and np.array_equal(np.abs(a[rows] - aref) <= band, quadratic):
            break  # a full step that stayed in its pattern: the exact minimizer
        if np.max(np.abs(step)) <= 1e-15 * (1.0 + np.max(np.abs(a))):
            break  # no descent left along Newton's direction: the minimizer, to rounding
    if zones is not None:
        zones[:] = zones_of(a)
    return a


__all__ = [
    "COULOMB_MODELS",
    "DEFAULT_COULOMB_WIDTH",
    "JointFriction",
    "ResolvedFriction",
    "soft_coulomb_acceleration",
    "soft_regularization",
]
