"""Joint friction and armature of a TRUE plant: one description that both plants (Pinocchio and
MuJoCo) apply, so a run states once what its truth contains.

Per joint (generalized velocity) i, the plant adds to the joint torque

    tau_i  -=  viscous_i q'_i  +  coulomb_i sgn(q'_i)          and M(q) += diag(armature)

- `viscous` (N m s/rad, N s/m for a prismatic joint): linear damping, identical on both plants.
- `armature` (kg m^2, kg): rotor inertia reflected through the gear, added to M's diagonal
  (Pinocchio's `model.armature`, which `aba`, `crba` and `rnea` include; MuJoCo's joint
  `armature`), identical on both plants.
- `coulomb` (N m, N): dry friction. MuJoCo models it as its `frictionloss` soft constraint (a
  bounded force, |f_i| <= coulomb_i, that also holds a joint at rest: stiction with MuJoCo's
  default softness). The Pinocchio plant, which only evaluates q'' = f(q, q', tau) for the
  simulator's fixed-step RK4, uses the smooth sign tanh(q'_i / coulomb_width): exact
  sliding friction above a few widths, a steep linear damper (coulomb / width) through zero.
  Its stiffness bounds the RK4 step: coulomb / (width * M_ii) * dt must stay below ~2.8 (the
  default width 0.01 rad/s with 1 N m, a 1 ms step and 0.1 kg m^2 armature gives 1.0). The two
  Coulomb models differ near zero velocity, so the two plants do not agree to rounding when
  coulomb > 0 (they do with viscous friction and armature only).

Where the numbers come from: a field left None takes the URDF's own value, which Pinocchio
parses into `model.damping` / `model.friction` (`<dynamics damping friction>`) and MuJoCo's URDF
importer into `damping` / `frictionloss`; armature None is the model's `armature` (0 from a
URDF). A field given explicitly REPLACES the URDF's value on every joint (it does not add to
it): `JointFriction(coulomb=1.0)` is 1 N m of dry friction plus the URDF's damping;
`JointFriction.none()` is a frictionless truth (what the Pinocchio plant simulated before this
module existed). A value is a scalar (every joint) or one entry per joint.

`JointFriction.from_text("1,0.5", "0.1")` parses the command line form `--friction C[,V]`
`--armature A`, where C, V and A are numbers or per-joint lists separated by ':'.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adaptive_tracking.exceptions import ParameterError

DEFAULT_COULOMB_WIDTH = 0.01  # rad/s (m/s): velocity scale of the Pinocchio plant's tanh sign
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
    or a sequence with one entry per joint; coulomb_width (rad/s) sets the Pinocchio plant's
    smooth sign. Values are validated here; their count against the robot in `resolve`."""

    coulomb: float | tuple[float, ...] | None = None
    viscous: float | tuple[float, ...] | None = None
    armature: float | tuple[float, ...] | None = None
    coulomb_width: float = DEFAULT_COULOMB_WIDTH

    def __post_init__(self) -> None:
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
    def none(cls) -> "JointFriction":
        """A frictionless truth without armature, whatever the URDF says."""
        return cls(coulomb=0.0, viscous=0.0, armature=0.0)

    @classmethod
    def from_text(cls, friction: str | None = None, armature: str | None = None,
                  coulomb_width: float = DEFAULT_COULOMB_WIDTH) -> "JointFriction":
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
        return cls(coulomb=coulomb, viscous=viscous, armature=arm, coulomb_width=coulomb_width)

    def resolve(self, model) -> "ResolvedFriction":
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
                                self.coulomb_width, sources)


@dataclass(frozen=True)
class ResolvedFriction:
    """JointFriction made concrete for one robot: arrays (nv,) in the plant's velocity order."""

    coulomb: np.ndarray  # N m
    viscous: np.ndarray  # N m s/rad
    armature: np.ndarray  # kg m^2
    coulomb_width: float  # rad/s
    sources: dict  # field -> "given", "urdf" or "model"

    @property
    def has_coulomb(self) -> bool:
        return bool(np.any(self.coulomb > 0))

    @property
    def has_viscous(self) -> bool:
        return bool(np.any(self.viscous > 0))

    def describe(self, coulomb_model: str) -> dict:
        """JSON-safe: per-joint values, where they came from, and how Coulomb is modelled."""
        return {
            "coulomb_Nm": self.coulomb.tolist(),
            "viscous_Nms_per_rad": self.viscous.tolist(),
            "armature_kgm2": self.armature.tolist(),
            "coulomb_model": coulomb_model if self.has_coulomb else None,
            "sources": dict(self.sources),
        }


__all__ = ["JointFriction", "ResolvedFriction", "DEFAULT_COULOMB_WIDTH"]
