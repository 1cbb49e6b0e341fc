"""The default backend, auto (issue 18 item 2): compiled where CasADi and a C compiler are present
and the run is covered, the Python path otherwise, said in one line and recorded in meta.

The rest of the suite pins the default to python (conftest: a cold compile per structure would
cost minutes); these tests lift the pin where they need the real default.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

casadi = pytest.importorskip("casadi")

from adaptive_tracking.compiled import loop as compiled_loop
from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.simulation import simulate
from adaptive_tracking.simulation.simulator import BACKEND_ENVIRONMENT, default_backend

from process_helpers import cli_env


def test_the_default_is_auto_and_the_environment_pins_it(monkeypatch):
    monkeypatch.delenv(BACKEND_ENVIRONMENT, raising=False)
    assert default_backend() == "auto"
    monkeypatch.setenv(BACKEND_ENVIRONMENT, "Compiled")
    assert default_backend() == "compiled"
    monkeypatch.setenv(BACKEND_ENVIRONMENT, "fortran")
    with pytest.raises(ParameterError, match=r"ADAPTIVE_TRACKING_BACKEND='fortran'.*python"):
        default_backend()


def _space_robot_run(backend, duration=0.2, **scenario):
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    built = build_scenario(ScenarioConfig(robot="space_robot_2link", duration=duration,
                                          backend=backend, **scenario))
    return built, built.simulate()


def test_auto_without_a_compiler_runs_python_and_says_why(monkeypatch):
    monkeypatch.setenv("ADAPTIVE_TRACKING_COMPILER", "none")  # the interpreter does not count
    _, python = _space_robot_run("python")
    _, auto = _space_robot_run("auto")
    assert auto.meta["backend"] == {"backend": "python", "requested": "auto",
                                    "python_because": "ADAPTIVE_TRACKING_COMPILER=none "
                                                      "(no C compilation)"}
    assert python.meta["backend"] == {"backend": "python"}
    np.testing.assert_array_equal(auto.tau, python.tau)  # the same path, bit for bit


def test_auto_falls_back_on_what_the_compiled_backend_does_not_cover(monkeypatch, tmp_path):
    if compiled_loop.find_compiler() is None:
        pytest.skip("no C compiler")
    from adaptive_tracking.experiments.paper import paper_setup

    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(tmp_path / "cache"))
    # the paper's analytic model: no compiled form of its controller, so auto runs python
    analytic = paper_setup(1, "analytic")
    auto = simulate(analytic.plant, analytic.controller("abttc"), analytic.trajectory, 0.05,
                    q0=analytic.q0, backend="auto")
    assert auto.meta["backend"]["backend"] == "python"
    assert "SpaceRobotAnalyticModel" in auto.meta["backend"]["python_because"]
    cache = tmp_path / "cache"  # the compiled loops sit directly under it: none was built
    assert not any(path.name == "loop.so" for path in cache.rglob("*"))


@pytest.mark.slow
def test_auto_with_a_compiler_runs_compiled_with_the_python_numbers(monkeypatch, tmp_path_factory):
    if compiled_loop.find_compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.delenv("ADAPTIVE_TRACKING_COMPILER", raising=False)
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR",
                       str(tmp_path_factory.getbasetemp() / "compiled-cache"))
    monkeypatch.setattr(compiled_loop, "_LOADED", {})
    monkeypatch.delenv(BACKEND_ENVIRONMENT)
    scenario, auto = _space_robot_run(None, duration=1.0)  # None: the default backend
    assert auto.meta["backend"]["backend"] == "compiled"
    assert auto.meta["backend"]["requested"] == "auto"
    assert "python_because" not in auto.meta["backend"]
    python = simulate(scenario.plant, scenario.controller, scenario.placement.reference, 1.0,
                      dt=scenario.config.dt, truth=scenario.truth, q0=scenario.placement.q0,
                      dq0=scenario.placement.dq0, backend="python")
    scale = np.max(np.abs(python.tau))
    assert np.max(np.abs(auto.tau - python.tau)) <= 1e-9 * scale
    assert abs(auto.ise - python.ise) <= 1e-9 * abs(python.ise)


def test_run_says_which_backend_auto_chose_in_one_line(tmp_path):
    env = cli_env()
    env.update({"ADAPTIVE_TRACKING_COMPILER": "none", BACKEND_ENVIRONMENT: "auto"})
    out = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, "-m", "adaptive_tracking", "run", "space_robot_2link", "--duration",
         "0.2", "--no-figures", "--no-replay", "--out", str(out)],
        capture_output=True, text=True, timeout=120, env=env, check=False)
    assert done.returncode == 0, done.stderr
    lines = [line for line in done.stdout.splitlines() if line.startswith("backend:")]
    assert lines == ["backend: python (auto: ADAPTIVE_TRACKING_COMPILER=none (no C compilation))"]
    meta = json.loads((out / "metrics.json").read_text())["abttc"]["meta"]["backend"]
    assert meta["requested"] == "auto" and meta["backend"] == "python"
