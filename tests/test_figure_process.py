"""Figures drawn in a second process (adaptive_tracking.viz.figure_process): the worker writes
the PNGs this process would write, pixel for pixel; an error while drawing reaches the
RunWriter as its one-line warning with every other output kept; a dead worker's figures are
drawn in this process, after one note; stop() ends the worker at once."""

from __future__ import annotations

import json
import multiprocessing
from dataclasses import replace

import numpy as np
import pytest
from PIL import Image

from adaptive_tracking.experiments.writer import RunWriter
from adaptive_tracking.simulation import SimulationResult
from adaptive_tracking.viz.figure_process import FigureProcess
from adaptive_tracking.viz.figures import write_figures


def _run(samples: int = 301) -> SimulationResult:
    t = np.linspace(0.0, 3.0, samples)
    x_d = np.column_stack([np.cos(t), np.sin(t)])
    return SimulationResult(
        t=t, q=np.zeros((samples, 3)), dq=np.zeros((samples, 3)), x=x_d + 1e-3 * np.exp(-t)[:, None],
        dx=np.zeros((samples, 2)), x_d=x_d, dx_d=np.zeros((samples, 2)),
        tau=np.column_stack([np.sin(t), np.cos(t), t]), theta_k_hat=np.ones((samples, 3)),
        theta_d_hat=np.ones((samples, 7)), lyapunov=np.exp(-t), duration=3.0)


@pytest.fixture(scope="module")
def figure_process():
    with FigureProcess(panels=2) as process:
        assert process.parallel
        yield process


def test_the_worker_writes_the_figures_drawn_here(tmp_path, figure_process):
    runs = {"abttc": _run(), "ajac": _run()}
    there = figure_process.draw(tmp_path / "worker", runs, case=1).result(timeout=120)
    here = write_figures(tmp_path / "here", runs, case=1)
    assert [p.name for p in there] == [p.name for p in here] and len(here) == 7
    for a, b in zip(there, here):
        with Image.open(a) as first, Image.open(b) as second:
            assert np.array_equal(np.asarray(first), np.asarray(second)), a.name


def test_an_error_while_drawing_warns_and_keeps_the_rest(tmp_path, capsys, figure_process):
    writer = RunWriter(tmp_path / "run", echo=lambda line: None, figure_process=figure_process)
    broken = replace(_run(), tau=np.zeros((5, 3)))  # 5 torque rows for 301 times
    writer.add("abttc", broken, {"rms": 1.0})
    writer.figures(case=1)
    writer.finish()
    err = capsys.readouterr().err
    assert err.startswith("warning: figures not written (IndexError: ") and err.count("\n") == 1
    assert json.loads((tmp_path / "run" / "metrics.json").read_text()) == {"abttc": {"rms": 1.0}}
    assert (tmp_path / "run" / "log_abttc.npz").is_file()
    # the worker lives on: the next figures are drawn
    assert len(figure_process.draw(tmp_path / "next", {"abttc": _run()}).result(timeout=120)) == 7


def test_a_dead_worker_is_reported_and_its_figures_drawn_here(tmp_path, capsys):
    before = set(multiprocessing.active_children())
    process = FigureProcess(panels=1)
    try:
        worker, = set(multiprocessing.active_children()) - before
        worker.kill()
        worker.join(timeout=30)
        writer = RunWriter(tmp_path / "run", echo=lambda line: None, figure_process=process)
        writer.add("abttc", _run(), {"rms": 1.0})
        writer.figures(case=1)
        writer.finish()
    finally:
        process.stop()
    err = capsys.readouterr().err
    assert err == ("note: the figure process ended (BrokenProcessPool); drawing the figures in "
                   "this process\n"), err
    drawn_here = write_figures(tmp_path / "here", {"abttc": _run()}, case=1)
    assert sorted(p.name for p in (tmp_path / "run").glob("*.png")) == sorted(
        p.name for p in drawn_here)
    assert (tmp_path / "run" / "metrics.json").is_file()


def test_stop_ends_the_worker_at_once():
    before = set(multiprocessing.active_children())
    process = FigureProcess(panels=1)
    worker, = set(multiprocessing.active_children()) - before
    process.stop()
    assert not worker.is_alive()


def test_a_script_read_from_stdin_still_gets_its_figures(tmp_path):
    """A spawned worker re-imports the caller's main module, which a script fed on stdin does
    not have: no worker is started (it would die printing a traceback), and the figures are
    drawn in the calling process."""
    import subprocess
    import sys

    script = f"""
import numpy as np
from adaptive_tracking.experiments.writer import RunWriter
from adaptive_tracking.simulation import SimulationResult
from adaptive_tracking.viz.figure_process import FigureProcess
t = np.linspace(0.0, 3.0, 301)
x_d = np.column_stack([np.cos(t), np.sin(t)])
run = SimulationResult(t=t, q=np.zeros((301, 3)), dq=np.zeros((301, 3)), x=x_d, dx=0 * x_d,
                       x_d=x_d, dx_d=0 * x_d, tau=np.zeros((301, 3)),
                       theta_k_hat=np.ones((301, 3)), theta_d_hat=np.ones((301, 7)),
                       lyapunov=np.exp(-t), duration=3.0)
with FigureProcess(panels=1) as process:
    assert not process.parallel
    writer = RunWriter({str(tmp_path / "run")!r}, echo=lambda line: None, figure_process=process)
    writer.add("abttc", run, {{"rms": 1.0}})
    writer.figures(case=1)
    writer.finish()
"""
    done = subprocess.run([sys.executable, "-"], input=script, capture_output=True, text=True,
                          timeout=180, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stderr == "", done.stderr
    assert len(list((tmp_path / "run").glob("*.png"))) == 7
