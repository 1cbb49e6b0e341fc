"""Excitation-aware leakage of the kinematic estimate: a sigma-modification toward the prior that
acts only along the directions of theta_k the motion does not excite.

Why. The kinematic gradient Y_k^T e (eq. 17 for ABTTC, AJAC's theta_k law) learns a direction v
of theta_k only as fast as the motion excites it, |Y_k(q, q') v|^2. A planar circle at a nearly
constant hand orientation barely excites the tool offset across the tool axis: the small residual
of each cycle (unmodelled friction, the dynamic estimate's error) is absorbed there and
integrates, so the tool-offset estimate walked from 4.7 mm (20 s) to 21 mm (600 s) of error on
the MuJoCo panda while the tracking error stayed flat. The paper's leakage (mu in eq. 17) pulls
every length toward 0, which is wrong for lengths; a leakage toward the prior everywhere would
bias well-learned directions (a long unknown tool) back toward the prior. This law leaks only
where nothing is learned.

The law. With Gamma the kinematic adaptation gain (ABTTC's Gamma_k, AJAC's L_k, diagonal),
theta_k0 the prior (the initial estimate), R the low-pass filtered information matrix of the
kinematic regressor with time constant T (forgetting), and eps > 0 an excitation threshold:

    R' = (Y_k^T Y_k - R) / T,                                     R(0) = 0
    S  = (R + eps Gamma^-1)^-1                                    (nk x nk, symmetric PD)
    theta_k_hat' = [eq. 17 or AJAC's rate] - sigma eps S Gamma^-1 (theta_k_hat - theta_k0)

In the coordinates u = Gamma^-1/2 theta, where the gradient law is isotropic, the leakage is
sigma eps (Gamma^1/2 R Gamma^1/2 + eps I)^-1 u~: along an eigenvector of Gamma^1/2 R Gamma^1/2
with eigenvalue lambda (1/s: how fast the gradient can learn that direction) it is
sigma eps / (lambda + eps): the full sigma where lambda << eps (unexcited: the estimate returns
to the prior at the rate sigma), and sigma eps / lambda -> 0 where lambda >> eps (excited: the
gradient alone decides). S is integrated directly, so no inverse is ever formed (plain
arithmetic, which also runs on the compiled backend's symbols):

    S' = -S R' S = (S - eps S Gamma^-1 S - (S Y_k^T)(S Y_k^T)^T) / T,   S(0) = Gamma / eps.

S stays symmetric positive definite and bounded, 0 < S <= Gamma / eps (R >= 0).

Lyapunov argument. The filter state S is a signal of the motion (no estimate enters it), so V2
(ABTTC, eqs. 14 + 25) and V (AJAC) keep their form; they hold theta_k_hat through
1/2 th~^T Gamma^-1 th~ (th~ = theta_k - theta_k_hat), whose rate gains, from the new term,

    sigma eps (Gamma^-1 th~)^T S (Gamma^-1 (theta_k_hat - theta_k0)).

With theta_k_hat - theta_k0 = d - th~, d = theta_k - theta_k0 (the prior's error) and
P = sigma eps Gamma^-1 S Gamma^-1 (symmetric, positive definite), this is
-th~^T P th~ + th~^T P d <= -1/2 th~^T P th~ + 1/2 d^T P d, so

    V2' <= -alpha|z1|^2 - beta|s|^2 - eta|z2|^2 - beta|Y_k th_k~|^2 - 1/2 |th_k~|_P^2
           + 1/2 |d|_P^2                                           (ABTTC; AJAC likewise)

P >= sigma eps Gamma^-1 (R_max + eps Gamma^-1)^-1 Gamma^-1 > 0 uniformly, R_max bounding
Y_k^T Y_k on the bounded motion, so the estimates are uniformly ultimately bounded (the
sigma-modification of Ioannou and Kokotovic, restricted here to the unexcited subspace), and
|d|_P is small exactly where the prior is used: P is large only along unexcited directions. When
the prior is right (d = 0) V2 is non-increasing, as without the option. The cost is the usual
one of a sigma-modification: a bias of the excited directions of order sigma eps / lambda times
the prior's error there. With the box projection, Proj is applied to the whole rate, leakage
included, and the projection module's argument holds unchanged.

State: S (nk x nk, row-major), then the prior theta_k0 (nk, rate 0: it rides in the state so the
compiled backend takes it as an input), appended to the controller's.
numpy only. Units: sigma 1/s, eps 1/s, T s; Y_k 1/s, Gamma of the kinematic law.
"""

