"""What a closed-loop run records: the decimated log (`Logger`), the per-tick bookkeeping both
simulator loops share (`TickBook`: ISE, peak torque, the log, the live-view observer), and the
memory check that refuses a log too large before any work.

Units: those of the log (module `simulation.log`).
"""

from __future__ import annotations

import sys

import numpy as np

from adaptive_tracking.controllers.task import orientation_error_angle
from adaptive_tracking.exceptions import ParameterError, SimulationDiverged
from adaptive_tracking.simulation.log import SimulationResult

# Refuse a log larger than this fraction of the memory available now: the run would otherwise
# fail with a MemoryError after its set-up, or push the machine into swap.
LOG_MEMORY_FRACTION = 0.5


def available_memory_bytes() -> int | None:
    """MemAvailable of /proc/meminfo (bytes), None where it cannot be read."""
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def log_bytes(rows: int, n: int, m: int, m_position: int, state_size: int,
              orientation: bool = False) -> int:
    """Bytes of a run's log with `rows` samples (the arrays `_Logger` allocates, float64)."""
    per_row = 1 + 4 * n + 3 * m + 2 * m_position + 1 + state_size + (19 if orientation else 0)
    return 8 * int(rows) * per_row


def log_rows(ticks: int, stride: int) -> int:
    """Samples the log of `ticks` controller ticks keeps, every `stride`-th (with room for the
    final one)."""
    return ticks // stride + 2


def check_run_fits(plant, controller, duration: float, dt: float = 1e-3,
                   rate: float | None = None, log_every: float = 0.01) -> None:
    """The memory check of a run (`simulate` makes it; a command makes it before it writes
    anything): rate None is the continuous loop at dt, else a digital controller at rate."""
    period = dt if rate is None else 1.0 / rate
    stride = max(1, int(round(log_every / period)))
    check_log_fits(log_rows(int(round(duration / period)), stride), plant.n, plant.m,
                   plant.m_position, controller.initial_state().size, plant.orientation,
                   stride * period, duration)


def check_log_fits(rows: int, n: int, m: int, m_position: int, state_size: int,
                   orientation: bool, log_period: float, duration: float) -> None:
    """ParameterError (before any work) when the log would not fit in memory, with the size
    and what to change."""
    size = log_bytes(rows, n, m, m_position, state_size, orientation)
    available = available_memory_bytes()
    if available is not None and size > LOG_MEMORY_FRACTION * available:
        raise ParameterError(
            f"the log of a {duration:g} s run sampled every {log_period:g} s would take "
            f"{size / 2**30:.3g} GiB, more than half the {available / 2**30:.3g} GiB available: "
            "log less often (--log-stride, or log_every) or simulate a shorter time")


