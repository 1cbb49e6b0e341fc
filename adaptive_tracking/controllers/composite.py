"""Composite adaptation (Slotine and Li 1989, "Composite adaptive control of robot manipulators"):
the dynamic update driven by the tracking error AND by a torque prediction error, with a
filtered regressor that needs no joint acceleration.

Filtered regressor. Along the motion tau = p' + Y_r theta with p = Y_p theta the momentum
(dynamics.DynamicRegressor.momentum_regressors: Y_p from q, q'; Y_r = Y_d(q, q', q', 0) minus
M' q', no q''). Through the first-order filter f = lambda / (s + lambda), f[p'] = lambda (p -
f[p]) (the robot starts at rest: p(0) = 0), so

    F_p' = lambda (Y_p - F_p),   F_r' = lambda (Y_r - F_r),   F_tau' = lambda (tau - F_tau)
    W = lambda (Y_p - F_p) + F_r,      W theta = f[tau]   for the true theta,
    epsilon = W theta_hat - F_tau = -W th_d~     (the filtered torque prediction error, N m)

(tau: the torque the controller commands; it is the plant's input when it is not saturated.)

The composite law adds the prediction-error gradient to the tracking-error one:

    ABTTC (eq. 30):  theta_d_hat' = -Gamma_d (Y_d^T z2 + W^T R epsilon) - diag(nu) theta_d_hat
    AJAC:            theta_d_hat' = -L_d (Y_d^T s + W^T R epsilon)
    physical law:    the natural law of controllers.physical for the gradient Y_d^T e + W^T R epsilon

with R = diag(`weight` / eta_i) (per joint, eta_i ABTTC's eta or AJAC's K: it puts the
prediction error, a torque, in the same units as the tracking term's z2 ~ torque error / eta).

Lyapunov argument. The filter states are signals of the motion (no estimate enters them), so V2
(ABTTC) and V (AJAC) are unchanged. The new gradient adds, through th_d~^T Gamma_d^-1
theta_d_hat' (or the Bregman term of the physical law, whose rate is the gradient times pi~),
th_d~^T W^T R epsilon = -|W th_d~|_R^2:

    V2' <= -alpha|z1|^2 - beta|s|^2 - eta|z2|^2 - beta|Y_k th_k~|^2 - |W th_d~|_R^2

(AJAC likewise), so the prediction error is driven to zero too, and where W is persistently
exciting so is th_d~ (the base-parameter error). Modelling errors (friction not in the columns,
saturation) enter epsilon as a bounded disturbance.

State: [F_p (n x nb, row-major), F_r (n x nb), F_tau (n)], appended to the controller's.
numpy only. Units: lambda 1/s, weight dimensionless, torques N m.
"""

from __future__ import annotations

import numpy as np

from adaptive_tracking.exceptions import ParameterError


class CompositeAdaptation:
    """The filtered regressor and the prediction-error gradient (module docstring).

    bandwidth: lambda (1/s) of the filter; weight: the dimensionless scale of R = weight /
    eta_i; damping: eta (ABTTC) or K (AJAC), per joint, given by the controller."""

    def __init__(self, bandwidth: float = 5.0, weight: float = 1.0) -> None:
        for name, value in (("bandwidth", bandwidth), ("weight", weight)):
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"composite adaptation {name} must be > 0, got {value!r}")
        self.bandwidth = float(bandwidth)
        self.weight = float(weight)

    def set_up(self, model, damping) -> None:
        """Sizes and the joint weights R of a controller's model and joint damping."""
        # a PinocchioControlModel's regressor has them, the compiled backend's symbolic model
        # has its own (the same formula)
        momentum = getattr(model, "momentum_regressors", None) or getattr(
            getattr(model, "dynamic", None), "momentum_regressors", None)
        if momentum is None:
            raise ParameterError("composite adaptation needs a model with momentum regressors "
                                 "(a PinocchioControlModel)")
        self._momentum = momentum
        self.n = int(model.n)
        self.nb = int(model.n_dynamic)
        self.size = 2 * self.n * self.nb + self.n
        damping = np.asarray(damping)  # numbers, or the compiled backend's symbolic gains
        if damping.dtype != object:
            damping = damping.astype(float)
        self.R = self.weight / np.broadcast_to(damping, (self.n,))

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.size)

    def split(self, filters: np.ndarray):
        block = self.n * self.nb
        return (filters[:block].reshape(self.n, self.nb),
                filters[block:2 * block].reshape(self.n, self.nb), filters[2 * block:])

    def filtered_regressor(self, q, dq, filters):
        """(W, Y_p, Y_r): W = lambda (Y_p - F_p) + F_r at this instant."""
        F_p, F_r, _ = self.split(filters)
        Y_p, Y_r = self._momentum(q, dq)
        return self.bandwidth * (Y_p - F_p) + F_r, Y_p, Y_r

    def prediction_error(self, q, dq, theta_d_hat, filters) -> np.ndarray:
        """epsilon = W theta_d_hat - F_tau (N m)."""
        W, _, _ = self.filtered_regressor(q, dq, filters)
        return W @ theta_d_hat - self.split(filters)[2]

    def gradient_and_rates(self, q, dq, tau, theta_d_hat, filters):
        """(W^T R epsilon, the filters' rates)."""
        F_p, F_r, F_tau = self.split(filters)
        W, Y_p, Y_r = self.filtered_regressor(q, dq, filters)
        epsilon = W @ theta_d_hat - F_tau
        lam = self.bandwidth
        rates = np.concatenate(((lam * (Y_p - F_p)).ravel(), (lam * (Y_r - F_r)).ravel(),
                                lam * (tau - F_tau)))
        return (self.R * epsilon) @ W, rates

    def describe(self) -> dict:
        return {"bandwidth_1_s": self.bandwidth, "weight": self.weight}


__all__ = ["CompositeAdaptation"]
