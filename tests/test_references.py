"""`sample_many` of trajectories and disturbances: the vectorized closed forms agree with
`sample` / `__call__` at every time, and a subclass that redefines `sample` (or `__call__`)
without a vectorized form is sampled through its own method, never through its parent's formula."""

from __future__ import annotations

import numpy as np

from adaptive_tracking.references import disturbances, trajectories
from adaptive_tracking.scenario.disturbance import ScaledPaperDisturbance

TIMES = np.concatenate((np.linspace(0.0, 3.0, 61), [0.7 + 1e-12, 1.0, 2.5]))


def _rows(trajectory, times):
    samples = [trajectory.sample(float(t)) for t in times]
    return [np.array([getattr(r, key) for r in samples]) for key in ("x", "dx", "ddx")]


def test_trajectory_sample_many_matches_sample():
    circle3 = trajectories.Circle(center=(0.1, 0.2, 0.3), radius=0.1, omega=-1.3, phase=0.4,
                                  basis=((1, 0, 0), (0, 0.6, 0.8)))
    for trajectory in (trajectories.Circle(), circle3,
                       trajectories.FigureEight(center=(0.0, 0.1), width=0.1, height=0.05, omega=2.0),
                       trajectories.MinimumJerk((0.0, 0.0, 0.0), (0.1, -0.2, 0.05), 1.5, t0=0.5),
                       trajectories.Blend(circle3, (0.05, 0.1, 0.2), 1.0),
                       trajectories.Waypoints([0.0, 1.0, 2.0], [[0, 0], [0.1, 0.05], [0.0, 0.1]])):
        got = trajectory.sample_many(TIMES)
        for block, expected in zip(got, _rows(trajectory, TIMES)):
            assert block.shape == (TIMES.size, trajectory.m)
            np.testing.assert_allclose(block, expected, rtol=0, atol=1e-14 * max(1.0, np.abs(expected).max()))


def test_a_subclass_that_redefines_sample_is_sampled_through_it():
    class Shifted(trajectories.Circle):
        def sample(self, t):
            reference = super().sample(t)
            reference.x = reference.x + 1.0
            return reference

    shifted = Shifted()
    x, _, _ = shifted.sample_many(TIMES)
    np.testing.assert_allclose(x, trajectories.Circle().sample_many(TIMES)[0] + 1.0, atol=1e-14)
    blended = trajectories.Blend(shifted, (0.0, 0.0), 1.0)  # Blend samples its target's way too
    np.testing.assert_allclose(blended.sample_many(TIMES)[0], _rows(blended, TIMES)[0], atol=1e-14)


def test_disturbance_sample_many_matches_call():
    class Doubled(disturbances.ConstantDisturbance):
        def __call__(self, t):
            return 2.0 * super().__call__(t) * (1.0 + t)

    for disturbance in (disturbances.PaperDisturbance(), ScaledPaperDisturbance(np.arange(1, 8)),
                        disturbances.ConstantDisturbance(2.0, 4),
                        disturbances.SinusoidalDisturbance(1.5, 10.0, 3, offset=0.5, phase=0.2),
                        Doubled(1.0, 2)):
        expected = np.array([disturbance(float(t)) for t in TIMES])
        got = disturbance.sample_many(TIMES)
        assert got.shape == (TIMES.size, disturbance.n)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-14 * max(1.0, np.abs(expected).max()))
