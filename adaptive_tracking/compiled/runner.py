"""The compiled backend's driver: the simulator's two loops (`simulation.simulator`) with the
per-tick work done by a `CompiledLoop`, CHUNK ticks per call.

What stays in Python, exactly as on the Python path: the trajectory and the disturbance are
sampled at the very times the Python loop samples them; the run's bookkeeping is the simulator's
own `TickBook` and `Logger` (ISE summed tick by tick in the same order, peak |tau|, the log at the
log stride, the observer); divergence is found where the Python loop finds it. A chunk computes
on past a divergence (its later ticks are discarded): the first tick whose evaluation found
J_hat singular (the Python loop raises there, before booking the tick), or whose new state fails
the one failure rule's state check (`simulation.failure.within_limits` and `check_state`:
booked, then stopped one step later), ends the run with the Python path's reason.

Units: those of the simulator.
"""

from __future__ import annotations

import numpy as np

from adaptive_tracking.controllers.inverse import SQUARE_SINGULAR, RightInverse
from adaptive_tracking.controllers.task import orientation_error_angle
from adaptive_tracking.simulation.failure import Diverged, check_state, within_limits

# the Python path's reasons (simulate's `f"{type(error).__name__}: {error}"` and _run_sampled's)
SINGULAR_REASON = ("SingularJacobianError: J_hat is singular (J_hat J_hat^T not numerically "
                   "positive definite); use DampedRightInverse or keep the trajectory away from "
                   "singularities")
NONFINITE_REASON = "non-finite torque or controller rate"


def singular_message(controller) -> str:
    """What the controller's inverse raises at a singular J_hat (the square LU's own message
    for an undamped square task)."""
    if isinstance(controller.inverse, RightInverse) and controller.m == controller.n:
        return SQUARE_SINGULAR
    return SINGULAR_REASON.split(": ", 1)[1]


def singular_reason(controller) -> str:
    return f"SingularJacobianError: {singular_message(controller)}"


def _reference_rows(trajectory, times) -> np.ndarray:
    """[x_d, x_d', x_d''] at each time, (T, 3m)."""
    from adaptive_tracking.compiled.sampling import reference_rows

    return reference_rows(trajectory, times)


def _disturbance_rows(disturbance, times, n: int) -> np.ndarray:
    from adaptive_tracking.compiled.sampling import disturbance_rows

    if disturbance is None:
        return np.zeros((len(times), n))
    return disturbance_rows(disturbance, times, n)


