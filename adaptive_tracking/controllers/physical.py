"""Physically consistent adaptation: the dynamic estimate adapted in the FULL per-link parameters
with the natural (log-det Bregman) law of Lee, Wensing and Park (2018, "Natural adaptive
control"), so that every link's estimate is physical at every tick.

Parameters. pi = [pi_1, ..., pi_L, x] with pi_i = [m, h_x, h_y, h_z, I_xx, I_xy, I_yy, I_xz,
I_yz, I_zz] of link i (Pinocchio's order, inertia about the joint frame's origin, h = m c) and x
the per-joint terms (armature, viscous, Coulomb, dynamics.JointTerms). The controllers keep
reading the base parameters theta_d_hat = E pi_hat (dynamics.DynamicRegressor.E): Y_d(base) E
is the full regressor, so Y_d theta_d_hat = Y_full pi_hat and the torque laws are unchanged.

Physical set. Link i is physical iff its pseudo-inertia

    J_i = [[Sigma, h], [h^T, m]],   Sigma = 1/2 tr(I) 1 - I    (4 x 4)

is positive definite (Wensing, Kim, Slotine 2017; this implies m > 0 and the triangle
inequalities of the rotational inertia about the centre of mass); joint terms are physical iff
x >= 0. J_i is linear in pi_i, and for the gradient g_i = (Y_full^T e)_i of a link (e the
velocity error: ABTTC's z2, AJAC's s) the symmetric G_i with tr(G_i J_i(p)) = g_i^T p for every p
is

    G_i = [[tr(S) 1 - S, g_h / 2], [g_h^T / 2, g_m]],   S = the symmetric matrix of g_I
                                                        (diagonal g_xx, g_yy, g_zz; off-diagonal
                                                        half of g_xy, g_xz, g_yz).

The law (replacing eq. 30 of ABTTC and AJAC's theta_d law; `rate`):

    J_i' = -J_i H_i J_i,     H_i = gamma_i G_i + kappa_i (J0_i^-1 - J_i^-1)
    x'   = Proj_{x >= 0}( -gamma_x g_x + kappa_x (x0 - x) )

gamma_i > 0 (one per link), gamma_x > 0 (one per joint term), kappa >= 0 the leakage toward the
prior pi0 (the nominal URDF, with its stated uncertainty in gamma). -J H J is the natural
gradient of the log-det metric (the inverse of the Hessian of F(J) = -log det J applied to H).

Lyapunov argument. The divergence D(J*||J) = log det J - log det J* + tr(J^-1 J*) - 4 >= 0 (zero
only at J = J*) replaces 1/2 th_d~^T Gamma_d^-1 th_d~ in ABTTC's V2 and AJAC's V:

    V_d = sum_i D(J*_i || J_i) / gamma_i + sum_x (x* - x)^2 / (2 gamma_x)

where pi* is any physical full vector with E pi* = the true base parameters (the truth's own
links). Along the law, dD/dt = -tr(J^-1 J' J^-1 (J* - J)) = gamma_i tr(G_i J~_i) = gamma_i g_i^T
pi~_i plus, from the leakage, kappa_i <grad F(J) - grad F(J0), J* - J> = kappa_i (D(J*||J0) -
D(J*||J) - D(J||J0)) (the three-point identity of Bregman divergences). Hence

    V_d' = g^T pi~ - sum_i (kappa_i / gamma_i) (D(J*_i||J_i) + D(J_i||J0_i) - D(J*_i||J0_i))
           - (leakage and projection terms of x, <= 0 up to the same kind of residual)

and g^T pi~ = e^T Y_full pi~ = e^T Y_d th_d~ is exactly the term that 1/2 th_d~^T Gamma_d^-1
th_d~ contributed to V2' (ABTTC) and V' (AJAC): it cancels the closed loop's e^T Y_d th_d~, and
V2' <= -alpha|z1|^2 - beta|s|^2 - eta|z2|^2 - beta|Y_k th_k~|^2 (AJAC: V' <= -s^T K s - ...)
holds unchanged with kappa = 0. With kappa > 0 it holds up to -(kappa/gamma) (D(J*||J) -
D(J*||J0)): the estimates are ultimately bounded around the prior, as with the sigma
modification it replaces. The projection of x onto x >= 0 keeps the classic property
(x~ (r - Proj r) <= 0 for a truth x* >= 0, here including x* = 0, a frictionless joint).

Discrete time (`step` T > 0, the sampled controller's period, which advances the state by
T * rate): the rate returned is that of the second-order update

    J_{k+1} = J - T J H J + T^2 / 2 J H J H J = J^1/2 (1 - B + B^2 / 2) J^1/2,  B = T J^1/2 H J^1/2,

which is positive definite for ANY step because 1 - b + b^2 / 2 = ((b - 1)^2 + 1) / 2 > 0 (it
agrees with the exponential map J^1/2 exp(-B) J^1/2 to second order and needs no
eigen-decomposition), and x_{k+1} = max(x + T r, 0), the exact projection. With T = 0 the rate
is the continuous law itself (what the Lyapunov tests integrate with RK4).

Step limit (T > 0 only). The natural law is relative: a large gradient grows J geometrically
(1 - b + b^2 / 2 is 61 at b = -10), and an estimate that gets heavier adapts faster. Where one
step would change J by more than `max_step_change` (||B||_F > 0.5 by default: J's eigenvalues
move by a factor within [0.625, 1.625]), H is scaled down to that size for that link and step.
This is a positive scaling of the rate (the estimate still descends the same divergence), it is
inactive whenever the sampling resolves the law, and it keeps the start-up transient (the
first ticks, when z2 is largest) from throwing a light link's estimate far out.

Links whose nominal pseudo-inertia is not positive definite (a massless link) cannot start on
the physical set: they are frozen (gamma_i = 0, not adapted) and listed by `describe()`.

The compiled backend runs this very `rate` on object arrays of CasADi symbols: the formulas
keep the entries' type (`pseudo_inertia`, `gradient_matrix`, `link_parameters`), the law's
numbers can be given as inputs (`law_inputs`, `with_law_inputs`) and its few elementwise
operations beyond arithmetic (np.minimum, np.maximum, `stop_at_floor`) replaced
(`with_operations`); on numbers nothing changes, bit for bit.

numpy only (controllers know no Pinocchio). Units: kg, kg m, kg m^2, N m s/rad, N m, s.
"""

