"""Default ABTTC and AJAC gains for any arm, by one documented rule scaled by the robot itself.

The paper tunes one planar robot by hand (Table 2). A scalar gain set cannot serve a 7-DOF arm
whose shoulder sees ~3 kg m^2 and whose wrist sees ~0.007 kg m^2: eta = 30 makes the panda's
wrist mode eta / M_77 ~ 4500 1/s, beyond RK4's stability limit at dt = 1 ms, while the shoulder
would be sluggish. Both controllers' proofs hold with positive diagonal gains (the smallest
entry takes the scalar's place in eq. 47), so every gain is scaled per joint or per parameter
from what the controller KNOWS: its model structure and its initial estimates (never the truth).

ABTTC rule (`abttc_default_gains`):
- alpha (1/s, every task axis) = `task_rate`: the task-space convergence rate of z1.
- eta_i (N m s/rad) = `joint_bandwidth` / (M_hat^-1)_ii(q_rest): every joint's velocity error
  z2 decays at about `joint_bandwidth` 1/s, whatever its inertia. 1 / (M^-1)_ii is the inertia
  joint i feels with the other joints free (its effective inertia); scaling by it rather than by
  M_ii keeps the fastest mode of M^-1 eta within ~2x of the bandwidth on every arm tried
  (scaling by M_ii gave 21x on the xarm7, whose last joint (1.6e-4 kg m^2) couples strongly
  to its wrist). M_hat is the mass matrix of the initial estimate theta_d_hat(0) (from the
  regressor: M_hat e_i = Y_d(q, 0, 0, e_i) theta - Y_d(q, 0, 0, 0) theta). The bandwidth is then
  capped so that the fastest mode of M_hat^-1 (eta + beta J_hat^T J_hat) times dt stays below
  `step_margin` (RK4 and zero-order hold both need lambda dt well below 2).
- beta (1/s) = `beta` (the paper's 15): weight of the true sliding vector.
- Gamma_k, Gamma_d (per parameter) = c * sigma_j^2, where sigma_j is the prior uncertainty of
  parameter j (a Kalman-like normalization: the adaptation moves every parameter in proportion
  to how unsure we are of it, and the Lyapunov weight Gamma^-1 measures errors in units of their
  prior spread; a plain scalar Gamma_k = 50 on the panda moved well-known link lengths as much
  as the unknown tool, joint 7's placement from 0.09 to 0.5 m within 0.2 s, and the run
  diverged at 0.46 s at dt = 1 ms). sigma, kinematic: `prior_length_error` * |theta_k0_j|
  for placements, plus `prior_tool_length` for the task frame's offset (an unknown tool).
  sigma, dynamic: `prior_inertial_error` * |theta_d0_j| plus the RMS change of that base
  parameter caused by a prior payload (`prior_payload_mass` kg held `prior_tool_length` m from
  the task frame along +-x, +-y, +-z). The scalar c sets a decay RATE, so one constant serves
  every arm. With the model's joint terms (dynamics.JointTerms) sigma adds, through |E|, the
  priors `prior_armature`, `prior_viscous`, `prior_coulomb` of each joint's terms
  (a base parameter that is one armature or viscous term alone instead adapts at its own
  per-joint rate, Gamma = `joint_term_rate` eta_i / column^2 with the column's typical size,
  `joint_term_adaptation_gains`: with c sigma^2 those gains were too small to move; Coulomb
  keeps c sigma^2 unless `coulomb_rate` is set, docs/guide/learning.md). Then
  dynamic, c = `dynamic_rate` * min_i eta_i / tau_unc_i^2 (tau_unc: the torque the
  prior uncertainty can make at q_rest, gravity plus 1 rad/s^2 of acceleration), i.e. a torque
  error is adapted away at ~`dynamic_rate` 1/s on the fastest joint; kinematic,
  c = `kinematic_rate` / ((speed/R)^2 |sigma_k|^2 (1/alpha + 2 beta)) (R the reach, speed
  `typical_speed`), i.e. the velocity error Y_k th_k~ decays at ~`kinematic_rate` 1/s.
  `kinematic_rate` = 2 rather than faster: at 8 the panda converged a little sooner, but under
  the paper's disturbance the xarm7's kinematic estimates drifted (pure gradient adaptation
  has no drift protection) until the torques saturated; at 2 every arm stays bounded.
- mu(0) = nu(0) = 0: the paper's leakage decays as exp(-t / Gamma); with per-parameter Gammas as
  small as 1e-5 that is a mode of 1e5 1/s, stiff for any fixed-step integrator, and the smooth
  blend onto the trajectory already keeps the start-up transient small.
- Redundant arms (n > m): a null-space posture term k0 (q_rest - q) with k0 = `null_space_gain`
  1/s keeps the self-motion from drifting (it leaves J_hat phi unchanged, so the proof holds),
  plus a joint-limit term (`joint_limit_gain`, `joint_limit_zone`: base.JointLimitTerm) that
  pushes a joint entering the outer fifth of its range back toward the middle.

AJAC rule (`ajac_default_gains`), the same care for the baseline: its joint damping K_i =
`joint_bandwidth` / (M_hat^-1)_ii (the role of eta, same cap), alpha = `task_rate`, task
gains K_v, K_p chosen for the same task bandwidth as ABTTC's (K_p / K_v = alpha), and the same
prior-scaled adaptation gains and the same null-space posture term, so the two controllers
differ by their laws, not by their tuning effort.

Projection bounds (`BoundRule`, `default_bounds`): the default boxes of the drift protection
(controllers.projection), from the same nominal knowledge and the same prior statements
(payload, tool, parameter error) as the gains.

This module is long because both default rules live here, gains and projection bounds: they
are derived from the same priors about what the controller does not know, and must stay
consistent with each other.

Units: SI (1/s, N m s/rad, m, kg).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from adaptive_tracking.exceptions import GainError


@dataclass(frozen=True)
class GainRule:
    """Constants of the default-gain rule (see the module docstring); SI units."""

    task_rate: float = 10.0  # alpha, 1/s
    beta: float = 15.0  # 1/s (the paper's Table 2)
    joint_bandwidth: float = 100.0  # eta_i / M_hat_ii, 1/s
    step_margin: float = 0.25  # largest lambda * dt allowed for the joint loop
    kinematic_rate: float = 2.0  # 1/s: decay rate of the velocity error Y_k theta_k~
    dynamic_rate: float = 50.0  # 1/s: decay rate of the torque error Y_d theta_d~ (per eta)
    typical_speed: float = 0.1  # m/s, task speed the kinematic rate is normalized at
    prior_length_error: float = 0.1  # fraction
    prior_inertial_error: float = 0.3  # fraction
    prior_tool_length: float = 0.1  # m
    prior_payload_mass: float = 1.0  # kg
    null_space_gain: float = 1.0  # k0, 1/s
    # the null-space posture's joint-limit term (controllers.base.JointLimitTerm): its push at
    # a limit is gain * half range (rad/s), acting in the outer `zone` of each joint's range
    joint_limit_gain: float = 1.0  # 1/s; 0: no joint-limit term
    joint_limit_zone: float = 0.2  # fraction of the half range
    # Prior uncertainty of the per-joint model terms (dynamics.JointTerms), when the model has
    # them; they have no nominal value (URDFs rarely state friction), so sigma is the spread
    # across geared arms (a Panda's joints have ~1 N m of dry friction, others up to ~3). Gamma
    # scales with sigma^2: with sigma_c = 1 N m the friction estimate lagged so much that, in
    # the start-up of a 2 N m run, the kinematic law absorbed the torque error and the tool
    # offset estimate swung 0.3 m (error 114 -> 320 mm); with 3 N m it never rose above its start.
    prior_coulomb: float = 3.0  # N m
    prior_viscous: float = 0.5  # N m s/rad
    prior_armature: float = 0.05  # kg m^2
    # The joint terms' own adaptation rates (`joint_term_adaptation_gains`): a joint term of
    # joint i adapts its torque at about this rate (1/s), Gamma = rate eta_i / column^2; None:
    # the sigma rule above (c sigma^2) for that kind. Armature and viscous: with c sigma^2 the
    # panda's gains were 0.055 and 5.6 (Coulomb 199) and those estimates never left ~0; at 5 they
    # adapt (MuJoCo panda, 20 s: viscous 0.05-0.26, armature up to 0.12, truth 0.5 and 0.1) at
    # no cost to tracking (0.124 against 0.123 mm); at 20 armature overshot to 0.35. Coulomb:
    # None, the sigma rule, whose fast wrist rate the friction case needs (a per-joint rate
    # r eta_i cost 0.38-0.69 mm against 0.31 at r = 20-1).
    coulomb_rate: float | None = None
    joint_term_rate: float | None = 5.0  # armature and viscous
    typical_joint_speed: float = 0.5  # rad/s: the viscous column's typical size
    typical_joint_acceleration: float = 2.0  # rad/s^2: the armature column's
    # AJAC: task stiffness/damping for the same task rate as ABTTC
    ajac_k_v: float = 2.0  # 1/s
    ajac_adaptation_scale: float = 1.0


DEFAULT_RULE = GainRule()


def estimated_mass_matrix(control_model, q: np.ndarray, theta_d: np.ndarray) -> np.ndarray:
    """M_hat(q) from the dynamic regressor and an estimate theta_d (kg m^2), symmetrized."""
    n = int(control_model.n)
    zero = np.zeros(n)
    gravity = control_model.dynamic_regressor(q, zero, zero, zero) @ theta_d
    columns = []
    for i in range(n):
        unit = np.zeros(n)
        unit[i] = 1.0
        columns.append(control_model.dynamic_regressor(q, zero, zero, unit) @ theta_d - gravity)
    M = np.column_stack(columns)
    return 0.5 * (M + M.T)


def _positive_floor(values: np.ndarray) -> np.ndarray:
    """Keep every entry strictly positive (gains must be): floor at 1e-6 of the largest."""
    values = np.abs(np.asarray(values, dtype=float))
    top = float(values.max()) if values.size else 1.0
    return np.maximum(values, 1e-6 * max(top, 1e-12))


def arm_reach(control_model) -> float:
    """Sum of the nominal joint-placement and frame-offset lengths on the task frame's support (m)."""
    loaded = control_model.loaded
    model = loaded.model
    parent = model.frames[loaded.frame_id].parentJoint
    joints = [int(j) for j in model.supports[parent]][2:]
    lengths = [np.linalg.norm(model.jointPlacements[j].translation) for j in joints]
    lengths.append(np.linalg.norm(model.frames[loaded.frame_id].placement.translation))
    return max(float(sum(lengths)), 1e-3)


