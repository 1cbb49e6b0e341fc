"""What every controller shares: the measurement it receives, the reference it tracks, and the
pure step interface the simulator integrates.

A controller knows only a `ControlModel` (structure, regressors, estimated kinematics) and its own
estimates; it never sees the truth. `output(t, measurement, reference, state)` returns the joint
torque and the time derivative of the controller state, and mutates nothing, so the simulator
can integrate the controller state together with the plant (RK4) or sample it (digital).
`lyapunov(...)` evaluates the controller's Lyapunov function; the simulator passes the truth
(true inertia matrix and parameters) to it, for monitoring only.

q is the model's configuration (nq entries: a continuous joint is (cos, sin)); q' and tau have
n entries.

Units: q in rad (or m), q' in rad/s, x in m, x' in m/s, x'' in m/s^2, tau in N m (or N).

This module is long because the pieces both controllers share live together: the measurement
and reference types, the null-space posture with its joint-limit term, the right-inverse paths,
and the physical, composite and kinematic (prediction error, excitation-aware leakage) options'
plumbing that both laws call.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from adaptive_tracking.model.control_model import ControlModel
from adaptive_tracking.controllers.task import task_of
from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.controllers.inverse import Factorization, RightInverse


@dataclass(slots=True)
class Measurement:
    """What the controller measures: joint configuration q (nq,), velocity q' (n,) from encoders, and
    the task position x (m,) and velocity x' (m,) of the TRUE task frame (camera).
    Not frozen (a frozen dataclass costs 5x more to build, and one is built per evaluation);
    treat it as read-only."""

    q: np.ndarray
    dq: np.ndarray
    x: np.ndarray
    dx: np.ndarray
    # pose tasks: the world rotation R (3, 3) of the TRUE task frame; x then holds the
    # position rows and dx [position rows; world angular velocity] (`controllers.task`)
    rotation: np.ndarray | None = None


@dataclass(slots=True)
class Reference:
    """Desired task position x_d (m,), velocity x_d' and acceleration x_d''. Pose tasks:
    `rotation` is R_d, and dx, ddx end with the desired angular velocity and acceleration."""

    x: np.ndarray
    dx: np.ndarray
    ddx: np.ndarray
    rotation: np.ndarray | None = None


def _ramp(x):
    """max(x, 0) written with abs only, so that CasADi's symbols go through it as numbers do."""
    return 0.5 * (x + abs(x))


