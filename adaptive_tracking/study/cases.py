"""A study's cases: `expand(spec)` turns a StudySpec into the list of runs, each a full
ScenarioConfig with a deterministic seed and a content hash.

Seeds and pairing. For robot r and sample s (0 .. samples - 1), the case seed and every drawn
factor value come from numpy SeedSequences of (study seed, robot key, s) and (study seed,
robot key, s, factor key), where the keys are stable digests of the robot's identity and the
factor's name (not positions: reordering robots or factors changes nothing). Controllers take
no part in it, so draw d of a robot has the SAME factor values and seed for every controller
and ABTTC-minus-AJAC differences are paired; each factor has its own stream, so adding a factor
leaves the others' values as they were. Grid factors are crossed: every sample is run at every
grid point (draw = grid_index * samples + s), the grid points sharing the sample's random
values (common random numbers).

Content hash (`case_id`): sha256 of a canonical JSON of the case's whole ScenarioConfig, the
library version, the schema version and, for a robot given as a URDF path, the file's own
sha256. Nothing else (not the study's name, not the case's position), so a changed spec reruns
exactly the cases whose runs changed.

Size. `case_count(spec)` is robots x samples x grid points x controllers, computed without
expanding; `expand` refuses (StudySpecError, one line) a study of more than MAX_CASES cases
before building any: each case holds its whole ScenarioConfig (about 3 kB, 1-2 ms to build),
so 100,000 cases already take a few hundred MB and minutes to expand (and, at a second or more
per run, days to run); split a larger study into several specs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from adaptive_tracking.exceptions import StudySpecError
from adaptive_tracking.study.factors import factor_columns, scenario_fields
from adaptive_tracking.study.spec import RobotEntry, StudySpec

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class StudyCase:
    """One run of a study."""

    case_id: str
    study: str
    robot: str  # the robot as the spec names it
    frame: str | None
    controller: str
    draw: int  # index of the draw within the robot: same draw => same factors and seed
    sample: int
    seed: int
    factors: tuple[tuple[str, Any], ...]  # (name, value) in the spec's order
    config: Any  # scenario.ScenarioConfig

    def factor_columns(self) -> dict[str, Any]:
        columns: dict[str, Any] = {}
        for name, value in self.factors:
            columns.update(factor_columns(name, value))
        return columns

    @property
    def label(self) -> str:
        return f"{self.robot} {self.controller} draw {self.draw}"


def stable_key(text: str) -> int:
    """A 32-bit integer of `text` that no Python hash seed changes."""
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def robot_key(entry: RobotEntry) -> int:
    return stable_key(json.dumps([entry.label, entry.frame, entry.task]))


def case_seed(study_seed: int, robot: int, sample: int) -> int:
    """The ScenarioConfig seed of sample `sample` of a robot (a uint32)."""
    return int(np.random.SeedSequence([study_seed, robot, sample]).generate_state(1)[0])


def factor_rng(study_seed: int, robot: int, sample: int, name: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([study_seed, robot, sample,
                                                         stable_key(name)]))


def canonical_json(value) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def file_digest(path: str) -> str:
    """sha256 of a file's bytes (cached by path, size and modification time)."""
    status = os.stat(path)
    return _digest(path, status.st_size, status.st_mtime_ns)


@lru_cache(maxsize=64)
def _digest(path: str, size: int, mtime_ns: int) -> str:
    with open(path, "rb") as handle:
        return hashlib.sha256(handle.read()).hexdigest()


def case_definition(config) -> dict:
    """Everything that determines a case's result, as JSON values (what `case_id` hashes)."""
    from adaptive_tracking import __version__
    from adaptive_tracking.study.spec import RobotEntry

    definition = {"schema": SCHEMA_VERSION, "version": __version__,
                  "config": dataclasses.asdict(config)}
    if RobotEntry(config.robot, config.robot).is_path:
        definition["urdf_sha256"] = file_digest(config.robot)
    return definition


def case_id(config) -> str:
    return hashlib.sha256(canonical_json(case_definition(config)).encode()).hexdigest()


def _base_fields(spec: StudySpec, entry: RobotEntry) -> dict:
    return {**dict(spec.scenario), "robot": entry.robot, "frame": entry.frame,
            "task": entry.task, "keep_joints": entry.keep_joints, "gravity": entry.gravity,
            "rest_posture": entry.rest_posture, "duration": spec.duration}


MAX_CASES = 100_000


def case_count(spec: StudySpec) -> int:
    """How many cases `expand(spec)` gives (robots x samples x grid points x controllers)."""
    grid = 1
    for factor in spec.factors:
        if factor.crossed:
            grid *= len(factor.values)
    return len(spec.robots) * spec.samples * grid * len(spec.controllers)


def expand(spec: StudySpec) -> list[StudyCase]:
    """Every case of `spec`, ordered robot, sample, grid point, controller (so a partial study
    is paired); more than MAX_CASES are refused before any is built (module docstring)."""
    from adaptive_tracking.controllers import registry
    from adaptive_tracking.scenario import ScenarioConfig

    count = case_count(spec)
    if count > MAX_CASES:
        grid = count // max(1, len(spec.robots) * spec.samples * len(spec.controllers))
        raise StudySpecError(
            f"{spec.source or 'study spec'}: the study has {count:,} cases ({len(spec.robots)} "
            f"robot(s) x {spec.samples:,} samples x {grid:,} grid point(s) x "
            f"{len(spec.controllers)} controller(s)), more than the limit of {MAX_CASES:,}: "
            "lower study.samples or split the study into several specs")

    gain_names = {c: tuple(registry.get(c).gain_names()) for c in spec.controllers}
    drawn = [f for f in spec.factors if not f.crossed]
    crossed = [f for f in spec.factors if f.crossed]
    grid_points = list(itertools.product(*(f.values for f in crossed)))
    order = [f.name for f in spec.factors]
    cases: list[StudyCase] = []
    seen: dict[str, StudyCase] = {}
    for entry in spec.robots:
        key = robot_key(entry)
        base = _base_fields(spec, entry)
        for sample in range(spec.samples):
            seed = case_seed(spec.seed, key, sample)
            values = {f.name: f.draw(factor_rng(spec.seed, key, sample, f.name)) for f in drawn}
            for grid_index, point in enumerate(grid_points):
                values.update({f.name: v for f, v in zip(crossed, point)})
                draw = grid_index * spec.samples + sample
                factors = tuple((name, values[name]) for name in order)
                for controller in spec.controllers:
                    fields = scenario_fields(values, gain_names[controller])
                    gains = {**spec.gains_of(controller), **fields.pop("gains", {})}
                    config = ScenarioConfig(**base, **fields, controller=controller, seed=seed,
                                            gains=tuple(sorted(gains.items())))
                    case = StudyCase(case_id(config), spec.name, entry.label, entry.frame,
                                     controller, draw, sample, seed, factors, config)
                    if case.case_id in seen:
                        raise StudySpecError(
                            f"{spec.source or 'study spec'}: cases {seen[case.case_id].label} "
                            f"and {case.label} are the same run")
                    seen[case.case_id] = case
                    cases.append(case)
    return cases