class Logger:
    """Preallocated decimated log."""

    def __init__(self, controller, plant, truth, capacity, with_disturbance) -> None:
        self.controller = controller
        self.plant = plant
        self.joint_angles = plant.joint_angles  # logs hold readable angles, not cos/sin
        self.truth = truth
        n, m, mp = plant.n, plant.m, plant.m_position
        self.count = 0
        self.t = np.empty(capacity)
        self.q = np.empty((capacity, n))
        self.dq = np.empty((capacity, n))
        self.x = np.empty((capacity, mp))
        self.dx = np.empty((capacity, m))
        self.x_d = np.empty((capacity, mp))
        self.dx_d = np.empty((capacity, m))
        self.ddx_d = np.empty((capacity, m))
        self.tau = np.empty((capacity, n))
        self.tau_d = np.empty((capacity, n)) if with_disturbance else None
        self.lyapunov = np.empty(capacity) if truth is not None else None
        # pose tasks: the frame's and the desired rotation, and the angle between them
        self.orientation = bool(plant.orientation)
        # the error on the axes the task tracks (a yaw task's twist angle, ...)
        self.rotation_axes = getattr(getattr(controller, "task", None), "rotation_axes", "xyz") \
            or "xyz"
        if self.orientation:
            self.rotation = np.empty((capacity, 3, 3))
            self.rotation_d = np.empty((capacity, 3, 3))
            self.orientation_error = np.empty(capacity)
        sample = controller.unpack(controller.initial_state())
        self.estimates = {k: np.empty((capacity, np.size(v))) for k, v in sample.items()}

    def record(self, t, measurement, reference, tau, tau_d, state) -> None:
        i = self.count
        if i >= self.t.size:
            return
        self.t[i] = t
        self.q[i] = self.joint_angles(measurement.q)
        self.dq[i] = measurement.dq
        self.x[i] = measurement.x
        self.dx[i] = measurement.dx
        self.x_d[i] = reference.x
        self.dx_d[i] = reference.dx
        self.ddx_d[i] = reference.ddx
        self.tau[i] = tau
        if self.tau_d is not None:
            self.tau_d[i] = tau_d
        if self.orientation:
            self.rotation[i] = measurement.rotation
            self.rotation_d[i] = reference.rotation
            self.orientation_error[i] = orientation_error_angle(
                measurement.rotation, reference.rotation, self.rotation_axes)
        for key, value in self.controller.unpack(state).items():
            self.estimates[key][i] = value
        if self.lyapunov is not None:
            try:
                # the physically consistent law measures its estimate against the full truth
                wants_full = getattr(self.controller, "physical", None) is not None
                self.lyapunov[i] = self.controller.lyapunov(
                    state, measurement, reference, self.plant.mass_matrix(measurement.q),
                    self.truth.theta_k,
                    self.truth.theta_d_full if wants_full else self.truth.theta_d,
                )
            except SimulationDiverged:
                self.lyapunov[i] = np.nan
        self.count = i + 1

    def result(self, diverged, diverged_at, reason, wall, ise, max_abs_tau, duration, dt, meta):
        k = self.count
        estimates = {key: value[:k].copy() for key, value in self.estimates.items()}
        extras = {"ddx_d": self.ddx_d[:k].copy()}
        if self.tau_d is not None:
            extras["tau_d"] = self.tau_d[:k].copy()
        if self.orientation:
            extras["rotation"] = self.rotation[:k].copy()
            extras["rotation_d"] = self.rotation_d[:k].copy()
            extras["orientation_error"] = self.orientation_error[:k].copy()
        extras.update({key: v for key, v in estimates.items()
                       if key not in ("theta_k_hat", "theta_d_hat")})
        return SimulationResult(
            t=self.t[:k].copy(), q=self.q[:k].copy(), dq=self.dq[:k].copy(),
            x=self.x[:k].copy(), dx=self.dx[:k].copy(),
            x_d=self.x_d[:k].copy(), dx_d=self.dx_d[:k].copy(), tau=self.tau[:k].copy(),
            theta_k_hat=estimates["theta_k_hat"], theta_d_hat=estimates["theta_d_hat"],
            lyapunov=None if self.lyapunov is None else self.lyapunov[:k].copy(),
            diverged=diverged, diverged_at=diverged_at, divergence_reason=reason,
            wall_time_s=wall, ise=ise, max_abs_tau=max_abs_tau, duration=duration, dt=dt,
            extras=extras, meta=meta,
        )


def call_observer(observer, t, q, x, x_d):
    """Observer failures must not lose the run: warn once, then stop calling it."""
    try:
        observer(t, q.copy(), x.copy(), x_d.copy())
        return observer
    except Exception as error:  # noqa: BLE001 - a display must never kill the simulation
        print(f"warning: live view observer failed ({type(error).__name__}: {error}); "
              "continuing without it", file=sys.stderr)
        return None


class TickBook:
    """What both loops do alike at each controller tick: the ISE of |z1|^2 (trapezoid over the
    ticks), the peak |tau| per joint, the decimated log, the observer (dropped once it fails),
    and the time reached (`t_now`, set by the loop), which dates a divergence."""

    def __init__(self, n, period, disturbance, logger, log_stride, observer, observer_stride) -> None:
        self.half_period = 0.5 * period
        self.disturbance = disturbance
        self.no_disturbance = np.zeros(n)
        self.logger = logger
        self.log_stride = log_stride
        self.observer = observer
        self.observer_stride = observer_stride
        self.ise = 0.0
        self.previous_error2 = None
        self.max_abs_tau = np.zeros(n)
        self.t_now = 0.0
        self.diverged, self.diverged_at, self.reason = False, None, None

    def account(self, tick, t, measurement, reference, tau, state, tau_d=None) -> None:
        """Book tick `tick` at t (s); `state` is copied when logged. tau_d: the disturbance
        torque applied, or None to evaluate it at t only when this tick is logged."""
        error = measurement.x - reference.x
        error2 = float(error.dot(error))
        if self.previous_error2 is not None:
            self.ise += self.half_period * (self.previous_error2 + error2)
        self.previous_error2 = error2
        np.maximum(self.max_abs_tau, abs(tau), out=self.max_abs_tau)
        if tick % self.log_stride == 0:
            if tau_d is None:
                tau_d = self.no_disturbance if self.disturbance is None else self.disturbance(t)
            self.logger.record(t, measurement, reference, tau, tau_d, state.copy())
        if self.observer_stride and tick % self.observer_stride == 0 and self.observer is not None:
            self.observer = call_observer(self.observer, t, measurement.q, measurement.x, reference.x)

    def stop(self, reason: str) -> None:
        self.diverged, self.diverged_at, self.reason = True, float(self.t_now), reason