def kinematic_prior_sigma(control_model, theta_k0: np.ndarray, rule: GainRule) -> np.ndarray:
    """Prior uncertainty (m) of each kinematic base parameter."""
    names = list(getattr(control_model, "kinematic_parameter_names", []))
    sigma = rule.prior_length_error * np.abs(np.asarray(theta_k0, dtype=float))
    for j, name in enumerate(names):
        if ".offset_" in name:
            sigma[j] += rule.prior_tool_length
    return _positive_floor(sigma + 1e-3)


def payload_parameter_change(control_model, mass: float, distance: float) -> np.ndarray:
    """RMS change of each dynamic base parameter from a `mass` kg sphere held `distance` m from
    the task frame along +-x, +-y, +-z of that frame (the prior payload), shape (n_dynamic,)."""
    import pinocchio as pin

    from adaptive_tracking.model.payload import payload_inertia

    loaded = control_model.loaded
    model = loaded.model
    frame = model.frames[loaded.frame_id]
    parent = int(frame.parentJoint)
    E = np.asarray(control_model.dynamic.E)
    changes = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            offset = np.zeros(3)
            offset[axis] = sign * distance
            placement = frame.placement * pin.SE3(np.eye(3), offset)
            full = np.zeros(E.shape[1])
            block = payload_inertia(mass).se3Action(placement).toDynamicParameters()
            full[10 * (parent - 1): 10 * parent] = block
            changes.append(E @ full)
    return np.sqrt(np.mean(np.square(changes), axis=0))


