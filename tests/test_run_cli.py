"""`adaptive-tracking run` end to end: outputs, a URDF given by path, the sampled-data mode, bad
inputs (one-line messages naming the flag, non-zero exit, nothing simulated) and viz failures
that keep the metrics. `bench` is tested in test_bench.py."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from adaptive_tracking.model import robots
from adaptive_tracking.cli import main
from adaptive_tracking.simulation.metrics import METRIC_KEYS

NPZ_KEYS = {"t", "q", "dq", "x", "dx", "x_d", "dx_d", "tau", "theta_k_hat", "theta_d_hat",
            "lyapunov", "meta"}


def _run(argv, capsys):
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_run_writes_the_same_outputs_as_paper(tmp_path, capsys):
    out = tmp_path / "ur5"
    code, stdout, _ = _run(["run", "ur5", "--payload", "0.5", "--tool-offset", "0,0,0.05",
                            "--param-error", "0.2", "--duration", "2", "--no-replay",
                            "--out", str(out)], capsys)
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics) == ["abttc"]
    entry = metrics["abttc"]
    assert set(METRIC_KEYS) <= set(entry)
    assert entry["diverged"] is False and entry["within_effort_limits"] is True
    assert entry["rms_error_tail"] < 2e-3
    assert entry["meta"]["scenario"]["payload"] == 0.5
    with np.load(out / "log_abttc.npz") as log:
        assert NPZ_KEYS <= set(log.files)
        meta = json.loads(str(log["meta"]))
        assert meta["robot"] == "ur5" and meta["tool_offset_m"] == [0.0, 0.0, 0.05]
        assert log["x"].shape == log["x_d"].shape and log["x"].shape[1] == 3
    assert list(out.glob("*.png")), "figures missing"
    assert "RMS error (2nd half)" in stdout


def test_urdf_given_by_path_with_frame_and_sampled_mode(tmp_path, capsys):
    """A user's URDF file (here the ur5 file itself, by path) with --frame, controller at 500 Hz."""
    urdf = robots.resolve_robot("ur5").urdf_path
    out = tmp_path / "by_path"
    code, stdout, _ = _run(["run", str(urdf), "--frame", "tool0", "--payload", "0.5",
                            "--duration", "1.5", "--rate", "500", "--no-replay", "--no-figures",
                            "--out", str(out)], capsys)
    assert code == 0
    entry = json.loads((out / "metrics.json").read_text())["abttc"]
    assert entry["meta"]["robot"] == Path(urdf).stem and entry["meta"]["task_frame"] == "tool0"
    assert entry["diverged"] is False
    with np.load(out / "log_abttc.npz") as log:
        meta = json.loads(str(log["meta"]))
    assert meta["mode"] == "sampled" and meta["rate"] == 500.0


def test_replay_failure_keeps_the_metrics(tmp_path, capsys, monkeypatch):
    import adaptive_tracking.viz.replay as replay

    def broken(*args, **kwargs):
        raise RuntimeError("no display for you")

    monkeypatch.setattr(replay, "write_replay", broken)
    out = tmp_path / "broken_viz"
    code, _, stderr = _run(["run", "space_robot_2link", "--controller", "ajac", "--duration",
                            "1", "--no-figures", "--out", str(out)], capsys)
    assert code == 0
    assert "warning: replay.html not written (RuntimeError: no display for you)" in stderr
    assert "ajac" in json.loads((out / "metrics.json").read_text())
    assert not (out / "replay.html").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "robbie"], "unknown robot 'robbie': registered robots are panda, "
                            "space_robot_2link, ur5, xarm7, z1"),
        (["run", "ur5", "--frame", "nose"], "no frame 'nose'; frames are:"),
        (["run", "ur5", "--center", "3,0,0.5"], "trajectory leaves the reachable workspace of ur5 "
                                                "at t=0.00 s"),
        (["run", "space_robot_2link", "--trajectory", "ptp", "--center", "2.2,0", "--size",
          "0.0825", "--duration", "4", "--rest-posture", "0,1.0471976,-2.0943951"],
         "trajectory passes near a singularity"),
        (["run", "ur5", "--center", "0.4,0"], "trajectory centre needs 3 coordinates"),
        (["run", "ur5", "--plane", "xq"], "trajectory plane 'xq'"),
    ],
)
def test_bad_inputs_give_one_line_errors_before_simulating(tmp_path, capsys, argv, message):
    out = tmp_path / "bad"
    code, _, stderr = _run(argv + ["--out", str(out)], capsys)
    assert code == 2
    assert message in stderr
    assert len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr
    assert not (out / "metrics.json").exists() and not (out / "log_abttc.npz").exists()


@pytest.mark.parametrize(
    "flag, value, message",
    [
        ("--duration", "-3", "argument --duration: --duration '-3' must be > 0"),
        ("--payload", "-1", "argument --payload: --payload '-1' must be >= 0"),
        ("--rate", "0", "argument --rate: --rate '0' must be > 0"),
        ("--param-error", "1.2", "argument --param-error: --param-error '1.2' must be in [0, 1)"),
        ("--tool-offset", "0,0", "argument --tool-offset: --tool-offset '0,0': expected 3 numbers"),
        ("--duration", "nan", "argument --duration: --duration 'nan' must be finite"),
    ],
)
def test_nonsense_numbers_are_refused_naming_the_flag(tmp_path, capsys, flag, value, message):
    with pytest.raises(SystemExit) as exit_info:
        main(["run", "ur5", flag, value, "--out", str(tmp_path / "x")])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_cli_exit_code_and_message_in_a_real_process(tmp_path):
    completed = subprocess.run(
        [sys.executable, "-m", "adaptive_tracking", "run", "robbie", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=120,
    )
    assert completed.returncode == 2
    assert completed.stderr.strip().startswith("adaptive-tracking run: error: unknown robot")
    assert "Traceback" not in completed.stderr


def test_urdf_path_without_frame_or_missing_file_is_refused(tmp_path, capsys):
    urdf = robots.resolve_robot("ur5").urdf_path
    code, _, stderr = _run(["run", str(urdf), "--out", str(tmp_path)], capsys)
    assert code == 2 and "needs --frame" in stderr
    code, _, stderr = _run(["run", str(tmp_path / "missing.urdf"), "--frame", "tool",
                            "--out", str(tmp_path)], capsys)
    assert code == 2 and "URDF file not found" in stderr


def test_run_with_live_view_stops_its_viewer_and_keeps_every_output(tmp_path, capsys):
    """`run ur5 --view`: the viewer (loopback) is gone once the command returns, and the run's
    outputs are all there."""
    import re
    import urllib.request

    out = tmp_path / "ur5_view"
    assert main(["run", "ur5", "--payload", "1", "--tool-offset", "0,0,0.1", "--duration", "0.5",
                     "--view", "--no-figures", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    live_port = int(re.search(r"http://127\.0\.0\.1:(\d+)/static/", printed).group(1))
    with pytest.raises(OSError):
        urllib.request.urlopen(f"http://127.0.0.1:{live_port}/static/", timeout=2)
    for name in ("metrics.json", "log_abttc.npz", "replay.html", "true_robot.urdf"):
        assert (out / name).is_file(), name
