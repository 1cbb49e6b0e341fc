"""Robot x controller x scenario comparison: the table a reviewer asks for.

Scenarios (each on a 10 cm-radius circle at 1 rad/s placed by `adaptive_tracking.scenario`,
default gains of `adaptive_tracking.default_gains`, torques saturated at the URDF's limits):

    nominal        the controller knows the URDF exactly: no payload, no tool, no error
    payload_tool   an unknown 1 kg payload on an unknown 0.1 m tool (along the task frame's
                   outward axis) - kinematics and dynamics both wrong
    param_error    30 % error on every inertial parameter, 10 % on lengths, no payload
    disturbance    payload_tool + param_error + the paper's eq. 57 disturbance (on arms rescaled
                   by each joint's effective inertia, so every joint suffers the accelerations
                   the paper's robot suffered)
    sampled_1khz   payload_tool + param_error with the controller run as a 1 kHz sampled-data
                   loop (zero-order hold) instead of inside the RK4 step

Each run gives ISE, settle times (1 cm, 1 mm), RMS and max error over the second half (after
the transient), max torque and its ratio to the effort limit, divergence and wall time. Runs go
in parallel over a process pool (each worker builds and caches its own models); a text progress
bar goes to stderr. Outputs: bench.md (Markdown table), bench.csv, bench.json.
"""

from __future__ import annotations

import csv
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from adaptive_tracking.exceptions import AdaptiveTrackingError, ParameterError

SCENARIOS: dict[str, dict] = {
    "nominal": {},
    "payload_tool": {"payload": 1.0, "tool_length": 0.1},
    "param_error": {"param_error": 0.3},
    "disturbance": {"payload": 1.0, "tool_length": 0.1, "param_error": 0.3,
                    "disturbance": "paper"},
    "sampled_1khz": {"payload": 1.0, "tool_length": 0.1, "param_error": 0.3, "rate": 1000.0},
}
CONTROLLER_NAMES = ("abttc", "ajac")
COLUMNS = (
    "robot", "controller", "scenario", "seed", "ise", "settle_time_1cm", "settle_time_1mm",
    "rms_error_tail", "max_error_tail", "max_torque", "max_torque_ratio", "diverged",
    "diverged_at", "wall_time_s", "error",
)


@dataclass(frozen=True)
class BenchCase:
    """One run of the grid."""

    robot: str
    controller: str
    scenario: str
    seed: int
    duration: float


def scenario_config(case: BenchCase, loaded):
    """The ScenarioConfig of a bench case (tool along the task frame's outward axis)."""
    from adaptive_tracking.scenario import ScenarioConfig, default_tool_direction

    settings = dict(SCENARIOS[case.scenario])
    tool_length = settings.pop("tool_length", 0.0)
    tool = tuple(float(v) for v in tool_length * default_tool_direction(loaded))
    return ScenarioConfig(robot=case.robot, controller=case.controller, duration=case.duration,
                          seed=case.seed, tool_offset=tool, **settings)


# Per-process cache: every worker builds each robot's models once.
_MODELS: dict[str, tuple] = {}


def _models(robot: str):
    if robot not in _MODELS:
        from adaptive_tracking import robots
        from adaptive_tracking.pinocchio_model import PinocchioControlModel

        loaded = robots.load(robot)
        _MODELS[robot] = (loaded, PinocchioControlModel(loaded, unknown_tool_offset=True))
    return _MODELS[robot]


def run_case(case: BenchCase) -> dict:
    """Run one case; returns a row (COLUMNS). A user error (unreachable path, bad gains) is
    recorded in the row's 'error' instead of stopping the bench."""
    from adaptive_tracking.scenario import build_scenario

    row = {key: None for key in COLUMNS}
    row.update(robot=case.robot, controller=case.controller, scenario=case.scenario, seed=case.seed)
    try:
        loaded, control_model = _models(case.robot)
        scenario = build_scenario(scenario_config(case, loaded), loaded, control_model)
        result = scenario.simulate()
        metrics = scenario.metrics(result)
        for key in COLUMNS:
            if key in metrics:
                row[key] = metrics[key]
    except AdaptiveTrackingError as error:
        row["error"] = f"{type(error).__name__}: {error}"
    return row


def grid(robots, controllers, scenarios, seeds: int, duration: float) -> list[BenchCase]:
    """All cases, validated (ParameterError naming an unknown controller or scenario)."""
    for name in controllers:
        if name not in CONTROLLER_NAMES:
            raise ParameterError(f"unknown controller {name!r}: use {', '.join(CONTROLLER_NAMES)}")
    for name in scenarios:
        if name not in SCENARIOS:
            raise ParameterError(f"unknown scenario {name!r}: use {', '.join(SCENARIOS)}")
    if seeds < 1:
        raise ParameterError(f"--seeds must be >= 1, got {seeds}")
    if not np.isfinite(duration) or duration <= 0:
        raise ParameterError(f"--duration must be > 0 s, got {duration}")
    return [BenchCase(r, c, s, seed, duration)
            for r in robots for s in scenarios for c in controllers for seed in range(seeds)]


