"""The one rule that says a closed-loop run failed; `simulate` applies it to every run, so
`run`, `paper`, `bench`, studies and the rate probe all judge a run the same way.

A run failed ("diverged" in its result and metrics, with `divergence_reason` saying why and
`diverged_at` when) when any of these holds:

1. Its state left the finite, bounded region while it ran (checked at every step by the loop,
   which stops there, keeping the log up to then): a non-finite q, q' or controller state, a
   joint speed above `velocity_limit` (rad/s, 1e3 by default), or a controller state
   (parameter estimates, mu, nu) above `state_limit` (1e8 by default); or J_hat became singular.
   `check_state` is this test on one state, `within_limits` the same test on many states at
   once (the compiled backend's chunks).
2. Its task error grew without bound: the error at the end of the run is above
   ERROR_GROWTH (100) times its value at the start AND above ERROR_FLOOR (0.1 m). A run that
   starts on its path (error 0) thus fails when it ends more than 10 cm off it; a transient that
   recovers does not count.
3. It sat at its effort limits while its Lyapunov function rose by orders of magnitude: in the
   second half of the log at least SATURATION_FRACTION (half) of the samples have some joint's
   abs(tau) at its effort limit (within SATURATION_TOLERANCE), and V at the end is above
   LYAPUNOV_GROWTH (100) times V at the start. Saturation hides divergence: the torque stays
   finite, so rule 1 never fires, while the arm is no longer controlled. Runs without effort
   limits, or without the truth (no V), are judged by rules 1 and 2 only.

Rules 2 and 3 read the decimated log after the run (`assess`), so the whole run is kept;
`diverged_at` is then the time from which the failing condition held to the end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ERROR_GROWTH = 100.0
ERROR_FLOOR = 0.1  # m
SATURATION_FRACTION = 0.5
SATURATION_TOLERANCE = 1e-3  # relative: |tau| >= (1 - tolerance) * limit counts as saturated
LYAPUNOV_GROWTH = 100.0


class Diverged(Exception):
    """Raised inside a simulator loop to stop the run; `reason` is the one line it records."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def check_state(q, dq, state, velocity_limit: float, state_limit: float) -> None:
    """Raise Diverged on a non-finite or exploding state, saying which (NaN fails every
    comparison)."""
    q_size = np.abs(q).max() if np.size(q) else 0.0
    speed = np.abs(dq).max() if np.size(dq) else 0.0
    size = np.abs(state).max() if np.size(state) else 0.0
    if not (q_size < math.inf and speed < math.inf and size < math.inf):
        raise Diverged("non-finite state")
    if not speed <= velocity_limit:
        raise Diverged(f"joint speed {speed:.3g} rad/s above the limit {velocity_limit:g}")
    if not size <= state_limit:
        raise Diverged(f"controller state {size:.3g} above the limit {state_limit:g}")


def within_limits(states: np.ndarray, n: int, velocity_limit: float,
                  state_limit: float, nq: int | None = None) -> np.ndarray:
    """`check_state` on many states at once: states are columns [q; q'; controller state]
    (q of nq entries, n by default; q' of n); returns a boolean per column, False where
    check_state would raise."""
    nq = n if nq is None else nq
    dq, c = states[nq:nq + n], states[nq + n:]
    with np.errstate(invalid="ignore", over="ignore"):
        size = np.abs(c).max(axis=0) if c.shape[0] else np.zeros(states.shape[1])
        return (np.isfinite(states).all(axis=0)
                & (np.abs(dq).max(axis=0) <= velocity_limit)
                & (size <= state_limit))


@dataclass(frozen=True)
class Failure:
    """Why (one line) and from when (s) a run failed by rule 2 or 3."""

    reason: str
    at: float


def _held_from(t: np.ndarray, condition: np.ndarray) -> float:
    """The first time from which `condition` holds to the end of the log."""
    failing = np.flatnonzero(~condition)
    start = failing[-1] + 1 if failing.size else 0
    return float(t[min(start, t.size - 1)])


def assess(t, error, tau=None, lyapunov=None, effort_limit=None) -> Failure | None:
    """Rules 2 and 3 (module docstring) on a log: t (T,) s, error (T,) the task error norm in m, tau
    (T, n) applied torques in N m, lyapunov (T,) or None, effort_limit (n,) or None. Returns
    the Failure, or None when the run passes."""
    t = np.asarray(t, dtype=float)
    error = np.asarray(error, dtype=float)
    if t.size < 2:
        return None
    threshold = max(ERROR_GROWTH * float(error[0]), ERROR_FLOOR)
    if error[-1] > threshold:
        return Failure(
            f"task error grew from {error[0] * 1e3:.3g} mm to {error[-1] * 1e3:.4g} mm (above "
            f"{ERROR_GROWTH:g}x its start and {ERROR_FLOOR * 1e3:g} mm)",
            _held_from(t, error > threshold))
    if effort_limit is None or lyapunov is None or tau is None:
        return None
    limit = np.asarray(effort_limit, dtype=float)
    lyapunov = np.asarray(lyapunov, dtype=float)
    tau = np.asarray(tau, dtype=float)
    limited = np.isfinite(limit) & (limit > 0)
    if not limited.any() or tau.shape[0] != t.size or lyapunov.size != t.size:
        return None
    at_limit = (1.0 - SATURATION_TOLERANCE) * limit[limited]
    saturated = (np.abs(tau[:, limited]) >= at_limit).any(axis=1)
    tail = t >= 0.5 * t[-1]
    fraction = float(saturated[tail].mean())
    start, end = lyapunov[0], lyapunov[-1]
    if not (math.isfinite(start) and math.isfinite(end)):
        return None
    rising = end > LYAPUNOV_GROWTH * start and end > start
    if fraction >= SATURATION_FRACTION and rising:
        return Failure(
            f"torque at the effort limit in {fraction:.0%} of the second half while the "
            f"Lyapunov function rose from {start:.3g} to {end:.3g}",
            _held_from(t, lyapunov > LYAPUNOV_GROWTH * start))
    return None


def assess_result(result, effort_limit=None) -> Failure | None:
    """`assess` on a SimulationResult (its log); None for a run that already stopped (rule 1
    holds its reason)."""
    if result.diverged:
        return None
    return assess(result.t, result.error, result.tau, result.lyapunov, effort_limit)