def joint_term_prior_sigma(control_model, rule: GainRule) -> np.ndarray:
    """Prior uncertainty of each dynamic base parameter due to the per-joint armature, viscous
    and Coulomb terms of the model (zeros without them): |E| times the full-parameter sigmas
    (`prior_armature`, `prior_viscous`, `prior_coulomb` per joint)."""
    dynamic = getattr(control_model, "dynamic", None)
    extra = getattr(dynamic, "joint_term_columns", None)
    if extra is None:
        return np.zeros(int(control_model.n_dynamic))
    per_kind = {"armature": rule.prior_armature, "viscous": rule.prior_viscous,
                "coulomb": rule.prior_coulomb}
    sigma_full = np.zeros(dynamic.n_full)
    sigma_full[dynamic.n_full - len(extra):] = [per_kind[kind] for kind, _ in extra]
    return np.abs(np.asarray(dynamic.E)) @ sigma_full


def dynamic_prior_sigma(control_model, theta_d0: np.ndarray, rule: GainRule) -> np.ndarray:
    """Prior uncertainty of each dynamic base parameter (its own units)."""
    sigma = rule.prior_inertial_error * np.abs(np.asarray(theta_d0, dtype=float))
    if rule.prior_payload_mass > 0:
        sigma = sigma + payload_parameter_change(
            control_model, rule.prior_payload_mass, rule.prior_tool_length
        )
    if getattr(getattr(control_model, "joint_terms", None), "any", False):
        sigma = sigma + joint_term_prior_sigma(control_model, rule)
    return _positive_floor(sigma)