@dataclass(frozen=True)
class JointLimitTerm:
    """Joint-limit avoidance inside the null-space posture: a joint velocity that pushes each
    limited joint back toward the middle of its range once it enters the outer `zone` of it.

    With s_i = (q_i - m_i) / h_i the joint's normalized position (m_i the middle of [lower_i,
    upper_i], h_i the half range; s = +-1 at the limits) and s0 = 1 - zone, the velocity is

        g_i = -gain h_i ((max(s_i - s0, 0))^2 - (max(-s_i - s0, 0))^2) / zone^2,

    the negative gradient of the barrier B = gain h_i^2 sum_i (max(|s_i| - s0, 0))^3 / (3 zone^2):
    zero inside the middle of the range, -gain h_i (toward the middle, rad/s or m/s) at a
    limit, continuously differentiable, so its rate g_i' = -gain (2 max(|s_i| - s0, 0) /
    zone^2) q_i' is exact and continuous. Continuous joints and joints without limits have
    weight 0. gain in 1/s; zone a fraction of the half range in (0, 1].
    """

    lower: np.ndarray  # (n,) readable limits, rad or m
    upper: np.ndarray
    q_index: np.ndarray  # (n,) entry of q holding each readable coordinate
    weight: np.ndarray  # (n,) 1 on limited joints, 0 elsewhere
    gain: float = 1.0
    zone: float = 0.2

    def __post_init__(self) -> None:
        lower = np.asarray(self.lower, dtype=float).ravel()
        upper = np.asarray(self.upper, dtype=float).ravel()
        weight = np.asarray(self.weight, dtype=float).ravel()
        index = np.asarray(self.q_index, dtype=int).ravel()
        if not (lower.size == upper.size == weight.size == index.size):
            raise ParameterError("joint-limit term: lower, upper, weight and q_index must have "
                                 "one entry per joint")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(upper > lower)):
            raise ParameterError("joint-limit term: limits must be finite with upper > lower")
        if not (np.isfinite(self.gain) and self.gain >= 0):
            raise ParameterError(f"joint-limit gain={self.gain!r} must be finite and >= 0 (1/s)")
        if not 0 < self.zone <= 1:
            raise ParameterError(f"joint-limit zone={self.zone!r} must be in (0, 1]")
        for name, value in (("lower", lower), ("upper", upper), ("weight", weight),
                            ("q_index", index)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "gain", float(self.gain))
        object.__setattr__(self, "zone", float(self.zone))
        # constants of velocity_with_rate, formed once (it runs at every evaluation)
        half = 0.5 * (upper - lower)
        scale = self.gain * weight / self.zone ** 2
        object.__setattr__(self, "_middle", 0.5 * (upper + lower))
        object.__setattr__(self, "_inverse_half", 1.0 / half)
        object.__setattr__(self, "_velocity_scale", -scale * half)
        object.__setattr__(self, "_rate_scale", -2.0 * scale)
        object.__setattr__(self, "_in_order", bool(np.array_equal(index, np.arange(index.size))))

    @classmethod
    def of_coordinates(cls, coordinates, gain: float = 1.0, zone: float = 0.2
                       ) -> JointLimitTerm | None:
        """The term of a model's `JointCoordinates` (its limited joints), or None when no joint
        has limits or the gain is 0."""
        limited = np.asarray(coordinates.limited, dtype=bool)
        if gain == 0 or not limited.any():
            return None
        return cls(lower=coordinates.lower, upper=coordinates.upper, q_index=coordinates.q_index,
                   weight=limited.astype(float), gain=gain, zone=zone)

    def velocity_with_rate(self, q, dq):
        """(g (n,), g' (n,)) at (q, q') (class docstring)."""
        angles = q if self._in_order and len(q) == self.q_index.size else q[self.q_index]
        s = (angles - self._middle) * self._inverse_half
        s0 = 1.0 - self.zone
        if isinstance(s, np.ndarray) and s.dtype != object:
            over, under = np.maximum(s - s0, 0.0), np.maximum(-s - s0, 0.0)
        else:  # symbols (the compiled backend): max written with abs
            over, under = _ramp(s - s0), _ramp(-s - s0)
        velocity = self._velocity_scale * (over * over - under * under)
        rate = self._rate_scale * (over + under) * dq
        return velocity, rate

    def describe(self) -> dict:
        return {"gain": self.gain, "zone": self.zone,
                "limited_joints": int(np.count_nonzero(self.weight))}


