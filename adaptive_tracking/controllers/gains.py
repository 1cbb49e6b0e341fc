"""Controller gains as typed, validated objects: ABTTC (Table 2 of the paper) and AJAC (ref. [9]).

Every gain is either a scalar (times identity) or a positive diagonal given as a sequence, one
entry per task axis, per joint or per parameter. The proofs of both controllers hold unchanged
with diagonal gains; where a theorem names a scalar (eq. 47), the smallest diagonal entry (the
smallest eigenvalue) takes its place.

    ABTTCGains   alpha, beta  per task axis (m)        1/s, 1/s
                 eta          per joint (n)             N m s/rad (torque per joint-velocity error)
                 gamma_k, mu0 per kinematic parameter   adaptation gain, initial leakage mu(0)
                 gamma_d, nu0 per dynamic parameter     adaptation gain, initial leakage nu(0)
    AJACGains    alpha, k_v, k_p  per task axis (m)
                 k            per joint (n)
                 l_k          per kinematic parameter, l_d per dynamic parameter

Gains are validated when created (positive, finite; mu0 and nu0 may be 0, which switches the
leakage off) and resolved to arrays of the right size against a robot model with `.resolve(model)`,
which raises `GainError` naming the gain, its value and the size it needed.

Eq. 47 (L2 design rule of Theorem 2): `guaranteed_l2_gain(gains, rho)` is the gamma that the
gains guarantee, `gains_for_l2_gain(gamma, rho)` proposes gains that guarantee a requested gamma.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import ClassVar, Sequence, Union

import numpy as np

from adaptive_tracking.exceptions import GainError

GainValue = Union[float, int, Sequence[float], np.ndarray]


def _check_gain(name: str, value: GainValue, allow_zero: bool = False) -> GainValue:
    """Validate one gain (scalar or diagonal) without knowing the robot yet."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise GainError(f"gain {name}={value!r} is not a number or a sequence of numbers") from error
    if array.ndim > 1:
        raise GainError(
            f"gain {name}={value!r}: give a scalar or the diagonal (1-D), not a {array.ndim}-D array"
        )
    if array.size == 0:
        raise GainError(f"gain {name} is empty")
    if not np.all(np.isfinite(array)):
        raise GainError(f"gain {name}={value!r} is not finite")
    if allow_zero:
        if np.any(array < 0):
            raise GainError(f"gain {name}={value!r} must be >= 0")
    elif np.any(array <= 0):
        raise GainError(f"gain {name}={value!r} must be positive")
    if array.ndim == 0:
        return float(array)
    return tuple(float(v) for v in array)


def _resolve(name: str, value: GainValue, size: int, what: str) -> np.ndarray:
    """Scalar -> constant array of `size`; diagonal -> array, checked to have `size` entries."""
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        return np.full(size, float(array))
    if array.size != size:
        raise GainError(
            f"gain {name} has {array.size} entries {tuple(array.tolist())} but the robot needs "
            f"{size} (one per {what}) or a scalar"
        )
    return array.copy()


# What one entry of a diagonal gain is for: (the model's size attribute, its name in errors).
_TASK_AXIS = ("m", "task axis")
_JOINT = ("n", "joint")
_KINEMATIC_PARAMETER = ("n_kinematic", "kinematic parameter")
_DYNAMIC_PARAMETER = ("n_dynamic", "dynamic parameter")


class _DiagonalGains:
    """Validation, resolution and serialization shared by the frozen gain dataclasses below.

    A subclass names, per field, what its entries are for (`_entries`), which fields may be 0
    (`_may_be_zero`) and the dataclass of arrays `resolve` returns (`_resolved`)."""

    _entries: ClassVar[dict[str, tuple[str, str]]]
    _may_be_zero: ClassVar[frozenset[str]] = frozenset()
    _resolved: ClassVar[type]

    def __post_init__(self) -> None:
        for field in fields(self):
            checked = _check_gain(
                field.name, getattr(self, field.name), allow_zero=field.name in self._may_be_zero
            )
            object.__setattr__(self, field.name, checked)

    def resolve(self, model):
        """Arrays of the sizes of `model` (a ControlModel): m task axes (its `m_task` when it
        tracks a subset of the rotation axes), n joints, parameters."""
        sizes = {attribute: int(getattr(model, attribute))
                 for attribute in ("m", "n", "n_kinematic", "n_dynamic")}
        sizes["m"] = int(getattr(model, "m_task", sizes["m"]))
        return self._resolved(**{
            name: _resolve(name, getattr(self, name), sizes[attribute], what)
            for name, (attribute, what) in self._entries.items()
        })

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def smallest(value: GainValue) -> float:
    """The smallest eigenvalue of a scalar-times-identity or positive diagonal gain."""
    return float(np.min(np.asarray(value, dtype=float)))


# --------------------------------------------------------------------------- ABTTC


@dataclass(frozen=True)
class ResolvedABTTCGains:
    """ABTTC gains as arrays of the robot's sizes (diagonals)."""

    alpha: np.ndarray  # (m,)
    beta: np.ndarray  # (m,)
    eta: np.ndarray  # (n,)
    gamma_k: np.ndarray  # (n_kinematic,)
    gamma_d: np.ndarray  # (n_dynamic,)
    mu0: np.ndarray  # (n_kinematic,)
    nu0: np.ndarray  # (n_dynamic,)