@dataclass(frozen=True)
class BoundRule:
    """Constants of the default projection bounds (`default_bounds`); SI units.

    Kinematic: a placement translation within `length_fraction` * max(|nominal|, `length_floor`)
    of its nominal value, the task frame's offset (the unknown tool) within +- `tool_reach` of
    nominal per axis, both on the full translations and mapped to the base parameters by
    interval arithmetic (a base parameter may regroup a placement with the tool offset). Dynamic: a box on the FULL per-link parameters around the nominal URDF,
    mapped to base parameters by interval arithmetic (projection.interval_image): mass within
    `mass_fraction` of nominal, first moments within `moment_fraction` |m c|, rotational
    inertia entries within `inertia_fraction` max_i |I_ii| (about the joint origin), plus, on
    the link that holds the task frame, a payload allowance of `payload_mass` kg anywhere within
    `payload_distance` m of the task frame; armature in [-0.1, 1] `armature_max`, viscous and
    Coulomb friction in [-0.1, 1] times `friction_fraction` of the joint's effort limit (per
    1 rad/s for viscous), or `friction_fallback` N m without a finite limit. The small negative
    lower ends put a frictionless truth (0) inside the inner box, where the projection's
    Lyapunov argument holds. `layer_fraction`: the boundary layer, a fraction of each half-width.

    These contain every scenario's truth and initial estimate with margin: 30 % inertial error
    scales mass, lever and rotational inertia by up to 1.3 each (first moments by up to 1.69,
    inertias about the joint by up to 2.2 of nominal), lengths are off by 10 %, tools are
    0.1-0.15 m and payloads 1 kg; the inner boxes (90 % of each half-width) hold 0.45 (mass),
    0.9 (moments), 1.35 (inertias), 0.27 (lengths) relative error and 0.27 m of tool."""

    length_fraction: float = 0.3
    length_floor: float = 0.05  # m
    tool_reach: float = 0.3  # m
    mass_fraction: float = 0.5
    moment_fraction: float = 1.0
    inertia_fraction: float = 1.5
    payload_mass: float = 2.0  # kg
    payload_distance: float = 0.3  # m
    armature_max: float = 1.0  # kg m^2
    friction_fraction: float = 0.25  # of the effort limit
    friction_fallback: float = 10.0  # N m (N m s/rad)
    layer_fraction: float = 0.1


DEFAULT_BOUND_RULE = BoundRule()