class ProgressBar:
    """A one-line text progress bar on a stream (stderr), redrawn in place."""

    def __init__(self, total: int, stream=sys.stderr, width: int = 30) -> None:
        self.total = max(total, 1)
        self.done = 0
        self.stream = stream
        self.width = width
        self.start = time.perf_counter()
        self._draw("")

    def _draw(self, label: str) -> None:
        filled = int(self.width * self.done / self.total)
        elapsed = time.perf_counter() - self.start
        bar = "#" * filled + "-" * (self.width - filled)
        self.stream.write(f"\r[{bar}] {self.done}/{self.total} {elapsed:5.0f} s {label[:40]:<40}")
        self.stream.flush()

    def advance(self, label: str = "") -> None:
        self.done += 1
        self._draw(label)
        if self.done >= self.total:
            self.stream.write("\n")
            self.stream.flush()


def run_bench(cases: list[BenchCase], jobs: int | None = None, stream=sys.stderr) -> list[dict]:
    """Run `cases` over `jobs` processes (default: the machine's cores); rows in grid order."""
    jobs = jobs or os.cpu_count() or 1
    rows: list[dict | None] = [None] * len(cases)
    bar = ProgressBar(len(cases), stream)
    if jobs == 1:
        for i, case in enumerate(cases):
            rows[i] = run_case(case)
            bar.advance(f"{case.robot} {case.controller} {case.scenario}")
        return rows  # type: ignore[return-value]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(run_case, case): i for i, case in enumerate(cases)}
        for future in as_completed(futures):
            i = futures[future]
            rows[i] = future.result()
            case = cases[i]
            bar.advance(f"{case.robot} {case.controller} {case.scenario}")
    return rows  # type: ignore[return-value]


# --------------------------------------------------------------------------- reports


def _median(values):
    numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
    return float(np.median(numbers)) if numbers else None


def summarize(rows: list[dict]) -> list[dict]:
    """One entry per (robot, controller, scenario): medians over seeds, divergence count."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault((row["robot"], row["controller"], row["scenario"]), []).append(row)
    summary = []
    for (robot, controller, scenario), members in groups.items():
        entry = {"robot": robot, "controller": controller, "scenario": scenario,
                 "runs": len(members),
                 "diverged": sum(bool(m["diverged"]) for m in members),
                 "errors": sorted({m["error"] for m in members if m["error"]})}
        for key in ("ise", "settle_time_1cm", "settle_time_1mm", "rms_error_tail",
                    "max_error_tail", "max_torque", "max_torque_ratio", "wall_time_s"):
            entry[key] = _median([m[key] for m in members])
        for threshold in ("1cm", "1mm"):
            entry[f"unsettled_{threshold}"] = sum(
                1 for m in members if m[f"settle_time_{threshold}"] is None and not m["error"])
        summary.append(entry)
    return summary


def _fmt(value, spec: str, scale: float = 1.0) -> str:
    if value is None:
        return "-"
    return format(value * scale, spec)


def markdown_table(summary: list[dict], duration: float) -> str:
    """The Markdown table of `summarize` (errors in mm, medians over seeds)."""
    header = ("| robot | controller | scenario | ISE (mm^2 s) | settle 1 cm (s) | settle 1 mm (s) "
              "| RMS 2nd half (mm) | max 2nd half (mm) | max torque (N m) | torque / limit "
              "| diverged | wall (s) |")
    lines = [header, "|" + "---|" * 12]
    for e in summary:
        settle = {}
        for threshold in ("1cm", "1mm"):
            settle[threshold] = _fmt(e[f"settle_time_{threshold}"], ".2f")
            if e[f"unsettled_{threshold}"]:
                settle[threshold] = f"not settled ({e[f'unsettled_{threshold}']}/{e['runs']})"
        diverged = f"{e['diverged']}/{e['runs']}"
        if e["errors"]:
            diverged += " (refused: " + "; ".join(e["errors"])[:80] + ")"
        lines.append(
            f"| {e['robot']} | {e['controller'].upper()} | {e['scenario']} "
            f"| {_fmt(e['ise'], '.4g', 1e6)} | {settle['1cm']} | {settle['1mm']} "
            f"| {_fmt(e['rms_error_tail'], '.3f', 1e3)} | {_fmt(e['max_error_tail'], '.3f', 1e3)} "
            f"| {_fmt(e['max_torque'], '.1f')} | {_fmt(e['max_torque_ratio'], '.0%')} "
            f"| {diverged} | {_fmt(e['wall_time_s'], '.1f')} |"
        )
    lines.append("")
    lines.append(f"{duration:g} s runs; error columns over the second half; medians over seeds. "
                 "Settle: last time |x - x_d| exceeded the threshold (0 = never).")
    return "\n".join(lines)


def write_outputs(out: Path, rows: list[dict], duration: float, settings: dict) -> dict[str, Path]:
    """bench.md, bench.csv (one row per run), bench.json (rows, summary, settings)."""
    from adaptive_tracking.simulation.log import json_safe

    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(rows)
    paths = {"md": out / "bench.md", "csv": out / "bench.csv", "json": out / "bench.json"}
    paths["md"].write_text(markdown_table(summary, duration) + "\n")
    with paths["csv"].open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(COLUMNS))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row[k] is None else row[k]) for k in COLUMNS})
    paths["json"].write_text(json.dumps(
        json_safe({"settings": settings, "rows": rows, "summary": summary}), indent=2) + "\n")
    return paths


def default_robots() -> list[str]:
    from adaptive_tracking.robots import registered_robots

    return list(registered_robots())


def with_duration(case: BenchCase, duration: float) -> BenchCase:
    return replace(case, duration=duration)
