"""Numbers rounded for people: what the commands print and the run browser shows.

Only human output goes through here; JSON files keep full precision. The module imports the
standard library only (no numpy), so the CLI can use it on its fast paths. numpy scalars work
anyway: every function takes anything `float()` accepts.

    significant(0.9400000000000001)   -> '0.94'
    seconds(0.94)                      -> '0.94 s'        seconds(None) -> 'not reached'
    settle_time(0.0)                   -> 'from the start'
    settle_time(None)                  -> 'not reached'
    millimetres(0.00031)               -> '0.31 mm'       (argument in metres)
    percent(0.253)                     -> '25.3 %'        (argument is a fraction)
    newtons(41.0)                      -> '41 N'          newton_metres(1.5e9) -> '1.5e9 N m'
    metrics_lines({...})               -> ['RMS error (2nd half): 0.31 mm', ...]

Settle-time convention (see `adaptive_tracking.simulation.metrics.settle_time`): the metric is the last
time the error exceeded the threshold, so 0.0 means it never exceeded it ("from the start")
and None means it still exceeds it at the end of the run ("not reached").
"""

from __future__ import annotations

import math
from collections.abc import Mapping

NOT_REACHED = "not reached"
FROM_THE_START = "from the start"
MISSING = "n/a"

# Fixed notation in this range of magnitudes, scientific outside it: 0.0012 and 123000 read
# fine, 1.5e9 (a diverged torque) and 3e-7 do not as digit strings.
_FIXED_MIN = 1e-3
_FIXED_MAX = 1e6


def _number(value) -> float | None:
    """float(value), or None for None (bool is refused: True is no measurement)."""
    if value is None:
        return None
    if isinstance(value, bool):
        raise TypeError("a bool is not a number to format")
    return float(value)


def significant(value, digits: int = 3, missing: str = MISSING) -> str:
    """`value` with `digits` significant figures, trailing zeros dropped.

    0.9400000000000001 -> '0.94', 12.34 -> '12.3', 41.0 -> '41', 1234.5 -> '1230',
    0.00012 -> '1.2e-4', 1.5e9 -> '1.5e9', 0 -> '0', None -> `missing`, inf -> 'inf'.
    Integer digits are never cut short of the decimal point's place value: 3 figures of 1234.5
    is 1230, not '1.23e+03'."""
    if digits < 1:
        raise ValueError(f"digits must be >= 1, not {digits}")
    number = _number(value)
    if number is None:
        return missing
    if math.isnan(number):
        return "nan"
    if math.isinf(number):
        return "inf" if number > 0 else "-inf"
    if number == 0:
        return "0"  # also -0.0
    # Round first, then choose the notation: 999.6 rounds to 1000, which has one more digit.
    # The 'e' format does the rounding and gives mantissa and exponent without float division
    # (which underflows for subnormals).
    mantissa, _, exponent_text = f"{number:.{digits - 1}e}".partition("e")
    exponent = int(exponent_text)
    if _FIXED_MIN <= abs(float(f"{mantissa}e{exponent}")) < _FIXED_MAX:
        decimals = max(0, digits - 1 - exponent)
        text = f"{float(f'{mantissa}e{exponent}'):.{decimals}f}"
        if "." in text:
            text = text.rstrip("0").rstrip(".")
        return text
    if "." in mantissa:
        mantissa = mantissa.rstrip("0").rstrip(".")
    return f"{mantissa}e{exponent}"


def quantity(value, unit: str, digits: int = 3, missing: str = MISSING) -> str:
    """`significant(value)` followed by a space and `unit` ('41 N m'); None -> `missing`."""
    number = _number(value)
    if number is None:
        return missing
    text = significant(number, digits)
    return f"{text} {unit}" if unit else text


def seconds(value, digits: int = 3, missing: str = NOT_REACHED) -> str:
    """A time in seconds: 0.94 -> '0.94 s', None -> 'not reached' (pass `missing` for another
    word, e.g. 'n/a' for a wall time that was not measured). 0.0 stays '0 s': for settle times
    use `settle_time`, where 0.0 has a meaning of its own."""
    return quantity(value, "s", digits, missing)


