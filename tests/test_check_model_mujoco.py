"""`check-model` with the model's joint terms (extended counts, exact residual against crba with
armature + Coriolis + gravity + viscous + tanh Coulomb) and `--plant mujoco` (MuJoCo's mass
matrix and bias against Pinocchio's on the same truth)."""

from __future__ import annotations

import json

import pytest

from adaptive_tracking import cli


def _report(capfd, *argv):
    code = cli.main(["check-model", *argv, "--json", "--states", "8"])
    out, err = capfd.readouterr()
    assert code == 0, err
    return json.loads(out)


@pytest.mark.parametrize("name, rigid, extended", [("panda", 43, 62), ("space_robot_2link", 7, 15)])
def test_extended_counts_and_the_joint_terms_residual(capfd, name, rigid, extended):
    report = _report(capfd, name)
    assert report["dynamic_base_parameters"] == rigid
    assert report["dynamic_base_parameters_with_joint_terms"] == extended
    assert report["joint_terms_residual"] < 1e-9 * max(1.0, report["residual_scales"]["joint_terms"])
    assert report["joint_terms"]["coulomb_width_rad_s"] > 0
    assert "mujoco_bias_residual" not in report


def test_mujoco_plant_residuals(capfd):
    pytest.importorskip("mujoco")
    report = _report(capfd, "panda", "--plant", "mujoco")
    assert report["mujoco_mass_matrix_residual"] < 1e-12
    assert report["mujoco_bias_residual"] < 1e-12
    assert report["passed"] is True
    cli.main(["check-model", "panda", "--plant", "mujoco", "--states", "4"])
    out, _ = capfd.readouterr()
    assert "MuJoCo M vs crba" in out and "dynamic + armature, friction" in out
