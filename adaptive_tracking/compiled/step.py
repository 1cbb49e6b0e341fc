"""One controller step as a CasADi function: the compiled `OnlineController` and the C export.

    step(state, gains, q, dq, x, dx, reference, h) -> (tau, state_next, rate, flags)
    initial_state(theta_k0, theta_d0, gains) -> state

`step` is one tick of the sampled-data controller: the controller's own `output` evaluated on
symbols (the same law methods the compiled loop evaluates, through `laws.symbolic_controller`:
no second copy of the laws), tau unsaturated, the state rate, and the forward-Euler update
state_next = state + h rate. reference is [x_d, x_d', x_d''] (3m); flags is [J_hat singular,
tau or rate not finite] (1.0 where true). On a pose task x and x_d hold the position rows, x',
x_d', x_d'' the m velocity rows, the reference ends with R_d row by row and the step takes the
measured rotation R (row by row) as a last input (the C export refuses pose tasks). `initial_state` is the controller's own
`initial_state` on symbolic initial estimates and gains (ABTTC's mu(0), nu(0) are gains).

Gains are inputs in the order of `laws.gain_vector`, so one function serves every gain set of a
structure; what is compiled in is the structure only (`step_structure`), which keys the disk
cache (`cache`) exactly as the loop's structure keys the loop.

`CompiledStep(controller)` is the per-step evaluation `OnlineController(..., backend="compiled")`
uses in place of `controller.output`: it takes and returns the same numbers, refuses the same
way (SingularJacobianError where the Python right inverse raises it); on panda a call costs
about 5 us on a loaded 2-core machine, of which the C code is about 2 us and copying the
inputs into one vector about 2 us (benchmarks/bench_user_loop.py). Its `advance` is the whole
tick (law, Euler update, finiteness flags) that OnlineController's compiled path calls. What the compiled laws do
not cover is refused with CompiledBackendUnsupported before any work (`laws.check_supported`,
`models.check_model_supported`).

Units: q rad (m for prismatic joints), dq rad/s, x m, dx m/s, x_d'' m/s^2, h s, tau N m (N).
"""

from __future__ import annotations

import os
import sys
import time

import casadi as ca
import numpy as np

from adaptive_tracking.compiled.cache import (
    COMPILER_ENVIRONMENT,
    cache_root,
    compile_into_cache,
    find_compiler,
    load,
)
from adaptive_tracking.compiled.laws import check_supported, gain_vector, symbolic_controller
from adaptive_tracking.compiled.loop import controller_structure, structure_key
from adaptive_tracking.compiled.models import SymbolicControlModel, check_model_supported
from adaptive_tracking.compiled.runner import singular_message
from adaptive_tracking.compiled.symbolic import as_objects, as_sx
from adaptive_tracking.controllers.base import Measurement, Reference
from adaptive_tracking.exceptions import SingularJacobianError

STEP_VERSION = 2  # 2: the packed step's third flag (an input not finite)
STEP_INPUTS = ("state", "gains", "q", "dq", "x", "dx", "reference", "h")
STEP_OUTPUTS = ("tau", "state_next", "rate", "flags")
INITIAL_INPUTS = ("theta_k0", "theta_d0", "gains")

_LOADED: dict[tuple[str, bool], tuple] = {}  # per process: a library is loaded once
_interpreter_noted = False


def check_step_supported(controller) -> None:
    """CompiledBackendUnsupported for what the compiled laws do not cover (before any work)."""
    check_model_supported(controller.model)
    check_supported(controller)


def step_structure(controller) -> dict:
    """Everything compiled into the step (the controller's part of the loop's structure)."""
    return {**controller_structure(controller), "kind": "controller_step",
            "step_version": STEP_VERSION}


