"""Running one case of a study: `run_case(case) -> row`, the function every executor (serial,
Dask worker) calls. It uses `run`'s machinery (`build_scenario(ScenarioConfig)`,
`Scenario.simulate()`, `Scenario.metrics()`), with each robot's LoadedRobot and control model
built once per process.

A row holds the case's identity (case_id, study, robot, frame, controller, draw, sample, seed),
its factor values (`factor.<name>`, 3-vectors as `.x .y .z`), its outcome (status "ok" |
"diverged" | "error", error: the refusal's one line or None; a SimulationDiverged raised
instead of a kept log is "diverged" with its message), timing (wall_time_s: the
simulation's own, from the metrics, or the time to the refusal; case_wall_time_s: the whole
case with building), worker (the Dask worker's address, None in-process) and every key of the
metrics dict under its own name, nested dicts flattened with "." and lists as JSON strings.
A refusal (AdaptiveTrackingError: unreachable path, bad gains) is a result: the row says so.
Anything else is a bug or a lost worker and propagates to the executor (the case is then not
stored, and --resume runs it again).
"""

from __future__ import annotations

import json
import sys
import time

from adaptive_tracking.exceptions import AdaptiveTrackingError, SimulationDiverged

IDENTITY_COLUMNS = ("case_id", "study", "robot", "frame", "controller", "draw", "sample", "seed",
                    "status", "error", "wall_time_s", "case_wall_time_s", "worker")

# Per-process cache: (robot, frame, task, gravity, keep_joints, model terms) -> models
_MODELS: dict[tuple, tuple] = {}


def models_for(config):
    """(LoadedRobot, PinocchioControlModel) for `config`, built once per process. The control
    model carries the joint terms `apply_physics` wants, so it is reused, not rebuilt."""
    from adaptive_tracking.scenario.physics import physics_of

    terms = physics_of(config).model_terms
    key = (config.robot, config.frame, config.task, config.gravity, config.keep_joints,
           getattr(config, "repair_inertia", False), terms)
    if key not in _MODELS:
        from adaptive_tracking.model import robots
        from adaptive_tracking.model.pinocchio_model import PinocchioControlModel

        loaded = robots.load(config.robot, frame=config.frame, task=config.task,
                             gravity=config.gravity, keep_joints=config.keep_joints,
                             repair_inertia=getattr(config, "repair_inertia", False))
        _MODELS[key] = (loaded, PinocchioControlModel(loaded, unknown_tool_offset=True,
                                                      joint_terms=terms))
    return _MODELS[key]


def flatten(metrics: dict, prefix: str = "") -> dict:
    """Nested dicts flattened with "."; lists, tuples and other non-scalars as JSON strings."""
    from adaptive_tracking.io.jsonsafe import json_safe

    flat: dict = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, f"{name}."))
            continue
        value = json_safe(value)
        if value is None or isinstance(value, (bool, int, float, str)):
            flat[name] = value
        else:
            flat[name] = json.dumps(value)
    return flat


def _worker_address() -> str | None:
    """The Dask worker's address when this runs on one, else None. Only a process that already
    imported `distributed` can be a Dask worker; importing it just to ask costs bench's forked
    workers 0.35-1 s each."""
    if "distributed" not in sys.modules:
        return None
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return None


def run_case(case) -> dict:
    """Run one StudyCase; returns its row (module docstring)."""
    from adaptive_tracking.scenario import build_scenario

    start = time.perf_counter()
    row: dict = {"case_id": case.case_id, "study": case.study, "robot": case.robot,
                 "frame": case.frame, "controller": case.controller, "draw": case.draw,
                 "sample": case.sample, "seed": case.seed, "status": "ok", "error": None,
                 "wall_time_s": None, "case_wall_time_s": None, "worker": _worker_address()}
    row.update(case.factor_columns())
    try:
        loaded, control_model = models_for(case.config)
        scenario = build_scenario(case.config, loaded, control_model)
        result = scenario.simulate()
        metrics = flatten(scenario.metrics(result))
    except AdaptiveTrackingError as error:
        # a divergence raised before any log was kept (a singular J_hat at the start) is a
        # divergence still; anything else is a refusal
        status = "diverged" if isinstance(error, SimulationDiverged) else "error"
        row.update(status=status, error=f"{type(error).__name__}: {error}",
                   wall_time_s=time.perf_counter() - start)
    else:
        clash = sorted(set(metrics) & (set(row) - {"wall_time_s"}))
        if clash:  # a metric named like an identity column would silently replace it
            raise RuntimeError(f"metric keys {clash} clash with the study's row columns")
        row.update(metrics)
        if metrics.get("diverged"):
            row["status"] = "diverged"
    row["case_wall_time_s"] = time.perf_counter() - start
    return row


def run_serial(cases, on_result, on_failure, on_start=None) -> None:
    """Run `cases` in this process, one after another: `on_start(case)` before and
    `on_result(case, row)` after each, or `on_failure(case, exception)` when run_case raised
    (a bug: the study goes on, the case is not stored)."""
    for case in cases:
        if on_start is not None:
            on_start(case)
        try:
            row = run_case(case)
        except Exception as error:  # noqa: BLE001 - reported by the runner, with its traceback
            on_failure(case, error)
            continue
        on_result(case, row)
