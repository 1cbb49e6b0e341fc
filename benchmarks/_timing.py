"""Timing helper shared by the benchmark scripts (run them as `python benchmarks/<script>.py`, so
this folder is on sys.path): the median per-call cost of a function over a list of states."""

from __future__ import annotations

import statistics
import time
from typing import Callable, Sequence


def median_microseconds(call: Callable, states: Sequence[tuple], repeats: int) -> float:
    """Median over `repeats` passes of the mean time per call over all `states` (us); the
    first 50 states are run once first as a warm-up."""
    for state in states[:50]:
        call(*state)
    per_call = []
    for _ in range(repeats):
        start = time.perf_counter()
        for state in states:
            call(*state)
        per_call.append((time.perf_counter() - start) / len(states) * 1e6)
    return statistics.median(per_call)
