"""`adaptive-tracking export-c`: the exported C99 step, compiled here with the system compiler
and run through its example harness, gives the Python step's torques over a closed loop; the
generated code needs nothing but libm; the layout says what the inputs and outputs are."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import adaptive_tracking as at
from adaptive_tracking.cli import build_parser, main
from adaptive_tracking.commands.run import config_from_args
from adaptive_tracking.compiled.cache import find_compiler
from adaptive_tracking.scenario import build_scenario

RATE = 1000.0
STEPS = 300
TOLERANCE = 1e-9
ARGUMENTS = ["export-c", "space_robot_2link", "--payload", "0.2", "--param-error", "0.2",
             "--rate", str(RATE)]
# what <math.h> offers that CasADi's generated code may call
LIBM = {"sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp",
        "log", "log10", "sqrt", "pow", "fabs", "floor", "ceil", "fmin", "fmax", "fmod", "erf",
        "expm1", "log1p", "asinh", "acosh", "atanh", "copysign", "round"}


@pytest.fixture(scope="module")
def compiler(tmp_path_factory):
    import os

    chosen = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or find_compiler()
    if chosen is None or shutil.which(chosen) is None:
        pytest.skip("no C compiler")
    return chosen


@pytest.fixture(scope="module")
def exported(compiler, tmp_path_factory):
    """`export-c space_robot_2link --rate 1000` into a directory, its example built."""
    out = tmp_path_factory.mktemp("export") / "abttc"
    assert main(ARGUMENTS + ["--out", str(out)]) == 0
    build = subprocess.run([compiler, "-std=c99", "-pedantic", "-Wall", "-O2", "-o",
                            str(out / "example"), str(out / "example.c"), str(out / "abttc.c"),
                            "-lm"], capture_output=True, text=True, check=False)
    assert build.returncode == 0, build.stderr
    return out


@pytest.fixture(scope="module")
def exported_scenario():
    """The scenario the export's flags describe (run's defaults for arms included)."""
    args = build_parser().parse_args(ARGUMENTS + ["--out", "unused"])
    return build_scenario(config_from_args(args))


def test_export_writes_the_files_and_a_layout_that_matches_the_controller(exported,
                                                                           exported_scenario):
    names = {p.name for p in exported.iterdir()}
    assert {"abttc.c", "abttc.h", "abttc_data.h", "example.c", "layout.json",
            "README.md"} <= names
    layout = json.loads((exported / "layout.json").read_text())
    scenario = exported_scenario
    controller = scenario.controller
    step = layout["functions"]["abttc_step"]
    assert [s["name"] for s in step["inputs"]] == ["state", "gains", "q", "dq", "x", "dx",
                                                   "reference", "h"]
    assert [s["name"] for s in step["outputs"]] == ["tau", "state_next", "rate", "flags"]
    sizes = {s["name"]: s["size"] for s in step["inputs"] + step["outputs"]}
    assert sizes["state"] == sizes["state_next"] == controller.initial_state().size
    assert sizes["q"] == sizes["tau"] == controller.n == 3
    assert sizes["reference"] == 3 * controller.m
    assert all(len(s["entries"]) == s["size"] for s in step["inputs"] + step["outputs"])
    assert step["inputs"][2]["entries"] == scenario.meta["joint_names"]
    assert layout["period"] == pytest.approx(1.0 / RATE)
    assert len(layout["values"]["gains"]) == sizes["gains"]
    readme = (exported / "README.md").read_text()
    assert "cc -std=c99 -O2 -o example example.c abttc.c -lm" in readme


def test_generated_code_needs_only_libm(exported, compiler):
    for name in ("abttc.c", "abttc.h"):
        includes = [line.split()[1] for line in (exported / name).read_text().splitlines()
                    if line.startswith("#include")]
        assert set(includes) <= {"<math.h>"}, (name, includes)
    obj = exported / "abttc.o"
    build = subprocess.run([compiler, "-std=c99", "-pedantic", "-Wall", "-Werror", "-c", "-o",
                            str(obj), str(exported / "abttc.c")], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    nm = shutil.which("nm")
    if nm is None:
        return
    listed = subprocess.run([nm, "-u", str(obj)], capture_output=True, text=True, check=True)
    undefined = {line.split()[-1] for line in listed.stdout.splitlines() if line.strip()}
    assert undefined <= LIBM, undefined - LIBM


def test_exported_c_step_gives_the_python_torques_over_a_closed_loop(exported,
                                                                      exported_scenario):
    """300 periods of the space robot's closed loop driven by the Python OnlineController; the
    harness, fed the same measurements and references on stdin, prints the same torques."""
    scenario = exported_scenario
    plant = scenario.plant
    online = at.OnlineController(scenario.controller, RATE)
    stepper = at.PlantStepper(plant)
    q, dq = scenario.placement.q0.copy(), scenario.placement.dq0.copy()
    lines, torques = [], []
    for tick in range(STEPS):
        t = tick / RATE
        x, dx = plant.measure(q, dq)
        reference = scenario.placement.reference.sample(t)
        tau = online.step(t, at.Measurement(q, dq, x, dx), reference)
        values = np.concatenate((q, dq, x, dx, reference.x, reference.dx, reference.ddx))
        lines.append(" ".join(repr(float(v)) for v in values))
        torques.append(tau)
        q, dq = stepper.advance(t, q, dq, tau, 1.0 / RATE)
    ran = subprocess.run([str(exported / "example")], input="\n".join(lines) + "\n",
                         capture_output=True, text=True, timeout=60, check=True)
    printed = np.array([[float(v) for v in line.split()] for line in ran.stdout.splitlines()])
    assert printed.shape == (STEPS, 3 + 2)
    np.testing.assert_array_equal(printed[:, 3:], 0.0)  # no flag raised
    python = np.array(torques)
    assert np.max(np.abs(printed[:, :3] - python) / np.maximum(1.0, np.abs(python))) <= TOLERANCE
    assert np.max(np.abs(python)) > 0.01


def test_the_harness_times_the_step(exported):
    ran = subprocess.run([str(exported / "example"), "--time", "200"], capture_output=True,
                         text=True, timeout=60, check=True)
    assert ran.stdout.startswith("200 steps: median ") and "(flags 0 0)" in ran.stdout


def test_refusals_are_one_line(tmp_path, capsys):
    assert main(["export-c", "space_robot_2link", "--task", "pose",
                 "--out", str(tmp_path / "pose")]) == 2
    assert "pose tasks" in capsys.readouterr().err
    assert main(["export-c", "space_robot_2link", "--name", "not-c",
                 "--out", str(tmp_path / "name")]) == 2
    assert "is not a C identifier" in capsys.readouterr().err
    assert not (tmp_path / "name").exists()
    continuous = Path(__file__).parent / "fixtures" / "arm5_continuous_prismatic.urdf"
    assert main(["export-c", str(continuous), "--frame", "tool",
                 "--out", str(tmp_path / "continuous")]) == 2
    assert "continuous joints in the C export" in capsys.readouterr().err
    assert not (tmp_path / "continuous").exists()
