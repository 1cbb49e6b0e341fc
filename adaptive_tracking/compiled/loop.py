"""The closed loop as CasADi functions, generated as C, compiled and cached on disk.

Three functions per (plant structure, controller structure, loop mode):

    step(y, gains, plant, w, h)      one controller tick: continuous mode one RK4 step of
                                     y = [q, q', controller state] with the controller inside the
                                     derivative (simulation.simulator's loop); sampled mode one
                                     digital-controller tick (tau held, state advanced by Euler,
                                     the plant sub-stepped by RK4) -> (y_next, out)
    chunk(...)                       `step` folded CHUNK times by `mapaccum`: one call advances
                                     CHUNK ticks and returns every tick's state and outputs
    lyapunov(y, reference, gains, plant, truth)   the controller's Lyapunov function (NaN where
                                     J_hat is singular, as the Python log records it) at
                                     LYAPUNOV_BLOCK log samples per call

With the physically consistent law, V's dynamic term is the log-det divergence of each link's
pseudo-inertia against the FULL truth (controllers.physical), NaN where either is not
positive definite. `lyapunov` holds the rest of V, and the runner adds the divergence in numpy
on the logged states, through the controller's own `physical_divergence` (compiled.runner):
that is exact (the Python log's very formula: slogdet, the eigenvalue test of positive
definiteness and its NaN), runs once per chunk on the LOGGED samples only (all of them in
one stacked call), and needs no input for the full truth; a symbolic Cholesky would have to reproduce the PD test's NaN and
the slogdet's rounding by an if_else of its pivots, for no gain in speed.

w holds the exogenous signals of a tick, sampled in Python at exactly the times the Python loop
samples them: continuous [x_d, x_d', x_d'' at t, t + h/2, t + h; tau_d at t, t + h/2, t + h],
sampled [x_d, x_d', x_d'' at t; tau_d at each sub-step's t, t + h/2, t + h] (on a pose task
each reference is [x_d, x_d', x_d'', R_d row by row], x_d' and x_d'' ending with the angular
velocity and acceleration: `reference_layout`). out is [tau (saturated), x, x', |x - x_d|^2,
J_hat singular at the first evaluation, at any evaluation, non-finite torque or rate], then on
a pose task the frame's rotation R row by row. y's configuration q has the plant's nq entries
(a continuous joint's (cos, sin)); RK4 moves it with the plant's integrate, as
`simulation.integrator.RK4` does.

Gains, initial estimates (the state), the truth's inertias, friction and effort limits, the
step and the truth for the Lyapunov function are inputs; what is compiled in is the structure
only. The cache key hashes that structure (joint types, axes, placements, frames, gravity, base
parameter selection, joint terms, task rows, tolerances, whether the truth's Coulomb friction
is the soft model and its step count), the loop mode, the sub-step count, CHUNK and
BACKEND_VERSION.

Cache: `cache_root()` is $ADAPTIVE_TRACKING_CACHE_DIR, else $XDG_CACHE_HOME/adaptive_tracking/
compiled, else ~/.cache/adaptive_tracking/compiled; one directory per key holding the C file,
the shared library and meta.json. Safe to delete at any time (the next run rebuilds). Builders
write into a temporary directory next to it and rename it into place, so concurrent builders
never leave a half-written entry (the loser of the race uses the winner's).

Without a C compiler (no $CC, cc or gcc on PATH, or $ADAPTIVE_TRACKING_COMPILER=none) the same
functions run in CasADi's interpreter (one line says so; slower, same results). A cold build
prints one line naming what it builds and roughly how long it takes, and one with the time it
took; `describe()` (the run's meta `backend` block) says how the loop was obtained: cache hit or
built, the build, compile and load times, and whether this process had it in memory already.

This module is long because the structure key, the symbolic loop (step, chunk, Lyapunov), the
loop's record and its preparation (memory, disk cache or build) must agree on one structure;
split, each part would need the others' private layout.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import threading
import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from adaptive_tracking.compiled.cache import (
    COMPILER_ENVIRONMENT,
    COMPILER_FLAGS,
    cache_root,
    compile_into_cache,
    cpu_fingerprint,
    find_compiler,
    load,
)
from adaptive_tracking.compiled import friction as soft_friction
from adaptive_tracking.compiled.laws import (
    check_supported,
    gain_vector,
    symbolic_controller,
)
from adaptive_tracking.compiled.models import (
    SymbolicControlModel,
    SymbolicPlant,
    check_model_supported,
    check_plant_supported,
)
from adaptive_tracking.compiled.symbolic import as_objects, as_sx
from adaptive_tracking.controllers.base import Measurement, Reference
from adaptive_tracking.exceptions import CompiledBackendUnsupported

BACKEND_VERSION = 12
CHUNK = 1000  # ticks per call of `chunk`
LYAPUNOV_BLOCK = 100  # log samples per call of `lyapunov`
_RK4_WEIGHTS = (1.0 / 6.0, 2.0 / 6.0, 2.0 / 6.0, 1.0 / 6.0)  # np.array([1, 2, 2, 1]) / 6
_interpreter_noted = False


# ---------------------------------------------------------------------- structure and key


def _model_structure(model) -> list:
    joints = []
    for j in range(1, model.njoints):
        placement = model.jointPlacements[j]
        joint = model.joints[j]
        axis = getattr(joint.extract(), "axis", None) if "Unaligned" in joint.shortname() else None
        joints.append([joint.shortname(), int(model.parents[j]),
                       None if axis is None else np.asarray(axis).ravel().tolist(),
                       np.asarray(placement.rotation).tolist(),
                       np.asarray(placement.translation).tolist()])
    return [joints, np.asarray(model.gravity.linear).tolist()]


def _frame_structure(model, frame_id: int, with_offset: bool = True) -> list:
    frame = model.frames[frame_id]
    offset = np.asarray(frame.placement.translation).tolist() if with_offset else None
    # the rotation: a pose task's measured orientation
    return [int(frame.parentJoint), offset, np.asarray(frame.placement.rotation).tolist()]


def controller_structure(controller) -> dict:
    """The controller's part of `structure_of`, also what `step` compiles in (JSON-safe)."""
    control_model = controller.model
    kinematic, dynamic = control_model.kinematic, control_model.dynamic
    estimate, columns = kinematic.structure, dynamic.structure
    return {
        "backend_version": BACKEND_VERSION,
        "casadi": ca.__version__,
        "compiler_flags": list(COMPILER_FLAGS),
        "cpu": cpu_fingerprint(),
        "controller": type(controller).__name__,
        "sizes": [controller.n, controller.m, controller.n_kinematic, controller.n_dynamic],
        "inverse": controller.inverse.describe(),  # its tolerance, or w0 and lambda_max
        "bounds": [None if bounds is None else [bounds.lower.tolist(), bounds.upper.tolist(),
                                                bounds.layer.tolist()]
                   for bounds in (controller.kinematic_bounds, controller.dynamic_bounds)],
        "posture": None if controller.posture is None else [
            list(np.shape(controller.posture.k0)),
            None if controller.posture.limits is None else [  # compiled in as constants
                controller.posture.limits.lower.tolist(), controller.posture.limits.upper.tolist(),
                controller.posture.limits.weight.tolist(), controller.posture.limits.gain,
                controller.posture.limits.zone]],
        "estimate_model": _model_structure(estimate.estimate_model),
        "estimate_frame": _frame_structure(estimate.estimate_model, estimate.estimate_frame),
        "real_q": np.asarray(estimate.real_q).tolist(),
        "virtual_q": np.asarray(estimate.virtual_q).tolist(),
        "task_rows": np.asarray(kinematic.task_rows).tolist(),
        "task": [type(controller.task).__name__, controller.task.rotation_axes,
                 getattr(controller.task, "scale", None)],
        "dynamic_model": _model_structure(dynamic.model),
        "base_inertia": np.asarray(columns.base_inertia).tolist(),
        "base_extra": {kind: [np.asarray(d).tolist(), np.asarray(c).tolist()]
                       for kind, (d, c) in sorted(columns.joint_terms.items())},
        "model_coulomb_width": float(dynamic.coulomb_width),
        # the kinematic law's options (compiled in as constants), named only when on so the
        # keys of loops without them stay as they were
        **({"kinematic_prediction": controller.kinematic_prediction}
           if getattr(controller, "kinematic_prediction", 0.0) else {}),
        **({"excitation_leakage": controller.excitation.describe()}
           if getattr(controller, "excitation", None) is not None else {}),
        # the dynamic law's options: what they compile in (their numbers are inputs)
        **({"physical": controller.physical.structure()}
           if getattr(controller, "physical", None) is not None else {}),
        **({"composite": True} if getattr(controller, "composite", None) is not None else {}),
    }