@dataclass(frozen=True)
class NullSpacePosture:
    """Secondary task for redundant arms: add (I - J^+ J) p to the reference joint velocity,
    with p = k0 (q_rest - q) + g(q), g the optional `JointLimitTerm` (a push off the joint
    limits). J_hat times it is 0, so J_hat phi = x_d' - alpha z1 still holds and every proof is
    kept; its rate (with p' = -k0 q' + g') enters phi'. k0 in 1/s (scalar or per joint).

    What the limit term does to the Lyapunov functions: nothing in task space (V1 and its
    derivative see J_hat phi only, which the term does not change); in V2 it changes phi, hence
    z2 = q' - phi and the torque that drives z2 to zero, but not the proof: the derivative of
    V2 is the same expression in z1, z2 and the estimation errors as without it, because the
    proof uses only J_hat phi = x_d' - alpha z1 and the exact phi', and g is C1 with its exact
    rate in phi'. So V2 is non-increasing wherever it was; what the term costs is joint effort
    (near a limit, z2 asks for the self-motion away from it)."""

    q_rest: np.ndarray
    k0: float | np.ndarray = 1.0
    limits: JointLimitTerm | None = None

    def __post_init__(self) -> None:
        q_rest = np.asarray(self.q_rest, dtype=float).ravel()
        k0 = np.asarray(self.k0, dtype=float)
        if not np.all(np.isfinite(q_rest)):
            raise ParameterError(f"null-space posture q_rest={self.q_rest!r} is not finite")
        if not np.all(np.isfinite(k0)) or np.any(k0 < 0):
            raise ParameterError(f"null-space posture gain k0={self.k0!r} must be finite and >= 0")
        object.__setattr__(self, "q_rest", q_rest)
        object.__setattr__(self, "k0", k0 if k0.ndim else float(k0))

    def check(self, n: int, nq: int | None = None) -> None:
        """q_rest must be a configuration of the robot (nq entries), k0 scalar or per joint."""
        nq = n if nq is None else nq
        if self.q_rest.size != nq:
            what = f"{n} joints" if nq == n else f"configurations of {nq} entries"
            raise ParameterError(f"null-space posture q_rest has {self.q_rest.size} entries, robot has {what}")
        if np.ndim(self.k0) and np.size(self.k0) != n:
            raise ParameterError(f"null-space posture k0 has {np.size(self.k0)} entries, robot has {n} joints")
        if self.limits is not None and (self.limits.weight.size != n
                                        or np.any(self.limits.q_index >= nq)):
            raise ParameterError(f"joint-limit term has {self.limits.weight.size} joints, robot "
                                 f"has {n}")

    def displacement(self, q: np.ndarray, difference=None) -> np.ndarray:
        """The tangent vector from q to q_rest (q_rest - q; `difference(q, q_rest)` of the
        model on a configuration with continuous joints, so a joint is pulled the short way)."""
        return self.q_rest - q if difference is None else difference(q, self.q_rest)

    def velocity_with_rate(self, q, dq, difference=None):
        """(p, p'): p = k0 (q_rest (-) q) + g(q), p' = -k0 q' + g' (g: the limit term)."""
        p = self.k0 * self.displacement(q, difference)
        dp = -self.k0 * dq
        if self.limits is not None:
            push, push_rate = self.limits.velocity_with_rate(q, dq)
            p, dp = p + push, dp + push_rate
        return p, dp

    def term_with_rate(
        self, factorization: Factorization, q: np.ndarray, dq: np.ndarray, difference=None
    ) -> tuple[np.ndarray, np.ndarray]:
        """((I - J^+ J) p, its rate) for p, p' of `velocity_with_rate`."""
        return factorization.nullspace_with_rate(*self.velocity_with_rate(q, dq, difference))

    def term(self, factorization: Factorization, q: np.ndarray, difference=None) -> np.ndarray:
        p, _ = self.velocity_with_rate(q, np.zeros(factorization.J.shape[1]), difference)
        return p - factorization.apply(factorization.J @ p)


def jacobian_and_rate_of(model):
    """(J, J') in one call: the model's own `jacobian_and_rate` when it has one (one pass over
    the kinematics), else `jacobian` then `jacobian_rate`."""
    combined = getattr(model, "jacobian_and_rate", None)
    if combined is not None:
        return combined

    def separate(q, dq, theta_k, dtheta_k):
        return model.jacobian(q, theta_k), model.jacobian_rate(q, dq, theta_k, dtheta_k)

    return separate


def parameter_vector(name: str, value, size: int) -> np.ndarray:
    """A finite float vector of exactly `size` entries, or ParameterError naming it."""
    try:
        array = np.array(value, dtype=float).ravel()
    except (TypeError, ValueError) as error:
        raise ParameterError(f"{name}={value!r} is not a vector of numbers") from error
    if array.size != size:
        raise ParameterError(f"{name} has {array.size} entries, the model has {size}")
    if not np.all(np.isfinite(array)):
        raise ParameterError(f"{name}={array.tolist()} is not finite")
    return array


