"""The closed loop: a controller (knowledge) driving the true plant (truth) along a trajectory.

Two modes:
    continuous  the controller state is integrated together with the plant: fixed-step RK4 of
                y = [q, q', controller state] with y' = [q', aba(q, q', sat(tau) + tau_d),
                state'], dt = 1 ms by default (the paper's simulation).
    sampled     a digital controller at `rate` Hz: at each sample it measures, computes tau
                (held constant, zero-order hold) and advances its own state by one forward-Euler
                step of its period; the plant is sub-stepped by RK4 at (at most) dt in between.

The controller only receives Measurement(q, q', x, x') of the true task frame. The truth
(`Truth(theta_k, theta_d)` in the controller model's parameterization, and the plant's M(q)) is
used here only to log the controller's Lyapunov function.

A measurement model (`measurement_model`, e.g. `simulation.sensors.CameraModel`) may stand
between the plant's measurement and the controller in sampled mode: the controller then sees
its x, x' (a camera's), while logs, metrics and the ISE keep the TRUE task position.

A run that produces a non-finite value, a joint speed above `velocity_limit` or a controller
state above `state_limit`, or whose J_hat becomes singular, stops there: `diverged=True`,
`diverged_at` = the time reached, and the log up to then is kept.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from adaptive_tracking.controllers.base import Measurement
from adaptive_tracking.controllers.online import OnlineController
from adaptive_tracking.exceptions import (
    ControllerOutputError,
    ParameterError,
    SimulationDiverged,
)
from adaptive_tracking.simulation.integrator import RK4, PlantStepper
from adaptive_tracking.simulation.log import SimulationResult
from adaptive_tracking.simulation.recording import Logger, TickBook, check_run_fits, log_rows
from adaptive_tracking.trajectories import check_trajectory
from adaptive_tracking.validation import positive_number

MODES = ("continuous", "sampled")
BACKENDS = ("python", "compiled")  # choices.BACKEND_NAMES


@dataclass(frozen=True)
class Truth:
    """True parameters in the controller model's parameterization (for the Lyapunov function)."""

    theta_k: np.ndarray
    theta_d: np.ndarray


