"""A run imports only what it uses (issue 18, set-up near zero): `run panda --no-figures
--no-replay` writes its true_robot.urdf without yourdfpy (and so trimesh), and with a warm
model-structure cache it needs no scipy.linalg either (only the cold build's pivoted QR does);
checked in fresh processes, since this test session has imported them all."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = ("yourdfpy", "trimesh", "scipy.linalg", "matplotlib")
SNIPPET = """
import json, sys
from adaptive_tracking.cli import main
code = main(sys.argv[1:])
print("LOADED " + json.dumps({"code": code, "heavy": [m for m in %r if m in sys.modules]}))
"""


@pytest.mark.slow
def test_a_run_without_figures_loads_no_heavy_module(tmp_path):
    root = Path(__file__).resolve().parent.parent
    environment = dict(os.environ, ADAPTIVE_TRACKING_CACHE_DIR=str(tmp_path / "cache"),
                       PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]))
    def loaded_by_a_run():
        out = tmp_path / "run"
        completed = subprocess.run(
            [sys.executable, "-c", SNIPPET % (HEAVY,), "run", "panda", "--duration", "0.05",
             "--no-figures", "--no-replay", "--out", str(out), "--overwrite"],
            cwd=str(root), env=environment, capture_output=True, text=True, timeout=300)
        line = next(line for line in completed.stdout.splitlines()
                    if line.startswith("LOADED "))
        report = json.loads(line[len("LOADED "):])
        assert report["code"] == 0, completed.stderr
        assert "tool_tip" in (out / "true_robot.urdf").read_text()
        return report["heavy"]

    assert loaded_by_a_run() == ["scipy.linalg"]  # cold cache: the base-parameter QR
    assert loaded_by_a_run() == []  # warm
