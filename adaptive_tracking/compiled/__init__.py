"""The compiled backend: the whole closed loop (plant forward dynamics, the controller's laws,
RK4 or the sampled-data tick) generated as C by CasADi, compiled with the system C compiler and
cached on disk, with the readable Python path as the reference it must match.

    simulate(plant, controller, trajectory, duration, backend="compiled")   # any simulate() call
    ScenarioConfig(..., backend="compiled");   adaptive-tracking paper|run --backend compiled

`backend="auto"` (the default of the commands and of `simulate`, unless
$ADAPTIVE_TRACKING_BACKEND says otherwise) uses this backend when CasADi and a C compiler are
present and the run is covered, and the Python path otherwise, saying why (`choose_for_run`).

How it keeps one source of truth: the controllers' equation groups (ABTTC's and AJAC's methods
and the right inverse of `adaptive_tracking.controllers.inverse`) are evaluated on numpy object arrays of
CasADi SX scalars with symbolic gains (`laws`), on symbolic versions of the same robot models
(`models`, built by `symbolic` from the constant `pin.Model`s), and the expressions they return
are what is compiled. A law changed in Python is a law changed in the compiled backend.

Covered: the URDF-generic control model on position and pose tasks (continuous joints and
square task Jacobians included), ABTTC and AJAC with RightInverse or DampedRightInverse, the
null-space posture, the projection, the model's joint terms (armature, viscous, Coulomb
columns), the physically consistent adaptation law and composite adaptation (`laws`), the
Pinocchio plant with its armature, viscous damping, Coulomb friction (tanh, or
soft with stiction: `friction`, a fixed number of Newton steps) and effort limits, any
disturbance and trajectory (sampled in Python at the Python loop's times), continuous RK4 and
sampled mode, divergence, the log and the Lyapunov monitor. Where the loop is not covered (the
MuJoCo plant, the camera model) the Python loop runs around the compiled controller step
(`ControllerStepRun`). Refused with CompiledBackendUnsupported naming the feature: the damped
inverse beyond three task axes, pose tasks, continuous joints and the physically consistent
and composite laws in the C export, the paper's analytic model, other controllers.

Modules: `symbolic` (kinematics, RNEA with symbolic inertial parameters, Cholesky forward
dynamics, continuous joints' configuration maps), `linear_algebra` (the right inverse's LU and
Cholesky where the Python path calls LAPACK), `models` (control model and plant), `friction`
(the truth's soft Coulomb solve), `laws` (symbolic controllers, gains as inputs), `loop` (the
step, chunk and Lyapunov functions, the structure key), `cache` (code generation, the
compiler, the disk cache), `runner` (the simulator's loops driving them), `step` (one
controller step alone, `OnlineController(..., backend="compiled")`), `export` (that step as C99
files, `adaptive-tracking export-c`).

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


class ControllerStepRun:
    """The controller alone compiled, for a simulate() call whose loop the backend does not
    cover (the MuJoCo plant, the camera model, a plant it cannot write symbolically): the
    Python loop runs with the controller's per-tick evaluation replaced by the compiled step
    (`step.CompiledStep`, the same laws), so the plant, the measurement model and the
    bookkeeping are the Python path's own. `loop_refusal` says why the whole loop is not
    compiled."""

    def __init__(self, step, loop_refusal: str) -> None:
        self.step = step
        self.loop_refusal = loop_refusal

    def describe(self) -> dict:
        return {**self.step.info, "loop": "python, the controller step compiled",
                "loop_not_compiled_because": f"the compiled loop does not cover "
                                             f"{self.loop_refusal} yet"}


def prepare_for_simulate(plant, controller, mode: str, substeps: int, measurement_model=None):
    """What `simulate(..., backend="compiled")` runs: the whole loop compiled (`PreparedRun`)
    where the backend covers it, else the Python loop around the compiled controller step
    (`ControllerStepRun`) where it covers the controller; CompiledBackendUnsupported naming
    what is not covered otherwise."""
    try:
        return prepare_run(plant, controller, mode, substeps, measurement_model)
    except CompiledBackendUnsupported as loop_refusal:
        if not available():
            raise
        step = online_output(controller)  # its own refusal names what the laws do not cover
        return ControllerStepRun(step, loop_refusal.feature)


def choose_for_run(plant, controller, mode: str, substeps: int,
                   measurement_model=None) -> tuple[PreparedRun | None, str]:
    """What `backend="auto"` runs: (the prepared compiled loop, "") where CasADi and a C
    compiler are present and the run is covered, else (None, why the Python path runs: the
    missing piece, or the feature not covered). CasADi's interpreter does not count: it is
    slower than the Python path on arms, so auto prefers Python then. A failed C build also
    falls back (its message is the reason), so a broken toolchain never stops a run."""
    if not available():
        return None, "CasADi is not installed (pip install 'adaptive_tracking[compiled]')"
    from adaptive_tracking.compiled.cache import COMPILER_ENVIRONMENT, find_compiler

    if find_compiler() is None:
        import os

        if os.environ.get(COMPILER_ENVIRONMENT, "").lower() == "none":
            return None, f"{COMPILER_ENVIRONMENT}=none (no C compilation)"
        return None, "no C compiler found ($CC, cc, gcc)"
    try:
        return prepare_for_simulate(plant, controller, mode, substeps, measurement_model), ""
    except CompiledBackendUnsupported as refusal:
        return None, f"the compiled backend does not cover {refusal.feature} yet"
    except RuntimeError as failure:  # the C compiler failed (cache.compile_into_cache)
        return None, f"the C build failed ({str(failure)[:200]})"


def substeps_for(dt: float, rate: float | None, plant=None, q0=None) -> int:
    """The plant sub-steps per controller tick simulate() uses at dt for a controller at
    `rate` Hz (1 when continuous), with those a stiff damping needs at q0 when the plant and
    q0 are given (`simulation.integrator.stiff_substeps`, as `simulate` counts them)."""
    from adaptive_tracking.simulation.integrator import plant_substeps, stiff_substeps

    if rate is None:
        return 1
    stiff = stiff_substeps(plant, q0, dt) if plant is not None and q0 is not None else 1
    return plant_substeps(1.0 / rate, dt, stiff)


def preflight_auto(plant, controller, dt: float = 1e-3, rate: float | None = None,
                   measurement_model=None, q0=None) -> str:
    """`choose_for_run` for the loop `simulate(..., dt=dt, rate=rate, backend="auto")` will
    run, before a command writes anything; returns the one line that says which backend runs
    and why."""
    prepared, why = choose_for_run(plant, controller,
                                   "continuous" if rate is None else "sampled",
                                   substeps_for(dt, rate, plant, q0), measurement_model)
    if prepared is None:
        return f"backend: python (auto: {why})"
    if isinstance(prepared, ControllerStepRun):
        return (f"backend: compiled controller step in the Python loop (auto: the compiled "
                f"loop does not cover {prepared.loop_refusal} yet)")
    return ("backend: compiled (auto: CasADi and a C compiler found; --backend python runs "
            "the readable reference)")


def preflight(plant, controller, dt: float = 1e-3, rate: float | None = None,
              measurement_model=None, q0=None):
    """`prepare_for_simulate` for the loop `simulate(..., dt=dt, rate=rate, q0=q0)` will run:
    the refusals (and the build or cache load) a command makes before it writes anything. With
    q0, a sampled loop's plant sub-steps include those a stiff damping needs there
    (`simulation.integrator.stiff_substeps`, as `simulate` counts them), so the loop built here
    is the one the run uses."""
    return prepare_for_simulate(plant, controller, "continuous" if rate is None else "sampled",
                                substeps_for(dt, rate, plant, q0), measurement_model)
