"""A study's factors: what may vary between cases, how it is drawn, and which ScenarioConfig
field it sets.

A factor is a name (a key of FACTOR_TARGETS, or `gains.<gain>`) with one distribution:

    uniform = [low, high]            scalars, or per-axis vectors ([[lx, ly, lz], [hx, hy, hz]])
    normal  = {mean = m, std = s}    optional clip = [low, high]; vectors per axis like uniform
    choice  = [a, b, ...]            drawn with equal probability
    grid    = [a, b, ...]            crossed: every case is run at every value (not drawn)

Values are SI like the `run` flags they stand for: payload kg, tool_offset m (task frame),
param_error / length_error / length_perturbation fractions, friction the truth's Coulomb
friction N m on every joint (the URDF's viscous damping stays), armature kg m^2, rates Hz,
camera_noise m, camera_latency s, gains the controller's own units. `gains.<gain>` overrides
that gain of every controller of the study that has it (`registry.ControllerEntry.gain_names`).

This module imports nothing heavy: `Factor.draw` takes a numpy Generator made by the caller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from adaptive_tracking.io.choices import DISTURBANCE_KINDS, TRAJECTORY_KINDS

DISTRIBUTIONS = ("uniform", "normal", "choice", "grid")


@dataclass(frozen=True)
class Target:
    """What a factor sets: `shape` "scalar" | "vector3" | "string"; `low` / `high` the allowed
    range of a number (inclusive unless `open_high`); `kinds` the allowed strings."""

    shape: str
    low: float = -math.inf
    high: float = math.inf
    open_high: bool = False
    kinds: tuple[str, ...] = ()
    unit: str = ""


FACTOR_TARGETS: dict[str, Target] = {
    "payload": Target("scalar", 0.0, unit="kg"),
    "tool_offset": Target("vector3", unit="m"),
    "param_error": Target("scalar", 0.0, 1.0, open_high=True),
    "length_error": Target("scalar", 0.0, 1.0, open_high=True),
    "length_perturbation": Target("scalar", 0.0, 1.0, open_high=True),
    "friction": Target("scalar", 0.0, unit="N m"),
    "armature": Target("scalar", 0.0, unit="kg m^2"),
    "disturbance": Target("string", kinds=DISTURBANCE_KINDS),
    "trajectory": Target("string", kinds=tuple(k for k in TRAJECTORY_KINDS if k != "waypoints")),
    "size": Target("scalar", 0.0, unit="m"),
    "period": Target("scalar", 0.0, unit="s"),
    "rate": Target("scalar", 0.0, unit="Hz"),
    "camera_rate": Target("scalar", 0.0, unit="Hz"),
    "camera_noise": Target("scalar", 0.0, unit="m"),
    "camera_latency": Target("scalar", 0.0, unit="s"),
    "coulomb_width": Target("scalar", 0.0, unit="rad/s"),
    "start_offset": Target("scalar", 0.0, unit="m"),
    "orientation_rate": Target("scalar", unit="rad/s"),
}
GAIN_PREFIX = "gains."
GAIN_TARGET = Target("scalar")


def target_of(name: str) -> Target | None:
    """The Target of a factor name (None: not a factor)."""
    if name.startswith(GAIN_PREFIX) and len(name) > len(GAIN_PREFIX):
        return GAIN_TARGET
    return FACTOR_TARGETS.get(name)


@dataclass(frozen=True)
class Factor:
    """One varied setting. `values`: the choice or grid values; `low`/`high`: uniform bounds,
    `mean`/`std` (and optional `clip`) a normal's, each a float or a 3-tuple."""

    name: str
    kind: str  # one of DISTRIBUTIONS
    target: Target
    values: tuple = ()
    low: Any = None
    high: Any = None
    mean: Any = None
    std: Any = None
    clip: tuple | None = None

    @property
    def crossed(self) -> bool:
        return self.kind == "grid"

    def draw(self, rng):
        """One value (float, str or 3-tuple of floats) from `rng` (numpy Generator)."""
        if self.kind == "uniform":
            return _per_axis(self.low, self.high, lambda lo, hi: lo + (hi - lo) * rng.random())
        if self.kind == "normal":
            value = _per_axis(self.mean, self.std, lambda m, s: m + s * rng.standard_normal())
            if self.clip is not None:
                value = _per_axis(value, None, lambda v, _: min(max(v, self.clip[0]), self.clip[1]))
            return value
        if self.kind == "choice":
            return self.values[int(rng.integers(len(self.values)))]
        raise ValueError(f"factor {self.name!r} is a grid: it is crossed, not drawn")

    def describe(self) -> dict:
        """The distribution as JSON-able values (study.json)."""
        described: dict = {"kind": self.kind}
        if self.kind in ("choice", "grid"):
            described["values"] = [list(v) if isinstance(v, tuple) else v for v in self.values]
        elif self.kind == "uniform":
            described.update(low=_listed(self.low), high=_listed(self.high))
        else:
            described.update(mean=_listed(self.mean), std=_listed(self.std),
                             clip=None if self.clip is None else list(self.clip))
        return described


def _listed(value):
    return list(value) if isinstance(value, tuple) else value


def _per_axis(a, b, function):
    """function(a, b) on scalars, or axis by axis on 3-tuples (b may be None)."""
    if isinstance(a, tuple):
        return tuple(float(function(a[i], None if b is None else b[i])) for i in range(len(a)))
    return float(function(a, b))


def scenario_fields(values: dict[str, Any], controller_gains: tuple[str, ...]) -> dict:
    """ScenarioConfig fields of drawn factor values ({name: value}); `controller_gains`: the gain
    names of the case's controller (a `gains.<gain>` factor applies only where it exists).
    Returns {field: value} with "gains" as {gain: value} (merged by the caller)."""
    fields: dict[str, Any] = {}
    gains: dict[str, float] = {}
    for name, value in values.items():
        if name.startswith(GAIN_PREFIX):
            gain = name[len(GAIN_PREFIX):]
            if gain in controller_gains:
                gains[gain] = float(value)
        elif name in ("friction", "armature"):
            fields[name] = repr(float(value))  # the --friction / --armature text, exact
        elif name == "tool_offset":
            fields[name] = tuple(float(v) for v in value)
        elif isinstance(value, str):
            fields[name] = value
        else:
            fields[name] = float(value)
    if gains:
        fields["gains"] = gains
    return fields


def factor_columns(name: str, value) -> dict[str, Any]:
    """The results-table columns of one factor value: `factor.<name>`, or `.x .y .z` of a
    3-vector."""
    if isinstance(value, (tuple, list)):
        return {f"factor.{name}.{axis}": float(v) for axis, v in zip("xyz", value)}
    return {f"factor.{name}": value}
