"""The statistics of a study: per-cell summaries and paired ABTTC - AJAC differences.

Input is the results table of a study (`DIR/results.parquet`, one row per case; a pyarrow
Table or a plain {column: list} mapping), output plain dicts and lists, so the report, the run
browser and a notebook share one computation. numpy only (no pandas).

Definitions (the report prints them):

    cell           the cases of one robot x controller (x each level of a grid factor, when
                   `levels` names grid factor columns)
    ran            cases with status "ok" or "diverged"; "error" cases (refused before or while
                   running: an unreachable path, a bad setting) did not test the controller and
                   are counted apart, in `errors`
    success        status "ok" (not diverged) and max_error_tail <= `tolerance` (default 1 mm):
                   the largest position error over the second half of the run stayed within
                   the tolerance, i.e. the arm stayed within 1 mm once the transient was over.
                   success rate = successes / ran.
    tail error     max_error_tail (m): largest |x - x_d| over the second half of a run; its
                   median and 95th percentile (numpy's linear interpolation) over the cell's
                   "ok" cases. rms_error_tail's median is given too.
    torque margin  1 - max_torque_ratio (largest |tau_i| / effort limit_i): median and worst
                   (smallest) over the cell's "ok" cases; 0 means a torque reached its limit
                   (applied torques are saturated there)

Paired differences: the same (robot, draw[, grid levels]) run by both controllers drew the
same factor values and seed, so ABTTC - AJAC per draw removes the draw-to-draw spread. For the
tail error, pairs where both cases are "ok"; for success, pairs where both ran. The estimate
(median and mean of the differences for the error, mean = difference of success rates for
success) comes with a 95 % percentile-bootstrap confidence interval: `resamples` resamples of
the pairs with replacement, numpy's default_rng(`seed`), so a report is reproducible; with
fewer than MIN_PAIRS pairs no interval is given.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from adaptive_tracking.exceptions import ParameterError

SUCCESS_TOLERANCE_M = 1e-3
ERROR_METRIC = "max_error_tail"
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
CONFIDENCE = 0.95
# Fewer pairs than this get an estimate but no interval: a bootstrap of 1-4 values says more
# about the resampling than about the controllers (one pair gives a zero-width "interval").
MIN_PAIRS = 5
REQUIRED_COLUMNS = ("robot", "controller", "draw", "status")
STATUSES = ("ok", "diverged", "error")


def columns(table, names=None) -> dict[str, list]:
    """{column: list of Python values} of a pyarrow Table or a mapping of sequences, for
    `names` (default all). A missing required column is a ParameterError naming it."""
    if hasattr(table, "column_names") and hasattr(table, "to_pydict"):
        available = list(table.column_names)
        picked = available if names is None else [n for n in names if n in available]
        data = table.select(picked).to_pydict()
    elif isinstance(table, Mapping):
        picked = list(table) if names is None else [n for n in names if n in table]
        data = {name: list(table[name]) for name in picked}
    else:
        raise ParameterError(f"a results table is a pyarrow Table or a mapping of columns, "
                             f"not {type(table).__name__}")
    missing = [name for name in REQUIRED_COLUMNS if name not in data and
               (names is None or name in names)]
    if missing:
        raise ParameterError(f"the results table has no column {missing[0]!r} "
                             f"(it has: {', '.join(sorted(data)) or 'none'})")
    lengths = {len(values) for values in data.values()}
    if len(lengths) > 1:
        raise ParameterError(f"the results table's columns differ in length: {sorted(lengths)}")
    for index, status in enumerate(data.get("status", [])):
        if status not in STATUSES:
            raise ParameterError(f"row {index} of the results table has status {status!r}: "
                                 f"expected one of {', '.join(STATUSES)}")
    return data


def finite_or_none(value) -> float | None:
    """A finite float, or None (missing, NaN, a bool, text)."""
    if value is None or isinstance(value, bool):
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def is_success(status, error_value, tolerance: float = SUCCESS_TOLERANCE_M) -> bool:
    """The module docstring's success: status "ok" and a tail error within `tolerance`."""
    number = finite_or_none(error_value)
    return status == "ok" and number is not None and number <= tolerance


def _check_metric(data: dict[str, list], error_metric: str) -> None:
    """A table without the metric column is refused when some case ran ok (the name is
    wrong); when none did (every case refused: a table without metric columns) the metric is
    missing everywhere, which is what it is."""
    if error_metric in data:
        return
    if "ok" in data["status"]:
        raise ParameterError(f"the results table has no column {error_metric!r} "
                             f"(the tail error of each case)")
    data[error_metric] = [None] * len(data["status"])


def _cell_keys(levels) -> tuple[str, ...]:
    return ("robot", "controller", *levels)


