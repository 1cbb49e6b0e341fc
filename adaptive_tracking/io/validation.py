"""Checks of user-given numbers shared across the package, each raising the caller's error class
with a one-line message that names the value."""

from __future__ import annotations

import math

from adaptive_tracking.exceptions import ParameterError


def positive_number(name: str, value, error=ParameterError, unit: str = "") -> float:
    """`value` as a positive, finite float, or `error` naming it ("rate=0.0 must be ...")."""
    try:
        number = float(value)
    except (TypeError, ValueError) as failure:
        raise error(f"{name}={value!r} is not a number{f' ({unit})' if unit else ''}") from failure
    if not (math.isfinite(number) and number > 0):
        raise error(f"{name}={value!r} must be positive and finite{f' ({unit})' if unit else ''}")
    return number
