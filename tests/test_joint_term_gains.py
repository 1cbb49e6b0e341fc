"""Default adaptation gains of the model's joint terms (controllers.default_gains,
`joint_term_adaptation_gains`): a base parameter that is one armature or viscous term alone adapts
at its own per-joint rate, Gamma = joint_term_rate eta_i / column^2; regrouped rows and the
Coulomb rows keep the sigma rule c sigma^2."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def panda():
    from adaptive_tracking.io.choices import CONTROL_COULOMB_WIDTH
    from adaptive_tracking.model import robots
    from adaptive_tracking.model.dynamics import JointTerms
    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel
    from adaptive_tracking.scenario import nominal_estimates

    loaded = robots.load("panda")
    model = PinocchioControlModel(loaded, unknown_tool_offset=True, samples=120,
                                  joint_terms=JointTerms(coulomb_width=CONTROL_COULOMB_WIDTH))
    theta_k0, theta_d0 = nominal_estimates(model, loaded, 0.3, 0)
    return model, theta_k0, theta_d0


def _gains(panda, **rule):
    from adaptive_tracking.controllers.default_gains import abttc_default_gains, with_rule

    model, theta_k0, theta_d0 = panda
    gains, _, _ = abttc_default_gains(model, model.coordinates.neutral(), theta_k0, theta_d0,
                                      1e-3, with_rule(**rule))
    return np.asarray(gains.eta), np.asarray(gains.gamma_d)


def test_single_joint_term_rows_adapt_at_their_own_rate(panda):
    from adaptive_tracking.controllers.default_gains import DEFAULT_RULE, joint_term_base_rows

    model = panda[0]
    names = model.dynamic_parameter_names
    eta, gamma = _gains(panda)
    _, sigma_rule = _gains(panda, joint_term_rate=None)
    rows = joint_term_base_rows(model)
    kinds = {kind for _, kind, _, _ in rows}
    assert kinds == {"armature", "viscous", "coulomb"}
    column = {"viscous": DEFAULT_RULE.typical_joint_speed,
              "armature": DEFAULT_RULE.typical_joint_acceleration}
    single = set()
    for j, kind, dof, coefficient in rows:
        single.add(j)
        assert names[j].endswith("." + kind)
        if kind == "coulomb":  # keeps the sigma rule by default
            assert gamma[j] == pytest.approx(sigma_rule[j])
        else:
            assert gamma[j] == pytest.approx(
                DEFAULT_RULE.joint_term_rate * eta[dof] / (coefficient * column[kind]) ** 2)
    # the panda's first joints' armatures regroup with link inertias: not single terms
    E = np.asarray(model.dynamic.E)
    first = model.dynamic.n_full - len(model.dynamic.joint_term_columns)
    regrouped = [j for j in range(E.shape[0]) if np.any(np.abs(E[j, first:]) > 1e-12)
                 and np.count_nonzero(np.abs(E[j]) > 1e-12) > 1]
    assert regrouped and not set(regrouped) & single
    others = [j for j in range(len(names)) if j not in single]
    assert np.allclose(gamma[others], sigma_rule[others])


def test_coulomb_rate_when_set(panda):
    from adaptive_tracking.controllers.default_gains import joint_term_base_rows

    eta, gamma = _gains(panda, coulomb_rate=2.0)
    for j, kind, dof, coefficient in joint_term_base_rows(panda[0]):
        if kind == "coulomb":
            assert gamma[j] == pytest.approx(2.0 * eta[dof] / coefficient**2)


def test_without_joint_terms_the_sigma_rule_is_untouched():
    """A model without joint terms keeps c sigma^2 whatever the joint-term rates, even when a
    model armature gives it armature columns (the paper's rigid model is untouched)."""
    import dataclasses

    from adaptive_tracking.controllers.default_gains import (
        abttc_default_gains,
        joint_term_base_rows,
        with_rule,
    )
    from adaptive_tracking.model import robots
    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel
    from adaptive_tracking.scenario import nominal_estimates

    loaded = robots.load("ur5")
    with_armature = loaded.model.copy()  # a copy: robots.load may share its model
    with_armature.armature = np.full(with_armature.nv, 0.01)
    loaded = dataclasses.replace(loaded, model=with_armature)
    model = PinocchioControlModel(loaded, unknown_tool_offset=True, samples=120)
    assert any(kind == "armature" for _, kind, _, _ in joint_term_base_rows(model))
    theta_k0, theta_d0 = nominal_estimates(model, loaded, 0.3, 0)
    q = model.coordinates.neutral()
    gains = [np.asarray(abttc_default_gains(model, q, theta_k0, theta_d0, 1e-3,
                                            with_rule(**rule))[0].gamma_d)
             for rule in ({}, {"joint_term_rate": None}, {"coulomb_rate": 3.0})]
    assert np.array_equal(gains[0], gains[1]) and np.array_equal(gains[0], gains[2])