def _order(value) -> tuple:
    """A sort key for a cell's labels: numbers by value, before text; None last."""
    number = finite_or_none(value)
    if number is not None:
        return (0, number, "")
    return (1, 0.0, str(value)) if value is not None else (2, 0.0, "")


def group_rows(data: dict[str, list], keys: tuple[str, ...]) -> dict[tuple, list[int]]:
    """Row indices per distinct value of `keys`, sorted by those values (the table's row order
    is the order cases finished in, which says nothing)."""
    groups: dict[tuple, list[int]] = {}
    count = len(data["robot"])
    for index in range(count):
        groups.setdefault(tuple(data[key][index] for key in keys), []).append(index)
    return dict(sorted(groups.items(), key=lambda item: tuple(_order(v) for v in item[0])))


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def summarize_cells(table, levels=(), tolerance: float = SUCCESS_TOLERANCE_M,
                    error_metric: str = ERROR_METRIC) -> list[dict]:
    """One dict per cell (robot, controller, each `levels` column), sorted by those:

    cases, ran, ok, diverged, errors, successes, success_rate (None if nothing ran),
    error_median, error_p95 (m, `error_metric` over "ok" cases), rms_median (m),
    torque_margin_median, torque_margin_worst, saturated (ok cases whose torque reached the
    limit), wall_time_median (s). `levels`: grid factor columns that split cells further."""
    levels = tuple(levels)
    wanted = (*REQUIRED_COLUMNS, *levels, error_metric, "rms_error_tail", "max_torque_ratio",
              "wall_time_s")
    data = columns(table, wanted)
    for level in levels:
        if level not in data:
            raise ParameterError(f"the results table has no grid factor column {level!r}")
    _check_metric(data, error_metric)
    count = len(data["robot"])
    for name in ("rms_error_tail", "max_torque_ratio", "wall_time_s"):
        data.setdefault(name, [None] * count)
    summary = []
    for key, rows in group_rows(data, _cell_keys(levels)).items():
        status = [data["status"][i] for i in rows]
        ok_rows = [i for i in rows if data["status"][i] == "ok"]
        ran = sum(s in ("ok", "diverged") for s in status)
        successes = sum(is_success(data["status"][i], data[error_metric][i], tolerance)
                        for i in rows)
        errors_ok = [v for v in (finite_or_none(data[error_metric][i]) for i in ok_rows) if v is not None]
        rms_ok = [v for v in (finite_or_none(data["rms_error_tail"][i]) for i in ok_rows)
                  if v is not None]
        margins = [1.0 - v for v in (finite_or_none(data["max_torque_ratio"][i]) for i in ok_rows)
                   if v is not None]
        walls = [v for v in (finite_or_none(data["wall_time_s"][i]) for i in rows) if v is not None]
        entry = dict(zip(_cell_keys(levels), key))
        entry.update(
            cases=len(rows), ran=ran, ok=len(ok_rows), diverged=status.count("diverged"),
            errors=status.count("error"), successes=successes,
            success_rate=successes / ran if ran else None,
            error_median=_percentile(errors_ok, 50), error_p95=_percentile(errors_ok, 95),
            rms_median=_percentile(rms_ok, 50),
            torque_margin_median=_percentile(margins, 50),
            torque_margin_worst=min(margins) if margins else None,
            # max_torque_ratio is 1 (to rounding) exactly when a torque was clipped
            saturated=sum(m <= 1e-9 for m in margins),
            wall_time_median=_percentile(walls, 50),
        )
        summary.append(entry)
    return summary


def bootstrap_interval(values, statistic=np.mean, resamples: int = BOOTSTRAP_RESAMPLES,
                       seed: int = BOOTSTRAP_SEED,
                       confidence: float = CONFIDENCE) -> tuple[float, float] | None:
    """The percentile-bootstrap interval of `statistic` (a numpy reduction taking `axis`) of
    `values`: `resamples` resamples with replacement drawn by default_rng(`seed`); the
    (1 - confidence) / 2 and (1 + confidence) / 2 percentiles of the resampled statistic.
    None for no values."""
    sample = np.asarray([float(v) for v in values], dtype=float)
    if sample.size == 0:
        return None
    if resamples < 1 or not 0.0 < confidence < 1.0:
        raise ParameterError(f"bootstrap needs resamples >= 1 and 0 < confidence < 1, got "
                             f"{resamples} and {confidence}")
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, sample.size, size=(resamples, sample.size))
    statistics = statistic(sample[picks], axis=1)
    tail = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(statistics, [tail, 100.0 - tail])
    return float(low), float(high)