def structure_of(plant, controller, mode: str, substeps: int) -> dict:
    """Everything compiled into the loop (JSON-safe; floats exact through repr)."""
    return {
        **controller_structure(controller),
        "chunk": CHUNK, "lyapunov_block": LYAPUNOV_BLOCK,
        "mode": mode, "substeps": int(substeps),
        "plant_model": _model_structure(plant.model),
        "plant_frame": _frame_structure(plant.model, plant.frame_id, with_offset=False),
        "plant_rows": np.asarray(plant.task_rows).tolist(),
        "plant_coulomb_width": float(plant.friction.coulomb_width),
        # the truth's soft Coulomb model is compiled in with its step count and stopping rule
        # (a loop cached before the settled test stopped the steps is another structure)
        "plant_soft_coulomb": ({"steps": soft_friction.NEWTON_STEPS, "stop": "settled"}
                               if plant.soft_coulomb else None),
    }


def structure_key(structure: dict) -> str:
    text = json.dumps(structure, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


# ---------------------------------------------------------------------- symbolic loop


def _objects(column) -> np.ndarray:
    return as_objects(column)


def reference_layout(plant) -> tuple[int, int, bool]:
    """(m_position, m, pose) of the plant's task: a reference block is [x_d (m_position),
    x_d' (m), x_d'' (m)], then on a pose task R_d row by row (9)."""
    pose = bool(plant.orientation)
    return int(plant.m_position if pose else plant.m), int(plant.m), pose


def reference_width(plant) -> int:
    m_position, m, pose = reference_layout(plant)
    return m_position + 2 * m + (9 if pose else 0)


def _reference(block, layout) -> Reference:
    m_position, m, pose = layout
    values = _objects(block)
    end = m_position + 2 * m
    rotation = values[end:end + 9].reshape(3, 3) if pose else None
    return Reference(values[:m_position], values[m_position:m_position + m],
                     values[m_position + m:end], rotation)


def _measurement(splant, q, dq, parameters):
    """(Measurement on symbols, x, x', R row by row or None): the plant's measurement, on a
    pose task with the frame's angular velocity ending x' and its rotation."""
    x, dx = splant.measure(q, dq, parameters)
    rotation_rows, rotation = None, None
    if splant.orientation:
        omega, rotation_rows = splant.measure_pose(q, dq)
        dx = ca.vertcat(dx, omega)
        rotation = _objects(rotation_rows).reshape(3, 3)
    return (Measurement(_objects(q), _objects(dq), _objects(x), _objects(dx), rotation), x, dx,
            rotation_rows)


def _evaluate(clone, recorder, splant, q, dq, c, reference, parameters):
    """One controller evaluation on the symbolic plant: (measurement (x, dx), tau saturated,
    state rate, singular flag, tau, R row by row or None)."""
    measurement, x, dx, rotation_rows = _measurement(splant, q, dq, parameters)
    tau, rate = clone.output(0.0, measurement, reference, _objects(c))
    singular = recorder.take()
    tau = as_sx(tau)
    return (x, dx, splant.saturate(tau, parameters), as_sx(rate), singular, tau,
            rotation_rows)


def build_functions(plant, controller, mode: str, substeps: int) -> dict[str, ca.Function]:
    """The step, chunk and lyapunov functions (module docstring), uncompiled."""
    splant = SymbolicPlant(plant)
    smodel = SymbolicControlModel(controller.model)
    clone, gains, recorder = symbolic_controller(controller, smodel)
    n, m, nq = splant.n, splant.m, splant.nq
    ns = controller.initial_state().size
    ny = nq + n + ns
    y = ca.SX.sym("y", ny)
    parameters = ca.SX.sym("plant", splant.size)
    h = ca.SX.sym("h")
    q, dq, c = y[:nq], y[nq:nq + n], y[nq + n:]
    layout = reference_layout(plant)
    pose_rows = ca.SX(0, 1)  # the frame's rotation of the logged evaluation (pose tasks)

    def advance(state, tangent):
        """state (+) tangent (integrator.RK4._advance): the configuration by the plant's
        integrate, the rest by addition (all of it by addition without continuous joints)."""
        if nq == n:
            return state + tangent
        return ca.vertcat(splant.integrate(state[:nq], tangent[:n]), state[nq:] + tangent[n:])
    r = reference_width(plant)
    if mode == "continuous":
        w = ca.SX.sym("w", 3 * r + 3 * n)
        refs = [_reference(w[i * r:(i + 1) * r], layout) for i in range(3)]
        dists = [w[3 * r + i * n:3 * r + (i + 1) * n] for i in range(3)]
        blocks = [w[i * r:(i + 1) * r] for i in range(3)]
        stage_inputs = ((blocks[0], dists[0]), (blocks[1], dists[1]), (blocks[1], dists[1]),
                        (blocks[2], dists[2]))
        # One RK4 stage (the controller and the plant's forward dynamics at one state) as a
        # never-inlined function called four times: the C code holds it once, so the compiler
        # sees a quarter of the code (panda's cold build: CPU time of gcc cut ~4x), at the cost
        # of the few subexpressions the stages shared.
        stage_y = ca.SX.sym("stage_y", ny)
        stage_block = ca.SX.sym("stage_reference", r)
        stage_disturbance = ca.SX.sym("stage_disturbance", n)
        x, dx, tau, rate, singular, _, rotation_rows = _evaluate(
            clone, recorder, splant, stage_y[:nq], stage_y[nq:nq + n], stage_y[nq + n:],
            _reference(stage_block, layout), parameters)
        acceleration = splant.acceleration(stage_y[:nq], stage_y[nq:nq + n],
                                           tau + stage_disturbance, parameters)
        stage = ca.Function(
            "at_stage", [stage_y, stage_block, stage_disturbance, gains, parameters],
            [ca.vertcat(stage_y[nq:nq + n], acceleration, rate), x, dx, tau, singular,
             ca.SX(0, 1) if rotation_rows is None else rotation_rows],
            {"never_inline": True})
        slopes, flags = [], []
        first = None
        state = y
        half = 0.5 * h
        for index, (block, disturbance) in enumerate(stage_inputs):
            slope, x, dx, tau, singular, rotation_rows = stage(state, block, disturbance, gains,
                                                               parameters)
            slopes.append(slope)
            flags.append(singular)
            if index == 0:
                first = (x, dx, tau)
                if splant.orientation:
                    pose_rows = rotation_rows
            if index < 3:
                state = advance(y, (half if index < 2 else h) * slopes[-1])
        combined = sum((weight * slope for weight, slope in zip(_RK4_WEIGHTS, slopes)),
                       ca.SX.zeros(n + n + ns))
        y_next = advance(y, h * combined)
        x, dx, tau = first
        error = x - ca.vertcat(*[ca.SX(v) for v in refs[0].x.tolist()])
        any_singular = flags[0]
        for flag in flags[1:]:
            any_singular = ca.logic_or(any_singular, flag)
        out = ca.vertcat(tau, x, dx, ca.dot(error, error), flags[0], any_singular, 0, pose_rows)
    elif mode == "sampled":
        w = ca.SX.sym("w", r + 3 * n * substeps)
        reference = _reference(w[:r], layout)
        x, dx, tau, rate, singular, raw, rotation_rows = _evaluate(
            clone, recorder, splant, q, dq, c, reference, parameters)
        if rotation_rows is not None:
            pose_rows = rotation_rows
        finite = ca.logic_and(ca.fabs(ca.dot(raw, raw)) < ca.inf, ca.fabs(ca.dot(rate, rate)) < ca.inf)
        c_next = c + h * rate  # h is the controller period here
        step = h / substeps

        # the plant's slope [q', q''] as a never-inlined function: the C code holds the forward
        # dynamics once instead of once per RK4 stage (a quarter of the code for gcc)
        slope_state, slope_torque = ca.SX.sym("s", nq + n), ca.SX.sym("torque", n)
        plant_slope = ca.Function(
            "at_plant_slope", [slope_state, slope_torque, parameters],
            [ca.vertcat(slope_state[nq:], splant.acceleration(
                slope_state[:nq], slope_state[nq:], slope_torque, parameters))],
            {"never_inline": True})

        def rk4_substep(plant_state, held, step):
            """One RK4 step of the plant under the held torque (+ the disturbance at t,
            t + step/2, t + step); the configuration moves by the plant's integrate."""
            half = 0.5 * step

            def slope(s, torque):
                return plant_slope(s, torque, parameters)

            k1 = slope(plant_state, held[0])
            k2 = slope(advance(plant_state, half * k1), held[1])
            k3 = slope(advance(plant_state, half * k2), held[1])
            k4 = slope(advance(plant_state, step * k3), held[2])
            combined = (_RK4_WEIGHTS[0] * k1 + _RK4_WEIGHTS[1] * k2 + _RK4_WEIGHTS[2] * k3
                        + _RK4_WEIGHTS[3] * k4)
            return advance(plant_state, step * combined)

        if substeps > 1:
            # several sub-steps: one never-inlined function called per sub-step, so the
            # generated C holds the plant's RK4 step once (with the soft Coulomb solve,
            # 8 inlined sub-steps made xarm7's loop ~5x larger)
            symbols = ca.SX.sym("s", nq + n), ca.SX.sym("held", n, 3), ca.SX.sym("step")
            called = ca.Function("at_plant_substep", [*symbols, parameters], [rk4_substep(
                symbols[0], [symbols[1][:, i] for i in range(3)], symbols[2])],
                {"never_inline": True})

            def substep(plant_state, held, step):
                return called(plant_state, ca.horzcat(*held), step, parameters)
        else:
            substep = rk4_substep
        plant_state = ca.vertcat(q, dq)
        for sub in range(substeps):
            base = r + 3 * n * sub
            held = [tau + w[base + i * n:base + (i + 1) * n] for i in range(3)]
            plant_state = substep(plant_state, held, step)
        y_next = ca.vertcat(plant_state, c_next)
        error = x - ca.vertcat(*[ca.SX(v) for v in reference.x.tolist()])
        out = ca.vertcat(tau, x, dx, ca.dot(error, error), singular, singular,
                         ca.logic_not(finite), pose_rows)
    else:
        raise CompiledBackendUnsupported(f"the loop mode {mode!r}")
    # dense outputs: the evaluation buffers below write them as plain arrays; common
    # subexpressions merged (the plant's and the model's sin/cos, rotations, ...)
    y_next, out = ca.densify(y_next), ca.densify(out)
    merged = ca.cse(ca.vertcat(y_next, out))
    y_next, out = merged[:ny], merged[ny:]
    step_function = ca.Function("at_step", [y, gains, parameters, w, h], [y_next, out],
                                ["y", "gains", "plant", "w", "h"], ["y_next", "out"])
    folded = step_function.mapaccum("at_fold", CHUNK)
    arguments = [ca.MX.sym(name, step_function.size_in(i)[0], 1 if name != "w" else CHUNK)
                 for i, name in enumerate(("y", "gains", "plant", "w", "h"))]
    chunk = ca.Function("at_chunk", arguments, folded(*arguments),
                        ["y", "gains", "plant", "w", "h"], ["states", "out"])

    # The Lyapunov function of the log, with the true M(q) and parameters.
    reference_block = ca.SX.sym("reference", r)
    truth = ca.SX.sym("truth", controller.n_kinematic + controller.n_dynamic)
    measurement = _measurement(splant, q, dq, parameters)[0]
    mass = as_objects(splant.mass_matrix(q, parameters))
    truth_objects = _objects(truth)
    value = clone.lyapunov_expression(
        _objects(c), measurement, _reference(reference_block, layout), mass,
        truth_objects[:controller.n_kinematic], truth_objects[controller.n_kinematic:])
    singular = recorder.take()
    value = ca.densify(ca.if_else(singular, np.nan, ca.SX(value)))
    lyapunov = ca.Function("lyapunov", [y, reference_block, gains, parameters, truth], [value],
                           ["y", "reference", "gains", "plant", "truth"], ["V"])
    block = lyapunov.map(LYAPUNOV_BLOCK)
    arguments = [ca.MX.sym(name, lyapunov.size_in(i)[0], LYAPUNOV_BLOCK if i < 2 else 1)
                 for i, name in enumerate(("y", "reference", "gains", "plant", "truth"))]
    lyapunov_block = ca.Function("at_lyapunov", arguments, [block(*arguments)],
                                 ["y", "reference", "gains", "plant", "truth"], ["V"])
    return {"at_step": step_function, "at_chunk": chunk, "at_lyapunov": lyapunov_block}


# ---------------------------------------------------------------------- compile and cache


class Evaluator:
    """A CasADi function evaluated into numpy arrays through its evaluation buffer (about 0.2 us
    per call instead of ~45 us for a DM call). Inputs: float64 arrays holding each input in
    column-major order (a (columns, rows) C-order array); outputs: new arrays of shape
    (columns, rows)."""

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self._buffer, self._evaluate = function.buffer()
        self._shapes_in = [function.size_in(i) for i in range(function.n_in())]
        self._shapes_out = [function.size_out(i) for i in range(function.n_out())]

    def __call__(self, *args) -> list[np.ndarray]:
        keep = []
        for i, (value, (rows, cols)) in enumerate(zip(args, self._shapes_in)):
            array = np.ascontiguousarray(value, dtype=float)
            if array.size != rows * cols:
                raise ValueError(f"{self.function.name()} input {i}: {array.size} values, "
                                 f"expected {rows * cols}")
            keep.append(array)
            self._buffer.set_arg(i, memoryview(array))
        outputs = []
        for i, (rows, cols) in enumerate(self._shapes_out):
            out = np.empty((cols, rows))
            self._buffer.set_res(i, memoryview(out))
            outputs.append(out)
        self._evaluate()
        del keep
        return outputs


@dataclass
class CompiledLoop:
    """The loop's functions (compiled or interpreted) and how they were obtained."""

    step: ca.Function
    chunk: ca.Function
    lyapunov: ca.Function
    key: str
    mechanism: str  # "compiled" | "interpreted"
    cache_hit: bool
    build_s: float = 0.0  # building the symbolic graph (0 on a cache hit)
    compile_s: float = 0.0  # C generation and the compiler (0 on a cache hit)
    load_s: float = 0.0
    directory: str | None = None
    notes: list[str] = field(default_factory=list)
    reused: bool = False  # taken from this process's memory; the times say how it was obtained

    def evaluators(self) -> tuple[Evaluator, Evaluator, Evaluator]:
        """(step, chunk, lyapunov) evaluators of this thread (a buffer holds one call's
        arguments, so threads running simulations at once each get their own)."""
        local = self.__dict__.setdefault("_threads", threading.local())
        if not hasattr(local, "evaluators"):
            local.evaluators = (Evaluator(self.step), Evaluator(self.chunk),
                                Evaluator(self.lyapunov))
        return local.evaluators

    def describe(self) -> dict:
        return {"backend": "compiled", "mechanism": self.mechanism, "cache_hit": self.cache_hit,
                "cache_key": self.key, "cache_directory": self.directory,
                "build_s": self.build_s, "compile_s": self.compile_s, "load_s": self.load_s,
                "reused_in_process": self.reused, "chunk_ticks": CHUNK, "backend_version": BACKEND_VERSION}


_LOADED: dict[str, CompiledLoop] = {}  # per process: a library is loaded once


def _say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def cold_build_estimate(n: int, compiled: bool, composite: bool = False) -> str:
    """Roughly how long a cold build of an n-joint loop takes (README's measurements: the
    2-joint space robot about a second, panda's 7 joints 5-11 s on a quiet 2-core machine and
    minutes on a saturated one; the symbolic graph alone, for the interpreter, a fraction).
    Composite adaptation's filters and momentum regressors make panda's build about ten times
    longer (71-76 s at load 6 against 7-12 s for the same loop without them)."""
    if not compiled:
        return "a few seconds" if n > 3 else "about a second"
    if composite and n > 3:
        return "one to a few minutes, depending on the machine's load"
    if n <= 3:
        return "a few seconds"
    if n <= 5:
        return "10-30 s"
    return "10 s to a few minutes, depending on the machine's load"


def prepare(plant, controller, mode: str, substeps: int, echo=None) -> CompiledLoop:
    """The compiled loop of this structure: from this process's memory, the disk cache, or
    built now (CompiledBackendUnsupported first, for anything not covered).

    A cold build says so first, in one line on stderr (`echo`), naming what is built and
    roughly how long it takes, and once more when it is done with the time it took; running
    in CasADi's interpreter (no C compiler, or $ADAPTIVE_TRACKING_COMPILER=none) is said once
    per process. A loop found in this process's memory (loaded by the command's preflight or
    an earlier run) keeps the `cache_hit`, `build_s` and `compile_s` of how it was obtained
    then, with `reused` True."""
    global _interpreter_noted
    echo = _say if echo is None else echo
    # refuse what is not covered first, also on a hit (the key is only the structure)
    check_plant_supported(plant)
    check_model_supported(controller.model)
    check_supported(controller)
    structure = structure_of(plant, controller, mode, substeps)
    key = structure_key(structure)
    compiler = find_compiler()
    memo = (key, compiler is not None)
    if memo in _LOADED:
        loop = _LOADED[memo]
        again = replace(loop, reused=True, notes=list(loop.notes))
        again._threads = loop.__dict__.setdefault("_threads", threading.local())
        return again
    root = cache_root()
    directory = root / key
    if compiler is not None and (directory / "loop.so").is_file():
        clock = time.perf_counter()
        step, chunk, lyapunov = load(directory)
        loop = CompiledLoop(step, chunk, lyapunov, key, "compiled", True,
                            load_s=time.perf_counter() - clock, directory=str(directory))
        _LOADED[memo] = loop
        return loop
    laws = [name for name, on in (("the physical law", getattr(controller, "physical", None) is not None),
                                  ("composite adaptation", getattr(controller, "composite", None) is not None))
            if on]
    what = (f"the {type(controller).__name__} closed loop of {plant.n} joints ({mode}"
            + (f", {substeps} plant sub-steps per tick" if mode == "sampled" else "")
            + "".join(f", {law}" for law in laws) + ")")
    if compiler is None:
        if not _interpreter_noted:
            why = ("ADAPTIVE_TRACKING_COMPILER=none"
                   if os.environ.get(COMPILER_ENVIRONMENT, "").lower() == "none"
                   else "no C compiler found ($CC, cc, gcc)")
            echo(f"note: {why}: the compiled backend runs in CasADi's interpreter (slower, "
                 "same results)")
            _interpreter_noted = True
    else:
        echo(f"compiled backend: building {what} as C with {os.path.basename(compiler)}, once "
             f"for this structure (cached in {root}); this takes "
             f"{cold_build_estimate(plant.n, True, 'composite adaptation' in laws)} ...")
    clock = time.perf_counter()
    functions = build_functions(plant, controller, mode, substeps)
    build_s = time.perf_counter() - clock
    if compiler is None:
        loop = CompiledLoop(functions["at_step"], functions["at_chunk"], functions["at_lyapunov"],
                            key, "interpreted", False, build_s=build_s)
        _LOADED[memo] = loop
        return loop
    clock = time.perf_counter()
    directory = compile_into_cache(functions, compiler, root, key, BACKEND_VERSION)
    compile_s = time.perf_counter() - clock
    clock = time.perf_counter()
    step, chunk, lyapunov = load(directory)
    loop = CompiledLoop(step, chunk, lyapunov, key, "compiled", False, build_s=build_s,
                        compile_s=compile_s, load_s=time.perf_counter() - clock,
                        directory=str(directory))
    echo(f"compiled backend: built in {build_s + compile_s:.1f} s (graph {build_s:.1f} s, "
         f"compiler {compile_s:.1f} s)")
    _LOADED[memo] = loop
    return loop


def inputs_of(plant, controller, truth) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(gains, plant parameters, truth) vectors of a run."""
    if truth is None:
        truth_vector = np.zeros(controller.n_kinematic + controller.n_dynamic)
    else:
        truth_vector = np.concatenate((np.asarray(truth.theta_k, float),
                                       np.asarray(truth.theta_d, float)))
    return gain_vector(controller), SymbolicPlant.parameter_vector(plant), truth_vector