from __future__ import annotations

import copy as _copy

import numpy as np

from adaptive_tracking.exceptions import ParameterError

LINK_PARAMETERS = 10


def _entries(values) -> np.ndarray:
    """values as a float array, or as they are when they hold objects (the compiled backend's
    symbols: the formulas below then build object arrays of expressions)."""
    values = np.asarray(values)
    return values if values.dtype == object else values.astype(float, copy=False)


def pseudo_inertia(links: np.ndarray) -> np.ndarray:
    """(..., 4, 4) pseudo-inertias of link parameter rows (..., 10) (numbers, or an object array
    of symbols)."""
    links = _entries(links)
    m = links[..., 0]
    h = links[..., 1:4]
    ixx, ixy, iyy, ixz, iyz, izz = (links[..., 4 + k] for k in range(6))
    half_trace = 0.5 * (ixx + iyy + izz)
    J = np.empty(links.shape[:-1] + (4, 4), dtype=links.dtype)
    J[..., 0, 0] = half_trace - ixx
    J[..., 1, 1] = half_trace - iyy
    J[..., 2, 2] = half_trace - izz
    J[..., 0, 1] = J[..., 1, 0] = -ixy
    J[..., 0, 2] = J[..., 2, 0] = -ixz
    J[..., 1, 2] = J[..., 2, 1] = -iyz
    J[..., :3, 3] = h
    J[..., 3, :3] = h
    J[..., 3, 3] = m
    return J


