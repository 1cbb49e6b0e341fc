"""External joint disturbances tau_d(t) (N m per joint) added to the plant: M q'' + C q' + g = tau + tau_d.

Each disturbance is callable, `tau_d(t) -> (n,)`, has `n` (joints), `describe()` and
`sample_many(times) -> (T, n)` (the same formula on a vector of times, for the simulators' inputs).

    PaperDisturbance   the paper's case 2 (section 4.2, eq. 57), for its 3-joint space robot:
                       (20 + 5 cos 20t + 5 e^-3t, 15 + 5 sin 30t + 5 e^-2t, 15 + 5 sin 40t + 5 e^-t)
    ConstantDisturbance     a constant torque per joint
    SinusoidalDisturbance   offset + amplitude sin(omega t + phase), per joint
"""

from __future__ import annotations

import math

import numpy as np

from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.references.trajectories import defining_class


def _vector(name: str, value, n: int | None = None) -> np.ndarray:
    try:
        array = np.array(value, dtype=float).ravel()
    except (TypeError, ValueError) as error:
        raise ParameterError(f"disturbance {name}={value!r} is not a vector of numbers") from error
    if n is not None and array.size == 1:
        array = np.full(n, float(array[0]))
    if array.size == 0 or (n is not None and array.size != n):
        raise ParameterError(f"disturbance {name} has {array.size} entries, expected {n}")
    if not np.all(np.isfinite(array)):
        raise ParameterError(f"disturbance {name}={value!r} is not finite")
    return array


class Disturbance:
    n: int

    def __call__(self, t: float) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def sample_many(self, times) -> np.ndarray:
        """tau_d at each time of `times` (s), shape (T, n), N m; the class's own vectorized
        formula (`_sample_times`) when it defines one beside its `__call__`, else one call per
        time (so a subclass that redefines `__call__` is never given a formula it does not match)."""
        t = np.atleast_1d(np.asarray(times, dtype=float))
        kind = type(self)
        vectorized = defining_class(kind, "_sample_times")
        if vectorized is not None and vectorized is defining_class(kind, "__call__"):
            return self._sample_times(t)
        return np.array([self(float(time)) for time in t], dtype=float).reshape(t.size, self.n)

    def describe(self) -> dict:
        return {"disturbance": type(self).__name__}


class PaperDisturbance(Disturbance):
    """Eq. 57 of the paper (N m, 3 joints): a bias of 15-20 N m, 5 N m ripples at 20, 30 and
    40 rad/s, and 5 N m transients decaying at 3, 2 and 1 1/s."""

    n = 3

    def __call__(self, t: float) -> np.ndarray:
        return np.array(
            [
                20.0 + 5.0 * math.cos(20.0 * t) + 5.0 * math.exp(-3.0 * t),
                15.0 + 5.0 * math.sin(30.0 * t) + 5.0 * math.exp(-2.0 * t),
                15.0 + 5.0 * math.sin(40.0 * t) + 5.0 * math.exp(-t),
            ]
        )

    def _sample_times(self, t: np.ndarray) -> np.ndarray:
        return np.stack((20.0 + 5.0 * np.cos(20.0 * t) + 5.0 * np.exp(-3.0 * t),
                         15.0 + 5.0 * np.sin(30.0 * t) + 5.0 * np.exp(-2.0 * t),
                         15.0 + 5.0 * np.sin(40.0 * t) + 5.0 * np.exp(-t)), axis=1)

    def describe(self) -> dict:
        return {"disturbance": "paper",
                "formula": "(20+5cos20t+5e^-3t, 15+5sin30t+5e^-2t, 15+5sin40t+5e^-t) N m"}


class ConstantDisturbance(Disturbance):
    """tau_d = value (N m per joint; a scalar is repeated over `n` joints)."""

    def __init__(self, value, n: int | None = None) -> None:
        self.value = _vector("value", value, n)
        self.n = int(self.value.size)

    def __call__(self, t: float) -> np.ndarray:
        return self.value.copy()

    def _sample_times(self, t: np.ndarray) -> np.ndarray:
        return np.tile(self.value, (t.size, 1))

    def describe(self) -> dict:
        return {"disturbance": "constant", "value": self.value.tolist()}


class SinusoidalDisturbance(Disturbance):
    """tau_d = offset + amplitude sin(omega t + phase), entrywise (N m, rad/s, rad)."""

    def __init__(self, amplitude, omega, n: int | None = None, offset=0.0, phase=0.0) -> None:
        self.amplitude = _vector("amplitude", amplitude, n)
        self.n = int(self.amplitude.size)
        self.omega = _vector("omega", omega, self.n)
        self.offset = _vector("offset", offset, self.n)
        self.phase = _vector("phase", phase, self.n)

    def __call__(self, t: float) -> np.ndarray:
        return self.offset + self.amplitude * np.sin(self.omega * t + self.phase)

    def _sample_times(self, t: np.ndarray) -> np.ndarray:
        return self.offset + self.amplitude * np.sin(self.omega * t[:, None] + self.phase)

    def describe(self) -> dict:
        return {"disturbance": "sine", "amplitude": self.amplitude.tolist(),
                "omega": self.omega.tolist(), "offset": self.offset.tolist(),
                "phase": self.phase.tolist()}
