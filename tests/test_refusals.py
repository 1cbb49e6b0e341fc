"""Inputs that cannot work are refused before any work, in one line, creating nothing; a run
that diverges follows one rule in every command (same warning, exit 1 unless expected)."""

from __future__ import annotations

import numpy as np
import pytest

from adaptive_tracking import cli
from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.experiments.writer import RunWriter
from adaptive_tracking.simulation import SimulationResult
from adaptive_tracking.simulation.recording import check_log_fits, log_bytes


def test_paper_refuses_a_controller_rate_too_low_for_its_gains(tmp_path, capsys):
    out = tmp_path / "slow"
    assert cli.main(["paper", "--case", "1", "--rate", "10", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "at --rate 10 Hz ABTTC diverges within" in err and "raise --rate" in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_a_log_that_would_not_fit_in_memory_is_refused_before_anything(tmp_path, capsys):
    out = tmp_path / "huge"
    assert cli.main(["paper", "--case", "1", "--duration", "1e9", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "GiB" in err and "--log-stride" in err
    assert not out.exists()
    # the estimate is the logger's own arrays: 8 bytes per entry
    assert log_bytes(10, 3, 2, 2, 20) == 8 * 10 * (1 + 12 + 6 + 4 + 1 + 20)
    with pytest.raises(ParameterError, match="would take"):
        check_log_fits(10**12, 7, 3, 3, 100, False, 0.01, 1e10)
    check_log_fits(1000, 7, 3, 3, 100, False, 0.01, 10.0)  # a normal run passes


def _result(diverged: bool) -> SimulationResult:
    t = np.linspace(0.0, 1.0, 3)
    z = np.zeros((3, 2))
    return SimulationResult(t=t, q=np.zeros((3, 3)), dq=np.zeros((3, 3)), x=z, dx=z, x_d=z,
                            dx_d=z, tau=np.zeros((3, 3)), theta_k_hat=z, theta_d_hat=z,
                            lyapunov=None, diverged=diverged, diverged_at=0.5 if diverged else None,
                            divergence_reason="non-finite state" if diverged else None)


def test_one_divergence_rule_warning_and_exit_code(tmp_path, capsys):
    writer = RunWriter(tmp_path / "expected", echo=lambda *_: None)
    writer.add("ajac", _result(True), {"diverged": True}, divergence_expected=True)
    writer.add("abttc", _result(False), {"diverged": False})
    assert writer.exit_code() == 0
    assert "AJAC diverged at 0.500 s (non-finite state) (expected" in capsys.readouterr().err
    writer = RunWriter(tmp_path / "unexpected", echo=lambda *_: None)
    writer.add("abttc", _result(True), {"diverged": True})
    assert writer.exit_code() == 1
    err = capsys.readouterr().err
    assert "warning: ABTTC diverged at 0.500 s" in err and "its log and metrics hold" in err
    assert (tmp_path / "unexpected" / "log_abttc.npz").exists()
    assert (tmp_path / "unexpected" / "metrics.json").exists()
