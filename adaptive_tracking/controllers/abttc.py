"""ABTTC: the paper's Adaptive Backstepping Trajectory Tracking Controller (eqs. 7-31, corrected as
in READING.md), generic over any `ControlModel`.

    z1     = x - x_d                                               (7)
    s      = x' - x_d' + alpha z1           true sliding vector    (10)
    s_hat  = J_hat q' - x_d' + alpha z1                            (11)
    phi    = J_hat^+ (x_d' - alpha z1)      virtual control        (16)
    z2     = q' - phi                                              (8)
    theta_k_hat' = Gamma_k Y_k^T (z1 + 2 beta s) - diag(mu) theta_k_hat,  mu' = -Gamma_k^-1 mu   (17)
    phi'   = (d/dt J_hat^+)(x_d' - alpha z1) + J_hat^+ (x_d'' - alpha (x' - x_d'))   (Remark 5:
             d/dt J_hat from q' and theta_k_hat' only, no joint acceleration)
    tau    = -J_hat^T z1 - beta J_hat^T s_hat - eta z2 + Y_d(q, q', phi, phi') theta_d_hat  (27)
    theta_d_hat' = -Gamma_d Y_d^T z2 - diag(nu) theta_d_hat,  nu' = -Gamma_d^-1 nu          (30)

Lyapunov function (eqs. 14 + 25), tilde = true - estimate:
    V2 = 1/2 z1.z1 + 1/2 th_k~^T Gamma_k^-1 th_k~ + th_k^T diag(mu) th_k
       + 1/2 z2^T M z2 + 1/2 th_d~^T Gamma_d^-1 th_d~ + th_d^T diag(nu) th_d
with V2' <= -alpha|z1|^2 - beta|s|^2 - eta|z2|^2 - beta|Y_k th_k~|^2 + z2.tau_d.

Gains may be diagonal (per task axis: alpha, beta; per joint: eta; per parameter: Gamma_k, mu,
Gamma_d, nu): every step of the proof holds with diagonal matrices. An optional null-space posture
term is added to phi for redundant arms; J_hat phi = x_d' - alpha z1 still holds, so does V2'.

Drift protection (optional, `kinematic_bounds` / `dynamic_bounds`, controllers.projection):
eqs. 17 and 30 become theta_hat' = Proj(theta_hat, their right-hand side), a smooth projection
onto a box in the Gamma^-1 metric, which keeps the estimates in the box and V2' at or below the
bound above whenever the truth is inside the box's inner part (projection module docstring).

Physically consistent adaptation (optional, `physical`, controllers.physical.PhysicalAdaptation):
eq. 30 is replaced by the natural (log-det Bregman) law on the full per-link parameters pi_hat,
theta_d_hat = E pi_hat; every link's estimate stays physical at every tick, and in V2 the term
1/2 th_d~^T Gamma_d^-1 th_d~ + th_d^T diag(nu) th_d becomes the law's divergence V_d (its
docstring gives the argument: V2' keeps the bound above, the same terms cancel).

Composite adaptation (optional, `composite`, controllers.composite.CompositeAdaptation): eq. 30's
gradient Y_d^T z2 gains W^T R epsilon, the filtered regressor times the filtered torque
prediction error, which adds -|W th_d~|_R^2 to V2' (its docstring); its filter states follow the
state below.

Kinematic prediction error (optional, `kinematic_prediction` = rho >= 0): eq. 17's gradient
gains 2 beta rho Y_k^T e_k, e_k = x' - Y_k(q, q') theta_k_hat = Y_k th_k~ (measured: the camera's
x' against the estimated kinematics' J_hat q', eq. 4's linearity), so
theta_k_hat' = Gamma_k Y_k^T (z1 + 2 beta s + 2 beta rho e_k) - diag(mu) theta_k_hat. Why: s =
s_hat + Y_k th_k~ with s_hat = J_hat z2 (Remark 1), so eq. 17 alone also learns from z2, the
joint-level error the dynamic residual (friction, theta_d's error) leaves: the kinematic
estimate absorbs it cycle after cycle. e_k holds no z2; with Gamma_k scaled by 1 / (1 + rho)
the estimate learns th_k~ as fast as before and follows the dynamic residual 1 + rho times
less. Lyapunov: th_k~^T Gamma_k^-1 theta_k_hat' gains 2 rho th_k~^T Y_k^T beta Y_k th_k~, so
V2' gains -2 rho |Y_k th_k~|_beta^2 (beta diagonal): the bound above holds with beta (1 + 2 rho)
in front of |Y_k th_k~|^2. Rows of e_k where Y_k is zero (orientation rows) contribute nothing.

Excitation-aware leakage (optional, `excitation`, controllers.excitation.ExcitationLeakage):
eq. 17 gains -sigma eps S Gamma_k^-1 (theta_k_hat - theta_k0), a sigma-modification toward the
prior along the directions the motion does not excite only (S: the inverse of the regularized,
filtered information matrix of Y_k); V2' gains -1/2 |th_k~|_P^2 + 1/2 |theta_k - theta_k0|_P^2,
which makes the estimates uniformly ultimately bounded (its docstring).

State layout: [theta_k_hat (nk), mu (nk), theta_d_hat (nd), nu (nd)]; with the physical law
[theta_k_hat (nk), mu (nk), pi_hat (n_full)] (no nu: the law's leakage replaces it); then the
composite filters and the excitation state when those options are on.
"""