from __future__ import annotations

import numpy as np

from adaptive_tracking.exceptions import ParameterError


class ExcitationLeakage:
    """The excitation-aware leakage of theta_k_hat toward its prior (module docstring).

    rate: sigma (1/s), the leakage rate along unexcited directions; threshold: eps (1/s), the
    learning rate below which a direction counts as unexcited; window: T (s), the forgetting
    time of the information matrix; prior: theta_k0 to leak toward (None: the controller's
    initial estimate, the user's prior)."""

    def __init__(self, rate: float = 0.05, threshold: float = 0.02, window: float = 20.0,
                 prior=None) -> None:
        for name, value in (("rate", rate), ("threshold", threshold), ("window", window)):
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"excitation leakage {name} must be > 0, got {value!r}")
        self.rate = float(rate)
        self.threshold = float(threshold)
        self.window = float(window)
        self.prior = None if prior is None else np.asarray(prior, dtype=float).ravel()

    @classmethod
    def from_text(cls, text: str) -> ExcitationLeakage:
        """"SIGMA[,EPS[,T]]" (the --kinematic-leakage flag), unset entries at their defaults."""
        try:
            values = [float(v) for v in str(text).split(",") if v.strip()]
        except ValueError as error:
            raise ParameterError(f"kinematic leakage {text!r}: give SIGMA[,EPS[,T]] as numbers "
                                 "(1/s, 1/s, s)") from error
        if not 1 <= len(values) <= 3:
            raise ParameterError(f"kinematic leakage {text!r}: give SIGMA[,EPS[,T]] (1 to 3 "
                                 "numbers)")
        return cls(*values)

    def set_up(self, n_kinematic: int, adaptation_gain, initial_estimate) -> None:
        """Sizes, the initial S = Gamma / eps and the prior (this law's, else the controller's
        initial estimate) of a controller (numbers)."""
        prior = initial_estimate if self.prior is None else self.prior
        if np.size(prior) != n_kinematic or not np.all(np.isfinite(prior)):
            raise ParameterError(f"excitation leakage prior has {np.size(prior)} entries (finite "
                                 f"numbers needed), the model has {n_kinematic} kinematic "
                                 "parameters")
        self.nk = int(n_kinematic)
        self.size = self.nk * self.nk + self.nk
        gain = np.broadcast_to(np.asarray(adaptation_gain, dtype=float), (self.nk,))
        self._start = np.concatenate((np.diag(gain / self.threshold).ravel(),
                                      np.asarray(prior, dtype=float).ravel()))

    def initial_state(self) -> np.ndarray:
        return self._start.copy()

    def split(self, filters: np.ndarray):
        """(S (nk, nk), prior (nk,)) from the option's slice of the controller state."""
        block = self.nk * self.nk
        return filters[:block].reshape(self.nk, self.nk), filters[block:]

    def leakage_and_rates(self, Y_k, theta_k_hat, inverse_gain, filters):
        """(sigma eps S Gamma^-1 (theta_k_hat - theta_k0), the rates of [S, prior]);
        inverse_gain: Gamma^-1 (the controller's, diagonal as a vector)."""
        S, prior = self.split(filters)
        eps = self.threshold
        leakage = (self.rate * eps) * S.dot(inverse_gain * (theta_k_hat - prior))
        SY = S.dot(Y_k.T)  # S Y_k^T (nk, m)
        dS = (S - eps * (S * inverse_gain).dot(S) - SY.dot(SY.T)) * (1.0 / self.window)
        return leakage, np.concatenate((dS.ravel(), 0.0 * prior))

    def information(self, filters, inverse_gain) -> np.ndarray:
        """R = S^-1 - eps Gamma^-1, the filtered information matrix (numbers; for analysis)."""
        S, _ = self.split(np.asarray(filters, dtype=float))
        return np.linalg.inv(S) - self.threshold * np.diag(inverse_gain)

    def describe(self) -> dict:
        return {"rate_1_s": self.rate, "threshold_1_s": self.threshold, "window_s": self.window}


__all__ = ["ExcitationLeakage"]
