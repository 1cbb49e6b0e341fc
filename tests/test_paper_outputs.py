"""`paper` writes its directory whole or not at all: a non-empty --out is refused unless
--overwrite, and SIGINT / SIGTERM during a run leave --out unchanged, keep what was computed in
DIR.incomplete, exit 130 / 143 and leave no process behind."""

from __future__ import annotations

import json
import os
import signal

import pytest
from process_helpers import session_processes, start_cli, wait_exit, wait_session_empty

from adaptive_tracking import cli

FAST = ["paper", "--case", "1", "--model", "analytic", "--duration", "0.2", "--no-replay"]


def test_existing_output_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "paper"
    assert cli.main([*FAST, "--controller", "ajac", "--out", str(out)]) == 0
    first = json.loads((out / "metrics.json").read_text())
    assert set(first) == {"ajac"}
    capsys.readouterr()
    assert cli.main([*FAST, "--controller", "abttc", "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert json.loads((out / "metrics.json").read_text()) == first  # untouched
    assert cli.main([*FAST, "--controller", "abttc", "--out", str(out), "--overwrite"]) == 0
    replaced = json.loads((out / "metrics.json").read_text())
    assert set(replaced) == {"abttc"}
    assert not (out / "log_ajac.npz").exists()  # replaced whole, never a mix
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paper"]  # no staging left


@pytest.mark.slow
@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupted_paper_keeps_what_it_computed_and_leaves_out_unchanged(tmp_path, signum, code):
    out = tmp_path / "paper"
    out.mkdir()
    (out / "old.txt").write_text("an earlier run")
    child = start_cli(["paper", "--case", "1", "--model", "analytic", "--duration", "30",
                       "--no-replay", "--out", str(out), "--overwrite"], tmp_path)
    assert child.wait_for_line("case 1, AJAC", timeout=120), child.stderr()  # ABTTC finished
    os.killpg(child.pid, signum)
    assert wait_exit(child, 20) is not None, "paper did not stop"
    assert child.process.returncode == code, child.stderr()
    assert wait_session_empty(child.pid, 10) == [], session_processes(child.pid)
    assert sorted(p.name for p in out.iterdir()) == ["old.txt"]  # --out is as it was
    kept = tmp_path / "paper.incomplete"
    assert (kept / "log_abttc.npz").exists()
    assert set(json.loads((kept / "metrics.json").read_text())) == {"abttc"}
    assert "paper.incomplete" in child.stderr()
