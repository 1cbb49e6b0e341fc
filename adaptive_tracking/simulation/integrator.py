"""The one fixed-step RK4 step both simulator loops use, on a state whose first block is a
configuration that lives on the plant's joint manifold.

The state is y = [q (nq), rest (r)]: q is a Pinocchio configuration (a continuous joint is
(cos, sin)), rest is a plain vector (q', and in the continuous loop the controller state). The
derivative is a tangent vector k = [q' (n), rest' (r)]. Each stage and the final update move q
with the plant's `integrate` (Pinocchio's exponential map) and rest by addition:

    y_i   = y (+) c_i h k_{i-1}                     c = (0, 1/2, 1/2, 1)
    y_new = y (+) h/6 (k1 + 2 k2 + 2 k3 + k4)

This is the classical RK4 (the Runge-Kutta-Munthe-Kaas step with the first-order
exponential) and reduces to it exactly when nq == n, where `integrate` is addition; in that case
the step skips the integrate calls and works on y as one vector.

RK4 is explicit: on a linear decay y' = -lambda y it is stable only for h lambda < 2.785 (its
real-axis limit). A plant's viscous damping D (and the "tanh" Coulomb model's slope F / width)
makes q' decay at the generalized eigenvalues lambda of (D, M(q)); a light joint with a URDF's
damping is stiff (the xarm7's last joint: 2 N m s/rad on 1.4e-4 kg m^2, lambda 1.4e4 /s, so
RK4 at 1 ms blows up in 3 ms once no stiction holds it). `stiff_substeps` says how many RK4
sub-steps of a step keep h lambda below `STIFF_STEP_LIMIT` (a margin for M(q) away from the
configuration it is evaluated at), and refuses in one line (ParameterError) beyond
`MAX_STIFF_SUBSTEPS`, naming the joint and the step it would need.

Units: those of the state (rad, m, rad/s, m/s, controller units); h in s.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from adaptive_tracking.exceptions import ParameterError

# derivative(t, y, out) writes y' (tangent, n + r entries) into `out` and may return anything
# (the first stage's return value is handed back to the caller for its bookkeeping).
Derivative = Callable[[float, np.ndarray, np.ndarray], object]


RK4_REAL_AXIS_LIMIT = 2.785  # h lambda at which classical RK4 stops damping y' = -lambda y
STIFF_STEP_LIMIT = 2.0  # h lambda kept below this by sub-stepping (28 % margin)
MAX_STIFF_SUBSTEPS = 64  # beyond: refused (the run would cost 64x its step count)


def damping_rate(plant, q: np.ndarray) -> tuple[float, int]:
    """(largest decay rate 1/s of q' under the plant's linear damping at configuration q, the
    velocity index that dominates its mode): the largest generalized eigenvalue of (D, M(q)),
    D = diag(viscous + the tanh Coulomb slope F / width). (0, -1) for a plant without friction."""
    friction = getattr(plant, "friction", None)
    if friction is None:
        return 0.0, -1
    slope = np.asarray(friction.viscous, dtype=float).copy()
    if friction.has_coulomb and friction.coulomb_model == "tanh":
        slope = slope + np.asarray(friction.coulomb, dtype=float) / friction.coulomb_width
    if not np.any(slope > 0):
        return 0.0, -1
    mass = np.asarray(plant.mass_matrix(q), dtype=float)
    # D x = lambda M x with M = L L^T is the symmetric L^-1 D L^-T y = lambda y, x = L^-T y
    # (numpy only: scipy.linalg's import would cost a run 0.3-0.9 s for this one call)
    lower = np.linalg.cholesky(0.5 * (mass + mass.T))
    scaled = np.linalg.solve(lower, np.diag(slope))
    rates, vectors = np.linalg.eigh(np.linalg.solve(lower, scaled.T))
    modes = np.linalg.solve(lower.T, vectors)
    return float(rates[-1]), int(np.argmax(np.abs(modes[:, -1])))


def _joint_label(plant, index: int) -> str:
    """The quoted name of the joint of velocity `index` (every supported joint has one
    velocity), or the index when the plant has no Pinocchio model."""
    names = getattr(getattr(plant, "model", None), "names", None)
    return repr(str(names[index + 1])) if names is not None and index + 1 < len(names) else str(index)


def stiff_substeps(plant, q: np.ndarray, step: float) -> int:
    """RK4 sub-steps of `step` s that keep h lambda <= STIFF_STEP_LIMIT for the plant's damping
    at q (1 when it is not stiff); ParameterError in one line when more than
    MAX_STIFF_SUBSTEPS would be needed."""
    rate, index = damping_rate(plant, q)
    needed = max(1, int(math.ceil(step * rate / STIFF_STEP_LIMIT - 1e-9)))
    if needed <= MAX_STIFF_SUBSTEPS:
        return needed
    joint = _joint_label(plant, index)
    raise ParameterError(
        f"the truth's damping makes joint {joint} decay at {rate:.3g} /s: RK4 needs steps below "
        f"{STIFF_STEP_LIMIT / rate:.2g} s, {needed}x finer than {step:g} s; lower its viscous "
        "friction (--friction C,V) or give a finer --dt")


def plant_substeps(period: float, dt: float, stiff: int = 1) -> int:
    """Plant sub-steps per controller period (sampled mode): as many of at most dt as fill it,
    times the `stiff` refinement a stiff damping needs (`stiff_substeps`)."""
    return max(1, int(math.ceil(period / dt - 1e-9))) * stiff


def stiff_notice(plant, q: np.ndarray, step: float) -> str:
    """One line saying that (and why) the run integrates at step / k, or '' when k = 1;
    ParameterError as `stiff_substeps` when it cannot."""
    substeps = stiff_substeps(plant, q, step)
    if substeps == 1:
        return ""
    rate, index = damping_rate(plant, q)
    joint = _joint_label(plant, index)
    return (f"integrating at {step / substeps:.3g} s ({substeps} RK4 sub-steps of {step:g} s): the "
            f"truth's damping makes joint {joint} decay at {rate:.3g} /s, beyond RK4's reach at "
            f"{step:g} s (lower its viscous friction with --friction C,V to run faster)")


class RK4:
    """Fixed-step classical RK4 over [configuration, vector]; built once per loop (its stage
    buffers are reused, so a step allocates only the stage states)."""

    def __init__(self, nq: int, n: int, rest: int, integrate=None) -> None:
        self.nq, self.n, self.rest = int(nq), int(n), int(rest)
        self.flat = self.nq == self.n
        if not self.flat and integrate is None:
            raise ParameterError("a configuration with nq != n needs the plant's integrate")
        self._integrate = integrate
        tangent = self.n + self.rest
        # The four stage slopes are the rows of one array, so the final combination
        # h/6 (k1 + 2 k2 + 2 k3 + k4) is a single product with the weights.
        self.slopes = np.empty((4, tangent))
        self._weights = np.array([1.0, 2.0, 2.0, 1.0]) / 6.0

    def _advance(self, y: np.ndarray, tangent: np.ndarray) -> np.ndarray:
        """y (+) tangent: the configuration part on the manifold, the rest by addition."""
        if self.flat:
            return y + tangent
        nq, n = self.nq, self.n
        out = np.empty_like(y)
        out[:nq] = self._integrate(y[:nq], tangent[:n])
        out[nq:] = y[nq:] + tangent[n:]
        return out

    def step(self, derivative: Derivative, t: float, y: np.ndarray, h: float,
             t_end: float | None = None):
        """One step of h from (t, y): returns (y_new, what the first stage's derivative call
        returned). `t_end` (default t + h) is the last stage's time, so a caller that counts
        ticks can make it equal its own next tick time to the bit (and reuse what it sampled)."""
        k1, k2, k3, k4 = self.slopes
        half = 0.5 * h
        t_half = t + half
        first = derivative(t, y, k1)
        derivative(t_half, self._advance(y, half * k1), k2)
        derivative(t_half, self._advance(y, half * k2), k3)
        derivative(t + h if t_end is None else t_end, self._advance(y, h * k3), k4)
        return self._advance(y, h * self._weights.dot(self.slopes)), first


class PlantStepper:
    """The plant under a held torque, advanced by RK4 sub-steps: what happens between two calls
    of a digital controller (zero-order hold), and what a user's own loop against one of the
    project's plants needs.

        stepper = PlantStepper(plant, disturbance=None)
        q, dq = stepper.advance(t, q, dq, tau, period, substeps=1)

    The actuator torque is saturated by the plant's effort limits before it is held; the
    disturbance tau_d(t) (N m, not saturated) is evaluated at every stage. On the first call
    the sub-steps are multiplied by what a stiff damping needs (`stiff_substeps` at that state
    and step; `guard_stiffness=False` for a caller that already did, as the simulator).
    """

    def __init__(self, plant, disturbance=None, guard_stiffness: bool = True) -> None:
        self.plant = plant
        self._stiff = None if guard_stiffness else 1
        self.n, self.nq = int(plant.n), int(plant.nq)
        self.disturbance = disturbance
        self._rk4 = RK4(self.nq, self.n, self.n, plant.integrate)
        self._acceleration = plant.acceleration
        self._held = np.zeros(self.n)

    def _derivative(self, t: float, y: np.ndarray, out: np.ndarray) -> None:
        nq, n = self.nq, self.n
        dq = y[nq:]
        tau = self._held if self.disturbance is None else self._held + self.disturbance(t)
        out[:n] = dq
        out[n:] = self._acceleration(y[:nq], dq, tau)

    def advance_state(self, t: float, y: np.ndarray, tau: np.ndarray, duration: float,
                      substeps: int = 1, saturated: bool = False) -> np.ndarray:
        """y = [q, q'] after `duration` s under the held actuator torque tau, saturated here
        unless the caller says it already is (`saturated=True`)."""
        self._held = tau if saturated else self.plant.saturate(tau)
        if self._stiff is None:
            self._stiff = stiff_substeps(self.plant, y[: self.nq], duration / substeps)
        substeps *= self._stiff
        step = duration / substeps
        for sub in range(substeps):
            y, _ = self._rk4.step(self._derivative, t + sub * step, y, step)
        return y

    def advance(self, t: float, q: np.ndarray, dq: np.ndarray, tau: np.ndarray,
                duration: float, substeps: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """(q, q') after `duration` s from (q, q') at t under the held torque tau."""
        y = self.advance_state(t, np.concatenate((q, dq)), tau, duration, substeps)
        return y[: self.nq].copy(), y[self.nq:].copy()