@dataclass(frozen=True)
class ABTTCGains(_DiagonalGains):
    """Gains of ABTTC; defaults are the paper's Table 2 (Gamma_k = 2 I, Gamma_d = 4 I,
    alpha = 1.5, beta = 15, eta = 100, mu_i(0) = 1, nu_i(0) = 0.01)."""

    alpha: GainValue = 1.5
    beta: GainValue = 15.0
    eta: GainValue = 100.0
    gamma_k: GainValue = 2.0
    gamma_d: GainValue = 4.0
    mu0: GainValue = 1.0
    nu0: GainValue = 0.01

    _entries: ClassVar[dict[str, tuple[str, str]]] = {
        "alpha": _TASK_AXIS, "beta": _TASK_AXIS, "eta": _JOINT,
        "gamma_k": _KINEMATIC_PARAMETER, "gamma_d": _DYNAMIC_PARAMETER,
        "mu0": _KINEMATIC_PARAMETER, "nu0": _DYNAMIC_PARAMETER,
    }
    _may_be_zero: ClassVar[frozenset[str]] = frozenset(("mu0", "nu0"))  # 0 = no leakage
    _resolved: ClassVar[type] = ResolvedABTTCGains

    def resolve(self, model) -> ResolvedABTTCGains:
        """Arrays of the sizes of `model` (a ControlModel): m task axes, n joints, parameters."""
        return super().resolve(model)


def _rho_triple(rho) -> tuple[float, float, float]:
    values = np.atleast_1d(np.asarray(rho, dtype=float))
    if values.size == 1:
        values = np.repeat(values, 3)
    if values.size != 3 or not np.all(np.isfinite(values)) or np.any(values < 0):
        raise GainError(f"rho={rho!r}: give one or three finite non-negative numbers (rho1, rho2, rho3)")
    return float(values[0]), float(values[1]), float(values[2])


def guaranteed_l2_gain(gains: ABTTCGains, rho=1.0) -> float | None:
    """The smallest gamma for which eq. 47 holds with these gains, or None if none does.

    Eq. 47: alpha >= rho1^2, beta >= rho2^2, eta >= rho3^2 + 1/(4 gamma^2), with the smallest
    diagonal entry of each gain. Then Theorem 2 gives ||y||_L2 <= gamma ||tau_d||_L2 + sqrt(V2(0))
    for y = [rho1 z1; rho2 s; rho3 z2]. With rho = 1 and eta = 100: 1/(2 sqrt(99)) = 0.0503.
    """
    rho1, rho2, rho3 = _rho_triple(rho)
    if smallest(gains.alpha) < rho1**2 or smallest(gains.beta) < rho2**2:
        return None
    margin = smallest(gains.eta) - rho3**2
    if margin <= 0:
        return None
    return 1.0 / (2.0 * math.sqrt(margin))


def gains_for_l2_gain(gamma: float, rho=1.0, base: ABTTCGains | None = None) -> ABTTCGains:
    """Gains that satisfy eq. 47 for the requested gamma: those of `base` (default Table 2),
    with alpha, beta, eta raised (entrywise) to the least values eq. 47 allows where they fall
    short. Raising eta costs torque (Remark 4): the smaller gamma, the larger eta."""
    if not (isinstance(gamma, (int, float)) and math.isfinite(gamma) and gamma > 0):
        raise GainError(f"requested L2 gain gamma={gamma!r} must be a positive finite number")
    rho1, rho2, rho3 = _rho_triple(rho)
    base = base or ABTTCGains()

    def at_least(value: GainValue, bound: float) -> GainValue:
        array = np.maximum(np.asarray(value, dtype=float), bound)
        return float(array) if array.ndim == 0 else tuple(array.tolist())

    # A hair above the bound so that guaranteed_l2_gain(result) <= gamma despite rounding.
    eta_bound = (rho3**2 + 1.0 / (4.0 * gamma**2)) * (1.0 + 1e-12)
    return replace(
        base,
        alpha=at_least(base.alpha, rho1**2),
        beta=at_least(base.beta, rho2**2),
        eta=at_least(base.eta, eta_bound),
    )


# --------------------------------------------------------------------------- AJAC


@dataclass(frozen=True)
class ResolvedAJACGains:
    """AJAC gains as arrays of the robot's sizes (diagonals)."""

    alpha: np.ndarray  # (m,)
    k_v: np.ndarray  # (m,)
    k_p: np.ndarray  # (m,)
    k: np.ndarray  # (n,)
    l_k: np.ndarray  # (n_kinematic,)
    l_d: np.ndarray  # (n_dynamic,)


@dataclass(frozen=True)
class AJACGains(_DiagonalGains):
    """Gains of AJAC (Cheah, Liu and Slotine 2006); defaults are the paper's section 4 values
    K_v = 2, K_p = 10, K = 8, L_k = 0.2, L_d = 0.5, alpha = 0.01, each read as scalar x identity
    (the paper prints 2x2 diagonals for a 3-joint robot with 3 and 6 parameters)."""

    alpha: GainValue = 0.01
    k_v: GainValue = 2.0
    k_p: GainValue = 10.0
    k: GainValue = 8.0
    l_k: GainValue = 0.2
    l_d: GainValue = 0.5

    _entries: ClassVar[dict[str, tuple[str, str]]] = {
        "alpha": _TASK_AXIS, "k_v": _TASK_AXIS, "k_p": _TASK_AXIS, "k": _JOINT,
        "l_k": _KINEMATIC_PARAMETER, "l_d": _DYNAMIC_PARAMETER,
    }
    _resolved: ClassVar[type] = ResolvedAJACGains

    def resolve(self, model) -> ResolvedAJACGains:
        """Arrays of the sizes of `model` (a ControlModel): m task axes, n joints, parameters."""
        return super().resolve(model)
