"""Shared fixtures: registered robots and their control models built once per test session
(model set-up is the slow part of many tests), and a small panda scenario."""

from __future__ import annotations

import os

import pytest

# The suite runs the Python reference by default: the default backend, auto, would compile a
# loop per structure (10 s to minutes each, cold); tests/test_auto_backend.py checks auto and
# the compiled tests ask for their backend. Set here, before any test, so the commands run in
# subprocesses and Dask workers inherit it.
os.environ["ADAPTIVE_TRACKING_BACKEND"] = "python"

from adaptive_tracking.model import robots
from adaptive_tracking.model.pinocchio_model import PinocchioControlModel


class _RobotModels:
    """name -> (LoadedRobot, PinocchioControlModel with the tool offset unknown), built on
    first use and kept for the session."""

    def __init__(self) -> None:
        self._built: dict[str, tuple] = {}

    def __getitem__(self, name: str):
        if name not in self._built:
            loaded = robots.load(name)
            self._built[name] = (loaded, PinocchioControlModel(loaded, unknown_tool_offset=True))
        return self._built[name]


@pytest.fixture(scope="session")
def robot_models() -> _RobotModels:
    return _RobotModels()


@pytest.fixture(scope="session")
def panda_scenario_config():
    """The README's panda case: unknown 1 kg payload on an unknown 0.1 m tool, 30 % error."""
    from adaptive_tracking.scenario import ScenarioConfig

    return ScenarioConfig(robot="panda", payload=1.0, tool_offset=(0.0, 0.0, 0.1),
                          param_error=0.3, rate=1000.0)