def default_bounds(control_model, rule: BoundRule = DEFAULT_BOUND_RULE):
    """(kinematic BoxBounds, dynamic BoxBounds) of a PinocchioControlModel by `BoundRule`, built
    from the nominal model only (never the truth)."""
    from adaptive_tracking.controllers.projection import BoxBounds, interval_image

    loaded = control_model.loaded
    model = loaded.model
    # kinematic: a box on the full translations, mapped to the base ones (a base parameter may
    # regroup a placement with the tool offset along a roll axis, as on the z1's joint 6)
    kinematics = control_model.kinematic
    full_k = np.asarray(kinematics.full_parameters(), dtype=float)
    radius_full = rule.length_fraction * np.maximum(np.abs(full_k), rule.length_floor)
    for j, name in enumerate(kinematics.full_parameter_names):
        if ".offset_" in name:
            radius_full[j] = rule.tool_reach
    lower_k, upper_k = interval_image(kinematics.E, full_k - radius_full, full_k + radius_full)
    kinematic = BoxBounds(lower_k, upper_k, rule.layer_fraction * (upper_k - lower_k) / 2,
                          names=control_model.kinematic_parameter_names)
    # dynamic: a box on the full parameters
    dynamic = control_model.dynamic
    full = np.asarray(dynamic.full_parameters(), dtype=float)
    radius = np.zeros(full.size)
    lower_extra = np.zeros(full.size, dtype=bool)
    holder = int(model.frames[loaded.frame_id].parentJoint)
    reach = np.linalg.norm(model.frames[loaded.frame_id].placement.translation) + rule.payload_distance
    for k in range(1, model.njoints):
        block = slice(10 * (k - 1), 10 * k)
        p = full[block]
        mass, moment, inertia = p[0], p[1:4], p[4:10]
        r = np.empty(10)
        r[0] = rule.mass_fraction * abs(mass)
        r[1:4] = rule.moment_fraction * np.linalg.norm(moment)
        r[4:10] = rule.inertia_fraction * max(abs(inertia[0]), abs(inertia[2]), abs(inertia[5]))
        if k == holder and rule.payload_mass > 0:
            r[0] += rule.payload_mass
            r[1:4] += rule.payload_mass * reach
            r[4:10] += rule.payload_mass * reach**2
        radius[block] = r
    effort = np.asarray(model.effortLimit, dtype=float)
    friction_top = np.where(np.isfinite(effort) & (effort > 0), rule.friction_fraction * effort,
                            rule.friction_fallback)
    inertia_columns = 10 * (model.njoints - 1)
    lower_full = full - radius
    upper_full = full + radius
    for j in range(inertia_columns, full.size):
        kind, dof = dynamic.joint_term_columns[j - inertia_columns]
        top = rule.armature_max if kind == "armature" else friction_top[dof]
        lower_full[j], upper_full[j] = -0.1 * top, top
        lower_extra[j] = True
    lower, upper = interval_image(dynamic.E, lower_full, upper_full)
    dynamic_box = BoxBounds(lower, upper, rule.layer_fraction * (upper - lower) / 2,
                            names=control_model.dynamic_parameter_names)
    return kinematic, dynamic_box


def torque_uncertainty(control_model, q: np.ndarray, sigma_d: np.ndarray) -> np.ndarray:
    """Per joint, the torque (N m) the prior parameter uncertainty can produce at rest posture q:
    sqrt(sum_j sigma_j^2 (Y_g,ij^2 + Y_a,ij^2)) with Y_g the gravity regressor and Y_a the
    inertial one for a 1 rad/s^2 acceleration of every joint."""
    n = int(control_model.n)
    zero = np.zeros(n)
    Y_g = control_model.dynamic_regressor(q, zero, zero, zero)
    Y_a = control_model.dynamic_regressor(q, zero, zero, np.ones(n)) - Y_g
    return np.sqrt((Y_g**2 + Y_a**2) @ sigma_d**2)


def dynamic_adaptation_gains(
    control_model, q: np.ndarray, sigma_d: np.ndarray, eta: np.ndarray, rule: GainRule
) -> np.ndarray:
    """Gamma_d = c sigma_d^2 with c such that the adaptation cancels a torque error at about
    `dynamic_rate` 1/s on every joint: the torque error obeys d(Y_d th~)/dt ~ -K z2 with
    K = Y_d Gamma_d Y_d^T ~ c tau_unc^2, and z2 ~ error / eta, so the rate is c tau_unc_i^2 / eta_i;
    the smallest c over the joints keeps every joint at or below the rate."""
    tau_unc = torque_uncertainty(control_model, q, sigma_d)
    ratio = np.asarray(eta, dtype=float) / np.maximum(tau_unc, 1e-9) ** 2
    c = rule.dynamic_rate * float(np.min(ratio))
    gamma = _positive_floor(c * sigma_d**2)
    return joint_term_adaptation_gains(control_model, gamma, eta, rule)


def joint_term_base_rows(control_model) -> list[tuple[int, str, int, float]]:
    """The base parameters that are one joint term alone: (base row, kind, DoF, coefficient of
    E on that term); a joint term regrouped with link inertias (the panda's joint 1 and 2
    armatures) is not one of them."""
    dynamic = getattr(control_model, "dynamic", None)
    extra = getattr(dynamic, "joint_term_columns", None)
    if not extra:
        return []
    E = np.asarray(dynamic.E)
    first = dynamic.n_full - len(extra)
    rows = []
    for j in range(E.shape[0]):
        used = np.flatnonzero(np.abs(E[j]) > 1e-12)
        if used.size == 1 and used[0] >= first:
            kind, dof = extra[used[0] - first]
            rows.append((j, kind, int(dof), float(E[j, used[0]])))
    return rows