def build_step_functions(controller, prefix: str = "at") -> dict[str, ca.Function]:
    """{prefix_step, prefix_initial_state} (module docstring), uncompiled."""
    check_step_supported(controller)
    clone, gains, recorder = symbolic_controller(controller, SymbolicControlModel(controller.model))
    n, m = controller.n, controller.m
    # a pose task: x and x_d hold the position rows, x' the velocity rows, and the rotations
    # R (measured) and R_d (ending the reference) come row by row
    pose = bool(controller.task.orientation)
    mp = controller.task.m_position if pose else m
    ns = controller.initial_state().size
    state = ca.SX.sym("state", ns)
    q, dq = ca.SX.sym("q", controller.nq), ca.SX.sym("dq", n)  # q: a configuration
    x, dx = ca.SX.sym("x", mp), ca.SX.sym("dx", m)
    reference = ca.SX.sym("reference", mp + 2 * m + (9 if pose else 0))
    rotation = ca.SX.sym("rotation", 9 if pose else 0)
    h = ca.SX.sym("h")
    values = as_objects(reference)
    end = mp + 2 * m
    measured = as_objects(rotation).reshape(3, 3) if pose else None
    desired = values[end:end + 9].reshape(3, 3) if pose else None
    tau, rate = clone.output(0.0, Measurement(as_objects(q), as_objects(dq), as_objects(x),
                                              as_objects(dx), measured),
                             Reference(values[:mp], values[mp:mp + m], values[mp + m:end],
                                       desired),
                             as_objects(state))
    singular = recorder.take()
    tau, rate = as_sx(tau), as_sx(rate)
    finite = ca.logic_and(ca.fabs(ca.dot(tau, tau)) < ca.inf, ca.fabs(ca.dot(rate, rate)) < ca.inf)
    outputs = [ca.densify(tau), ca.densify(state + h * rate), ca.densify(rate),
               ca.densify(ca.vertcat(singular, ca.logic_not(finite)))]
    merged = ca.cse(ca.vertcat(*outputs))
    sizes = np.cumsum([0] + [o.numel() for o in outputs])
    outputs = [merged[sizes[i]:sizes[i + 1]] for i in range(len(outputs))]
    # (the C export's signature; a pose task's step takes the measured rotation last)
    step = ca.Function(f"{prefix}_step", [state, gains, q, dq, x, dx, reference, h]
                       + ([rotation] if pose else []), outputs,
                       list(STEP_INPUTS) + (["rotation"] if pose else []), list(STEP_OUTPUTS))

    # the initial state from symbolic estimates and gains, by the controller's own method
    theta_k0 = ca.SX.sym("theta_k0", controller.n_kinematic)
    theta_d0 = ca.SX.sym("theta_d0", controller.n_dynamic)
    clone.theta_k0, clone.theta_d0 = as_objects(theta_k0), as_objects(theta_d0)
    initial = ca.densify(as_sx(clone.initial_state()))
    initial_state = ca.Function(f"{prefix}_initial_state", [theta_k0, theta_d0, gains], [initial],
                                list(INITIAL_INPUTS), ["state"])
    # the same expressions with the per-call inputs packed in one vector, for the Python
    # caller: one copy in instead of six (OnlineController's compiled backend); its flags gain
    # a third entry, "an input is not finite", so the caller checks finiteness once, here
    inputs = ca.vertcat(state, q, dq, x, dx, reference, rotation)
    packed_outputs = outputs[:3] + [ca.vertcat(
        outputs[3], ca.logic_not(ca.fabs(ca.dot(inputs, inputs)) < ca.inf))]
    packed = ca.Function(f"{prefix}_packed_step", [inputs, gains, h], packed_outputs,
                         ["packed", "gains", "h"], list(STEP_OUTPUTS))
    return {step.name(): step, initial_state.name(): initial_state, packed.name(): packed}