def settle_time(value, digits: int = 3) -> str:
    """A settle time (last time the error exceeded a threshold): None -> 'not reached' (it
    still exceeds it at the end), 0.0 -> 'from the start' (it never exceeded it), else seconds."""
    number = _number(value)
    if number is None:
        return NOT_REACHED
    if number == 0.0:
        return FROM_THE_START
    return seconds(number, digits)


def millimetres(metres, digits: int = 3, missing: str = MISSING) -> str:
    """A length given in metres, shown in millimetres: 0.00031 -> '0.31 mm', 0.777 -> '777 mm'."""
    number = _number(metres)
    return missing if number is None else quantity(number * 1000.0, "mm", digits)


def percent(fraction, digits: int = 3, missing: str = MISSING) -> str:
    """A fraction shown as a percentage: 0.253 -> '25.3 %', 1.0 -> '100 %', 0.5 -> '50 %'."""
    number = _number(fraction)
    return missing if number is None else quantity(number * 100.0, "%", digits)


def newtons(value, digits: int = 3, missing: str = MISSING) -> str:
    """A force in newtons: 41.0 -> '41 N'."""
    return quantity(value, "N", digits, missing)


def newton_metres(value, digits: int = 3, missing: str = MISSING) -> str:
    """A torque in newton metres: 88.0 -> '88 N m', 1.5e9 -> '1.5e9 N m'."""
    return quantity(value, "N m", digits, missing)


def yes_no(value, missing: str = MISSING) -> str:
    """True -> 'yes', False -> 'no', None -> `missing`."""
    if value is None:
        return missing
    return "yes" if value else "no"


# key -> (label, formatter), in the order `metrics_lines` prints them.
METRIC_FORMATS: dict[str, tuple[str, object]] = {
    "rms_error_tail": ("RMS error (2nd half)", millimetres),
    "max_error_tail": ("max error (2nd half)", millimetres),
    "final_error": ("final error", millimetres),
    "settle_time_1cm": ("settled to 1 cm", settle_time),
    "settle_time_1mm": ("settled to 1 mm", settle_time),
    "max_torque": ("max |torque|", newton_metres),
    "max_torque_ratio": ("max torque / limit", percent),
    "diverged": ("diverged", yes_no),
    "diverged_at": ("diverged at", lambda v: seconds(v, missing=MISSING)),
    "wall_time_s": ("wall time", lambda v: seconds(v, missing=MISSING)),
}


def format_metric(key: str, value) -> str:
    """One metric's value as people read it, by the convention of its key (unknown keys get
    3 significant figures, or their text)."""
    entry = METRIC_FORMATS.get(key)
    if entry is not None:
        return entry[1](value)
    if value is None or isinstance(value, bool):
        return yes_no(value)
    if isinstance(value, (int, float)):
        return significant(value)
    try:  # numpy scalars and the like
        return significant(float(value))
    except (TypeError, ValueError):
        return str(value)


def metrics_lines(metrics: Mapping, keys=None, indent: str = "") -> list[str]:
    """Short 'label: value' lines for a metrics dict's main keys (`keys`, default those in
    METRIC_FORMATS, in that order), skipping keys the dict lacks; `diverged_at` only when the
    run diverged. Example: ['RMS error (2nd half): 0.31 mm', 'settled to 1 cm: 0.8 s',
    'settled to 1 mm: not reached', 'max |torque|: 41 N m', 'diverged: no', 'wall time: 3.2 s']."""
    chosen = list(METRIC_FORMATS) if keys is None else list(keys)
    lines = []
    for key in chosen:
        if key not in metrics:
            continue
        if key == "diverged_at" and not metrics.get("diverged"):
            continue
        label = METRIC_FORMATS[key][0] if key in METRIC_FORMATS else key.replace("_", " ")
        lines.append(f"{indent}{label}: {format_metric(key, metrics[key])}")
    return lines


def metrics_line(metrics: Mapping, keys=None, separator: str = "; ") -> str:
    """`metrics_lines` joined on one line, for tables and one-line summaries."""
    return separator.join(metrics_lines(metrics, keys))