def joint_term_adaptation_gains(control_model, gamma_d: np.ndarray, eta: np.ndarray,
                                rule: GainRule) -> np.ndarray:
    """gamma_d with every base parameter that is one joint term alone given its own rate: the
    term's torque error on joint i, column * x~, decays at about the kind's rate when
    Gamma = rate eta_i / (E coefficient * column)^2, column the kind's typical size (Coulomb:
    tanh, 1; viscous: `typical_joint_speed`; armature: `typical_joint_acceleration`). Only with
    the model's joint terms on (as in `dynamic_prior_sigma`): the paper's rigid model is
    untouched."""
    gamma = np.array(gamma_d, dtype=float)
    if not getattr(getattr(control_model, "joint_terms", None), "any", False):
        return gamma  # no joint terms asked for (a model armature alone keeps the sigma rule)
    rates = {"coulomb": rule.coulomb_rate, "viscous": rule.joint_term_rate,
             "armature": rule.joint_term_rate}
    column = {"coulomb": 1.0, "viscous": rule.typical_joint_speed,
              "armature": rule.typical_joint_acceleration}
    eta = np.broadcast_to(np.asarray(eta, dtype=float), (int(control_model.n),))
    for j, kind, dof, coefficient in joint_term_base_rows(control_model):
        if rates[kind] is not None:
            gamma[j] = rates[kind] * eta[dof] / (coefficient * column[kind]) ** 2
    return gamma


def kinematic_adaptation_gains(
    sigma_k: np.ndarray, reach: float, alpha: float, beta: float, rule: GainRule
) -> np.ndarray:
    """Gamma_k = c sigma_k^2 with c such that the velocity error Y_k th_k~ decays at about
    `kinematic_rate` 1/s when the arm moves at `typical_speed`: eq. 17 with s ~ Y_k th_k~ and
    z1 ~ s / alpha gives the rate lambda(Y_k Gamma_k Y_k^T) (1/alpha + 2 beta), and
    |Y_k sigma| ~ (speed / reach) |sigma|."""
    omega = rule.typical_speed / reach
    scale = omega**2 * float(np.sum(sigma_k**2)) * (1.0 / alpha + 2.0 * beta)
    return _positive_floor(rule.kinematic_rate * sigma_k**2 / scale)


def _scalar_when_uniform(values: np.ndarray):
    """A per-row gain as one float when every row has the same value (what a task without a
    lowered row had before), else the tuple."""
    values = np.asarray(values, dtype=float)
    return float(values[0]) if np.all(values == values[0]) else tuple(values.tolist())


def _fastest_task_mode(M: np.ndarray, J: np.ndarray, damping_rows: np.ndarray) -> float:
    """The fastest mode (1/s) of M^-1 J^T diag(damping_rows) J: the joint loop's share of the
    task-velocity term beta J_hat^T s_hat (or AJAC's K_v term)."""
    return float(np.max(np.real(np.linalg.eigvals(
        np.linalg.solve(M, J.T @ (damping_rows[:, None] * J))))))


def task_jacobian_at_rest(control_model, q_rest: np.ndarray, theta_k0: np.ndarray) -> np.ndarray:
    """J_task at the rest posture with no orientation error (R_e = I, where E = I and a
    single axis's twist gradient is the axis): the position rows, then the tracked angular
    rows weighted by the orientation scale (controllers.task)."""
    J = control_model.jacobian(q_rest, theta_k0)
    if not getattr(control_model, "orientation", False):
        return J
    from adaptive_tracking.controllers.task import ORIENTATION_SCALE

    axes = getattr(control_model, "rotation_axes", "xyz") or "xyz"
    angular = J[-3:][["xyz".index(a) for a in axes]]
    return np.concatenate((J[:-3], ORIENTATION_SCALE * angular))