def prepare_step(controller) -> tuple[ca.Function, dict]:
    """(the packed step function, how it was obtained) of this controller's structure: from this
    process's memory, the disk cache, or built now; compiled with the system C compiler, or
    CasADi's interpreter without one."""
    global _interpreter_noted
    check_step_supported(controller)
    key = structure_key(step_structure(controller))
    compiler = find_compiler()
    memo = (key, compiler is not None)
    if memo in _LOADED:
        step, info = _LOADED[memo]
        return step, {**info, "cache_hit": True, "build_s": 0.0, "compile_s": 0.0}
    root = cache_root()
    directory = root / key
    info = {"backend": "compiled", "cache_key": key, "build_s": 0.0, "compile_s": 0.0}
    if compiler is not None and (directory / "loop.so").is_file():
        step = load(directory, ("at_packed_step",))[0]
        info.update(mechanism="compiled", cache_hit=True, cache_directory=str(directory))
    else:
        clock = time.perf_counter()
        functions = build_step_functions(controller)
        info["build_s"] = time.perf_counter() - clock
        if compiler is None:
            quiet = os.environ.get(COMPILER_ENVIRONMENT, "").lower() == "none"
            if not (_interpreter_noted or quiet):
                print("note: no C compiler found ($CC, cc, gcc): the compiled controller step "
                      "runs in CasADi's interpreter (slower, same results)", file=sys.stderr)
                _interpreter_noted = True
            step = functions["at_packed_step"]
            info.update(mechanism="interpreted", cache_hit=False, cache_directory=None)
        else:
            clock = time.perf_counter()
            # the packed step only: what this process calls (the export generates the rest)
            directory = compile_into_cache({"at_packed_step": functions["at_packed_step"]},
                                           compiler, root, key, STEP_VERSION)
            info["compile_s"] = time.perf_counter() - clock
            step = load(directory, ("at_packed_step",))[0]
            info.update(mechanism="compiled", cache_hit=False, cache_directory=str(directory))
    _LOADED[memo] = (step, info)
    return step, info


class CompiledStep:
    """`controller.output` evaluated by the compiled step: `self(t, measurement, reference,
    state) -> (tau, rate)`, new arrays each call, SingularJacobianError where the Python right
    inverse raises it. The gains are read once, here (as the compiled loop reads them per run).

    The evaluation buffer keeps pointers to this object's input arrays, so a call copies the
    measurement into them and runs the function, with no CasADi object built per call."""

    def __init__(self, controller) -> None:
        self.function, self.info = prepare_step(controller)
        self._singular = singular_message(controller)
        self._pose = bool(controller.task.orientation)
        n = controller.n
        ns = controller.initial_state().size
        self._buffer, self._evaluate = self.function.buffer()
        self._packed = np.zeros(self.function.size1_in(0))
        self._gains = np.ascontiguousarray(gain_vector(controller), dtype=float)
        self._period = np.zeros(1)  # h: state_next is read by `advance` only
        for index, array in enumerate((self._packed, self._gains, self._period)):
            self._buffer.set_arg(index, memoryview(array))
        self._tau, self._next, self._rate, self._flags = (np.empty(n), np.empty(ns),
                                                          np.empty(ns), np.empty(3))
        for index, array in enumerate((self._tau, self._next, self._rate, self._flags)):
            self._buffer.set_res(index, memoryview(array))

    def __call__(self, t, measurement, reference, state):
        if self._pose:
            np.concatenate((state, measurement.q, measurement.dq, measurement.x, measurement.dx,
                            reference.x, reference.dx, reference.ddx, reference.rotation.ravel(),
                            measurement.rotation.ravel()), out=self._packed)
        else:
            np.concatenate((state, measurement.q, measurement.dq, measurement.x, measurement.dx,
                            reference.x, reference.dx, reference.ddx), out=self._packed)
        self._evaluate()
        if self._flags[0]:
            raise SingularJacobianError(self._singular)
        return self._tau.copy(), self._rate.copy()

    def advance(self, measurement, reference, state, period: float):
        """One whole tick for OnlineController's compiled path: (tau, state_next, rate, flags)
        with state_next = state + period rate computed in C, flags [J_hat singular, tau or rate
        not finite, an input not finite]. The arrays are this object's buffers, overwritten by
        the next call (the caller copies what it keeps); nothing is raised here."""
        np.concatenate((state, measurement.q, measurement.dq, measurement.x, measurement.dx,
                        reference.x, reference.dx, reference.ddx), out=self._packed)
        self._period[0] = period
        self._evaluate()
        return self._tau, self._next, self._rate, self._flags
