"""Which dynamic update law a scenario's controller runs, and the default physically consistent
law (controllers.physical.PhysicalAdaptation) for a robot, from what the controller knows.

    plain     the paper's eq. 30 (AJAC's theta_d law) on base parameters
    box       the same, projected onto the box of controllers.projection (issue 10's default)
    physical  the natural (log-det Bregman) law on the full link parameters: every link physical
              at every tick, joint terms >= 0

The kinematic law keeps its box whenever the projection is on (the tool-length estimate is not
a physical-consistency question).

Default physical law (`default_physical_law`), by the same intent as default_gains' Gamma_d
(a torque error adapted away at about `dynamic_rate` 1/s on the fastest joint):

- links: gamma_i = c s_i^2 with s_i the prior RELATIVE uncertainty of link i
  (`prior_inertial_error`, plus `prior_payload_mass` / (m_i + `prior_payload_mass`) on the link
  holding the task frame):
  the natural law moves J by gamma J G J, so gamma is a relative (per unit of J) gain. c is
  chosen as in default_gains.dynamic_adaptation_gains, with the law's effective base-parameter
  gain at the start, Gamma_eff = E diag(gamma_i P_i) E^T (P_i the linear map g -> -pi' of link
  i at J0_i): c = dynamic_rate min_i eta_i / (Y_g Gamma_eff Y_g^T + Y_a Gamma_eff Y_a^T)_ii.
- joint terms (item 3 of issue 17): each term of joint i adapts its torque at about
  `joint_term_rate` 1/s, gamma = joint_term_rate eta_i / column^2 with the column's typical size
  (Coulomb: 1; viscous: `typical_joint_speed` rad/s; armature: `typical_joint_acceleration`
  rad/s^2). Today's Gamma = c sigma^2 gave armature 0.055 and viscous 5.6 against 199 for
  Coulomb on the panda: the first two never moved. The prior is the URDF's value (Coulomb 0 on
  most URDFs), the physical lower bound 0 is kept exactly, so a frictionless robot's Coulomb
  estimate stays at 0 unless the data push it up.
- leakage toward the prior (the initial estimate, i.e. the URDF's values off by the user's
  stated error): `leakage` 1/s on the links, so directions the path does not excite return to
  the prior instead of wandering; none on the joint terms (their prior, 0, is the bound).
- links whose nominal pseudo-inertia is singular (a URDF lamina or rod, I_zz = I_xx + I_yy)
  are thickened: `thickening` of their trace added to Sigma, so that they can start on the
  open physical set.

Units: SI (1/s, rad/s, rad/s^2, kg).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adaptive_tracking.exceptions import ParameterError

ADAPTATION_LAWS = ("physical", "box", "plain")


@dataclass(frozen=True)
class PhysicalLawRule:
    """Constants of the default physical law (module docstring); SI units."""

    # 1/s. The same intent as default_gains.GainRule.dynamic_rate, but the natural law's
    # effective gain is computed from the links only (the joint terms have their own rate), so
    # the same number adapts more slowly. Measured (benchmarks/long_run.py, MuJoCo panda 20 s,
    # RMS 10-20 s; box law 0.310 mm): 50 -> 0.44 mm, 150 -> 0.30, 200 -> 0.28, 300 -> 0.21
    # (joint_term_rate 50); but at 300 the ur5 diverges (Pinocchio plant, 5 s): the natural
    # law's gain grows with J, so a link whose estimate gets heavier adapts faster. 200 keeps
    # the ur5 at 0.24 mm (box 0.28).
    dynamic_rate: float = 200.0
    prior_inertial_error: float = 0.3
    prior_payload_mass: float = 1.0  # kg
    # 1/s; at 50 (with armature's typical acceleration 1 rad/s^2) the ur5's armature estimates
    # ran away to 65 kg m^2 within 3 s; 20 with 2 rad/s^2 is stable on the four arms tried
    joint_term_rate: float = 20.0
    typical_joint_speed: float = 0.5  # rad/s
    typical_joint_acceleration: float = 2.0  # rad/s^2
    leakage: float = 0.02  # 1/s
    # 1/s, toward the joint terms' prior (the URDF's values); 0: none (the bound 0 only)
    joint_term_leakage: float = 0.0
    thickening: float = 1e-3  # of trace(Sigma)


def adaptation_of(config) -> str:
    """The law a ScenarioConfig asks for: its `adaptation` field, or (None) "box" with the
    projection on and "plain" without."""
    law = getattr(config, "adaptation", None)
    if law is None:
        return "box" if getattr(config, "projection", False) else "plain"
    if law not in ADAPTATION_LAWS:
        raise ParameterError(f"adaptation {law!r}: use one of {', '.join(ADAPTATION_LAWS)}")
    return law


def thickened(pi_full: np.ndarray, links: int, fraction: float) -> np.ndarray:
    """pi with every link whose pseudo-inertia is not positive definite (but has mass) given
    `fraction` of trace(Sigma) more on Sigma's diagonal (module docstring)."""
    from adaptive_tracking.controllers.physical import (
        is_positive_definite,
        link_parameters,
        pseudo_inertia,
    )

    out = np.array(pi_full, dtype=float)
    rows = out[: 10 * links].reshape(links, 10)
    for i in range(links):
        J = pseudo_inertia(rows[i])
        if rows[i, 0] > 0 and not is_positive_definite(J):
            J[:3, :3] += np.eye(3) * fraction * max(np.trace(J[:3, :3]), 1e-9)
            if is_positive_definite(J):
                rows[i] = link_parameters(J)
    return out