def task_damping_rows(M: np.ndarray, J: np.ndarray, task_damping: float, dt: float,
                      rule: GainRule, fastest_per_bandwidth: float, orientation: str) -> np.ndarray:
    """The task-velocity gain per task row (beta for ABTTC, K_v for AJAC): `task_damping` on
    every row, except on a pose task (`orientation`: its rotation axes, the last rows of J)
    whose weighted orientation rows alone would eat the step
    budget: there the orientation rows' gain is lowered (bisection on a common factor) until
    the joint bandwidth `joint_bandwidth` fits in `step_margin` / dt beside it.

    Why: on a light wrist (a 6-DOF arm whose last link sees 4e-4 kg m^2 about its axis) the
    orientation rows' mode of M^-1 beta J^T J is ~355 1/s, above the whole budget 250 1/s at
    1 ms; capping the joint bandwidth instead dropped eta to ~1e-4 of its value, and with it
    Gamma_d (scaled by eta), so the payload was never adapted (36 mm, 0.1 rad off). Any
    positive diagonal beta keeps the proof (V2' <= -alpha|z1|^2 - beta_min|s|^2 ...)."""
    rows = np.full(J.shape[0], float(task_damping))
    if dt <= 0 or not orientation:
        return rows
    m_position = J.shape[0] - len(orientation)
    target = rule.step_margin / dt - rule.joint_bandwidth * fastest_per_bandwidth
    if _fastest_task_mode(M, J, rows) <= target:
        return rows
    low, high = 0.0, 1.0  # the orientation rows' factor
    for _ in range(40):
        middle = 0.5 * (low + high)
        rows[m_position:] = middle * task_damping
        low, high = (middle, high) if _fastest_task_mode(M, J, rows) <= target else (low, middle)
    rows[m_position:] = max(low, 1e-3) * task_damping
    return rows


def joint_damping(
    control_model,
    q_rest: np.ndarray,
    theta_k0: np.ndarray,
    theta_d0: np.ndarray,
    dt: float,
    rule: GainRule,
    beta: float,
) -> tuple[np.ndarray, float, np.ndarray]:
    """eta_i = bandwidth / (M_hat^-1)_ii(q_rest) with the bandwidth capped for step stability,
    after lowering a pose task's orientation-row task damping where it alone would not leave
    room for the bandwidth (`task_damping_rows`); returns (eta, bandwidth used in 1/s, the
    task damping per task row)."""
    M = estimated_mass_matrix(control_model, q_rest, theta_d0)
    try:
        inverse_diagonal = np.diag(np.linalg.inv(M))
    except np.linalg.LinAlgError:
        inverse_diagonal = np.full(M.shape[0], -1.0)
    if np.any(inverse_diagonal <= 0) or not np.all(np.isfinite(inverse_diagonal)):
        raise GainError(
            "the initial dynamic estimate gives a mass matrix that is not positive definite at "
            f"the rest posture (diagonal {np.round(np.diag(M), 6).tolist()}): cannot scale eta by it"
        )
    effective_inertia = 1.0 / inverse_diagonal
    J = task_jacobian_at_rest(control_model, q_rest, theta_k0)
    orientation = bool(getattr(control_model, "orientation", False))
    fastest_per_bandwidth = float(
        np.max(np.real(np.linalg.eigvals(np.linalg.solve(M, np.diag(effective_inertia)))))
    )
    rotation_axes = (getattr(control_model, "rotation_axes", "xyz") or "xyz") if orientation else ""
    rows = task_damping_rows(M, J, beta, dt, rule, fastest_per_bandwidth, rotation_axes)
    fastest_task = _fastest_task_mode(M, J, rows)
    bandwidth = rule.joint_bandwidth
    if dt > 0:
        allowed = rule.step_margin / dt - fastest_task
        bandwidth = min(bandwidth, max(allowed, 1e-3) / max(fastest_per_bandwidth, 1e-12))
    return bandwidth * effective_inertia, bandwidth, rows


@dataclass(frozen=True)
class _SharedDesign:
    """What the ABTTC and AJAC rules compute alike: joint damping (eta or K) with the bandwidth
    used, the arm's reach (m), the prior sigmas of the estimates, and the null-space posture."""

    q_rest: np.ndarray
    joint_damping: np.ndarray
    sigma_k: np.ndarray
    sigma_d: np.ndarray
    reach: float
    posture: object  # NullSpacePosture | None
    details: dict
    task_damping: np.ndarray  # beta (ABTTC) or K_v (AJAC) per task row


