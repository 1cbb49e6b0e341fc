"""The report of a finished (or interrupted) study: DIR/study.md, DIR/analysis.json and plots.

`report(out)` reads DIR/results.parquet (and DIR/spec.toml, DIR/study.json when present) and
writes, each atomically:

    study.md              the spec's name, seed, duration and counts, how success is defined,
                          the per-cell summary table and the paired ABTTC - AJAC table
                          (`adaptive_tracking.study.analysis` computes both)
    analysis.json         the same numbers in full precision, for the run browser and scripts
    tail_error_box.png    box plot of the tail error per cell, log scale, tolerance marked
    tail_error_cdf.png    per robot, the fraction of cases (that ran) whose tail error is at or
                          below e, one curve per controller: its height at the tolerance is the
                          success rate, a diverged case never arrives

The study engine calls it at the end of a study; `adaptive-tracking study-report DIR` calls it
alone (commands/study_report.py). A factor drawn from a `grid` in the spec splits the cells by
its levels.
"""

from __future__ import annotations

import json
from pathlib import Path

from adaptive_tracking.io import formatting
from adaptive_tracking.exceptions import OutputError
from adaptive_tracking.study import analysis

RESULTS = "results.parquet"
SPEC = "spec.toml"
META = "study.json"
MARKDOWN = "study.md"
ANALYSIS = "analysis.json"
BOX_PLOT = "tail_error_box.png"
CDF_PLOT = "tail_error_cdf.png"
LABELS = {"abttc": "ABTTC", "ajac": "AJAC"}


def _label(controller) -> str:
    return LABELS.get(str(controller), str(controller))


def read_table(out: Path):
    """DIR/results.parquet as a pyarrow Table; OutputError naming the file if it is missing or
    unreadable."""
    path = Path(out) / RESULTS
    if not path.is_file():
        raise OutputError(f"{out} holds no study results ({RESULTS} is missing)")
    try:
        from pyarrow import parquet
    except ImportError as error:
        raise OutputError("reading a study needs pyarrow: pip install "
                          "'adaptive_tracking[dask]'") from error
    try:
        return parquet.read_table(path)
    except (OSError, ValueError) as error:  # ArrowInvalid is a ValueError
        raise OutputError(f"{path} is not a readable parquet file: {error}") from None


def read_spec(out: Path) -> dict:
    """The [study] table of DIR/spec.toml ({} when there is none or it is unreadable: the report
    then says less, it does not fail)."""
    path = Path(out) / SPEC
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    try:
        document = tomllib.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    study = document.get("study")
    return study if isinstance(study, dict) else {}


def read_meta(out: Path) -> dict:
    try:
        meta = json.loads((Path(out) / META).read_text())
    except (OSError, ValueError):
        return {}
    return meta if isinstance(meta, dict) else {}


def grid_levels(spec: dict, column_names, meta: dict | None = None) -> tuple[str, ...]:
    """The results' columns of the factors the spec crosses as a grid (`name = { grid = [...] }`
    in spec.toml, or kind "grid" in study.json's factors): `factor.name`, or
    `factor.name.x/.y/.z` for a vector."""
    grids = []
    factors = spec.get("factors")
    if isinstance(factors, dict):
        grids += [n for n, v in factors.items() if isinstance(v, dict) and "grid" in v]
    described = (meta or {}).get("factors")
    if isinstance(described, dict):
        grids += [n for n, v in described.items()
                  if isinstance(v, dict) and v.get("kind") == "grid" and n not in grids]
    names = list(column_names)
    levels = []
    for name in grids:
        column = f"factor.{name}"
        levels += [c for c in names if c == column or c.startswith(column + ".")]
    return tuple(levels)


# --------------------------------------------------------------------------- markdown


def _mm(value) -> str:
    return "-" if value is None else formatting.significant(value * 1e3)


def _fraction(value) -> str:
    return "-" if value is None else formatting.percent(value)


def _level_text(value) -> str:
    return formatting.significant(value) if isinstance(value, (int, float)) \
        and not isinstance(value, bool) else str(value)