class _Run:
    """One run's inputs and bookkeeping around the compiled functions."""

    def __init__(self, loop, plant, controller, truth, book, velocity_limit, state_limit):
        from adaptive_tracking.compiled.loop import inputs_of

        self.loop = loop
        self.evaluators = loop.evaluators()
        self.gains, self.parameters, self.truth = inputs_of(plant, controller, truth)
        self.with_truth = truth is not None
        # the physical law's V ends with its log-det divergence against the full truth, added
        # here in numpy (the compiled `lyapunov` holds the rest: compiled.loop's docstring)
        self.physical = getattr(controller, "physical", None)
        self.truth_full = None if truth is None else getattr(truth, "theta_d_full", None)
        self.book = book
        self.controller = controller
        self.n, self.m = plant.n, plant.m
        # a pose task: x and x_d hold the position rows, x' the velocity rows (m)
        self.m_position = plant.m_position if plant.orientation else plant.m
        self.orientation = bool(plant.orientation)
        self.nq = plant.nq  # the configuration's entries (a continuous joint's (cos, sin))
        self.joint_angles = plant.joint_angles  # logs hold readable angles, as the Python path's
        self.velocity_limit, self.state_limit = velocity_limit, state_limit

    def advance(self, y, w, h, count):
        """(states after each tick, outputs of each tick), both (rows, ticks), for `count`
        ticks from state y with the exogenous rows w (ticks, entries): one chunk call when
        count == CHUNK, else one step call per tick."""
        from adaptive_tracking.compiled.loop import CHUNK

        step, chunk, _ = self.evaluators
        if count == CHUNK:
            states, out = chunk(y, self.gains, self.parameters, w, h)
            return states.T, out.T
        states, outs = [], []
        for j in range(count):
            y, out = step(y, self.gains, self.parameters, w[j], h)
            y = y.ravel()
            states.append(y)
            outs.append(out.ravel())
        return np.array(states).T, np.array(outs).T

    def lyapunov(self, states, references, full_estimates=None) -> np.ndarray:
        """V at each column of `states` with the reference rows, LYAPUNOV_BLOCK per call (the
        last block padded with its last sample); with the physical law plus its divergence at
        the full estimates (n_full, columns)."""
        from adaptive_tracking.compiled.loop import LYAPUNOV_BLOCK

        evaluate = self.evaluators[2]
        count = states.shape[1]
        values = []
        for start in range(0, count, LYAPUNOV_BLOCK):
            block = np.arange(start, start + LYAPUNOV_BLOCK).clip(max=count - 1)
            value = evaluate(states[:, block].T, references[block], self.gains,
                             self.parameters, self.truth)[0]
            values.append(value.ravel()[:min(LYAPUNOV_BLOCK, count - start)])
        values = np.concatenate(values)
        if self.physical is not None:  # every sample in one call (a stack of them)
            values = values + self.controller.physical_divergence(
                self.truth_full, np.asarray(full_estimates).T)
        return values

    # the chunk's outputs -------------------------------------------------------------

    def rows(self) -> tuple[int, int, int, int]:
        """Rows of `out`: |x - x_d|^2, singular at the first evaluation, at any, non-finite."""
        base = self.n + self.m_position + self.m
        return base, base + 1, base + 2, base + 3

    def first_stop(self, evaluation_stops, states: np.ndarray):
        """(index of the first tick that stops the run, reason, booked?) or None.

        evaluation_stops: [(flags per tick, reason)] of the controller's evaluations (the tick
        is not booked); states: the state after each checked tick (columns; the tick is booked,
        then the run stops)."""
        n, nq = self.n, self.nq
        candidates = []
        for order, (flags, reason) in enumerate(evaluation_stops):
            hits = np.flatnonzero(flags != 0.0)
            if hits.size:
                candidates.append((int(hits[0]), order, reason, False))
        if states.shape[1]:
            good = within_limits(states, n, self.velocity_limit, self.state_limit, nq)
            bad = np.flatnonzero(~good)
            if bad.size:
                index = int(bad[0])
                try:
                    check_state(states[:nq, index], states[nq:nq + n, index],
                                states[nq + n:, index], self.velocity_limit, self.state_limit)
                    reason = "non-finite state"  # pragma: no cover - check_state agrees
                except Diverged as error:
                    reason = error.reason
                candidates.append((index, len(evaluation_stops), reason, True))
        if not candidates:
            return None
        index, _, reason, booked = min(candidates)
        return index, reason, booked

    def book_ticks(self, first_tick, period, starts, references, disturbances, out, count):
        """Book `count` ticks from `first_tick`: ISE, peak |tau|, the log and the observer."""
        if count <= 0:
            return
        book = self.book
        n, m, mp = self.n, self.m, self.m_position
        tau = out[:n, :count]
        x = out[n:n + mp, :count]
        dx = out[n + mp:n + mp + m, :count]
        # a pose task's frame rotations, row by row, after the flags
        rotations = out[n + mp + m + 4:n + mp + m + 13, :count] if self.orientation else None
        half = book.half_period
        previous = book.previous_error2
        ise = book.ise
        for error2 in out[n + mp + m, :count].tolist():
            if previous is not None:
                ise += half * (previous + error2)
            previous = error2
        book.ise, book.previous_error2 = ise, previous
        np.maximum(book.max_abs_tau, np.abs(tau).max(axis=1), out=book.max_abs_tau)
        ticks = np.arange(first_tick, first_tick + count)
        logged = np.flatnonzero(ticks % book.log_stride == 0)
        if logged.size:
            self._log(ticks[logged] * period, starts[:, logged], references[logged],
                      disturbances[logged], tau[:, logged], x[:, logged], dx[:, logged],
                      None if rotations is None else rotations[:, logged])
        if book.observer_stride and book.observer is not None:
            from adaptive_tracking.simulation.recording import call_observer

            for j in np.flatnonzero(ticks % book.observer_stride == 0):
                if book.observer is None:
                    break
                book.observer = call_observer(book.observer, float(ticks[j] * period),
                                               starts[:self.nq, j], x[:, j],
                                               references[j, :mp])

    def _log(self, times, states, references, disturbances, tau, x, dx, rotations=None):
        logger = self.book.logger
        start = logger.count
        rows = min(times.size, logger.t.size - start)
        if rows <= 0:
            return
        stop = start + rows
        n, m, nq, mp = self.n, self.m, self.nq, self.m_position
        logger.t[start:stop] = times[:rows]
        if nq == n:
            logger.q[start:stop] = states[:n, :rows].T
        else:
            for row in range(rows):
                logger.q[start + row] = self.joint_angles(states[:nq, row])
        logger.dq[start:stop] = states[nq:nq + n, :rows].T
        logger.x[start:stop] = x[:, :rows].T
        logger.dx[start:stop] = dx[:, :rows].T
        logger.x_d[start:stop] = references[:rows, :mp]
        logger.dx_d[start:stop] = references[:rows, mp:mp + m]
        logger.ddx_d[start:stop] = references[:rows, mp + m:mp + 2 * m]
        if rotations is not None:
            for row in range(rows):
                rotation = rotations[:, row].reshape(3, 3)
                desired = references[row, mp + 2 * m:mp + 2 * m + 9].reshape(3, 3)
                logger.rotation[start + row] = rotation
                logger.rotation_d[start + row] = desired
                logger.orientation_error[start + row] = orientation_error_angle(
                    rotation, desired, logger.rotation_axes)
        logger.tau[start:stop] = tau[:, :rows].T
        if logger.tau_d is not None:
            logger.tau_d[start:stop] = disturbances[:rows]
        controller_states = states[nq + n:, :rows]
        estimates = self.controller.unpack(controller_states)
        for key, value in estimates.items():
            logger.estimates[key][start:stop] = np.asarray(value).T
        if logger.lyapunov is not None:
            logger.lyapunov[start:stop] = self.lyapunov(states[:, :rows], references[:rows],
                                                        estimates.get("full_dynamic_hat"))
        logger.count = stop


