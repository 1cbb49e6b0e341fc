"""A study spec: the TOML file `adaptive-tracking study SPEC.toml` reads, parsed and validated
into a StudySpec. Every refusal is a StudySpecError naming the file, the key and the value.

    [study]
    name = "payload-and-friction"   # default: the file's stem
    seed = 0                        # study seed (every case's seed derives from it)
    duration = 10.0                 # s per run
    samples = 20                    # draws per robot x controller (x grid point) cell

    [[study.robots]]                # a registered name, or a URDF path (relative to this
    robot = "panda"                 # file) with its task frame; optional task, keep_joints,
    [[study.robots]]                # gravity, rest_posture
    robot = "urdf/my_arm.urdf"
    frame = "tool0"

    [study.controllers]
    names = ["abttc", "ajac"]
    gains = { abttc = { eta = 400.0 } }     # optional fixed overrides per controller

    [study.factors]                 # what varies (adaptive_tracking.study.factors)
    payload = { uniform = [0.0, 2.0] }
    tool_offset = { uniform = [[0, 0, 0], [0, 0, 0.15]] }
    param_error = { choice = [0.1, 0.3] }
    friction = { grid = [0.0, 0.5] }

    [study.scenario]                # optional fixed ScenarioConfig fields for every case
    rate = 1000.0                   # (SCENARIO_SETTINGS: trajectory, size, dt, plant, ...)

Physics defaults are `run`'s for arms (bench.DEFAULT_PHYSICS): the URDF's friction in the truth,
the model's joint terms and the projection on, the Pinocchio plant.

This module is long because every key of a spec is checked where it is read, each refusal with
its own message naming the file, the key and the value.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from adaptive_tracking.io.choices import ARM_DEFAULTS, CONTROLLER_NAMES
from adaptive_tracking.exceptions import AdaptiveTrackingError, StudySpecError
from adaptive_tracking.study.factors import (
    DISTRIBUTIONS,
    FACTOR_TARGETS,
    Factor,
    Target,
    target_of,
)

# run's physics for arms (io.choices.ARM_DEFAULTS, as bench.DEFAULT_PHYSICS: a module that
# imports nothing, so parsing a spec does not import numpy)
DEFAULT_PHYSICS: dict[str, Any] = dict(ARM_DEFAULTS)

# Fixed settings [study.scenario] accepts, with their types
SCENARIO_SETTINGS: dict[str, str] = {
    "trajectory": "str", "size": "float", "period": "float", "center": "vector3", "plane": "str",
    "payload": "float", "tool_offset": "vector3", "param_error": "float",
    "length_error": "float", "length_perturbation": "float", "disturbance": "str",
    "rate": "float", "dt": "float", "blend_time": "float", "start_offset": "float",
    "effort_limits": "bool", "log_every": "float", "orientation_rate": "float",
    "orientation_axis": "vector3", "plant": "str", "friction": "float_or_str",
    "armature": "float_or_str", "truth_friction": "str", "model_friction": "bool",
    "coulomb_width": "float", "projection": "bool", "bounds": "table",
    "camera_rate": "float", "camera_latency": "float", "camera_noise": "float",
    "backend": "str",
}
STUDY_KEYS = ("name", "seed", "duration", "samples", "description", "robots", "controllers",
              "factors", "scenario")
ROBOT_KEYS = ("robot", "frame", "task", "keep_joints", "gravity", "rest_posture")


@dataclass(frozen=True)
class RobotEntry:
    """One robot of a study. `robot`: a registered name or an absolute URDF path; `label`: the
    name as the spec wrote it (the results' robot column)."""

    robot: str
    label: str
    frame: str | None = None
    task: str | None = None
    keep_joints: tuple[str, ...] | str | None = None
    gravity: tuple[float, float, float] | None = None
    rest_posture: tuple[float, ...] | None = None

    @property
    def is_path(self) -> bool:
        return os.path.isabs(self.robot)


@dataclass(frozen=True)
class StudySpec:
    """A validated study spec (module docstring)."""

    name: str
    seed: int
    duration: float
    samples: int
    robots: tuple[RobotEntry, ...]
    controllers: tuple[str, ...]
    factors: tuple[Factor, ...] = ()
    # fixed ScenarioConfig fields for every case (physics defaults included)
    scenario: tuple[tuple[str, Any], ...] = ()
    # per controller, fixed gain overrides: ((controller, ((gain, value), ...)), ...)
    controller_gains: tuple[tuple[str, tuple[tuple[str, float], ...]], ...] = ()
    description: str = ""
    source: Path | None = None
    text: str = field(default="", repr=False)  # the TOML as read (copied to DIR/spec.toml)

    @property
    def digest(self) -> str:
        """sha256 of the spec's text."""
        return hashlib.sha256(self.text.encode()).hexdigest()

    def gains_of(self, controller: str) -> dict[str, float]:
        return dict(dict(self.controller_gains).get(controller, ()))


def _toml():
    try:
        import tomllib
    except ImportError:  # pragma: no cover - Python 3.10
        try:
            import tomli as tomllib
        except ImportError:
            raise StudySpecError("a study spec on Python 3.10 needs tomli: pip install "
                                 "'adaptive_tracking[dask]'") from None
    return tomllib


def load_spec(path) -> StudySpec:
    """Read and validate a study spec file (StudySpecError naming the file, key and value)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StudySpecError(f"study spec {path} not found") from None
    except (OSError, UnicodeDecodeError) as error:
        raise StudySpecError(f"study spec {path} cannot be read: {error}") from None
    return parse_spec(text, source=path)


def parse_spec(text: str, source: Path | None = None) -> StudySpec:
    """Validate the TOML `text` of a spec; relative URDF paths are relative to `source`'s folder
    (the current directory without one)."""
    where = str(source) if source is not None else "<study spec>"
    toml = _toml()
    try:
        document = toml.loads(text)
    except toml.TOMLDecodeError as error:
        raise StudySpecError(f"{where}: not valid TOML: {error}") from None
    return _Parser(where, source).study(document, text)


class _Parser:
    def __init__(self, where: str, source: Path | None) -> None:
        self.where = where
        self.base = source.parent if source is not None else Path.cwd()
        self.stem = source.stem if source is not None else "study"

    def fail(self, key: str, message: str):
        raise StudySpecError(f"{self.where}: {key}: {message}")

    def table(self, value, key: str, known: tuple[str, ...] | None = None) -> dict:
        if not isinstance(value, dict):
            self.fail(key, f"must be a table, got {value!r}")
        if known is not None:
            unknown = sorted(set(value) - set(known))
            if unknown:
                self.fail(f"{key}.{unknown[0]}", f"unknown key (known: {', '.join(known)})")
        return value

    def number(self, value, key: str, low: float = -math.inf, high: float = math.inf,
               open_high: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(key, f"must be a finite number, got {value!r}")
        if value < low or value > high or (open_high and value >= high):
            top = f"{high:g})" if open_high else f"{high:g}]"
            self.fail(key, f"must be in [{low:g}, {top}, got {value!r}")
        return float(value)

    def integer(self, value, key: str, low: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            self.fail(key, f"must be an integer >= {low}, got {value!r}")
        return int(value)

    def string(self, value, key: str, kinds: tuple[str, ...] = ()) -> str:
        if not isinstance(value, str) or not value:
            self.fail(key, f"must be a non-empty string, got {value!r}")
        if kinds and value not in kinds:
            self.fail(key, f"unknown value {value!r}: use {', '.join(kinds)}")
        return value

    def vector(self, value, key: str, size: int | None = 3, low: float = -math.inf) -> tuple:
        if (not isinstance(value, list) or (size is not None and len(value) != size)
                or not value):
            count = f"{size} numbers" if size is not None else "numbers"
            self.fail(key, f"must be a list of {count}, got {value!r}")
        return tuple(self.number(v, f"{key}[{i}]", low) for i, v in enumerate(value))

    # ------------------------------------------------------------------ the study table

    def study(self, document: dict, text: str) -> StudySpec:
        for key in sorted(set(document) - {"study"}):
            self.fail(key, "unknown top-level key (a study spec has one [study] table)")
        if "study" not in document:
            self.fail("study", "missing: the spec needs a [study] table")
        study = self.table(document["study"], "study", STUDY_KEYS)
        name = self.string(study.get("name", self.stem), "study.name")
        seed = self.integer(study.get("seed", 0), "study.seed", 0)
        duration = self.number(study.get("duration", 10.0), "study.duration", 0.0)
        if duration <= 0:
            self.fail("study.duration", f"must be > 0 s, got {study['duration']!r}")
        samples = self.integer(study.get("samples", 1), "study.samples", 1)
        description = self.string(study.get("description", "-"), "study.description")
        robots = self.robots(study.get("robots"))
        controllers, gains = self.controllers(study.get("controllers"))
        factors = self.factors(study.get("factors", {}), controllers)
        scenario = self.scenario(study.get("scenario", {}), factors)
        return StudySpec(name=name, seed=seed, duration=duration, samples=samples, robots=robots,
                         controllers=controllers, factors=factors, scenario=scenario,
                         controller_gains=gains, description=description,
                         source=None if self.where == "<study spec>" else Path(self.where),
                         text=text)

    def robots(self, value) -> tuple[RobotEntry, ...]:
        from adaptive_tracking.model.robots import resolve_robot

        if value is None:
            self.fail("study.robots", "missing: add [[study.robots]] tables, each with robot = "
                                      "\"NAME\" or a URDF path and its frame")
        if not isinstance(value, list) or not value:
            self.fail("study.robots", f"must be an array of tables ([[study.robots]]), got {value!r}")
        entries, seen = [], set()
        for index, item in enumerate(value):
            key = f"study.robots[{index}]"
            item = self.table(item, key, ROBOT_KEYS)
            if "robot" not in item:
                self.fail(f"{key}.robot", "missing: a registered robot name or a URDF path")
            label = self.string(item["robot"], f"{key}.robot")
            frame = None if "frame" not in item else self.string(item["frame"], f"{key}.frame")
            task = None if "task" not in item else self.string(item["task"], f"{key}.task")
            keep = item.get("keep_joints")
            if keep is not None:
                if isinstance(keep, list) and all(isinstance(k, str) and k for k in keep):
                    keep = tuple(keep)
                elif not isinstance(keep, str):
                    self.fail(f"{key}.keep_joints", f"must be \"all\", \"a,b\" or a list of joint "
                                                    f"names, got {keep!r}")
            gravity = (None if "gravity" not in item
                       else self.vector(item["gravity"], f"{key}.gravity"))
            rest = (None if "rest_posture" not in item
                    else self.vector(item["rest_posture"], f"{key}.rest_posture", None))
            robot = label
            path = Path(label)
            if path.suffix.lower() in (".urdf", ".xml") or "/" in label or os.sep in label:
                robot = str((self.base / path).resolve())
            try:
                resolve_robot(robot, frame=frame, task=task, gravity=gravity, keep_joints=keep)
            except AdaptiveTrackingError as error:
                self.fail(f"{key}.robot", f"{label!r}: {error}")
            identity = (robot, frame, task)
            if identity in seen:
                self.fail(f"{key}.robot", f"{label!r} (frame {frame}) is listed twice")
            seen.add(identity)
            entries.append(RobotEntry(robot=robot, label=label, frame=frame, task=task,
                                      keep_joints=keep, gravity=gravity, rest_posture=rest))
        return tuple(entries)

    def controllers(self, value):
        key = "study.controllers"
        if value is None:
            return CONTROLLER_NAMES, ()
        if isinstance(value, list):  # controllers = ["abttc", "ajac"]
            value = {"names": value}
        table = self.table(value, key, ("names", "gains"))
        names = table.get("names", list(CONTROLLER_NAMES))
        if not isinstance(names, list) or not names:
            self.fail(f"{key}.names", f"must be a non-empty list of controller names, got {names!r}")
        for i, name in enumerate(names):
            self.string(name, f"{key}.names[{i}]", CONTROLLER_NAMES)
        if len(set(names)) != len(names):
            self.fail(f"{key}.names", f"lists a controller twice: {names!r}")
        gains = self.table(table.get("gains", {}), f"{key}.gains", tuple(names))
        fixed = []
        for controller, overrides in gains.items():
            where = f"{key}.gains.{controller}"
            overrides = self.table(overrides, where)
            known = _gain_names(controller)
            pairs = []
            for gain, number in sorted(overrides.items()):
                if gain not in known:
                    self.fail(f"{where}.{gain}", f"unknown gain of {controller} (its gains: "
                                                 f"{', '.join(known)})")
                pairs.append((gain, self.number(number, f"{where}.{gain}")))
            fixed.append((controller, tuple(pairs)))
        return tuple(names), tuple(sorted(fixed))

    # ------------------------------------------------------------------ factors

    def factors(self, value, controllers) -> tuple[Factor, ...]:
        table = self.table(value, "study.factors")
        factors = []
        for name, definition in table.items():
            if name == "gains":  # gains = { eta = { uniform = [...] } }
                for gain, inner in self.table(definition, "study.factors.gains").items():
                    factors.append(self.factor(f"gains.{gain}", inner, controllers))
            else:
                factors.append(self.factor(name, definition, controllers))
        return tuple(factors)

    def factor(self, name: str, definition, controllers) -> Factor:
        key = f"study.factors.{name}"
        target = target_of(name)
        if target is None:
            self.fail(key, f"unknown factor (factors: {', '.join(FACTOR_TARGETS)}, "
                           f"gains.<gain>)")
        if name.startswith("gains."):
            gain = name[len("gains."):]
            if not any(gain in _gain_names(c) for c in controllers):
                known = sorted({g for c in controllers for g in _gain_names(c)})
                self.fail(key, f"no controller of the study has a gain {gain!r} (their gains: "
                               f"{', '.join(known)})")
        if not isinstance(definition, dict):
            self.fail(key, f"must be a distribution table like {{ uniform = [low, high] }} or "
                           f"{{ choice = [...] }}, got {definition!r} (fixed values go in "
                           f"[study.scenario])")
        kinds = [k for k in definition if k in DISTRIBUTIONS]
        extra = sorted(set(definition) - set(DISTRIBUTIONS) - {"clip"})
        if len(kinds) != 1 or extra:
            self.fail(key, f"needs exactly one of {', '.join(DISTRIBUTIONS)}, got "
                           f"{', '.join(sorted(definition)) or 'nothing'}")
        kind = kinds[0]
        spec = definition[kind]
        where = f"{key}.{kind}"
        if "clip" in definition and kind != "normal":
            self.fail(f"{key}.clip", "only a normal distribution takes clip")
        if kind in ("choice", "grid"):
            if not isinstance(spec, list) or not spec:
                self.fail(where, f"must be a non-empty list of values, got {spec!r}")
            values = tuple(self.value(v, f"{where}[{i}]", target) for i, v in enumerate(spec))
            if len(set(values)) != len(values):
                self.fail(where, f"lists a value twice: {spec!r}")
            return Factor(name, kind, target, values=values)
        if target.shape == "string":
            self.fail(where, f"{name} takes strings: use choice or grid, not {kind}")
        if kind == "uniform":
            if not isinstance(spec, list) or len(spec) != 2:
                self.fail(where, f"must be [low, high], got {spec!r}")
            low = self.value(spec[0], f"{where}[0]", target)
            high = self.value(spec[1], f"{where}[1]", target)
            pairs = zip(low, high) if isinstance(low, tuple) else [(low, high)]
            if any(lo > hi for lo, hi in pairs):
                self.fail(where, f"low must be <= high, got {spec!r}")
            return Factor(name, kind, target, low=low, high=high)
        spec = self.table(spec, where, ("mean", "std"))
        if "mean" not in spec or "std" not in spec:
            self.fail(where, f"needs mean and std, got {spec!r}")
        mean = self.value(spec["mean"], f"{where}.mean", target)
        std = self.value(spec["std"], f"{where}.std", Target(target.shape, 0.0))
        clip = None
        if "clip" in definition:
            bounds = definition["clip"]
            if not isinstance(bounds, list) or len(bounds) != 2:
                self.fail(f"{key}.clip", f"must be [low, high], got {bounds!r}")
            clip = (self.number(bounds[0], f"{key}.clip[0]", target.low, target.high),
                    self.number(bounds[1], f"{key}.clip[1]", target.low, target.high))
            if clip[0] > clip[1]:
                self.fail(f"{key}.clip", f"low must be <= high, got {bounds!r}")
        elif target.shape == "scalar" and (math.isfinite(target.low) or math.isfinite(target.high)):
            self.fail(key, f"a normal {name} can leave its range [{target.low:g}, "
                           f"{target.high:g}]: add clip = [low, high]")
        return Factor(name, kind, target, mean=mean, std=std, clip=clip)

    def value(self, value, key: str, target: Target):
        if target.shape == "string":
            return self.string(value, key, target.kinds)
        if target.shape == "vector3":
            return self.vector(value, key)
        return self.number(value, key, target.low, target.high, target.open_high)

    # ------------------------------------------------------------------ fixed settings

    def scenario(self, value, factors) -> tuple[tuple[str, Any], ...]:
        table = self.table(value, "study.scenario", tuple(SCENARIO_SETTINGS))
        settings: dict[str, Any] = dict(DEFAULT_PHYSICS)
        varied = {f.name for f in factors}
        for name, raw in table.items():
            key = f"study.scenario.{name}"
            if name in varied:
                self.fail(key, f"is also a factor (study.factors.{name}): set it in one place")
            kind = SCENARIO_SETTINGS[name]
            if kind == "float":
                settings[name] = self.number(raw, key)
            elif kind == "bool":
                if not isinstance(raw, bool):
                    self.fail(key, f"must be true or false, got {raw!r}")
                settings[name] = raw
            elif kind == "str":
                settings[name] = self.string(raw, key)
            elif kind == "vector3":
                settings[name] = self.vector(raw, key)
            elif kind == "float_or_str":
                if isinstance(raw, str):
                    settings[name] = self.string(raw, key)
                else:
                    settings[name] = repr(self.number(raw, key, 0.0))
            else:  # bounds = { length_fraction = 0.2 }
                table_value = self.table(raw, key)
                settings[name] = tuple(sorted(
                    (k, self.number(v, f"{key}.{k}")) for k, v in table_value.items()))
        camera = "camera_rate" in settings or "camera_rate" in varied
        if camera and "rate" not in settings and "rate" not in varied:
            self.fail("study.scenario.rate", "a camera (camera_rate) needs a sampled-data "
                                             "controller: set rate = HZ")
        return tuple(sorted(settings.items()))


def _gain_names(controller: str) -> list[str]:
    from adaptive_tracking.controllers import registry

    return registry.get(controller).gain_names()