def cells_table(cells: list[dict], levels: tuple[str, ...]) -> str:
    level_heads = "".join(f" {name.removeprefix('factor.')} |" for name in levels)
    lines = [(f"| robot | controller |{level_heads} cases | success | tail error median (mm) "
             "| tail error p95 (mm) | RMS tail median (mm) | torque margin median "
             "| torque margin worst | clipped | diverged | errors |"),
             "|" + "---|" * (12 + len(levels))]
    for c in cells:
        levels_text = "".join(f" {_level_text(c[name])} |" for name in levels)
        success = (f"{_fraction(c['success_rate'])} ({c['successes']}/{c['ran']})"
                   if c["ran"] else "-")
        lines.append(
            f"| {c['robot']} | {_label(c['controller'])} |{levels_text} {c['cases']} "
            f"| {success} | {_mm(c['error_median'])} | {_mm(c['error_p95'])} "
            f"| {_mm(c['rms_median'])} | {_fraction(c['torque_margin_median'])} "
            f"| {_fraction(c['torque_margin_worst'])} | {c['saturated']}/{c['ok']} "
            f"| {c['diverged']} | {c['errors']} |")
    return "\n".join(lines)


def _difference(entry: dict, value) -> str:
    if value is None:
        return "-"
    if entry["quantity"] == "success":
        return f"{value * 100:+.3g} pts"
    return f"{value * 1e3:+.3g} mm"


def pairs_table(pairs: list[dict], levels: tuple[str, ...]) -> str:
    level_heads = "".join(f" {name.removeprefix('factor.')} |" for name in levels)
    lines = [(f"| robot |{level_heads} quantity | statistic | pairs | ABTTC - AJAC | 95 % CI "
             "| ABTTC / AJAC better | note |"), "|" + "---|" * (8 + len(levels))]
    for p in pairs:
        levels_text = "".join(f" {_level_text(p[name])} |" for name in levels)
        interval = ("-" if p["ci_low"] is None else
                    f"[{_difference(p, p['ci_low'])}, {_difference(p, p['ci_high'])}]")
        lines.append(
            f"| {p['robot']} |{levels_text} {p['quantity']} | {p['statistic']} | {p['pairs']} "
            f"| {_difference(p, p['estimate'])} | {interval} "
            f"| {p['first_better']} / {p['second_better']} | {analysis.verdict(p)} |")
    return "\n".join(lines)


def _status_counts(data: dict) -> dict[str, int]:
    return {status: data["status"].count(status) for status in analysis.STATUSES}


