"""The compiled-against-Python comparisons the compiled backend's tests share: the relative
difference of two signals and the issue's bar on every number of a run's metrics."""

from __future__ import annotations

import numpy as np


def relative_difference(a, b) -> float:
    """max |a - b| / max |a| (NaN where both are NaN, 0 for empty or all-NaN signals)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    assert np.array_equal(np.isnan(a), np.isnan(b))
    if a.size == 0 or np.all(np.isnan(a)):
        return 0.0
    return float(np.nanmax(np.abs(a - b))) / max(float(np.nanmax(np.abs(a))), 1e-300)


def assert_metrics_agree(python, compiled, controller, tolerance=1e-6) -> None:
    """Every number of the run's metrics to `tolerance` relative (the issue's bar)."""
    from adaptive_tracking.simulation.metrics import compute_metrics

    expected, got = compute_metrics(python, controller), compute_metrics(compiled, controller)
    compared = 0
    for key, value in expected.items():
        if isinstance(value, float) and key != "wall_time_s":
            if np.isnan(value):
                assert np.isnan(got[key]), key
            else:
                assert relative_difference(value, got[key]) <= tolerance, key
            compared += 1
    assert compared > 5
