"""The compiled backend where its whole loop does not apply (issue 18): the Python loop around
the compiled controller step. The MuJoCo plant and the camera model (its noise from the same
seeded stream) run with the controller's evaluation replaced by `compiled.step.CompiledStep`, and give the Python path's numbers to 1e-9; the run's
meta says which loop ran and why. CasADi's interpreter: the same expressions, no compiler run.
"""

from __future__ import annotations

import numpy as np
import pytest

casadi = pytest.importorskip("casadi")

from adaptive_tracking.compiled import loop as compiled_loop
from adaptive_tracking.scenario import ScenarioConfig, build_scenario

TOLERANCE = 1e-9
COMPARED = ("q", "dq", "x", "tau", "theta_k_hat", "theta_d_hat", "lyapunov")


@pytest.fixture
def interpreted(monkeypatch, tmp_path):
    monkeypatch.setenv("ADAPTIVE_TRACKING_COMPILER", "none")
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(compiled_loop, "_LOADED", {})


def run_both(**config):
    """The same scenario simulated on the Python and the compiled backend."""
    runs = []
    for backend in ("python", "compiled"):
        scenario = build_scenario(ScenarioConfig(robot="space_robot_2link", duration=0.3,
                                                 payload=0.2, param_error=0.2, backend=backend,
                                                 **config))
        runs.append(scenario.simulate())
    return runs


def assert_equivalent(python, compiled):
    for key in COMPARED:
        a, b = np.asarray(getattr(python, key)), np.asarray(getattr(compiled, key))
        scale = max(float(np.nanmax(np.abs(a))), 1e-300)
        assert np.nanmax(np.abs(a - b)) <= TOLERANCE * scale, key
    assert abs(python.ise - compiled.ise) <= TOLERANCE * abs(python.ise)
    assert python.diverged == compiled.diverged


@pytest.mark.parametrize("rate", [None, 500.0])
def test_mujoco_plant_runs_the_compiled_controller_step(interpreted, rate):
    pytest.importorskip("mujoco")
    python, compiled = run_both(plant="mujoco", rate=rate)
    assert_equivalent(python, compiled)
    meta = compiled.meta["backend"]
    assert meta["backend"] == "compiled" and meta["loop"] == "python, the controller step compiled"
    assert "mujoco plant" in meta["loop_not_compiled_because"]


def test_camera_noise_is_the_same_stream(interpreted):
    python, compiled = run_both(rate=500.0, camera_rate=100.0, camera_noise=1e-4,
                                camera_latency=0.004)
    assert_equivalent(python, compiled)
    assert "camera" in compiled.meta["backend"]["loop_not_compiled_because"]

