"""The trajectory and disturbance at many times at once, for the compiled backend's inputs.

The compiled loop is fed the reference and the disturbance at the times the Python loop samples
them (two per RK4 step); sampling 80,000 times through `sample(t)` costs more than the compiled
loop itself. For the project's own trajectory and disturbance classes (exact types: a subclass
may change `sample`) the same formulas are evaluated on a vector of times here, in the same
operation order as their `sample` / `__call__` (tests/test_compiled_backend.py checks them
against those to rounding); anything else is sampled one time at a time. These belong next to
the classes (a `sample_many(times)` of each); until then they live here.

Units: those of the trajectories (m, m/s, m/s^2) and disturbances (N m).
"""

from __future__ import annotations

import numpy as np


def _circle(trajectory, t):
    w = trajectory.omega
    angle = w * t + trajectory.phase
    c, s = np.cos(angle), np.sin(angle)
    dc, ds = -w * s, w * c
    ddc, dds = -w * w * c, -w * w * s
    columns = [[], [], []]
    for center, ru, rv in trajectory._axes:
        columns[0].append(center + (c * ru + s * rv))
        columns[1].append(dc * ru + ds * rv)
        columns[2].append(ddc * ru + dds * rv)
    return [np.stack(block, axis=1) for block in columns]


def _figure_eight(trajectory, t):
    w = trajectory.omega
    s1, c1 = np.sin(w * t), np.cos(w * t)
    s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
    basis = trajectory._basis
    x = np.stack((s1, s2), axis=1) @ basis + trajectory.center
    dx = np.stack((w * c1, 2 * w * c2), axis=1) @ basis
    ddx = np.stack((-w * w * s1, -4 * w * w * s2), axis=1) @ basis
    return [x, dx, ddx]


def _quintic(tau):
    t2 = tau * tau
    sigma = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    dsigma = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    ddsigma = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2)
    before, after = tau <= 0.0, tau >= 1.0
    sigma = np.where(before, 0.0, np.where(after, 1.0, sigma))
    dsigma = np.where(before | after, 0.0, dsigma)
    ddsigma = np.where(before | after, 0.0, ddsigma)
    return sigma, dsigma, ddsigma


def _minimum_jerk(trajectory, t):
    T = trajectory.duration
    sigma, dsigma, ddsigma = _quintic((t - trajectory.t0) / T)
    delta = trajectory._delta
    return [trajectory.start + sigma[:, None] * delta, (dsigma / T)[:, None] * delta,
            (ddsigma / (T * T))[:, None] * delta]


def _blend(trajectory, t):
    target = reference_blocks(trajectory.trajectory, t)
    if target is None:
        return None
    x, dx, ddx = target
    T = trajectory.blend_time
    blending = t < T
    if not blending.any():
        return target
    sigma, dsigma, ddsigma = _quintic(t / T)
    dsigma = dsigma / T
    ddsigma = ddsigma / (T * T)
    offset = x - trajectory.start
    s, d, dd = sigma[:, None], dsigma[:, None], ddsigma[:, None]
    blended = [trajectory.start + s * offset, d * offset + s * dx,
               dd * offset + (2.0 * d) * dx + s * ddx]
    keep = blending[:, None]
    return [np.where(keep, new, old) for new, old in zip(blended, target)]


def reference_blocks(trajectory, t):
    """[x_d, x_d', x_d''] at the times t (T,), each (T, m), or None for a class not known here."""
    from adaptive_tracking.references import trajectories

    vectorized = {trajectories.Circle: _circle, trajectories.FigureEight: _figure_eight,
                  trajectories.MinimumJerk: _minimum_jerk, trajectories.Blend: _blend}
    function = vectorized.get(type(trajectory))
    return None if function is None else function(trajectory, np.asarray(t, dtype=float))


def reference_rows(trajectory, times) -> np.ndarray:
    """[x_d, x_d', x_d''] at each time, (T, 3m)."""
    blocks = reference_blocks(trajectory, times)
    if blocks is None:
        samples = list(map(trajectory.sample, times))
        blocks = [np.array([r.x for r in samples]), np.array([r.dx for r in samples]),
                  np.array([r.ddx for r in samples])]
    return np.hstack(blocks)


def disturbance_rows(disturbance, times, n: int) -> np.ndarray:
    """tau_d at each time, (T, n)."""
    from adaptive_tracking.references import disturbances
    from adaptive_tracking.scenario.disturbance import ScaledPaperDisturbance

    t = np.asarray(times, dtype=float)
    kind = type(disturbance)
    if kind is disturbances.PaperDisturbance or kind is ScaledPaperDisturbance:
        paper = np.stack((20.0 + 5.0 * np.cos(20.0 * t) + 5.0 * np.exp(-3.0 * t),
                          15.0 + 5.0 * np.sin(30.0 * t) + 5.0 * np.exp(-2.0 * t),
                          15.0 + 5.0 * np.sin(40.0 * t) + 5.0 * np.exp(-t)), axis=1)
        if kind is disturbances.PaperDisturbance:
            return paper
        return paper[:, disturbance._component] * disturbance.scale
    if kind is disturbances.ConstantDisturbance:
        return np.tile(disturbance.value, (t.size, 1))
    if kind is disturbances.SinusoidalDisturbance:
        return disturbance.offset + disturbance.amplitude * np.sin(
            disturbance.omega * t[:, None] + disturbance.phase)
    return np.array([disturbance(time) for time in times], dtype=float).reshape(t.size, n)