from __future__ import annotations

import numpy as np

from adaptive_tracking.model.control_model import ControlModel
from adaptive_tracking.controllers.base import (
    Controller,
    Measurement,
    NullSpacePosture,
    Reference,
)
from adaptive_tracking.controllers.gains import ABTTCGains, guaranteed_l2_gain


class ABTTC(Controller):
    """Adaptive backstepping task-space tracking controller of the paper.

    model: a ControlModel; gains: ABTTCGains (default Table 2); theta_k0, theta_d0: initial
    estimates theta_k_hat(0) (m), theta_d_hat(0) (model's base parameters); inverse: how
    J_hat^+ is formed (RightInverse, or DampedRightInverse near singularities); posture: an
    optional NullSpacePosture for redundant arms; kinematic_bounds, dynamic_bounds: optional
    projection boxes (controllers.projection.BoxBounds) of theta_k_hat, theta_d_hat;
    physical: an optional PhysicalAdaptation replacing eq. 30 (then theta_d0 may be None: it is
    E pi0, and dynamic_bounds must be None); composite: an optional CompositeAdaptation
    (controllers.composite) adding the torque prediction error to eq. 30; excitation: an
    optional ExcitationLeakage (controllers.excitation) adding the leakage toward theta_k0 along
    unexcited directions to eq. 17; kinematic_prediction: rho >= 0, the weight of the
    kinematic prediction error in eq. 17 (None or 0: the paper's eq. 17).
    """

    name = "abttc"
    capabilities = frozenset({"theorem1_bound", "guaranteed_l2_gain"})

    def __init__(
        self,
        model: ControlModel,
        gains: ABTTCGains | None = None,
        theta_k0=None,
        theta_d0=None,
        inverse=None,
        posture: NullSpacePosture | None = None,
        kinematic_bounds=None,
        dynamic_bounds=None,
        physical=None,
        composite=None,
        excitation=None,
        kinematic_prediction=None,
    ) -> None:
        super().__init__(model)
        self.gains = gains if gains is not None else ABTTCGains()
        self.set_resolved_gains(self.gains.resolve(model))
        theta_d0 = self._set_up_physical_law(physical, theta_d0, dynamic_bounds)
        self._set_up_estimates_and_inverse(theta_k0, theta_d0, inverse, posture)
        self._set_up_bounds(kinematic_bounds, dynamic_bounds)
        # State slices: [theta_k_hat, mu, theta_d_hat, nu] or [theta_k_hat, mu, pi_hat].
        nk = self.n_kinematic
        nd = self.n_dynamic if physical is None else physical.n_full
        nn = self.n_dynamic if physical is None else 0
        self._k = slice(0, nk)
        self._mu = slice(nk, 2 * nk)
        self._d = slice(2 * nk, 2 * nk + nd)
        self._nu = slice(2 * nk + nd, 2 * nk + nd + nn)
        self.state_size = 2 * nk + nd + nn
        self._set_up_composite(composite)
        self._set_up_excitation(excitation, self.gamma_k)
        self._set_up_kinematic_prediction(kinematic_prediction)

    @property
    def composite_damping(self):
        """The joint damping that weights composite adaptation's prediction error: eta."""
        return self.eta

    def set_resolved_gains(self, resolved) -> None:
        """The gains the laws read (ResolvedABTTCGains) and the constants derived from them.
        Plain arithmetic only, so the compiled backend can hand in symbolic gains and the laws
        below become its expressions (adaptive_tracking.compiled)."""
        self.alpha = resolved.alpha
        self.beta = resolved.beta
        self.eta = resolved.eta
        self.gamma_k = resolved.gamma_k
        self.gamma_d = resolved.gamma_d
        self.mu0 = resolved.mu0
        self.nu0 = resolved.nu0
        self.two_beta = 2.0 * self.beta
        self.inv_gamma_k = 1.0 / self.gamma_k
        self.inv_gamma_d = 1.0 / self.gamma_d
        self.minus_gamma_d = -self.gamma_d
        self.mu_decay = -self.inv_gamma_k  # mu' = -Gamma_k^-1 mu
        self.nu_decay = -self.inv_gamma_d  # nu' = -Gamma_d^-1 nu

    # ------------------------------------------------------------------ state

    def initial_state(self) -> np.ndarray:
        if self.physical is not None:
            start = [self.theta_k0, self.mu0, self.physical.pi0]
        else:
            start = [self.theta_k0, self.mu0, self.theta_d0, self.nu0]
        return np.concatenate(start + [self._composite_start, self._excitation_start])

    def unpack(self, state: np.ndarray) -> dict[str, np.ndarray]:
        if self.physical is not None:
            return {
                "theta_k_hat": state[self._k],
                "mu": state[self._mu],
                "theta_d_hat": self.physical.base(state[self._d]),
                "full_dynamic_hat": state[self._d],
            }
        return {
            "theta_k_hat": state[self._k],
            "mu": state[self._mu],
            "theta_d_hat": state[self._d],
            "nu": state[self._nu],
        }

    def describe(self) -> dict:
        return {
            **self._describe_gains_inverse_and_posture(),
            **self._describe_bounds(),
            **self._describe_physical(),
            "guaranteed_l2_gain_rho1": guaranteed_l2_gain(self.gains, 1.0),
        }

    # ------------------------------------------------------------------ equation groups

    def tracking_errors(self, measurement: Measurement, reference: Reference):
        """Eqs. 7 and 10: z1 = x - x_d, z1' = x' - x_d' (measured), s = z1' + alpha z1, and the
        desired rate r, r' (x_d', x_d''; on a pose task's orientation rows those of
        `controllers.task`, which keep eq. 13's form). Returns (z1, z1', s, r, r', aux)."""
        z1, dz1, r, dr, aux = self.task.errors(measurement, reference)
        s = dz1 + self.alpha * z1
        return z1, dz1, s, r, dr, aux

    def kinematic_update(self, Y_k, z1, s, theta_k_hat, mu, leakage=None, prediction=None):
        """Eq. 17: theta_k_hat' = Gamma_k Y_k^T (z1 + 2 beta s) - diag(mu) theta_k_hat,
        mu' = -Gamma_k^-1 mu; with the kinematic prediction error e_k (`prediction`) the
        gradient gains 2 beta rho e_k; minus the excitation-aware `leakage` sigma eps S
        Gamma_k^-1 (theta_k_hat - theta_k0) when that option is on; projected onto the
        kinematic bounds when set."""
        # e.dot(Y) is Y^T e without the transpose view (here and below)
        feedback = z1 + self.two_beta * s
        if prediction is not None:
            feedback = feedback + self.kinematic_prediction * self.two_beta * prediction
        dtheta_k = self.gamma_k * feedback.dot(Y_k) - mu * theta_k_hat
        if leakage is not None:
            dtheta_k = dtheta_k - leakage
        if self.kinematic_bounds is not None:
            dtheta_k = self.kinematic_bounds.project(theta_k_hat, dtheta_k)
        dmu = self.mu_decay * mu
        return dtheta_k, dmu

    def virtual_control(self, J_hat, J_hat_rate, z1, dz1, r, dr, q, dq):
        """Eq. 16 and its rate (Remark 5): phi = J_hat^+ w, w = x_d' - alpha z1, and
        phi' = (d/dt J_hat^+) w + J_hat^+ w', w' = x_d'' - alpha z1' (x_d', x_d'' being the
        desired rate r, r'); plus the null-space posture term and its rate when one is set.
        Returns (phi, phi', w)."""
        alpha = self.alpha
        w = r - alpha * z1
        dw = dr - alpha * dz1
        phi, dphi = self._inverse_with_rate(J_hat, J_hat_rate, w, dw, q, dq)
        return phi, dphi, w

    @staticmethod
    def estimated_sliding(J_hat, dq, w):
        """Eq. 11: s_hat = J_hat q' - x_d' + alpha z1 = J_hat q' - w (= J_hat z2, Remark 1)."""
        return J_hat.dot(dq) - w

    def control_torque(self, J_hat, z1, s_hat, z2, Y_d, theta_d_hat):
        """Eq. 27: tau = -J_hat^T z1 - beta J_hat^T s_hat - eta z2 + Y_d(q, q', phi, phi') theta_d_hat."""
        return Y_d.dot(theta_d_hat) - (z1 + self.beta * s_hat).dot(J_hat) - self.eta * z2

    def dynamic_update(self, Y_d, z2, theta_d_hat, nu, prediction_gradient=None):
        """Eq. 30: theta_d_hat' = -Gamma_d Y_d^T z2 - diag(nu) theta_d_hat, nu' = -Gamma_d^-1 nu;
        projected onto the dynamic bounds when set. Composite adaptation adds W^T R epsilon
        (`prediction_gradient`) to Y_d^T z2."""
        gradient = z2.dot(Y_d)
        if prediction_gradient is not None:
            gradient = gradient + prediction_gradient
        if self.physical is not None:
            return self.physical_dynamic_update(gradient, theta_d_hat)
        dtheta_d = self.minus_gamma_d * gradient - nu * theta_d_hat
        if self.dynamic_bounds is not None:
            dtheta_d = self.dynamic_bounds.project(theta_d_hat, dtheta_d)
        dnu = self.nu_decay * nu
        return dtheta_d, dnu

    def physical_dynamic_update(self, gradient, pi_hat):
        """Eq. 30 physically consistent (controllers.physical): pi_hat' = the natural law for the
        gradient Y_d^T z2 (eq. 30's, without Gamma_d; plus W^T R epsilon with composite
        adaptation), theta_d_hat = E pi_hat. Returns (pi_hat', the empty nu')."""
        return self.physical.rate(pi_hat, gradient), self._no_leakage_state

    # ------------------------------------------------------------------ step

    def output(self, t, measurement, reference, state):
        """tau (eq. 27) and the state rate [theta_k_hat', mu', theta_d_hat', nu'] (eqs. 17, 30),
        the equation groups in the order the derivation builds them."""
        model = self.model
        q, dq = measurement.q, measurement.dq
        theta_k_hat = state[self._k]
        mu = state[self._mu]
        nu = state[self._nu]
        if self.physical is None:
            theta_d_hat = adapted_d = state[self._d]
        else:  # the full estimate is adapted, the base one drives the torque
            adapted_d = state[self._d]
            theta_d_hat = self.physical.base(adapted_d)

        z1, dz1, s, r, dr, aux = self.tracking_errors(measurement, reference)
        Y_k = self.task.kinematic_rows(model.kinematic_regressor(q, dq))
        if self.excitation is None:
            leakage, dexcitation = None, self._excitation_start
        else:
            leakage, dexcitation = self.excitation_leakage(Y_k, theta_k_hat, self.inv_gamma_k,
                                                           state)
        prediction = (self.kinematic_prediction_error(Y_k, dz1, r, theta_k_hat)
                      if self.kinematic_prediction else None)
        dtheta_k, dmu = self.kinematic_update(Y_k, z1, s, theta_k_hat, mu, leakage, prediction)

        J_hat, J_hat_rate = self.task.jacobian(
            *self._jacobian_and_rate(q, dq, theta_k_hat, dtheta_k), aux)
        phi, dphi, w = self.virtual_control(J_hat, J_hat_rate, z1, dz1, r, dr, q, dq)
        z2 = dq - phi  # eq. 8
        s_hat = self.estimated_sliding(J_hat, dq, w)

        Y_d = model.dynamic_regressor(q, dq, phi, dphi)
        tau = self.control_torque(J_hat, z1, s_hat, z2, Y_d, theta_d_hat)
        if self.composite is None:
            dtheta_d, dnu = self.dynamic_update(Y_d, z2, adapted_d, nu)
            return tau, np.concatenate((dtheta_k, dmu, dtheta_d, dnu, dexcitation))
        prediction_gradient, dfilters = self.composite_prediction(q, dq, tau, theta_d_hat, state)
        dtheta_d, dnu = self.dynamic_update(Y_d, z2, adapted_d, nu, prediction_gradient)
        return tau, np.concatenate((dtheta_k, dmu, dtheta_d, dnu, dfilters, dexcitation))

    # ------------------------------------------------------------------ analysis

    def signals(self, measurement: Measurement, reference: Reference, state: np.ndarray) -> dict:
        """z1, s, s_hat, z2 and phi at this instant (no rates): for logs, Lyapunov and Theorem 2."""
        q, dq = measurement.q, measurement.dq
        theta_k_hat = state[self._k]
        z1, dz1, s, r, _, _ = self.tracking_errors(measurement, reference)
        J_hat = self.task.jacobian_only(self.model.jacobian(q, theta_k_hat), measurement, reference)
        w = r - self.alpha * z1
        phi = self._right_inverse(J_hat, w, q)  # eq. 16
        return {
            "z1": z1,
            "s": s,
            "s_hat": self.estimated_sliding(J_hat, dq, w),
            "z2": dq - phi,
            "phi": phi,
        }

    def lyapunov(self, state, measurement, reference, mass_matrix, theta_k_true, theta_d_true):
        """V2 of eqs. 14 + 25 (needs the true M(q), theta_k, theta_d: monitoring only)."""
        return float(self.lyapunov_expression(
            state, measurement, reference, mass_matrix, np.asarray(theta_k_true, dtype=float),
            np.asarray(theta_d_true, dtype=float)))

    def lyapunov_expression(self, state, measurement, reference, mass_matrix, theta_k_true,
                            theta_d_true):
        """V2 as `lyapunov` computes it, from arrays, not converted to float (the compiled
        backend evaluates it on symbolic arrays)."""
        signals = self.signals(measurement, reference, state)
        z1, z2 = signals["z1"], signals["z2"]
        tk = theta_k_true - state[self._k]
        mu = state[self._mu]
        common = (0.5 * z1 @ z1 + 0.5 * tk @ (self.inv_gamma_k * tk)
                  + theta_k_true @ (mu * theta_k_true) + 0.5 * z2 @ (mass_matrix @ z2))
        if self.physical is not None:  # theta_d_true: the FULL truth (Truth.theta_d_full)
            return common + self.physical_divergence(theta_d_true, state[self._d])
        td = theta_d_true - state[self._d]
        nu = state[self._nu]
        return common + 0.5 * td @ (self.inv_gamma_d * td) + theta_d_true @ (nu * theta_d_true)

    def theorem1_bound(self, v2_initial: float) -> float:
        """Theorem 1 (ii): ``int |z1|^2 dt <= V2(0) / alpha``, with the smallest alpha (m^2 s)."""
        return float(v2_initial) / float(np.min(self.alpha))

    def guaranteed_l2_gain(self, rho=1.0) -> float | None:
        """Eq. 47: the L2 gain gamma these gains guarantee for outputs weighted by rho."""
        return guaranteed_l2_gain(self.gains, rho)
