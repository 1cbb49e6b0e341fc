"""A controller in the user's own loop: `OnlineController` owns a controller's state and advances
it one period per call, the way a robot driver, a ROS 2 node or another simulator calls it.

    online = OnlineController(ABTTC(model, gains, theta_k0, theta_d0), rate=1000.0)
    while running:
        tau = online.step(t, Measurement(q, dq, x, dx), trajectory.sample(t))
        send(tau)

Each `step(t, measurement, reference)` evaluates the pure law `controller.output`, returns the
torque tau (N m) and advances the controller state (the estimates theta_k_hat, theta_d_hat and
auxiliary signals) by one forward-Euler step of the period, exactly as the simulator's
sampled-data mode does (that mode is this object in a loop, so the two cannot drift apart).

Timing. Calls are expected every period 1/rate. A call that comes up to `max_late_periods`
periods after the previous one is integrated honestly: the state is advanced over the time that
really elapsed (with the rate held from the previous call), not over one nominal period. A call
later than that, or one whose t does not increase, raises `ControllerTimingError` and leaves the
state unchanged: after a pause, call `resume(t)` to restart the clock from the current state.

Refusals. A measurement of the wrong size or with a non-finite entry raises
`MeasurementError` (signals may be lists or tuples: they are converted once); a t that is not a
finite number raises `ControllerTimingError`, on the first call too; a non-finite torque or
state rate (the estimated Jacobian became singular, say) raises `ControllerOutputError`. In all
these cases the state is left as it was, so the user's loop can hold the last torque or stop
safely.

Checkpoints. `state` is a copy of the controller state (settable); `checkpoint()` /
`restore(checkpoint)` give and take a JSON-safe dict (controller name, sizes, time, state),
and `save(path)` / `load(path)` write and read it as a JSON file (a file that cannot be
written raises `CheckpointError`, the library's error for it, also an OSError; one that
cannot be read or parsed, ParameterError).

Backends. `backend="python"` (default) evaluates the readable laws; `backend="compiled"`
evaluates the same laws as one compiled CasADi function (`adaptive_tracking.compiled.step`,
built once here, cached on disk; CasADi's interpreter without a C compiler), with the same
timing, refusals and checkpoints. On position tasks whose signals are already float64 arrays of
the right shapes, one compiled call does the whole tick (the law, the Euler update and the
finiteness checks; the error messages come from the general checks, run only when a flag is
raised): about 6 us less per call on panda than replacing `controller.output` alone. What the
compiled backend does not cover raises CompiledBackendUnsupported here, before the first call.

Units: t in s, rate in Hz, tau in N m (N for prismatic joints).
"""

from __future__ import annotations

import contextlib
import importlib
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from adaptive_tracking.controllers.base import Controller, Measurement, Reference
from adaptive_tracking.exceptions import (
    CheckpointError,
    ControllerOutputError,
    ControllerTimingError,
    MeasurementError,
    ParameterError,
)
from adaptive_tracking.io.validation import positive_number

CHECKPOINT_FORMAT = "adaptive_tracking.OnlineController/1"
# backend -> "module:function" building the per-step evaluation (controller -> callable with
# controller.output's signature), imported on first use as the controller registry imports its
# default-gain rules: the compiled backend is a layer above the controllers
STEP_BACKENDS = {"compiled": "adaptive_tracking.compiled:online_output"}


def step_evaluation(controller: Controller, backend: str):
    """controller.output for backend "python", else the backend's evaluation of the same laws."""
    if backend == "python":
        return controller.output
    if backend not in STEP_BACKENDS:
        raise ParameterError(f"backend={backend!r}: choose one of "
                             f"{', '.join(['python', *STEP_BACKENDS])}")
    module_name, function_name = STEP_BACKENDS[backend].split(":")
    return getattr(importlib.import_module(module_name), function_name)(controller)


def _float_array(value, name: str) -> np.ndarray:
    """A measurement signal as a float array (MeasurementError if it is not numbers)."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise MeasurementError(f"measurement {name} = {value!r} is not an array of numbers; "
                               "the controller state is unchanged") from error


def _as_reference(reference: Reference) -> Reference:
    """The reference with float-array signals (converted only when given as sequences)."""
    signals = (reference.x, reference.dx, reference.ddx)
    if all(type(value) is np.ndarray for value in signals):
        return reference
    try:
        x, dx, ddx = (np.asarray(value, dtype=float) for value in signals)
    except (TypeError, ValueError) as error:
        raise ParameterError(f"reference {reference!r} is not arrays of numbers") from error
    rotation = None if reference.rotation is None else np.asarray(reference.rotation, dtype=float)
    return Reference(x, dx, ddx, rotation)


def _finite_time(t) -> bool:
    """Whether t is a finite number (NaN and inf would refuse every later call)."""
    try:
        return math.isfinite(t)
    except TypeError:
        return False


def _os_reason(error: OSError) -> str:
    """An OSError's reason without its repeated path ("Read-only file system")."""
    return error.strerror or str(error)