def run_continuous(loop, plant, controller, trajectory, disturbance, q, dq, state, ticks, h,
                   book, velocity_limit, state_limit, truth) -> None:
    """The continuous loop (simulator._run_continuous) on the compiled RK4 step."""
    from adaptive_tracking.compiled.loop import CHUNK

    run = _Run(loop, plant, controller, truth, book, velocity_limit, state_limit)
    n = plant.n
    half = 0.5 * h
    y = np.concatenate((q, dq, state))
    tick = 0
    tick_rows = _reference_rows(trajectory, [0.0])
    tick_disturbances = _disturbance_rows(disturbance, [0.0], n)
    _, first_row, any_row, _ = run.rows()
    while tick < ticks:
        count = min(CHUNK, ticks - tick)
        times = [(tick + j) * h for j in range(count + 1)]  # as the Python loop forms them
        halves = [t + half for t in times[:-1]]
        references = np.vstack((tick_rows[-1:], _reference_rows(trajectory, times[1:])))
        reference_halves = _reference_rows(trajectory, halves)
        disturbances = np.vstack((tick_disturbances[-1:],
                                  _disturbance_rows(disturbance, times[1:], n)))
        disturbance_halves = _disturbance_rows(disturbance, halves, n)
        w = np.hstack((references[:-1], reference_halves, references[1:], disturbances[:-1],
                       disturbance_halves, disturbances[1:]))
        states, out = run.advance(y, w, h, count)
        starts = np.hstack((y[:, None], states[:, :-1]))
        stop = run.first_stop([(out[any_row], singular_reason(controller))], states)
        if stop is None:
            run.book_ticks(tick, h, starts, references, disturbances, out, count)
            y = states[:, -1].copy()
            tick += count
            tick_rows, tick_disturbances = references, disturbances
            continue
        index, reason, booked = stop
        run.book_ticks(tick, h, starts, references, disturbances, out, index + int(booked))
        book.t_now = (tick + index + int(booked)) * h
        book.stop(reason)
        return
    # the final sample is logged, not integrated (its first evaluation only)
    book.t_now = ticks * h
    w = np.concatenate((tick_rows[-1], tick_rows[-1], tick_rows[-1], tick_disturbances[-1],
                        tick_disturbances[-1], tick_disturbances[-1]))
    _, out = run.advance(y, w[None, :], h, 1)
    if out[first_row, 0] != 0.0:
        book.stop(singular_reason(controller))
        return
    run.book_ticks(ticks, h, y[:, None], tick_rows[-1:], tick_disturbances[-1:], out, 1)


def run_sampled(loop, plant, controller, trajectory, disturbance, q, dq, ticks, period,
                substeps, book, velocity_limit, state_limit, truth) -> None:
    """The sampled loop (simulator._run_sampled) on the compiled controller tick."""
    from adaptive_tracking.compiled.loop import CHUNK

    run = _Run(loop, plant, controller, truth, book, velocity_limit, state_limit)
    n = plant.n
    step = period / substeps
    half = 0.5 * step
    y = np.concatenate((q, dq, controller.initial_state()))
    _, _, any_row, nonfinite_row = run.rows()
    tick = 0
    while tick <= ticks:
        count = min(CHUNK, ticks + 1 - tick)  # the final tick is booked too
        times = [(tick + j) * period for j in range(count)]
        references = _reference_rows(trajectory, times)
        stage_times = []
        for t in times:
            for sub in range(substeps):
                start = t + sub * step
                stage_times += [start, start + half, start + step]
        disturbances = _disturbance_rows(disturbance, stage_times, n)
        w = np.hstack((references, disturbances.reshape(count, 3 * substeps * n)))
        states, out = run.advance(y, w, period, count)
        starts = np.hstack((y[:, None], states[:, :-1]))
        logged_disturbances = disturbances[::3 * substeps]
        final = tick + count - 1 == ticks
        # the final tick's new state is never formed on the Python path: not checked
        stop = run.first_stop([(out[any_row], singular_reason(controller)), (out[nonfinite_row], NONFINITE_REASON)],
                              states[:, :-1] if final else states)
        if stop is None:
            run.book_ticks(tick, period, starts, references, logged_disturbances, out, count)
            y = states[:, -1].copy()
            tick += count
            continue
        index, reason, booked = stop
        run.book_ticks(tick, period, starts, references, logged_disturbances, out,
                       index + int(booked))
        t = (tick + index) * period
        book.t_now = t + period if booked else t
        book.stop(reason)
        return
    book.t_now = ticks * period


