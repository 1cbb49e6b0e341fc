"""The trajectory and disturbance at many times at once, for the compiled backend's inputs.

The compiled loop is fed the reference and the disturbance at the times the Python loop samples
them (two per RK4 step); sampling 80,000 times through `sample(t)` costs more than the compiled
loop itself, so both come from the classes' own `sample_many(times)` (a closed form on the
vector of times where the class has one, the same formulas as its `sample` / `__call__`;
tests/test_compiled_backend.py checks them against those to rounding).

Units: those of the trajectories (m, m/s, m/s^2) and disturbances (N m).
"""

from __future__ import annotations

import numpy as np

from adaptive_tracking.references.orientation import PoseTrajectory
from adaptive_tracking.references.trajectories import defining_class


def reference_rows(trajectory, times) -> np.ndarray:
    """[x_d, x_d', x_d''] at each time, (T, 3m); for a pose trajectory [x_d (m_p), x_d' (m),
    x_d'' (m), R_d row by row (9)] (m = m_p + 3: the angular velocity and acceleration end x_d'
    and x_d''), the layout of `loop.reference_layout`."""
    if not getattr(trajectory, "orientation", False):
        return np.hstack(trajectory.sample_many(times))
    position = getattr(trajectory, "position_trajectory", None)
    orientation = getattr(trajectory, "orientation_reference", None)
    if position is None or orientation is None or defining_class(
            type(trajectory), "sample") is not PoseTrajectory:
        samples = [trajectory.sample(float(t)) for t in times]  # a pose trajectory of its own
        return np.array([np.concatenate((r.x, r.dx, r.ddx, np.ravel(r.rotation)))
                         for r in samples]).reshape(len(samples), -1)
    x, dx, ddx = position.sample_many(times)
    rotations, omegas, domegas = orientation.sample_many(times)
    return np.hstack((x, dx, omegas, ddx, domegas, rotations.reshape(len(rotations), 9)))


def disturbance_rows(disturbance, times, n: int) -> np.ndarray:
    """tau_d at each time, (T, n); a user's disturbance without `sample_many` is called per time."""
    t = np.asarray(times, dtype=float)
    if hasattr(disturbance, "sample_many"):
        return np.asarray(disturbance.sample_many(t), dtype=float).reshape(t.size, n)
    return np.array([disturbance(time) for time in times], dtype=float).reshape(t.size, n)
