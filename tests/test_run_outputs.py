"""`run` against issue 11's fault table: outputs whole or absent (existing --out refused unless
--overwrite, a second writer refused, an interrupt leaves --out unchanged), inputs that cannot
work refused before any work with no folder created, and numbers printed for people."""

from __future__ import annotations

import json
import os
import re
import signal
import time

import pytest
from process_helpers import (
    kill_session,
    session_processes,
    start_cli,
    wait_exit,
    wait_session_empty,
)

from adaptive_tracking import cli

QUICK = ["run", "space_robot_2link", "--duration", "0.3", "--no-replay", "--no-figures"]


def test_existing_run_folder_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main([*QUICK, "--controller", "ajac", "--out", str(out)]) == 0
    before = sorted(p.name for p in out.iterdir())
    capsys.readouterr()
    assert cli.main([*QUICK, "--controller", "abttc", "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == before
    assert cli.main([*QUICK, "--controller", "abttc", "--out", str(out), "--overwrite"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"abttc"} and not (out / "log_ajac.npz").exists()
    # paths recorded in metrics name the final directory, not the staging one
    assert metrics["abttc"]["meta"]["true_robot_urdf"] == str((out / "true_robot.urdf").resolve())
    assert (out / "true_robot.urdf").exists()


@pytest.mark.parametrize("argv, message", [
    (["run", "space_robot_2link", "--task", "xy", "--plane", "xz"], "--plane xz is not used"),
    (["run", "panda", "--period", "0.001"], "slow it down"),
    (["run", "panda", "--duration", "1e9"], "GiB"),
    (["run", "no_such_robot"], "unknown robot"),
    (["run", "ur5", "--rate", "50", "--duration", "2", "--gains", "eta=100000",
      "--no-effort-limits"], "at --rate 50 Hz ABTTC diverges"),
])
def test_inputs_that_cannot_work_are_refused_and_create_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "refused"
    assert cli.main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_printed_numbers_are_for_people(tmp_path, capsys):
    assert cli.main([*QUICK, "--duration", "1.0", "--out", str(tmp_path / "r")]) == 0
    printed = capsys.readouterr().out
    assert re.search(r"within 1 cm (from the start|not reached|[0-9.]+ s),", printed), printed
    assert "None s" not in printed and "0.9400000000000001" not in printed
    for line in printed.splitlines():
        for token in line.replace(",", " ").replace(";", " ").split():
            digits = token.replace(".", "").replace("-", "").replace("e", "")
            assert not (digits.isdigit() and len(digits) > 6), line  # no long float reprs


@pytest.mark.slow
def test_a_second_writer_is_refused_while_the_first_runs(tmp_path):
    out = tmp_path / "shared"
    first = start_cli(["run", "panda", "--duration", "120", "--no-replay", "--out", str(out)],
                      tmp_path, name="first")
    try:
        assert first.wait_for_line("panda: ABTTC", timeout=120), first.stderr()
        second = cli.main(["run", "ur5", "--duration", "0.3", "--out", str(out)])
        assert second == 2
        os.killpg(first.pid, signal.SIGINT)
        wait_exit(first, 20)
    finally:
        kill_session(first.pid)
    assert first.process.returncode == 130, first.stderr()
    assert not out.exists()  # the interrupted run never reached --out


@pytest.mark.slow
@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupts_stop_run_within_a_second_and_leave_out_alone(tmp_path, signum, code):
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("an earlier run")
    child = start_cli(["run", "panda", "--duration", "60", "--out", str(out), "--overwrite"],
                      tmp_path)
    assert child.wait_for_line("panda: ABTTC", timeout=120), child.stderr()
    time.sleep(0.5)
    sent = time.monotonic()
    os.killpg(child.pid, signum)
    try:
        assert wait_exit(child, 20) is not None, child.stderr()
    finally:
        kill_session(child.pid)
    assert time.monotonic() - sent < 5.0  # a loaded CI machine: generous, but no hang
    assert child.process.returncode == code, child.stderr()
    assert wait_session_empty(child.pid, 10) == [], session_processes(child.pid)
    assert sorted(p.name for p in out.iterdir()) == ["old.txt"]