class _Diverged(Exception):
    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def simulate(
    plant,
    controller,
    trajectory,
    duration: float,
    dt: float = 1e-3,
    mode: str = "continuous",
    rate: float | None = None,
    disturbance=None,
    truth: Truth | None = None,
    q0=None,
    dq0=None,
    log_every: float = 0.01,
    observer=None,
    observer_rate: float = 30.0,
    velocity_limit: float = 1e3,
    state_limit: float = 1e8,
    meta: dict | None = None,
    measurement_model=None,
    backend: str = "python",
) -> SimulationResult:
    """Run the closed loop for `duration` s and return its log.

    plant: simulation.Plant (truth); controller: ABTTC/AJAC (or any Controller); trajectory:
    anything with m and sample(t); dt: integration step (s); rate: controller rate (Hz, sampled
    mode); disturbance: callable tau_d(t) -> (n,) N m; truth: for the Lyapunov log; q0, dq0:
    initial state (default zeros); log_every: log period (s, rounded to a multiple of the step);
    observer(t, q, x, x_d): called about `observer_rate` times per simulated second;
    measurement_model(t, measurement) -> measurement: what the controller sees instead of the
    true measurement (sampled mode only; its `reset()` is called first); backend: "python" (the
    readable reference) or "compiled" (the same loop generated as C by CasADi, see
    adaptive_tracking.compiled; anything it does not cover is refused with
    CompiledBackendUnsupported naming the feature).
    """
    if backend not in BACKENDS:
        raise ParameterError(f"backend={backend!r}: use one of {', '.join(BACKENDS)}")
    duration = positive_number("duration", duration)
    dt = positive_number("dt", dt)
    log_every = positive_number("log_every", log_every)
    if mode not in MODES:
        raise ParameterError(f"mode={mode!r}: use one of {', '.join(MODES)}")
    n, m = plant.n, plant.m
    if controller.n != n or controller.m != m:
        raise ParameterError(
            f"controller is for n={controller.n}, m={controller.m} but the plant has n={n}, m={m}"
        )
    check_trajectory(trajectory, plant.m_position, orientation=plant.orientation)
    nq = plant.nq
    if q0 is None and nq != n:
        raise ParameterError(f"the plant has continuous joints (nq={nq}, n={n}): give q0")
    q = np.zeros(n) if q0 is None else np.array(q0, dtype=float).ravel()
    dq = np.zeros(n) if dq0 is None else np.array(dq0, dtype=float).ravel()
    if q.size != nq or dq.size != n or not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
        sizes = f"{n}-vectors" if nq == n else f"vectors of {nq} (configuration) and {n} entries"
        raise ParameterError(f"q0 and dq0 must be finite {sizes}, got {q.tolist()}, {dq.tolist()}")
    if disturbance is not None:
        sample = np.asarray(disturbance(0.0), dtype=float)
        if sample.shape != (n,):
            raise ParameterError(f"disturbance gives shape {sample.shape}, the plant has {n} joints")
    if truth is not None:
        truth = Truth(np.asarray(truth.theta_k, dtype=float), np.asarray(truth.theta_d, dtype=float))
        if truth.theta_k.size != controller.n_kinematic or truth.theta_d.size != controller.n_dynamic:
            raise ParameterError(
                f"truth has {truth.theta_k.size} kinematic / {truth.theta_d.size} dynamic parameters, "
                f"the controller {controller.n_kinematic} / {controller.n_dynamic}"
            )

    if measurement_model is not None:
        if mode != "sampled":
            raise ParameterError("a measurement model (camera) needs sampled mode: give the "
                                 "controller rate (--rate HZ)")
        if hasattr(measurement_model, "reset"):
            measurement_model.reset()
    if mode == "sampled":
        if rate is None:
            raise ParameterError("sampled mode needs the controller rate (Hz)")
        period = 1.0 / positive_number("rate", rate)
        substeps = max(1, int(math.ceil(period / dt - 1e-9)))
        step = period / substeps
        control_period = period
    else:
        substeps = 1
        step = dt
        control_period = dt
    # Controller updates ("ticks"): every step (continuous) or every sample (sampled).
    ticks = int(round(duration / control_period))
    if ticks < 1:
        raise ParameterError(f"duration={duration} is shorter than one step ({control_period} s)")
    log_stride = max(1, int(round(log_every / control_period)))
    observer_stride = max(1, int(round(1.0 / (observer_rate * control_period)))) if observer else 0

    state = controller.initial_state()
    ns = state.size
    check_run_fits(plant, controller, duration, dt, rate if mode == "sampled" else None, log_every)
    logger = Logger(controller, plant, truth, log_rows(ticks, log_stride), disturbance is not None)
    book = TickBook(n, control_period, disturbance, logger, log_stride, observer, observer_stride)
    compiled = None
    if backend == "compiled":
        from adaptive_tracking.compiled import prepare_run

        # built or loaded before the clock starts: the wall time is the run's
        compiled = prepare_run(plant, controller, mode, substeps, measurement_model)
    clock = time.perf_counter()
    try:
        if compiled is not None:
            compiled.run(plant, controller, trajectory, disturbance, q, dq, state, ticks,
                         control_period, substeps, book, velocity_limit, state_limit, truth)
        elif mode == "continuous":
            _run_continuous(plant, controller, trajectory, disturbance, q, dq, state, ticks,
                            control_period, book, velocity_limit, state_limit)
        else:
            online = OnlineController(controller, float(rate))
            _run_sampled(plant, online, trajectory, disturbance, q, dq, ticks, control_period,
                         substeps, book, velocity_limit, state_limit, measurement_model)
    except _Diverged as error:
        book.stop(error.reason)
    except (SimulationDiverged, FloatingPointError, np.linalg.LinAlgError) as error:
        book.stop(f"{type(error).__name__}: {error}")
    wall = time.perf_counter() - clock

    run_meta = {
        "controller": getattr(controller, "name", type(controller).__name__),
        "controller_config": controller.describe(),
        "trajectory": trajectory.describe() if hasattr(trajectory, "describe") else type(trajectory).__name__,
        "disturbance": (disturbance.describe() if hasattr(disturbance, "describe") else repr(disturbance))
        if disturbance is not None else None,
        "mode": mode,
        "rate": rate,
        "substeps": substeps,
        "log_every": log_stride * control_period,
        "effort_limit": None if plant.effort_limit is None else plant.effort_limit.tolist(),
        "truth": None if truth is None else {
            "theta_k": truth.theta_k.tolist(), "theta_d": truth.theta_d.tolist()},
        "n": n, "m": m, "state_size": ns,
    }
    if measurement_model is not None:
        run_meta["measurement_model"] = (measurement_model.describe()
                                         if hasattr(measurement_model, "describe")
                                         else repr(measurement_model))
    if compiled is not None:
        run_meta["backend"] = compiled.describe()
    run_meta.update(meta or {})
    return logger.result(
        diverged=book.diverged,
        diverged_at=book.diverged_at,
        reason=book.reason,
        wall=wall,
        ise=book.ise,
        max_abs_tau=book.max_abs_tau,
        duration=duration,
        dt=step,
        meta=run_meta,
    )


