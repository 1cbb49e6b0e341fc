"""AJAC: the Approximate (adaptive) Jacobian tracking controller of Cheah, Liu and Slotine (2006),
the paper's baseline (its ref. [9]), generic over any `ControlModel`, as in READING.md.

    dx = x - x_d,  dx' = x' - x_d'
    x_r'  = x_d' - alpha dx,                 x_r'' = x_d'' - alpha dx'
    q_r'  = J_hat^+ x_r',                    q_r'' = J_hat^+ x_r'' + (d/dt J_hat^+) x_r'
    s     = q' - q_r'
    tau   = -J_hat^T (K_v dx' + K_p dx) - K s + Y_d(q, q', q_r', q_r'') theta_d_hat
    theta_k_hat' = +L_k Y_k^T(q, q') (K_v dx' + K_p dx)
    theta_d_hat' = -L_d Y_d^T s

Lyapunov function and its rate (no disturbance):
    V  = 1/2 s^T M s + 1/2 th_d~^T L_d^-1 th_d~ + 1/2 th_k~^T L_k^-1 th_k~ + 1/2 dx^T (K_p + alpha K_v) dx
    V' = -s^T K s - dx'^T K_v dx' - dx^T alpha K_p dx

All gains may be diagonal (alpha, K_v, K_p per task axis; K per joint; L_k, L_d per parameter).
The same optional null-space posture term as ABTTC may be added to q_r' (J_hat s is unchanged).

Drift protection (optional, `kinematic_bounds` / `dynamic_bounds`): both update laws become
theta_hat' = Proj(theta_hat, right-hand side), the box projection of controllers.projection;
V' stays at or below the rate above while the truth is in the boxes' inner part.

Physically consistent adaptation (optional, `physical`, controllers.physical.PhysicalAdaptation):
the theta_d law is replaced by the natural (log-det Bregman) law on the full per-link parameters
pi_hat, theta_d_hat = E pi_hat, driven by the same gradient Y_d^T s; in V the term
1/2 th_d~^T L_d^-1 th_d~ becomes the law's divergence V_d and V' is unchanged (its docstring).

Composite adaptation (optional, `composite`, controllers.composite): the gradient Y_d^T s gains
W^T R epsilon (filtered regressor, filtered torque prediction error), adding -|W th_d~|_R^2 to V';
its filter states follow the state below.

Kinematic prediction error (optional, `kinematic_prediction` = rho >= 0): the theta_k gradient
gains K_v rho e_k, e_k = x' - Y_k(q, q') theta_k_hat = Y_k th_k~ (no s in it, so nothing of the
joint-level error the dynamic residual leaves; ABTTC's docstring), and V' gains
-rho |Y_k th_k~|_K_v^2; with L_k scaled by 1 / (1 + rho) the estimate learns as fast as before
and follows the dynamic residual 1 + rho times less.

Excitation-aware leakage (optional, `excitation`, controllers.excitation.ExcitationLeakage):
the theta_k law gains -sigma eps S L_k^-1 (theta_k_hat - theta_k0), the leakage toward the prior
along unexcited directions only; V' gains -1/2 |th_k~|_P^2 + 1/2 |theta_k - theta_k0|_P^2
(uniform ultimate boundedness; its docstring).

State layout: [theta_k_hat (nk), theta_d_hat (nd)]; with the physical law [theta_k_hat (nk),
pi_hat (n_full)]; then the composite filters and the excitation state when those are on.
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
from adaptive_tracking.controllers.gains import AJACGains


class AJAC(Controller):
    """Approximate-Jacobian adaptive tracking controller (baseline)."""

    name = "ajac"

    def __init__(
        self,
        model: ControlModel,
        gains: AJACGains | None = None,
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
        self.gains = gains if gains is not None else AJACGains()
        self.set_resolved_gains(self.gains.resolve(model))
        theta_d0 = self._set_up_physical_law(physical, theta_d0, dynamic_bounds)
        self._set_up_estimates_and_inverse(theta_k0, theta_d0, inverse, posture)
        self._set_up_bounds(kinematic_bounds, dynamic_bounds)
        # State slices: [theta_k_hat, theta_d_hat] or [theta_k_hat, pi_hat].
        nk = self.n_kinematic
        nd = self.n_dynamic if physical is None else physical.n_full
        self._k = slice(0, nk)
        self._d = slice(nk, nk + nd)
        self.state_size = nk + nd
        self._set_up_composite(composite)
        self._set_up_excitation(excitation, self.l_k)
        self._set_up_kinematic_prediction(kinematic_prediction)

    @property
    def composite_damping(self):
        """The joint damping that weights composite adaptation's prediction error: K."""
        return self.k

    def set_resolved_gains(self, resolved) -> None:
        """The gains the laws read (ResolvedAJACGains) and the constants derived from them;
        plain arithmetic, so symbolic gains work too (as ABTTC's)."""
        self.alpha = resolved.alpha
        self.k_v = resolved.k_v
        self.k_p = resolved.k_p
        self.k = resolved.k
        self.l_k = resolved.l_k
        self.l_d = resolved.l_d
        self.inv_l_k = 1.0 / self.l_k
        self.inv_l_d = 1.0 / self.l_d
        self.minus_l_d = -self.l_d

    def initial_state(self) -> np.ndarray:
        start = self.physical.pi0 if self.physical is not None else self.theta_d0
        return np.concatenate([self.theta_k0, start, self._composite_start,
                               self._excitation_start])

    def unpack(self, state: np.ndarray) -> dict[str, np.ndarray]:
        if self.physical is not None:
            return {"theta_k_hat": state[self._k],
                    "theta_d_hat": self.physical.base(state[self._d]),
                    "full_dynamic_hat": state[self._d]}
        return {"theta_k_hat": state[self._k], "theta_d_hat": state[self._d]}

    def describe(self) -> dict:
        return {**self._describe_gains_inverse_and_posture(), **self._describe_bounds(),
                **self._describe_physical()}

    # ------------------------------------------------------------------ equation groups

    def task_errors(self, measurement: Measurement, reference: Reference):
        """dx = x - x_d, dx' = x' - x_d', the task feedback e = K_v dx' + K_p dx, and the
        desired rate r, r' (x_d', x_d''; on a pose task's orientation rows those of
        `controllers.task`). Returns (dx, dx', e, r, r', aux)."""
        dx, ddx, r, dr, aux = self.task.errors(measurement, reference)
        return dx, ddx, self.k_v * ddx + self.k_p * dx, r, dr, aux

    def reference_velocity(self, J_hat, J_hat_rate, dx, ddx, r, dr, q, dq):
        """x_r' = x_d' - alpha dx, x_r'' = x_d'' - alpha dx', q_r' = J_hat^+ x_r',
        q_r'' = J_hat^+ x_r'' + (d/dt J_hat^+) x_r' (plus the null-space posture term);
        x_d', x_d'' being the desired rate r, r'."""
        xr_dot = r - self.alpha * dx
        xr_ddot = dr - self.alpha * ddx
        return self._inverse_with_rate(J_hat, J_hat_rate, xr_dot, xr_ddot, q, dq)

    def kinematic_update(self, Y_k, feedback, theta_k_hat=None, leakage=None, prediction=None):
        """theta_k_hat' = +L_k Y_k^T (K_v dx' + K_p dx), plus L_k Y_k^T K_v rho e_k with the
        kinematic prediction error e_k (`prediction`), minus the excitation-aware `leakage`
        sigma eps S L_k^-1 (theta_k_hat - theta_k0) when that option is on; projected onto the
        kinematic bounds when set (then theta_k_hat is needed)."""
        if prediction is not None:
            feedback = feedback + self.kinematic_prediction * self.k_v * prediction
        rate = self.l_k * feedback.dot(Y_k)  # e.dot(Y) is Y^T e without the transpose view
        if leakage is not None:
            rate = rate - leakage
        if self.kinematic_bounds is not None:
            rate = self.kinematic_bounds.project(theta_k_hat, rate)
        return rate

    def control_torque(self, J_hat, feedback, s, Y_d, theta_d_hat):
        """tau = -J_hat^T (K_v dx' + K_p dx) - K s + Y_d(q, q', q_r', q_r'') theta_d_hat."""
        return Y_d.dot(theta_d_hat) - feedback.dot(J_hat) - self.k * s

    def dynamic_update(self, Y_d, s, theta_d_hat=None, prediction_gradient=None):
        """theta_d_hat' = -L_d Y_d^T s, projected onto the dynamic bounds when set; with the
        physical law, the rate of pi_hat (then theta_d_hat is pi_hat). Composite adaptation
        adds W^T R epsilon (`prediction_gradient`) to Y_d^T s."""
        gradient = s.dot(Y_d)
        if prediction_gradient is not None:
            gradient = gradient + prediction_gradient
        if self.physical is not None:
            return self.physical_dynamic_update(gradient, theta_d_hat)
        rate = self.minus_l_d * gradient
        if self.dynamic_bounds is not None:
            rate = self.dynamic_bounds.project(theta_d_hat, rate)
        return rate

    def physical_dynamic_update(self, gradient, pi_hat):
        """The theta_d law physically consistent (controllers.physical): pi_hat' = the natural
        law for the gradient Y_d^T s (plus W^T R epsilon with composite adaptation),
        theta_d_hat = E pi_hat."""
        return self.physical.rate(pi_hat, gradient)

    # ------------------------------------------------------------------ step

    def output(self, t, measurement, reference, state):
        """tau and the state rate [theta_k_hat', theta_d_hat'] of the AJAC law."""
        model = self.model
        q, dq = measurement.q, measurement.dq
        theta_k_hat = state[self._k]
        if self.physical is None:
            theta_d_hat = adapted_d = state[self._d]
        else:  # the full estimate is adapted, the base one drives the torque
            adapted_d = state[self._d]
            theta_d_hat = self.physical.base(adapted_d)

        dx, ddx, feedback, r, dr, aux = self.task_errors(measurement, reference)
        Y_k = self.task.kinematic_rows(model.kinematic_regressor(q, dq))
        if self.excitation is None:
            leakage, dexcitation = None, self._excitation_start
        else:
            leakage, dexcitation = self.excitation_leakage(Y_k, theta_k_hat, self.inv_l_k, state)
        prediction = (self.kinematic_prediction_error(Y_k, ddx, r, theta_k_hat)
                      if self.kinematic_prediction else None)
        dtheta_k = self.kinematic_update(Y_k, feedback, theta_k_hat, leakage, prediction)
        J_hat, J_hat_rate = self.task.jacobian(
            *self._jacobian_and_rate(q, dq, theta_k_hat, dtheta_k), aux)
        qr_dot, qr_ddot = self.reference_velocity(J_hat, J_hat_rate, dx, ddx, r, dr, q, dq)
        s = dq - qr_dot
        Y_d = model.dynamic_regressor(q, dq, qr_dot, qr_ddot)
        tau = self.control_torque(J_hat, feedback, s, Y_d, theta_d_hat)
        if self.composite is None:
            dtheta_d = self.dynamic_update(Y_d, s, adapted_d)
            return tau, np.concatenate((dtheta_k, dtheta_d, dexcitation))
        prediction_gradient, dfilters = self.composite_prediction(q, dq, tau, theta_d_hat, state)
        dtheta_d = self.dynamic_update(Y_d, s, adapted_d, prediction_gradient)
        return tau, np.concatenate((dtheta_k, dtheta_d, dfilters, dexcitation))

    # ------------------------------------------------------------------ analysis

    def signals(self, measurement: Measurement, reference: Reference, state: np.ndarray) -> dict:
        """dx, dx', s and q_r' at this instant (no rates)."""
        q, dq = measurement.q, measurement.dq
        dx, ddx, _, r, _, _ = self.task_errors(measurement, reference)
        J_hat = self.task.jacobian_only(self.model.jacobian(q, state[self._k]), measurement,
                                        reference)
        qr_dot = self._right_inverse(J_hat, r - self.alpha * dx, q)
        return {"dx": dx, "ddx": ddx, "s": dq - qr_dot, "qr_dot": qr_dot}

    def lyapunov(self, state, measurement, reference, mass_matrix, theta_k_true, theta_d_true):
        """V = 1/2 s^T M s + 1/2 th_d~ L_d^-1 th_d~ + 1/2 th_k~ L_k^-1 th_k~ + 1/2 dx (K_p + alpha K_v) dx."""
        return float(self.lyapunov_expression(
            state, measurement, reference, mass_matrix, np.asarray(theta_k_true, dtype=float),
            np.asarray(theta_d_true, dtype=float)))

    def lyapunov_expression(self, state, measurement, reference, mass_matrix, theta_k_true,
                            theta_d_true):
        """V as `lyapunov` computes it, from arrays, not converted to float (for the compiled
        backend's symbolic arrays)."""
        signals = self.signals(measurement, reference, state)
        s, dx = signals["s"], signals["dx"]
        tk = theta_k_true - state[self._k]
        common = (0.5 * s @ (mass_matrix @ s) + 0.5 * tk @ (self.inv_l_k * tk)
                  + 0.5 * dx @ ((self.k_p + self.alpha * self.k_v) * dx))
        if self.physical is not None:  # theta_d_true: the FULL truth (Truth.theta_d_full)
            return common + self.physical_divergence(theta_d_true, state[self._d])
        td = theta_d_true - state[self._d]
        return common + 0.5 * td @ (self.inv_l_d * td)
