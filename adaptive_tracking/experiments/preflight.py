"""Checks a command runs before its real work, so an input that cannot work is refused in a
line and creates nothing.

`probe_sampling_rate`: a digital controller whose rate is too low for its gains diverges within
a fraction of a second (the paper's Table 2 gains need more than 300 Hz: at 300 Hz ABTTC's
torque reaches 3e6 N m by 0.08 s). No closed-form bound predicts this well (the fast modes
come from the joint gain eta, the task gains and the adaptation together, and depend on the
state), so the check simulates the start of the very run at the requested rate: PROBE_SECONDS,
or PROBE_SAMPLES controller periods when those are longer (at 10 Hz, 2 s: a slow controller's
instability takes a few of its periods to show), and never more than the run. It is cheap (a
few hundred controller steps) and exactly the run's own behaviour, judged by the one failure
rule (`simulation.failure`: a non-finite state, an error grown far beyond its start, sustained
saturation with a rising Lyapunov function), not only by finiteness. `run` and `paper` both
call it, so both refuse the same way (ParameterError: exit code 2).

`backend_preflight`: the compiled backend's refusals (`--backend compiled`) or its choice
(`--backend auto`, the default) made before anything is written, the loop built or loaded then,
so the run finds it in memory and its wall time is the simulation's.
"""

from __future__ import annotations

from typing import Callable

from adaptive_tracking.exceptions import ParameterError

PROBE_SECONDS = 0.5
PROBE_SAMPLES = 20


def probe_sampling_rate(simulate_for: Callable[[float], object], rate: float | None,
                        duration: float, what: str = "the controller") -> None:
    """Refuse (ParameterError) a sampled-data run that fails within its probe window (module
    docstring); `simulate_for(seconds)` runs the same closed loop for that long and returns its
    SimulationResult. Continuous runs (rate None) are not probed."""
    if rate is None:
        return
    probe = min(max(PROBE_SECONDS, PROBE_SAMPLES / rate), duration)
    result = simulate_for(probe)
    if result.diverged:
        raise ParameterError(
            f"at --rate {rate:g} Hz {what} diverges within {result.diverged_at:.3g} s "
            f"({result.divergence_reason}): its gains need a faster digital controller; raise "
            "--rate (1000 Hz is the default of the examples) or soften the gains")


def backend_preflight(backend: str | None, plant, controller, dt: float, rate: float | None,
                      measurement_model=None, q0=None) -> str | None:
    """Before a command writes anything: refuse what --backend compiled does not cover
    (CompiledBackendUnsupported), or make auto's choice; returns the one line that says what
    auto chose and why (None for an explicit backend). q0: the run's start, so that a sampled
    loop is built with the plant sub-steps a stiff damping needs there."""
    from adaptive_tracking.simulation.simulator import resolve_backend

    backend = resolve_backend(backend)
    if backend == "python":
        return None
    from adaptive_tracking.compiled import preflight, preflight_auto

    if backend == "compiled":
        preflight(plant, controller, dt, rate, measurement_model, q0)
        return None
    return preflight_auto(plant, controller, dt, rate, measurement_model, q0)