def _effective_gain(law) -> np.ndarray:
    """Gamma_eff (n_full, n_full) of the law at pi0, pi' = -Gamma_eff g for a full gradient g
    (no leakage): link i's block maps g_i to gamma_i params(J0_i G(g_i) J0_i)."""
    from adaptive_tracking.controllers.physical import (
        gradient_matrix,
        link_parameters,
        pseudo_inertia,
    )

    n = law.n_full
    gain = np.zeros((n, n))
    split = 10 * law.links
    units = np.eye(10)
    for i in range(law.links):
        J = pseudo_inertia(law.pi0[10 * i: 10 * i + 10])
        block = link_parameters(J @ gradient_matrix(units) @ J)  # row j: the image of e_j
        gain[10 * i: 10 * i + 10, 10 * i: 10 * i + 10] = law.gamma_links[i] * block.T
    gain[split:, split:] = np.diag(law.gamma_terms)
    return gain


def default_physical_law(control_model, pi0, eta, q_rest, step: float = 0.0,
                         rule: PhysicalLawRule = PhysicalLawRule()):
    """The PhysicalAdaptation of a PinocchioControlModel (module docstring): pi0 the initial
    full estimate (thickened where needed), eta the joint damping (ABTTC's eta or AJAC's K),
    q_rest the rest posture, step the sampled controller's period (0: continuous)."""
    from adaptive_tracking.controllers.physical import PhysicalAdaptation

    dynamic = control_model.dynamic
    loaded = control_model.loaded
    model = loaded.model
    links = model.njoints - 1
    pi0 = thickened(pi0, links, rule.thickening)
    eta = np.asarray(eta, dtype=float)
    relative = np.full(links, rule.prior_inertial_error)
    holder = int(model.frames[loaded.frame_id].parentJoint) - 1
    if rule.prior_payload_mass > 0 and pi0[10 * holder] > 0:
        # relative to the link WITH the payload: the natural law's gain grows with J, so a
        # light wrist that picks up 1 kg must not start with a gain for 1 / m_i times its mass
        relative[holder] += rule.prior_payload_mass / (pi0[10 * holder] + rule.prior_payload_mass)
    column = {"coulomb": 1.0, "viscous": rule.typical_joint_speed,
              "armature": rule.typical_joint_acceleration}
    gamma_terms = np.array([rule.joint_term_rate * eta[dof] / column[kind] ** 2
                            for kind, dof in dynamic.joint_term_columns])
    unit = PhysicalAdaptation(dynamic.E, links, pi0, gamma_links=relative**2,
                              gamma_terms=gamma_terms if gamma_terms.size else (),
                              names=dynamic.full_parameter_names)
    # c from the links' effective base gain (the joint terms have their own rate)
    effective = _effective_gain(unit)
    split = 10 * links
    effective[split:, :] = 0.0
    effective[:, split:] = 0.0
    base_gain = dynamic.E @ effective @ dynamic.E.T
    n = int(control_model.n)
    zero = np.zeros(n)
    Y_g = control_model.dynamic_regressor(q_rest, zero, zero, zero)
    Y_a = control_model.dynamic_regressor(q_rest, zero, zero, np.ones(n)) - Y_g
    stiffness = np.einsum("ij,jk,ik->i", Y_g, base_gain, Y_g) + np.einsum(
        "ij,jk,ik->i", Y_a, base_gain, Y_a)
    c = rule.dynamic_rate * float(np.min(eta / np.maximum(stiffness, 1e-12)))
    return PhysicalAdaptation(dynamic.E, links, pi0, gamma_links=c * relative**2,
                              gamma_terms=gamma_terms if gamma_terms.size else (),
                              leakage=rule.leakage, leakage_terms=rule.joint_term_leakage,
                              step=step,
                              names=dynamic.full_parameter_names)


__all__ = ["ADAPTATION_LAWS", "PhysicalLawRule", "adaptation_of", "default_physical_law",
           "thickened"]