def markdown(name: str, spec: dict, meta: dict, data: dict, cells: list[dict], pairs: list[dict],
             levels: tuple[str, ...], tolerance: float, plots: list[str]) -> str:
    counts = _status_counts(data)
    total = len(data["status"])
    expected = meta.get("cases") if isinstance(meta.get("cases"), int) else None
    # spec.toml's settings, else study.json's (a bench run as a study has no spec.toml)
    spec = {**{k: meta[k] for k in ("seed", "duration", "samples") if meta.get(k) is not None},
            **spec}
    settings = [f"seed {spec['seed']}" if "seed" in spec else None,
                f"{formatting.significant(spec['duration'])} s runs" if "duration" in spec
                else None,
                f"{spec['samples']} draws per robot x controller"
                + (" x " + " x ".join(n.removeprefix("factor.") for n in levels) + " level"
                   if levels else "") if "samples" in spec else None]
    lines = [f"# Study: {name}", "",
             ("Spec: " + ", ".join(s for s in settings if s) + ".") if any(settings) else
             "Spec: not found (no spec.toml or study.json beside the results).",
             f"Cases: {total} in results.parquet ({counts['ok']} ok, {counts['diverged']} "
             f"diverged, {counts['error']} error)"
             + (f" of the spec's {expected}" if expected is not None and expected != total
                else "") + "."]
    factors = spec.get("factors")
    if isinstance(factors, dict) and factors:
        lines.append("Factors: " + "; ".join(f"{k} = {json.dumps(v)}"
                                             for k, v in factors.items()) + ".")
    rate = meta.get("cases_per_minute")
    if isinstance(rate, (int, float)) and isinstance(meta.get("ran_now"), int):
        where = (f"Dask, {meta['workers']} worker(s)" if meta.get("workers") else
                 f"Dask scheduler {meta['scheduler']}" if meta.get("scheduler") else
                 str(meta.get("executor", "")))
        lines.append(f"Last run: {meta['ran_now']} case(s) in "
                     f"{formatting.significant(meta.get('elapsed_s'))} s, "
                     f"{formatting.significant(rate)} cases/min ({where}).")
    lines += [
        "",
        (f"Success: the case ran without diverging and its tail error (the largest position "
        f"error |x - x_d| over the second half of the run) stayed within "
        f"{formatting.significant(tolerance * 1e3)} mm. Success rate = successes / cases that "
        f"ran (ok or diverged); error cases (refused, e.g. an unreachable path) are counted "
        f"apart. Tail error percentiles are over the ok cases; torque margin = 1 - max "
        f"|tau_i| / effort limit_i over the ok cases (0 = a torque reached its limit: "
        f"'clipped')."),
        "", "## Per cell", "", cells_table(cells, levels), "",
        "## ABTTC - AJAC on the same draws", "",
        ("Each draw (robot, draw index) ran both controllers with the same factor values and "
        "seed. Negative tail-error differences and positive success differences favour ABTTC. "
        f"95 % percentile-bootstrap intervals over the pairs ({analysis.BOOTSTRAP_RESAMPLES} "
        f"resamples, seed {analysis.BOOTSTRAP_SEED}); tail error over pairs where both are ok, "
        "success over pairs where both ran."), "",
        pairs_table(pairs, levels) if pairs else "No robot ran both ABTTC and AJAC.", ""]
    if plots:
        lines += ["## Plots", ""] + [f"![{plot}]({plot})" for plot in plots] + [""]
    return "\n".join(lines)


# --------------------------------------------------------------------------- plots


def _figure(width: float, height: float):
    """A matplotlib Figure on its own Agg canvas: no pyplot, so a report written from a user's
    session (a notebook, a GUI) neither switches their backend nor leaves a figure open."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height))
    FigureCanvasAgg(figure)
    return figure


def _save(figure, path: Path) -> Path:
    """Lay out and write `figure` as a PNG at `path`, atomically."""
    from adaptive_tracking.io.outputs import atomic_path

    figure.tight_layout()
    with atomic_path(path) as temporary:
        figure.savefig(temporary, dpi=110, format="png")
    return path


def _log_ticks(axis) -> None:
    """Ticks at 1, 2 and 5 of each decade, labelled as plain numbers (0.2, 0.5, 1, 2): a
    study's errors often span less than a decade, where only powers of ten would be labelled."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    axis.set_minor_formatter(NullFormatter())


def _ok_errors(data: dict, rows: list[int]) -> list[float]:
    values = []
    for i in rows:
        if data["status"][i] == "ok":
            number = analysis.finite_or_none(data[analysis.ERROR_METRIC][i])
            if number is not None:
                values.append(max(number, 1e-9))  # a log axis cannot show 0
    return values


def box_plot(path: Path, data: dict, cells: list[dict], levels: tuple[str, ...],
             tolerance: float) -> Path:
    groups = analysis.group_rows(data, ("robot", "controller", *levels))
    labels, samples = [], []
    for key, rows in groups.items():
        robot, controller, *level_values = key
        label = f"{robot}\n{_label(controller)}" + "".join(
            f"\n{name.removeprefix('factor.')}={_level_text(v)}"
            for name, v in zip(levels, level_values))
        labels.append(label)
        samples.append([v * 1e3 for v in _ok_errors(data, rows)])
    fig = _figure(max(4.0, 1.1 * len(labels) + 1.5), 4.2)
    ax = fig.subplots()
    ax.boxplot([s if s else [float("nan")] for s in samples], whis=(5, 95), showfliers=True)
    ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
    ax.set_yscale("log")
    _log_ticks(ax.yaxis)
    ax.axhline(tolerance * 1e3, color="tab:red", lw=0.8, ls="--",
               label=f"success tolerance {formatting.significant(tolerance * 1e3)} mm")
    ax.set_ylabel("tail error: max |x - x_d|, 2nd half (mm)")
    ax.set_title("Tail error per cell (ok cases; whiskers 5-95 %)")
    ax.legend(fontsize=8, loc="best")
    return _save(fig, path)