def _pairs(data: dict[str, list], levels: tuple[str, ...], first: str, second: str
           ) -> list[tuple[tuple, int, int]]:
    """(cell key without controller, row of `first`, row of `second`) per draw both ran.
    A draw with more than one row of one controller is ambiguous: refused."""
    keys = ("robot", *levels, "draw")
    rows: dict[tuple, dict[str, int]] = {}
    for index in range(len(data["robot"])):
        controller = data["controller"][index]
        if controller not in (first, second):
            continue
        key = tuple(data[k][index] for k in keys)
        slot = rows.setdefault(key, {})
        if controller in slot:
            raise ParameterError(f"the results table has two {controller} rows for "
                                 f"{dict(zip(keys, key))}: draws must be unique per cell")
        slot[controller] = index
    return [(key, slot[first], slot[second]) for key, slot in rows.items()
            if first in slot and second in slot]


def _estimate(name: str, statistic, differences: list[float], resamples: int, seed: int,
              min_pairs: int) -> dict:
    values = np.asarray(differences, dtype=float)
    estimate = float(statistic(values)) if values.size else None
    interval = bootstrap_interval(values, statistic, resamples, seed) \
        if values.size >= max(min_pairs, 1) else None
    excludes_zero = interval is not None and (interval[0] > 0.0 or interval[1] < 0.0)
    return {"statistic": name, "estimate": estimate,
            "ci_low": None if interval is None else interval[0],
            "ci_high": None if interval is None else interval[1],
            "excludes_zero": excludes_zero}


def paired_differences(table, first: str = "abttc", second: str = "ajac", levels=(),
                       tolerance: float = SUCCESS_TOLERANCE_M, error_metric: str = ERROR_METRIC,
                       resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED,
                       min_pairs: int = MIN_PAIRS) -> list[dict]:
    """`first` minus `second` on the same draws, per robot (x grid levels): one dict per
    (group, quantity, statistic) with robot (and levels), quantity ("tail error" in m, or
    "success"), statistic ("median", "mean"), pairs (how many), estimate, ci_low, ci_high,
    excludes_zero, first_better (pairs where `first` had the smaller error / succeeded while
    `second` did not), second_better. Nothing for a robot missing either controller; no
    interval (ci_low = ci_high = None) for fewer than `min_pairs` pairs."""
    levels = tuple(levels)
    data = columns(table, (*REQUIRED_COLUMNS, *levels, error_metric))
    _check_metric(data, error_metric)
    by_group: dict[tuple, list[tuple[int, int]]] = {}
    for key, a, b in _pairs(data, levels, first, second):
        by_group.setdefault(key[:-1], []).append((a, b))
    by_group = dict(sorted(by_group.items(), key=lambda item: tuple(_order(v) for v in item[0])))
    status, error = data["status"], data[error_metric]
    results = []
    for group, pairs in by_group.items():
        labels = dict(zip(("robot", *levels), group))
        both_ok = [(a, b) for a, b in pairs if status[a] == "ok" and status[b] == "ok"
                   and finite_or_none(error[a]) is not None and finite_or_none(error[b]) is not None]
        error_differences = [finite_or_none(error[a]) - finite_or_none(error[b]) for a, b in both_ok]
        better = sum(d < 0 for d in error_differences), sum(d > 0 for d in error_differences)
        for name, statistic in (("median", np.median), ("mean", np.mean)):
            results.append({**labels, "quantity": "tail error", "unit": "m", "pairs": len(both_ok),
                            **_estimate(name, statistic, error_differences, resamples, seed,
                                          min_pairs),
                            "first_better": better[0], "second_better": better[1]})
        both_ran = [(a, b) for a, b in pairs
                    if status[a] != "error" and status[b] != "error"]
        success = [(int(is_success(status[a], error[a], tolerance)),
                    int(is_success(status[b], error[b], tolerance))) for a, b in both_ran]
        success_differences = [float(x - y) for x, y in success]
        results.append({**labels, "quantity": "success", "unit": "", "pairs": len(both_ran),
                        **_estimate("mean", np.mean, success_differences, resamples, seed,
                                  min_pairs),
                        "first_better": sum(x > y for x, y in success),
                        "second_better": sum(x < y for x, y in success)})
    return results


def verdict(entry: dict, first: str = "ABTTC", second: str = "AJAC") -> str:
    """One phrase for a paired difference: which controller the interval favours, or that it
    includes 0."""
    if entry["estimate"] is None:
        return "no pairs"
    if entry["ci_low"] is None:
        return f"{entry['pairs']} pair(s): too few for an interval"
    if not entry["excludes_zero"]:
        return "CI includes 0: no significant difference"
    lower_is_better = entry["quantity"] != "success"
    first_wins = (entry["ci_high"] < 0) == lower_is_better
    winner = first if first_wins else second
    return f"CI excludes 0: {winner} better"
