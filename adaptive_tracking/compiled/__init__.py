"""The compiled backend: the whole closed loop (plant forward dynamics, the controller's laws,
RK4 or the sampled-data tick) generated as C by CasADi, compiled with the system C compiler and
cached on disk, with the readable Python path as the reference it must match.

    simulate(plant, controller, trajectory, duration, backend="compiled")   # any simulate() call
    ScenarioConfig(..., backend="compiled");   adaptive-tracking paper|run --backend compiled

How it keeps one source of truth: the controllers' equation groups (ABTTC's and AJAC's methods
and the right inverse of `adaptive_tracking.controllers.inverse`) are evaluated on numpy object arrays of
CasADi SX scalars with symbolic gains (`laws`), on symbolic versions of the same robot models
(`models`, built by `symbolic` from the constant `pin.Model`s), and the expressions they return
are what is compiled. A law changed in Python is a law changed in the compiled backend.

Covered: the URDF-generic control model on position tasks, ABTTC and AJAC with RightInverse,
the null-space posture, the projection, the model's joint terms (armature, viscous, Coulomb
columns), the Pinocchio plant with its armature, viscous damping, Coulomb friction (tanh, or
soft with stiction: `friction`, a fixed number of Newton steps) and effort limits, any
disturbance and trajectory (sampled in Python at the Python loop's times), continuous RK4 and
sampled mode, divergence, the log and the Lyapunov monitor. Refused with
CompiledBackendUnsupported naming the feature: pose tasks, continuous joints, the MuJoCo plant,
the camera model, the damped inverse, square task Jacobians, the paper's analytic model, other
controllers.

Modules: `symbolic` (kinematics, RNEA with symbolic inertial parameters, Cholesky forward
dynamics), `models` (control model and plant), `friction` (the truth's soft Coulomb
solve), `laws` (symbolic controllers, gains as inputs),
`loop` (the step, chunk and Lyapunov functions, the structure key), `cache` (code generation,
the compiler, the disk cache), `runner` (the simulator's loops driving them), `step` (one
controller step alone: `OnlineController(..., backend="compiled")`), `export` (that step as
C99 files, `adaptive-tracking export-c`).

Cache: see `cache.cache_root()` ($ADAPTIVE_TRACKING_CACHE_DIR, else
$XDG_CACHE_HOME/adaptive_tracking/compiled); safe to delete.

CasADi is an optional dependency (`pip install adaptive_tracking[compiled]`); this package
imports without it (numpy-free too), and a compiled run then raises CompiledBackendUnsupported
saying that CasADi is missing.
"""

from __future__ import annotations

from adaptive_tracking.exceptions import CompiledBackendUnsupported


def available() -> bool:
    """Is CasADi importable?"""
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def _require_casadi() -> None:
    if not available():
        raise CompiledBackendUnsupported(
            "this installation: CasADi is missing (pip install 'adaptive_tracking[compiled]')")


def online_output(controller):
    """`OnlineController(..., backend="compiled")`'s per-step evaluation (`step.CompiledStep`),
    or CompiledBackendUnsupported naming what is not covered (CasADi missing included)."""
    _require_casadi()
    from adaptive_tracking.compiled.step import CompiledStep

    return CompiledStep(controller)


class PreparedRun:
    """A CompiledLoop bound to one simulate() call: `run(...)` drives it, `describe()` says how
    it was obtained (cache hit, compile and load times)."""

    def __init__(self, loop, mode: str) -> None:
        self.loop = loop
        self.mode = mode

    def run(self, plant, controller, trajectory, disturbance, q, dq, state, ticks, period,
            substeps, book, velocity_limit, state_limit, truth) -> None:
        from adaptive_tracking.compiled import runner

        if self.mode == "continuous":
            runner.run_continuous(self.loop, plant, controller, trajectory, disturbance, q, dq,
                                  state, ticks, period, book, velocity_limit, state_limit, truth)
        else:
            runner.run_sampled(self.loop, plant, controller, trajectory, disturbance, q, dq,
                               ticks, period, substeps, book, velocity_limit, state_limit, truth)

    def describe(self) -> dict:
        return self.loop.describe()


def prepare_run(plant, controller, mode: str, substeps: int, measurement_model=None) -> PreparedRun:
    """The compiled loop for a simulate() call, or CompiledBackendUnsupported naming what is
    not covered (before any work)."""
    _require_casadi()
    if measurement_model is not None:
        raise CompiledBackendUnsupported("the camera model (measurement models)")
    from adaptive_tracking.compiled.loop import prepare

    return PreparedRun(prepare(plant, controller, mode, substeps), mode)


def preflight(plant, controller, dt: float = 1e-3, rate: float | None = None,
              measurement_model=None, q0=None) -> PreparedRun:
    """`prepare_run` for the loop `simulate(..., dt=dt, rate=rate, q0=q0)` will run: the
    refusals (and the build or cache load) a command makes before it writes anything. With q0,
    a sampled loop's plant sub-steps include those a stiff damping needs there
    (`simulation.integrator.stiff_substeps`, as `simulate` counts them), so the loop built here
    is the one the run uses."""
    import math

    substeps = 1 if rate is None else max(1, math.ceil((1.0 / rate) / dt - 1e-9))
    if rate is not None and q0 is not None:
        from adaptive_tracking.simulation.integrator import stiff_substeps

        substeps *= stiff_substeps(plant, q0, dt)
    return prepare_run(plant, controller, "continuous" if rate is None else "sampled", substeps,
                       measurement_model)