def link_parameters(J: np.ndarray) -> np.ndarray:
    """The inverse of `pseudo_inertia`: (..., 10) rows from (..., 4, 4) (symmetric) matrices."""
    sigma = J[..., :3, :3]
    trace = np.trace(sigma, axis1=-2, axis2=-1)
    out = np.empty(J.shape[:-2] + (LINK_PARAMETERS,), dtype=J.dtype)
    out[..., 0] = J[..., 3, 3]
    out[..., 1:4] = 0.5 * (J[..., :3, 3] + J[..., 3, :3])
    out[..., 4] = trace - sigma[..., 0, 0]
    out[..., 5] = -0.5 * (sigma[..., 0, 1] + sigma[..., 1, 0])
    out[..., 6] = trace - sigma[..., 1, 1]
    out[..., 7] = -0.5 * (sigma[..., 0, 2] + sigma[..., 2, 0])
    out[..., 8] = -0.5 * (sigma[..., 1, 2] + sigma[..., 2, 1])
    out[..., 9] = trace - sigma[..., 2, 2]
    return out


def gradient_matrix(gradients: np.ndarray) -> np.ndarray:
    """(..., 4, 4) symmetric G with tr(G J(p)) = g^T p for every p, from gradient rows (..., 10)
    (module docstring)."""
    g = _entries(gradients)
    S = np.empty(g.shape[:-1] + (3, 3), dtype=g.dtype)
    S[..., 0, 0], S[..., 1, 1], S[..., 2, 2] = g[..., 4], g[..., 6], g[..., 9]
    S[..., 0, 1] = S[..., 1, 0] = 0.5 * g[..., 5]
    S[..., 0, 2] = S[..., 2, 0] = 0.5 * g[..., 7]
    S[..., 1, 2] = S[..., 2, 1] = 0.5 * g[..., 8]
    G = np.empty(g.shape[:-1] + (4, 4), dtype=g.dtype)
    G[..., :3, :3] = -S
    trace = g[..., 4] + g[..., 6] + g[..., 9]
    for k in range(3):
        G[..., k, k] += trace
    G[..., :3, 3] = 0.5 * g[..., 1:4]
    G[..., 3, :3] = 0.5 * g[..., 1:4]
    G[..., 3, 3] = g[..., 0]
    return G


def is_positive_definite(J: np.ndarray) -> np.ndarray:
    """Per matrix of a (..., k, k) stack: is it (numerically) positive definite?"""
    J = np.asarray(J, dtype=float)
    return np.linalg.eigvalsh(0.5 * (J + np.swapaxes(J, -1, -2)))[..., 0] > 0.0


def log_det_divergence(J_true: np.ndarray, J: np.ndarray) -> np.ndarray:
    """D(J*||J) = log det J - log det J* + tr(J^-1 J*) - k per matrix of two (..., k, k) stacks;
    NaN where either is not positive definite (the divergence is then not defined: a truth on
    the boundary of the physical set, such as a flat lamina link, has D = infinity)."""
    k = J.shape[-1]
    sign, logdet = np.linalg.slogdet(J)
    sign_true, logdet_true = np.linalg.slogdet(J_true)
    good = (sign > 0) & (sign_true > 0) & is_positive_definite(J) & is_positive_definite(J_true)
    safe = np.where(good[..., None, None], J, np.eye(k))
    trace = np.trace(np.linalg.solve(safe, J_true), axis1=-2, axis2=-1)
    with np.errstate(invalid="ignore"):
        return np.where(good, logdet - logdet_true + trace - k, np.nan)