class OnlineController:
    """Stateful wrapper of a `Controller` for a loop at `rate` Hz.

    controller: ABTTC, AJAC or any Controller; rate: calls per second (Hz);
    max_late_periods: how many periods a call may come after the previous one and still be
    integrated (default 5); effort_limit: optional (n,) or scalar N m, ``|tau|`` is clipped to it
    (the adaptation laws do not depend on tau, so clipping changes no estimate);
    backend: "python" or "compiled" (module docstring).
    """

    def __init__(self, controller: Controller, rate: float, max_late_periods: float = 5.0,
                 effort_limit=None, backend: str = "python") -> None:
        rate = positive_number("rate", rate, unit="Hz")
        if not (math.isfinite(max_late_periods) and max_late_periods >= 1):
            raise ParameterError(f"max_late_periods={max_late_periods!r} must be >= 1")
        self.controller = controller
        self.rate = rate
        self.period = 1.0 / rate
        self.max_late_periods = float(max_late_periods)
        self.n, self.m = controller.n, controller.m
        self.nq = controller.nq
        task = controller.task
        self._shapes = ((self.nq,), (self.n,), (task.m_position,), (self.m,))
        self._orientation = task.orientation
        self._limit = None
        if effort_limit is not None:
            limit = np.array(effort_limit, dtype=float).ravel()
            if limit.size == 1:
                limit = np.full(self.n, float(limit[0]))
            if limit.size != self.n or np.any(np.isnan(limit)) or np.any(limit <= 0):
                raise ParameterError(
                    f"effort_limit must be positive, one value or {self.n}, got {limit.tolist()}")
            self._limit = limit
        self.backend = backend
        self._output = step_evaluation(controller, backend)
        # the compiled backend's whole-tick call (checks, law and Euler update in C) on
        # position tasks; pose tasks and the Python backend take the general path
        self._advance = None if task.orientation else getattr(self._output, "advance", None)
        self._reference_shape = (self.m,)
        # how the step was obtained (compiled: mechanism, cache hit, build and compile times)
        self.backend_info = dict(getattr(self._output, "info", {"backend": backend}))
        self.reset()

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        """Back to the controller's initial state; the next call starts the clock."""
        self._state = self.controller.initial_state()
        self.last_state = self._state
        self._last_t: float | None = None
        self._last_rate: np.ndarray | None = None
        self.steps = 0

    def resume(self, t: float | None = None) -> None:
        """Keep the state but restart the clock (after a pause): the next call is not checked
        against the previous one, and the state is not advanced over the gap."""
        if t is not None and not _finite_time(t):
            raise ControllerTimingError(f"resume at t={t!r}: t must be a finite number of seconds")
        self._last_t = None if t is None else float(t) - self.period
        self._last_rate = None

    @property
    def state(self) -> np.ndarray:
        """A copy of the controller state at the next call's time."""
        return self._state.copy()

    @state.setter
    def state(self, value) -> None:
        array = np.array(value, dtype=float).ravel()
        if array.shape != self._state.shape or not np.all(np.isfinite(array)):
            raise ParameterError(
                f"state must be {self._state.size} finite numbers, got {array.size} entries")
        self._state = array

    @property
    def state_view(self) -> np.ndarray:
        """The state itself, not a copy (no cost; do not modify it)."""
        return self._state

    @property
    def estimates(self) -> dict[str, np.ndarray]:
        """Named copies of the state: theta_k_hat (m), theta_d_hat, and the controller's
        auxiliary signals (ABTTC: mu, nu)."""
        return {key: np.array(value) for key, value in self.controller.unpack(self._state).items()}

    @property
    def time(self) -> float | None:
        """t of the last accepted call (s), None before the first."""
        return self._last_t

    # ------------------------------------------------------------------ the loop

    def _check(self, measurement: Measurement) -> Measurement:
        """Shapes and finiteness; one dot-product sum flags any NaN or inf (the detailed check
        then names the signal), so a good measurement costs a few hundred nanoseconds. Signals
        given as sequences (lists, tuples) or integer arrays are converted to float arrays once,
        into a new Measurement (the caller's is not modified), which is returned."""
        q, dq, x, dx = signals = (measurement.q, measurement.dq, measurement.x, measurement.dx)
        rotation = measurement.rotation if self._orientation else None
        if not (type(q) is np.ndarray and type(dq) is np.ndarray and type(x) is np.ndarray
                and type(dx) is np.ndarray and q.dtype == dq.dtype == x.dtype == dx.dtype
                == np.float64) or (self._orientation and type(rotation) is not np.ndarray):
            signals = tuple(_float_array(value, name) for value, name
                            in zip(signals, ("q", "dq", "x", "dx")))
            if self._orientation:
                rotation = None if rotation is None else _float_array(rotation, "rotation")
            measurement = Measurement(*signals, rotation=rotation if self._orientation
                                      else measurement.rotation)
        for value, shape, name in zip(signals, self._shapes, ("q", "dq", "x", "dx")):
            if value.shape != shape:
                raise MeasurementError(
                    f"measurement {name} has shape {value.shape}, expected {shape}; "
                    "the controller state is unchanged")
        if self._orientation:
            if getattr(rotation, "shape", None) != (3, 3):
                raise MeasurementError(
                    f"measurement rotation has shape {np.shape(rotation)}, expected (3, 3) on a "
                    "pose task; the controller state is unchanged")
            signals = signals + (rotation.ravel(),)
        total = 0.0
        for value in signals:
            total += value.dot(value)
        if not math.isfinite(total):
            for value, name in zip(signals, ("q", "dq", "x", "dx", "rotation")):
                if not np.all(np.isfinite(value)):
                    raise MeasurementError(
                        f"measurement {name} = {np.asarray(value).tolist()} is not finite; "
                        "the controller state is unchanged")
        return measurement

    def _state_at(self, t) -> np.ndarray:
        """The state a call at t starts from (ControllerTimingError for a t that is not finite,
        not after the previous call, or too late)."""
        if not _finite_time(t):
            raise ControllerTimingError(
                f"step at t={t!r}: t must be a finite number of seconds; the controller state "
                "is unchanged")
        state = self._state
        last_t = self._last_t
        if last_t is not None:
            elapsed = t - last_t
            period = self.period
            if not elapsed > 0:
                raise ControllerTimingError(
                    f"step at t={t!r} s does not come after the previous one at {last_t!r} s; "
                    "the controller state is unchanged (call reset() or resume(t))")
            if elapsed > self.max_late_periods * period:
                raise ControllerTimingError(
                    f"step at t={t:.6g} s is {elapsed / period:.1f} periods after the previous "
                    f"one (at most {self.max_late_periods:g}); the controller state is "
                    "unchanged (call resume(t) after a pause)")
            if self._last_rate is not None and abs(elapsed - period) > 1e-9 * period:
                # the previous call advanced the state by one period; account for the rest of
                # the time that really elapsed, at the rate held from that call
                state = state + (elapsed - period) * self._last_rate
        return state

    def _plain(self, measurement: Measurement, reference: Reference) -> bool:
        """Whether every signal is already a float64 array of its shape (then nothing needs
        converting and only finiteness is left to check, which the compiled tick does)."""
        shapes = self._shapes
        r = self._reference_shape
        for value, shape in ((measurement.q, shapes[0]), (measurement.dq, shapes[1]),
                             (measurement.x, shapes[2]), (measurement.dx, shapes[3]),
                             (reference.x, r), (reference.dx, r), (reference.ddx, r)):
            if type(value) is not np.ndarray or value.dtype != np.float64 or value.shape != shape:
                return False
        return True

    def _compiled_tick(self, t: float, measurement: Measurement, reference: Reference):
        """`step` on the compiled backend's whole-tick call: the same checks in the same order
        and the same refusals as the general path (a bad measurement is named before a timing
        error, as there), with finiteness judged in C."""
        try:
            state = self._state_at(t)
        except ControllerTimingError:
            self._check(measurement)  # a bad measurement is reported first, as in `step`
            raise
        tau, state_next, rate, flags = self._advance(measurement, reference, state, self.period)
        if flags[2]:  # an input is not finite: the general check names a bad measurement
            self._check(measurement)
        if flags[0]:  # the evaluation's own refusal (SingularJacobianError), by calling it
            self._output(t, measurement, reference, state)
        if flags[1]:
            raise ControllerOutputError(
                f"the controller produced a non-finite torque or state rate at t={t:.6g} s; "
                "the controller state is unchanged")
        tau = tau.copy()
        if self._limit is not None:
            np.minimum(np.maximum(tau, -self._limit, out=tau), self._limit, out=tau)
        self.last_state = state
        self._state = state_next.copy()
        self._last_t = t
        self._last_rate = rate.copy()
        self.steps += 1
        return tau

    def step(self, t: float, measurement: Measurement, reference: Reference) -> np.ndarray:
        """tau (n,) at time t (s) for this measurement and reference; advances the state.
        Measurement and reference signals may be sequences (converted once to float arrays)."""
        if self._advance is not None and self._plain(measurement, reference):
            return self._compiled_tick(t, measurement, reference)
        measurement = self._check(measurement)
        reference = _as_reference(reference)
        state = self._state_at(t)
        tau, rate = self._output(t, measurement, reference, state)
        if not (math.isfinite(tau.dot(tau)) and math.isfinite(rate.dot(rate))):
            raise ControllerOutputError(
                f"the controller produced a non-finite torque or state rate at t={t:.6g} s; "
                "the controller state is unchanged")
        if self._limit is not None:
            tau = np.clip(tau, -self._limit, self._limit)
        self.last_state = state  # what tau was computed from (never mutated afterwards)
        self._state = state + self.period * rate  # the digital controller's own (Euler) update
        self._last_t = t
        self._last_rate = rate
        self.steps += 1
        return tau

    # ------------------------------------------------------------------ checkpoints

    def checkpoint(self) -> dict:
        """A JSON-safe snapshot: format, controller name, sizes, rate, time, state."""
        return {
            "format": CHECKPOINT_FORMAT,
            "controller": self.controller.name,
            "n": self.n, "m": self.m,
            "n_kinematic": self.controller.n_kinematic,
            "n_dynamic": self.controller.n_dynamic,
            "rate": self.rate,
            "time": self._last_t,
            "steps": self.steps,
            "state": self._state.tolist(),
            "last_rate": None if self._last_rate is None else self._last_rate.tolist(),
        }

    def restore(self, checkpoint: dict) -> None:
        """Take back a `checkpoint()` of a controller of the same kind and size."""
        if not isinstance(checkpoint, dict) or checkpoint.get("format") != CHECKPOINT_FORMAT:
            raise ParameterError(f"not an OnlineController checkpoint (format {CHECKPOINT_FORMAT})")
        mine = self.checkpoint()
        for key in ("controller", "n", "m", "n_kinematic", "n_dynamic"):
            if checkpoint.get(key) != mine[key]:
                raise ParameterError(
                    f"checkpoint is for {key}={checkpoint.get(key)!r}, this controller has "
                    f"{mine[key]!r}")
        state = np.array(checkpoint["state"], dtype=float)
        if state.shape != self._state.shape or not np.all(np.isfinite(state)):
            raise ParameterError(f"checkpoint state must be {self._state.size} finite numbers")
        self._state = state
        self._last_t = checkpoint.get("time")
        last_rate = checkpoint.get("last_rate")
        self._last_rate = None if last_rate is None else np.array(last_rate, dtype=float)
        self.steps = int(checkpoint.get("steps") or 0)

    def save(self, path) -> Path:
        """Write `checkpoint()` as JSON (atomically: a crash never leaves half a file). A file
        that cannot be written (read-only or missing directory, full disk) raises
        CheckpointError naming the path, and leaves no temporary file behind."""
        path = Path(path)
        text = json.dumps(self.checkpoint())
        try:
            handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
        except OSError as error:
            raise CheckpointError(f"cannot write checkpoint {path}: {_os_reason(error)}") from error
        try:
            with os.fdopen(handle, "w") as stream:
                stream.write(text)
            os.replace(temporary, path)
        except BaseException as error:
            with contextlib.suppress(OSError):
                os.unlink(temporary)
            if isinstance(error, OSError):
                raise CheckpointError(
                    f"cannot write checkpoint {path}: {_os_reason(error)}") from error
            raise
        return path

    def load(self, path) -> None:
        """`restore` from a file written by `save`."""
        try:
            checkpoint = json.loads(Path(path).read_text())
        except (OSError, ValueError) as error:
            raise ParameterError(f"cannot read checkpoint {path}: {error}") from error
        self.restore(checkpoint)
