"""The `paper` command end to end (short horizons) and the paper's section-4 claims that a few
simulated seconds can check: ABTTC settles by about 5 s, AJAC is far slower."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from adaptive_tracking import cli
from adaptive_tracking.experiments.paper import comparison_table, paper_setup, run_controller
from adaptive_tracking.simulation.metrics import METRIC_KEYS, compute_metrics
from adaptive_tracking.space_robot import PAPER_EXPERIMENT, paper_kinematic_parameters

FIGURES = ("path.png", "tracking_error.png", "torque.png", "kinematic_estimates.png",
           "dynamic_estimates.png", "lyapunov.png")


def _has_replay() -> bool:
    return importlib.util.find_spec("adaptive_tracking.viz.replay") is not None


def test_paper_case_2_writes_metrics_logs_figures_and_replay(tmp_path, capsys):
    out = tmp_path / "case2"
    code = cli.main(["paper", "--case", "2", "--model", "analytic", "--duration", "0.3",
                     "--out", str(out)])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"abttc", "ajac"}
    for name in ("abttc", "ajac"):
        assert tuple(k for k in metrics[name] if k != "meta") == METRIC_KEYS
        assert metrics[name]["meta"]["case"] == 2 and metrics[name]["meta"]["model"] == "analytic"
        with np.load(out / f"log_{name}.npz") as log:
            assert log["t"][-1] == pytest.approx(0.3)
            assert log["tau_d"].shape == (31, 3)  # case 2 logs the disturbance
            meta = json.loads(str(log["meta"]))
            assert meta["robot"] == "space_robot_2link" and meta["case"] == 2
            assert meta["task_axes"] == "xy" and meta["task_frame"] == "end_effector"
    assert metrics["abttc"]["guaranteed_l2_gain"] == pytest.approx(0.0503, abs=1e-4)
    assert metrics["ajac"]["theorem1_bound"] is None
    for figure in FIGURES:
        assert (out / figure).stat().st_size > 10_000, figure
    if _has_replay():
        assert (out / "replay.html").stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert "settle time 1 cm" in printed and "ABTTC" in printed and "AJAC" in printed


def test_paper_without_case_runs_both_cases_into_subdirectories(tmp_path):
    code = cli.main(["paper", "--controller", "abttc", "--duration", "0.1", "--out", str(tmp_path),
                     "--no-replay"])
    assert code == 0
    for case in (1, 2):
        metrics = json.loads((tmp_path / f"case{case}" / "metrics.json").read_text())
        assert set(metrics) == {"abttc"}
        assert metrics["abttc"]["meta"]["model"] == "urdf"
        assert not (tmp_path / f"case{case}" / "log_ajac.npz").exists()


def test_urdf_model_path_maps_the_papers_initial_estimates():
    setup = paper_setup(case=1, model_path="urdf")
    assert setup.control_model.n_kinematic == 3 and setup.control_model.n_dynamic == 7
    # theta_k: the structured kinematic parameters ARE the paper's (V0, V1, V2)
    assert np.allclose(setup.theta_k0, PAPER_EXPERIMENT.theta_k_hat0, atol=1e-12)
    assert np.allclose(setup.truth.theta_k, paper_kinematic_parameters(), atol=1e-12)
    fit = setup.meta["initial_estimate_fit"]
    assert fit["kinematic_residual"] < 1e-12
    # the paper's t2, t3 are independent, the URDF ties t2/t3 = V1/V0: the map is approximate
    assert 0.0 < fit["dynamic_residual"] < 0.2
    assert len(fit["theta_d_hat0"]) == 7


@pytest.mark.parametrize("argv, fragment", [
    (["paper", "--duration", "-1"], "--duration '-1' must be > 0"),
    (["paper", "--case", "3"], "invalid choice"),
    (["paper", "--model", "mujoco"], "invalid choice"),
    (["paper", "--ajac-gains", "k"], "expected name=value pairs"),
    (["paper", "--ajac-gains", "k=1e"], "is not a number"),
])
def test_paper_refuses_bad_flags(argv, fragment, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    assert exit_info.value.code == 2
    assert fragment in capsys.readouterr().err


def test_abttc_settles_by_about_5_s_while_ajac_is_still_far_off():
    """Section 4.1: ABTTC's error reaches zero by about 4-5 s; AJAC needs almost 30 s."""
    setup = paper_setup(case=1, model_path="analytic")
    metrics = {}
    for name in ("abttc", "ajac"):
        controller, result = run_controller(setup, name, duration=7.0)
        metrics[name] = compute_metrics(result, controller)
    assert metrics["abttc"]["settle_time_1cm"] < 4.0
    assert metrics["abttc"]["settle_time_1mm"] < 6.0
    assert metrics["ajac"]["settle_time_1mm"] is None  # still above 1 mm at 7 s
    assert metrics["ajac"]["final_error"] > 10 * metrics["abttc"]["final_error"]
    assert metrics["abttc"]["lyapunov_max_increase"] == 0.0
    assert metrics["abttc"]["ise"] <= metrics["abttc"]["theorem1_bound"]
    table = comparison_table(metrics, "case 1")
    assert "Theorem 1 bound" in table


def test_figures_of_a_single_3d_run_without_truth(tmp_path):
    """write_figures also serves `run` on any arm: one run, a 3-D task, no Lyapunov log."""
    from adaptive_tracking.viz.figures import write_figures
    from adaptive_tracking.simulation import SimulationResult

    t = np.linspace(0.0, 2.0, 201)
    x_d = np.column_stack([0.4 + 0.1 * np.cos(t), np.zeros_like(t), 0.5 + 0.1 * np.sin(t)])
    result = SimulationResult(
        t=t, q=np.zeros((201, 7)), dq=np.zeros((201, 7)), x=x_d + 1e-3, dx=np.zeros((201, 3)),
        x_d=x_d, dx_d=np.zeros((201, 3)), tau=np.ones((201, 7)),
        theta_k_hat=np.ones((201, 9)), theta_d_hat=np.ones((201, 43)), lyapunov=None,
        duration=2.0)
    written = write_figures(tmp_path, {"abttc": result}, task_axes="xyz", title="panda")
    names = {path.name for path in written}
    assert {"path.png", "tracking_error.png", "torque.png", "kinematic_estimates.png",
            "dynamic_estimates.png"} <= names
    assert "lyapunov.png" not in names


def test_gain_overrides_reach_the_controller_and_are_recorded(tmp_path):
    out = tmp_path / "k100"
    code = cli.main(["paper", "--case", "1", "--controller", "ajac", "--duration", "0.2",
                     "--no-replay", "--ajac-gains", "k=100,k_p=50", "--out", str(out)])
    assert code == 0
    gains = json.loads((out / "metrics.json").read_text())["ajac"]["meta"]["gains"]
    assert gains["k"] == 100.0 and gains["k_p"] == 50.0 and gains["k_v"] == 2.0


@pytest.mark.parametrize("argv, fragment", [
    (["--ajac-gains", "eta=400"], "--ajac-gains: unknown gain(s) eta; the gains are alpha"),
    (["--abttc-gains", "eta=-1"], "gain eta=-1.0 must be positive"),
])
def test_bad_gain_overrides_are_refused_before_simulating(argv, fragment, tmp_path, capsys):
    code = cli.main(["paper", "--case", "1", "--duration", "0.2", "--no-replay",
                     "--out", str(tmp_path / "bad"), *argv])
    assert code == 2
    assert fragment in capsys.readouterr().err
    assert not (tmp_path / "bad" / "metrics.json").exists()