def _shared_design(control_model, q_rest, theta_k0, theta_d0, dt, rule, task_damping) -> _SharedDesign:
    """The common part of both rules; `task_damping` is the task-velocity gain (beta or K_v)
    that the joint-bandwidth cap accounts for."""
    from adaptive_tracking.controllers.base import JointLimitTerm, NullSpacePosture

    q_rest = np.asarray(q_rest, dtype=float)
    damping, bandwidth, rows = joint_damping(control_model, q_rest, theta_k0, theta_d0, dt, rule,
                                             task_damping)
    reach = arm_reach(control_model)
    posture = None
    if control_model.n > getattr(control_model, "m_task", control_model.m) \
            and rule.null_space_gain > 0:
        coordinates = getattr(control_model, "coordinates", None)
        limits = None if coordinates is None else JointLimitTerm.of_coordinates(
            coordinates, rule.joint_limit_gain, rule.joint_limit_zone)
        posture = NullSpacePosture(q_rest=q_rest, k0=rule.null_space_gain, limits=limits)
    return _SharedDesign(
        q_rest=q_rest,
        joint_damping=damping,
        sigma_k=kinematic_prior_sigma(control_model, theta_k0, rule),
        sigma_d=dynamic_prior_sigma(control_model, theta_d0, rule),
        reach=reach,
        posture=posture,
        details={"rule": rule.__dict__.copy(), "joint_bandwidth_used": bandwidth, "reach_m": reach,
                 "task_damping_rows": rows.tolist()},
        task_damping=rows,
    )


def abttc_default_gains(
    control_model,
    q_rest: np.ndarray,
    theta_k0: np.ndarray,
    theta_d0: np.ndarray,
    dt: float = 1e-3,
    rule: GainRule = DEFAULT_RULE,
):
    """ABTTC gains for this robot by the rule above (see the module docstring).

    Returns (ABTTCGains, NullSpacePosture | None, details dict for the log)."""
    from adaptive_tracking.controllers.gains import ABTTCGains

    design = _shared_design(control_model, q_rest, theta_k0, theta_d0, dt, rule, rule.beta)
    eta = design.joint_damping
    gamma_k = kinematic_adaptation_gains(design.sigma_k, design.reach, rule.task_rate, rule.beta, rule)
    gamma_d = dynamic_adaptation_gains(control_model, design.q_rest, design.sigma_d, eta, rule)
    gains = ABTTCGains(
        alpha=rule.task_rate,
        beta=_scalar_when_uniform(design.task_damping),
        eta=tuple(eta),
        gamma_k=tuple(gamma_k),
        gamma_d=tuple(gamma_d),
        mu0=0.0,
        nu0=0.0,
    )
    return gains, design.posture, design.details


def ajac_default_gains(
    control_model,
    q_rest: np.ndarray,
    theta_k0: np.ndarray,
    theta_d0: np.ndarray,
    dt: float = 1e-3,
    rule: GainRule = DEFAULT_RULE,
):
    """AJAC gains for this robot with the same care as ABTTC's (module docstring).

    Returns (AJACGains, NullSpacePosture | None, details dict)."""
    from adaptive_tracking.controllers.gains import AJACGains

    k_v = rule.ajac_k_v
    design = _shared_design(control_model, q_rest, theta_k0, theta_d0, dt, rule, k_v)
    k = design.joint_damping
    gains = AJACGains(
        alpha=rule.task_rate,
        k_v=_scalar_when_uniform(design.task_damping),
        k_p=_scalar_when_uniform(rule.task_rate * design.task_damping),
        k=tuple(k),
        l_k=tuple(rule.ajac_adaptation_scale
                  * kinematic_adaptation_gains(design.sigma_k, design.reach, rule.task_rate,
                                               rule.beta, rule)),
        l_d=tuple(rule.ajac_adaptation_scale
                  * dynamic_adaptation_gains(control_model, design.q_rest, design.sigma_d, k, rule)),
    )
    return gains, design.posture, design.details


def with_rule(**overrides) -> GainRule:
    """DEFAULT_RULE with some constants replaced (GainError on unknown names)."""
    known = set(DEFAULT_RULE.__dict__)
    unknown = set(overrides) - known
    if unknown:
        raise GainError(f"unknown gain-rule constant(s) {sorted(unknown)}; known: {sorted(known)}")
    return replace(DEFAULT_RULE, **overrides)