def cdf_plot(path: Path, data: dict, tolerance: float) -> Path:
    import numpy as np

    robots = list(dict.fromkeys(k[0] for k in analysis.group_rows(data, ("robot",))))
    fig = _figure(4.6 * len(robots), 3.8)
    axes = fig.subplots(1, len(robots), squeeze=False)
    for ax, robot in zip(axes[0], robots):
        subset = {k: [v for v, r in zip(values, data["robot"]) if r == robot]
                  for k, values in data.items()}
        per_controller = analysis.group_rows(subset, ("controller",))
        for (controller,), rows in per_controller.items():
            ran = sum(subset["status"][i] in ("ok", "diverged") for i in rows)
            errors = np.sort(np.asarray(_ok_errors(subset, rows)) * 1e3)
            if not ran or not errors.size:
                continue
            fraction = np.arange(1, errors.size + 1) / ran
            ax.step(np.concatenate([[errors[0]], errors]),
                    np.concatenate([[0.0], fraction]), where="post",
                    label=f"{_label(controller)} ({errors.size}/{ran} ok)")
        ax.set_xscale("log")
        _log_ticks(ax.xaxis)
        ax.set_ylim(0.0, 1.02)
        ax.axvline(tolerance * 1e3, color="tab:red", lw=0.8, ls="--")
        ax.set_xlabel("tail error (mm)")
        ax.set_ylabel("fraction of cases that ran")
        ax.set_title(str(robot))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    fig.suptitle("Tail error CDF (dashed: success tolerance)")
    return _save(fig, path)


# --------------------------------------------------------------------------- report


def report(out, tolerance: float = analysis.SUCCESS_TOLERANCE_M, plots: bool = True) -> Path:
    """Write study.md, analysis.json and (with `plots`) the PNGs into DIR `out`; returns the
    path of study.md."""
    from adaptive_tracking.io.jsonsafe import json_safe
    from adaptive_tracking.io.outputs import atomic_write_text

    out = Path(out)
    table = read_table(out)
    spec, meta = read_spec(out), read_meta(out)
    levels = grid_levels(spec, table.column_names, meta)
    data = analysis.columns(table, (*analysis.REQUIRED_COLUMNS, *levels, analysis.ERROR_METRIC,
                                    "study"))
    data.setdefault(analysis.ERROR_METRIC, [None] * len(data["status"]))
    cells = analysis.summarize_cells(table, levels, tolerance)
    pairs = analysis.paired_differences(table, levels=levels, tolerance=tolerance)
    name = str(spec.get("name") or meta.get("study") or meta.get("name") or
               next(iter(data.get("study") or []), None) or out.name)
    written = []
    if plots and data["status"]:
        written.append(box_plot(out / BOX_PLOT, data, cells, levels, tolerance).name)
        if any(s == "ok" for s in data["status"]):
            written.append(cdf_plot(out / CDF_PLOT, data, tolerance).name)
    document = {"name": name, "tolerance_m": tolerance, "error_metric": analysis.ERROR_METRIC,
                "levels": list(levels), "counts": _status_counts(data), "cells": cells,
                "paired_differences": pairs, "plots": written,
                "bootstrap": {"resamples": analysis.BOOTSTRAP_RESAMPLES,
                              "seed": analysis.BOOTSTRAP_SEED,
                              "confidence": analysis.CONFIDENCE}}
    atomic_write_text(out / ANALYSIS, json.dumps(json_safe(document), indent=2) + "\n")
    return atomic_write_text(out / MARKDOWN, markdown(name, spec, meta, data, cells, pairs,
                                                      levels, tolerance, written))