class PhysicalAdaptation:
    """The natural adaptation law on full parameters (module docstring).

    regrouping: E (n_base, n_full) with theta_base = E pi; links: the number L of link blocks
    (the first 10 L full entries), the rest being joint terms; pi0: the initial full estimate
    (physical); prior: the leakage's centre (default pi0); gamma_links (L,), gamma_terms
    (n_full - 10 L,): adaptation gains (> 0; a link whose start is not physical is frozen);
    leakage: kappa (1/s, >= 0, scalar or per link) for the links, leakage_terms for the joint
    terms; step: T (s) of the discrete update (0: the continuous law); names: the full
    parameter names (messages)."""

    def __init__(self, regrouping, links: int, pi0, gamma_links, gamma_terms=(), prior=None,
                 leakage=0.0, leakage_terms=0.0, step: float = 0.0, names=None,
                 max_step_change: float = 0.5) -> None:
        self.E = np.asarray(regrouping, dtype=float)
        self.n_base, self.n_full = self.E.shape
        self.links = int(links)
        self.n_terms = self.n_full - LINK_PARAMETERS * self.links
        if self.n_terms < 0:
            raise ParameterError(f"{links} links need {LINK_PARAMETERS * links} full parameters, "
                                 f"the regrouping has {self.n_full}")
        self.names = list(names) if names is not None else [str(i) for i in range(self.n_full)]
        self.pi0 = self._vector("pi0", pi0, self.n_full)
        self.prior = self.pi0.copy() if prior is None else self._vector("prior", prior, self.n_full)
        self.gamma_links = self._vector("gamma_links", gamma_links, self.links, broadcast=True)
        self.gamma_terms = self._vector("gamma_terms", gamma_terms, self.n_terms, broadcast=True)
        self.kappa = self._vector("leakage", leakage, self.links, broadcast=True)
        self.kappa_terms = self._vector("leakage_terms", leakage_terms, self.n_terms,
                                        broadcast=True)
        if np.any(self.gamma_links < 0) or np.any(self.gamma_terms <= 0) or np.any(
                self.kappa < 0) or np.any(self.kappa_terms < 0):
            raise ParameterError("adaptation gains must be > 0 and leakages >= 0")
        if not (np.isfinite(step) and step >= 0):
            raise ParameterError(f"step must be a period >= 0 s, got {step!r}")
        self.step = float(step)
        if not (np.isfinite(max_step_change) and max_step_change > 0):
            raise ParameterError(f"max_step_change must be > 0, got {max_step_change!r}")
        self.max_step_change = float(max_step_change)
        terms0 = self.pi0[LINK_PARAMETERS * self.links:]
        if np.any(terms0 < 0):
            bad = [self.names[LINK_PARAMETERS * self.links + i] for i in np.flatnonzero(terms0 < 0)]
            raise ParameterError(f"the initial joint terms {', '.join(bad[:5])} are negative: "
                                 "the physical law needs them >= 0")
        J0 = pseudo_inertia(self._link_rows(self.pi0))
        physical = is_positive_definite(J0) if self.links else np.zeros(0, bool)
        # a link that cannot start on the physical set is frozen (docstring)
        self.frozen = np.flatnonzero(~physical)
        self.gamma_links = np.where(physical, self.gamma_links, 0.0)
        self.kappa = np.where(physical, self.kappa, 0.0)
        self._adapted = np.flatnonzero(physical)
        prior_J = pseudo_inertia(self._link_rows(self.prior))
        if not np.all(is_positive_definite(prior_J[self._adapted])):
            raise ParameterError("the prior of the physical law is not physical on every adapted link")
        self._split = LINK_PARAMETERS * self.links
        # the structure of `rate` (which branches it takes); the numbers it reads are
        # `law_inputs()`
        self._use_leakage = bool(np.any(self.kappa > 0))
        self._discrete = self.step > 0
        self._identity = np.eye(4)
        self._floor_shrink = 1.0 - 8.0 * np.finfo(float).eps
        self._set_law_constants(
            self.gamma_links[self._adapted, None, None], self.kappa[self._adapted, None, None],
            np.linalg.inv(prior_J[self._adapted]), self.gamma_terms, self.kappa_terms,
            self.prior[self._split:], self.step, self.max_step_change)

    def _set_law_constants(self, gamma_adapted, kappa_adapted, prior_inverse, gamma_terms,
                           kappa_terms, prior_terms, step, max_step_change) -> None:
        """The numbers `rate` reads, and what it derives from them (numbers or symbols)."""
        self._gamma_adapted, self._kappa_adapted = gamma_adapted, kappa_adapted
        self._prior_inverse = prior_inverse
        self._gamma_terms, self._kappa_terms, self._prior_terms = (gamma_terms, kappa_terms,
                                                                   prior_terms)
        self._step, self._max_step_change = step, max_step_change
        self._half_step = 0.5 * step
        self._inverse_step = 1.0 / step if self._discrete else 0.0

    def _vector(self, name, value, size, broadcast=False):
        array = np.array(value, dtype=float).ravel()
        if broadcast and array.size == 1:
            array = np.full(size, float(array[0]))
        if array.size != size or not np.all(np.isfinite(array)):
            raise ParameterError(f"{name} must be {size} finite numbers, got {array.size}")
        return array

    def _link_rows(self, pi):
        return np.asarray(pi)[: LINK_PARAMETERS * self.links].reshape(self.links, LINK_PARAMETERS)

    # ------------------------------------------------------------------ the law

    def base(self, pi: np.ndarray) -> np.ndarray:
        """theta_base = E pi."""
        return self.E @ pi

    def full_gradient(self, base_gradient: np.ndarray) -> np.ndarray:
        """g = Y_full^T e = E^T (Y_d^T e) from the base one."""
        return base_gradient @ self.E

    # the elementwise operations `rate` needs beyond arithmetic, numpy's own; the compiled
    # backend gives a copy their symbolic forms (`with_law_inputs`, `with_operations`)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)

    @staticmethod
    def stop_at_floor(x, r):
        """r, zero where x <= 0 and r < 0 (the continuous law's projection onto x >= 0)."""
        return np.where((x <= 0.0) & (r < 0.0), 0.0, r)

    def rate(self, pi: np.ndarray, base_gradient: np.ndarray) -> np.ndarray:
        """pi' of the law (module docstring) for the base gradient Y_d^T e (numbers, or, on a
        copy from `with_law_inputs`, object arrays of symbols)."""
        g = self.full_gradient(base_gradient)
        out = np.zeros(self.n_full, dtype=g.dtype)
        split = self._split
        if self._adapted.size:
            adapted = self._adapted
            J = pseudo_inertia(self._link_rows(pi)[adapted])
            # J H = gamma J G + kappa (J J0^-1 - 1): no inverse of J (which may be near singular)
            JH = J @ (self._gamma_adapted * gradient_matrix(
                g[:split].reshape(self.links, LINK_PARAMETERS)[adapted]))
            if self._use_leakage:
                JH = JH + self._kappa_adapted * (J @ self._prior_inverse - self._identity)
            if self._discrete:
                # the step limit: ||B||_F = T sqrt(tr(J H J H)) at most `max_step_change`
                size = self._step * np.sqrt(np.abs(np.einsum("kij,kji->k", JH, JH)))
                scale = self.minimum(1.0, self._max_step_change / self.maximum(size, 1e-300))
                JH = JH * scale[:, None, None]
            JHJ = JH @ J
            rate_J = -JHJ
            if self._discrete:
                rate_J = rate_J + self._half_step * (JH @ JHJ)
            rows = out[:split].reshape(self.links, LINK_PARAMETERS)
            rows[adapted] = link_parameters(rate_J)
        if self.n_terms:
            x = pi[split:]
            r = -self._gamma_terms * g[split:] + self._kappa_terms * (self._prior_terms - x)
            if self._discrete:
                # x + T r = max(x + T r, 0); the floor is shrunk by a few ulps so that the
                # state's own x + T * (-x / T) cannot round to a negative number
                r = self.maximum(r, -(x * self._inverse_step) * self._floor_shrink)
            else:
                r = self.stop_at_floor(x, r)
            out[split:] = r
        return out

    # ------------------------------------------------------------------ the law's numbers

    def law_input_size(self) -> int:
        """The length of `law_inputs()`."""
        adapted = self._adapted.size
        return 2 * adapted + 16 * adapted + 3 * self.n_terms + 2

    def law_inputs(self) -> np.ndarray:
        """The numbers `rate` reads, one vector: [gamma of the adapted links, their kappa, their
        prior's inverse pseudo-inertias (16 each, row-major), gamma_terms, kappa_terms, the
        prior's joint terms, T, max_step_change]. What `rate` compiles in is the rest: which
        links are adapted, the regrouping E, whether there is leakage and whether T > 0
        (`structure()`)."""
        return np.concatenate([np.ravel(self._gamma_adapted), np.ravel(self._kappa_adapted),
                               np.ravel(self._prior_inverse), self._gamma_terms,
                               self._kappa_terms, self._prior_terms,
                               [self._step, self._max_step_change]]).astype(float)

    def with_law_inputs(self, values):
        """A copy whose `rate` reads `values` (laid out as `law_inputs()`; numbers or an object
        array of symbols) instead of its own numbers; the structure stays this law's."""
        values = np.asarray(values)
        if values.shape != (self.law_input_size(),):
            raise ParameterError(f"the physical law reads {self.law_input_size()} numbers, "
                                 f"got {values.shape}")
        adapted, terms = self._adapted.size, self.n_terms
        cuts = np.cumsum([adapted, adapted, 16 * adapted, terms, terms, terms, 1])
        gamma, kappa, inverse, gamma_terms, kappa_terms, prior_terms, step, change = np.split(
            values, cuts)
        copy = _copy.copy(self)
        copy._set_law_constants(gamma.reshape(adapted, 1, 1), kappa.reshape(adapted, 1, 1),
                                inverse.reshape(adapted, 4, 4), gamma_terms, kappa_terms,
                                prior_terms, step, change)  # T and the limit as (1,)
        return copy

    def with_operations(self, minimum, maximum, stop_at_floor):
        """A copy whose `rate` uses these elementwise operations (the symbolic forms of
        np.minimum, np.maximum and `stop_at_floor`)."""
        copy = _copy.copy(self)
        copy.minimum, copy.maximum, copy.stop_at_floor = minimum, maximum, stop_at_floor
        return copy

    def structure(self) -> dict:
        """What `rate` compiles in (JSON-safe): the regrouping, the adapted links, the sizes
        and the branches taken (leakage, T > 0)."""
        return {"links": self.links, "n_terms": self.n_terms,
                "adapted": self._adapted.tolist(), "leakage": self._use_leakage,
                "discrete": bool(self._discrete), "regrouping": self.E.tolist()}

    # ------------------------------------------------------------------ analysis

    def divergence(self, pi_true: np.ndarray, pi: np.ndarray):
        """V_d = sum_i D(J*_i||J_i) / gamma_i + sum_x (x* - x)^2 / (2 gamma_x) (adapted links);
        a float for one estimate pi (n_full,), an array for a stack of them (..., n_full)."""
        pi = np.asarray(pi, dtype=float)
        adapted = self._adapted
        total = np.zeros(pi.shape[:-1])
        if adapted.size:
            J_true = pseudo_inertia(self._link_rows(pi_true)[adapted])
            rows = pi[..., :self._split].reshape(pi.shape[:-1] + (self.links, LINK_PARAMETERS))
            J = pseudo_inertia(rows[..., adapted, :])
            total = total + np.sum(log_det_divergence(J_true, J) / self.gamma_links[adapted],
                                   axis=-1)
        if self.n_terms:
            error = np.asarray(pi_true)[self._split:] - pi[..., self._split:]
            total = total + np.sum(error**2 / (2.0 * self.gamma_terms), axis=-1)
        return float(total) if pi.ndim == 1 else total

    def physical(self, pi: np.ndarray) -> bool:
        """Is every link's pseudo-inertia positive definite and every joint term >= 0?"""
        links_ok = bool(np.all(is_positive_definite(pseudo_inertia(self._link_rows(pi))[self._adapted])))
        return links_ok and bool(np.all(np.asarray(pi)[self._split:] >= 0.0))

    def link_minimum_eigenvalues(self, pi: np.ndarray) -> np.ndarray:
        """Smallest eigenvalue of each link's pseudo-inertia (kg m^2), shape (L,)."""
        return np.linalg.eigvalsh(pseudo_inertia(self._link_rows(pi)))[:, 0]

    def describe(self) -> dict:
        return {
            "law": "natural (log-det Bregman) on full link parameters",
            "gamma_links": self.gamma_links.tolist(),
            "gamma_terms": self.gamma_terms.tolist(),
            "leakage_links": self.kappa.tolist(),
            "leakage_terms": self.kappa_terms.tolist(),
            "step_s": self.step,
            "max_step_change": self.max_step_change,
            "frozen_links": [int(i) for i in self.frozen],
        }


__all__ = ["PhysicalAdaptation", "gradient_matrix", "is_positive_definite", "link_parameters",
           "log_det_divergence", "pseudo_inertia"]