def _check_state(q, dq, state, velocity_limit, state_limit):
    """Stop on a non-finite or exploding state, saying which (NaN fails every comparison)."""
    q_size = np.abs(q).max()
    speed = np.abs(dq).max()
    size = np.abs(state).max() if state.size else 0.0
    if not (q_size < math.inf and speed < math.inf and size < math.inf):
        raise _Diverged("non-finite state")
    if not speed <= velocity_limit:
        raise _Diverged(f"joint speed {speed:.3g} rad/s above the limit {velocity_limit:g}")
    if not size <= state_limit:
        raise _Diverged(f"controller state {size:.3g} above the limit {state_limit:g}")


def _run_continuous(plant, controller, trajectory, disturbance, q, dq, state, ticks, h,
                    book, velocity_limit, state_limit):
    """RK4 of y = [q, q', controller state] with the controller inside the derivative."""
    n, nq, ns = plant.n, plant.nq, state.size
    measure = plant.measure
    saturate = plant.saturate
    acceleration = plant.acceleration
    output = controller.output
    sample = trajectory.sample
    account = book.account
    no_disturbance = book.no_disturbance
    saturating = plant.effort_limit is not None
    rk4 = RK4(nq, n, n + ns, plant.integrate)
    iq, idq, ic = slice(0, nq), slice(nq, nq + n), slice(nq + n, nq + n + ns)
    # The reference at each stage time; the last stage's is the next tick's first (t_end is
    # computed as the tick time is, so the two are the same float).
    references: dict[float, object] = {}

    def derivative(t, yy, out):
        reference = references.get(t)
        if reference is None:
            reference = references[t] = sample(t)
        qq, vv, cc = yy[iq], yy[idq], yy[ic]
        measurement = Measurement(qq, vv, *measure(qq, vv))
        tau, cdot = output(t, measurement, reference, cc)
        if saturating:
            tau = saturate(tau)
        tau_d = no_disturbance if disturbance is None else disturbance(t)
        out[:n] = vv
        out[n:2 * n] = acceleration(qq, vv, tau if disturbance is None else tau + tau_d)
        out[2 * n:] = cdot
        return measurement, reference, tau, tau_d

    y = np.concatenate((q, dq, state))
    quick_limit2 = min(velocity_limit, state_limit) ** 2
    for tick in range(ticks + 1):
        t = book.t_now = tick * h
        if tick == ticks:  # the final sample is logged, not integrated
            measurement, reference, tau, tau_d = derivative(t, y, rk4.slopes[0])
            account(tick, t, measurement, reference, tau, y[ic], tau_d)
            break
        t_next = (tick + 1) * h
        y_new, (measurement, reference, tau, tau_d) = rk4.step(derivative, t, y, h, t_end=t_next)
        account(tick, t, measurement, reference, tau, y[ic], tau_d)
        next_reference = references[t_next]
        references.clear()
        references[t_next] = next_reference
        y = y_new
        book.t_now = t_next
        # One dot product flags any non-finite entry (NaN fails <=) or any entry as large as
        # the smaller limit; only then the detailed check runs (and says what went wrong).
        if not y.dot(y) <= quick_limit2:
            _check_state(y[iq], y[idq], y[ic], velocity_limit, state_limit)


def _run_sampled(plant, online, trajectory, disturbance, q, dq, ticks, period, substeps,
                 book, velocity_limit, state_limit, measurement_model=None):
    """A digital controller (`OnlineController`) at 1/period Hz, zero-order hold, the plant
    sub-stepped by `PlantStepper`."""
    nq = plant.nq
    measure = plant.measure
    saturate = plant.saturate
    sample = trajectory.sample
    stepper = PlantStepper(plant, disturbance)
    y = np.concatenate((q, dq))
    for tick in range(ticks + 1):
        t = book.t_now = tick * period
        qq, vv = y[:nq].copy(), y[nq:].copy()
        reference = sample(t)
        measurement = Measurement(qq, vv, *measure(qq, vv))
        # the controller sees the measurement model's (camera's) x, x'; the book keeps the truth
        seen = measurement if measurement_model is None else measurement_model(t, measurement)
        try:
            tau = saturate(online.step(t, seen, reference))
        except ControllerOutputError as error:
            raise _Diverged("non-finite torque or controller rate") from error
        book.account(tick, t, measurement, reference, tau, online.last_state)
        if tick == ticks:
            break
        y = stepper.advance_state(t, y, tau, period, substeps, saturated=True)
        book.t_now = t + period
        _check_state(y[:nq], y[nq:], online.state_view, velocity_limit, state_limit)