class Controller(ABC):
    """Interface the simulator uses. Subclasses define the state layout and the laws.

    `capabilities` names the optional analyses a controller offers (metrics ask for them
    instead of comparing names): "theorem1_bound" (``int |z1|^2 <= V(0) / alpha``) and
    "guaranteed_l2_gain" (the L2 gain its gains guarantee)."""

    name: str = "controller"
    capabilities: frozenset[str] = frozenset()

    def __init__(self, model: ControlModel) -> None:
        for attribute in ("n", "m", "n_kinematic", "n_dynamic"):
            if not hasattr(model, attribute):
                raise ParameterError(f"{type(model).__name__} is not a ControlModel (no {attribute!r})")
        self.model = model
        self.n = int(model.n)
        self.nq = int(getattr(model, "nq", model.n))
        self.m = int(model.m)
        self.task = task_of(model)  # position task (the paper's) or pose task
        self.n_kinematic = int(model.n_kinematic)
        self.n_dynamic = int(model.n_dynamic)

    def _set_up_estimates_and_inverse(
        self, theta_k0, theta_d0, inverse, posture: NullSpacePosture | None
    ) -> None:
        """What ABTTC and AJAC set up alike: the checked initial estimates theta_k_hat(0),
        theta_d_hat(0), the right inverse J_hat^+ (default RightInverse), the optional null-space
        posture, and the per-step kinematics call J_hat, J_hat' of the model."""
        self.theta_k0 = parameter_vector("theta_k0", theta_k0, self.n_kinematic)
        self.theta_d0 = parameter_vector("theta_d0", theta_d0, self.n_dynamic)
        self.inverse = inverse if inverse is not None else RightInverse()
        if posture is not None:
            posture.check(self.n, self.nq)
        self.posture = posture
        # On configurations with continuous joints the posture error is the model's
        # difference (the short way round); elsewhere plain subtraction.
        self._difference = self.model.difference if self.nq != self.n else None
        self._jacobian_and_rate = jacobian_and_rate_of(self.model)
        self.choose_inverse_path()

    def choose_inverse_path(self) -> None:
        """J_hat^+ w and its rate without a Factorization object when the inverse offers
        `solve_with_rate` (the per-step case; with a posture term, one solve of the shifted
        rate), else through its Factorization. Chosen once here; call it again after swapping
        `self.inverse` (the compiled backend does), so the controllers call `_inverse_with_rate` and never
        branch per step."""
        posture = self.posture
        solve = getattr(self.inverse, "solve_with_rate", None)
        self._solve_with_rate = solve
        if solve is None:
            self._inverse_with_rate = self._factored_inverse_with_rate
        elif posture is None:
            self._inverse_with_rate = lambda J_hat, J_hat_rate, w, dw, q, dq: solve(
                J_hat, J_hat_rate, w, dw)
        else:
            self._inverse_with_rate = self._posture_inverse_with_rate

    def _posture_inverse_with_rate(
        self, J_hat, J_hat_rate, w, dw, q, dq
    ) -> tuple[np.ndarray, np.ndarray]:
        """J_hat^+ w + (I - J_hat^+ J_hat) p and its rate, written p + J_hat^+ (w - J_hat p):
        J_hat^+ is linear (the damped inverse too), so this is the factored form's vector
        (equal to 2e-15 on panda) from one solve instead of a factorization applied twice,
        which took 21 of ABTTC's 59 us per evaluation. p, p': `NullSpacePosture.velocity_with_rate`."""
        p, dp = self.posture.velocity_with_rate(q, dq, self._difference)
        solution, rate = self._solve_with_rate(
            J_hat, J_hat_rate, w - J_hat @ p, dw - J_hat_rate @ p - J_hat @ dp)
        return solution + p, rate + dp

    def _set_up_bounds(self, kinematic_bounds, dynamic_bounds) -> None:
        """The optional projection boxes (controllers.projection.BoxBounds) of theta_k_hat and
        theta_d_hat; each must have one entry per parameter and hold the initial estimate."""
        for what, bounds, size, start in (
                ("kinematic", kinematic_bounds, self.n_kinematic, self.theta_k0),
                ("dynamic", dynamic_bounds, self.n_dynamic, self.theta_d0)):
            if bounds is None:
                continue
            if not hasattr(bounds, "project") or getattr(bounds, "size", None) != size:
                raise ParameterError(f"{what} bounds must be a BoxBounds of {size} parameters")
            bounds.check(f"the initial {what} estimate", start)
        self.kinematic_bounds = kinematic_bounds
        self.dynamic_bounds = dynamic_bounds

    def _set_up_physical_law(self, physical, theta_d0, dynamic_bounds):
        """Check the optional physically consistent law (controllers.physical.PhysicalAdaptation)
        against the model and return the initial base estimate: E pi0 (theta_d0, when given,
        must equal it: the law starts from pi0)."""
        self.physical = physical
        self._no_leakage_state = np.zeros(0)
        if physical is None:
            return theta_d0
        if not hasattr(physical, "rate") or getattr(physical, "n_base", None) != self.n_dynamic:
            raise ParameterError(f"physical must be a PhysicalAdaptation of {self.n_dynamic} base "
                                 "parameters")
        if dynamic_bounds is not None:
            raise ParameterError("the physical law keeps the dynamic estimate physical by itself: "
                                 "give no dynamic bounds with it")
        start = physical.base(physical.pi0)
        if theta_d0 is not None:
            given = parameter_vector("theta_d0", theta_d0, self.n_dynamic)
            if not np.allclose(given, start, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(start).max())):
                raise ParameterError("theta_d0 differs from E pi0 of the physical law: give the "
                                     "full initial estimate to the law and theta_d0=None")
        return start

    @property
    def composite_damping(self):
        """The joint damping (per joint, or one number) that weights composite adaptation's
        prediction error, R = weight / damping (controllers.composite); each controller that
        takes composite adaptation names its own."""
        raise ParameterError(f"{type(self).__name__} does not take composite adaptation")

    def _set_up_composite(self, composite) -> None:
        """The optional composite adaptation (controllers.composite.CompositeAdaptation),
        weighted by the controller's `composite_damping`: its filter states go after the
        controller's own (`state_size` grows by its size)."""
        self.composite = composite
        self._composite_start = np.zeros(0)
        if composite is None:
            return
        if not hasattr(composite, "gradient_and_rates"):
            raise ParameterError("composite must be a CompositeAdaptation")
        composite.set_up(self.model, self.composite_damping)
        self._f = slice(self.state_size, self.state_size + composite.size)
        self.state_size += composite.size
        self._composite_start = composite.initial_state()

    def _set_up_excitation(self, excitation, adaptation_gain) -> None:
        """The optional excitation-aware leakage of theta_k_hat (controllers.excitation.
        ExcitationLeakage) toward theta_k0: its state [S, prior] goes after everything else
        (`state_size` grows by its size)."""
        self.excitation = excitation
        self._excitation_start = np.zeros(0)
        if excitation is None:
            return
        if not hasattr(excitation, "leakage_and_rates"):
            raise ParameterError("excitation must be an ExcitationLeakage")
        excitation.set_up(self.n_kinematic, adaptation_gain, self.theta_k0)
        self._x = slice(self.state_size, self.state_size + excitation.size)
        self.state_size += excitation.size
        self._excitation_start = excitation.initial_state()

    def _set_up_kinematic_prediction(self, rho) -> None:
        """The optional weight rho >= 0 of the kinematic prediction error in the theta_k law
        (None or 0: off)."""
        if rho is not None and not (np.isfinite(rho) and rho >= 0):
            raise ParameterError(f"kinematic_prediction={rho!r} must be a finite number >= 0")
        self.kinematic_prediction = 0.0 if rho is None else float(rho)

    @staticmethod
    def kinematic_prediction_error(Y_k, dz1, r, theta_k_hat):
        """e_k = x' - Y_k(q, q') theta_k_hat = Y_k th_k~ (eq. 4: J(q, theta_k) q' = Y_k
        theta_k), x' = z1' + r on the position rows; on rows where Y_k is zero (orientation)
        it enters no gradient."""
        return dz1 + r - Y_k.dot(theta_k_hat)

    def excitation_leakage(self, Y_k, theta_k_hat, inverse_gain, state):
        """Excitation-aware leakage (controllers.excitation): sigma eps S Gamma^-1
        (theta_k_hat - theta_k0) and the rates of its state."""
        return self.excitation.leakage_and_rates(Y_k, theta_k_hat, inverse_gain, state[self._x])

    def composite_prediction(self, q, dq, tau, theta_d_hat, state):
        """Composite adaptation (controllers.composite): the prediction-error gradient
        W^T R epsilon, epsilon = W theta_d_hat - f[tau], and the filters' rates."""
        return self.composite.gradient_and_rates(q, dq, tau, theta_d_hat, state[self._f])

    def physical_divergence(self, theta_d_full_true, pi_hat):
        """The physical law's V_d (its Bregman divergence) against the full truth, for one full
        estimate or a stack of them (`PhysicalAdaptation.divergence`); NaN when the full truth
        is not known (a Truth without theta_d_full)."""
        if theta_d_full_true is None or np.size(theta_d_full_true) != self.physical.n_full:
            return float("nan")
        return self.physical.divergence(theta_d_full_true, pi_hat)

    def _describe_physical(self) -> dict:
        return {"physical_adaptation": None if self.physical is None else self.physical.describe(),
                "composite_adaptation": None if getattr(self, "composite", None) is None
                else self.composite.describe(),
                "excitation_leakage": None if getattr(self, "excitation", None) is None
                else self.excitation.describe()}

    def _describe_bounds(self) -> dict:
        def summary(bounds):
            if bounds is None:
                return None
            return {"parameters": bounds.size,
                    "mean_half_width": float(np.mean(bounds.upper - bounds.lower) / 2),
                    "layer_fraction_of_half_width": float(
                        np.mean(2 * bounds.layer / (bounds.upper - bounds.lower)))}
        return {"projection": {"kinematic": summary(self.kinematic_bounds),
                               "dynamic": summary(self.dynamic_bounds)}}

    def _factored_inverse_with_rate(
        self, J_hat, J_hat_rate, w, dw, q, dq
    ) -> tuple[np.ndarray, np.ndarray]:
        """(J_hat^+ w, d/dt (J_hat^+ w)) through the inverse's Factorization, plus the null-space
        posture term and its rate when one is set: the general `_inverse_with_rate`."""
        factorization = self.inverse.factor(J_hat, J_hat_rate)
        solution, rate = factorization.apply_with_rate(w, dw)
        if self.posture is not None:
            extra, extra_rate = self.posture.term_with_rate(factorization, q, dq, self._difference)
            solution = solution + extra
            rate = rate + extra_rate
        return solution, rate

    def _right_inverse(self, J_hat, w, q) -> np.ndarray:
        """J_hat^+ w plus the null-space posture term when one is set (no rates)."""
        factorization = self.inverse.factor(J_hat)
        solution = factorization.apply(w)
        if self.posture is not None:
            solution = solution + self.posture.term(factorization, q, self._difference)
        return solution

    def _describe_gains_inverse_and_posture(self) -> dict:
        """The JSON-safe entries every adaptive controller's `describe()` shares."""
        inverse = self.inverse
        return {
            "controller": self.name,
            "gains": self.gains.as_dict(),
            "inverse": inverse.describe() if hasattr(inverse, "describe") else repr(inverse),
            "posture": None if self.posture is None else {
                "q_rest": self.posture.q_rest.tolist(),
                "k0": np.asarray(self.posture.k0).tolist(),
                "joint_limits": None if self.posture.limits is None
                else self.posture.limits.describe(),
            },
        }

    @abstractmethod
    def initial_state(self) -> np.ndarray:
        """Controller state at t = 0 (estimates and auxiliary signals), a fresh array."""

    @abstractmethod
    def output(
        self, t: float, measurement: Measurement, reference: Reference, state: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(tau (n,) in N m, state' (same shape as state)); pure."""

    @abstractmethod
    def lyapunov(
        self,
        state: np.ndarray,
        measurement: Measurement,
        reference: Reference,
        mass_matrix: np.ndarray,
        theta_k_true: np.ndarray,
        theta_d_true: np.ndarray,
    ) -> float:
        """The controller's Lyapunov function at this instant (needs the truth: monitoring only)."""

    @abstractmethod
    def unpack(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """Named views of the state; always holds 'theta_k_hat' and 'theta_d_hat'."""

    def describe(self) -> dict:
        """JSON-safe description (name, gains) for logs and metrics."""
        return {"controller": self.name}
