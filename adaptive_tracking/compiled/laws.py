"""The controllers' own laws, evaluated symbolically: one source of truth for both backends.

`symbolic_controller(controller, model)` returns a shallow copy of an ABTTC or AJAC whose model
is a `SymbolicControlModel`, whose gains are SX symbols (through the controller's own
`set_resolved_gains`, so derived constants such as 2 beta or Gamma^-1 are formed by the same
code) and whose right inverse records its singularity test instead of raising. Calling the copy's
`output(...)` / `lyapunov_expression(...)` on object arrays of SX then runs exactly the Python
methods (tracking errors, kinematic_update, virtual_control, estimated_sliding, control_torque,
dynamic_update, and the right inverse with its rate of `adaptive_tracking.inverse`), and what
they return are the expressions the compiled backend generates C code from.

Gains are inputs (`gain_vector(controller)` packs a controller's resolved gains in the order of
the symbols), so one compiled function serves every gain set of a structure.

The null-space posture runs through the same Factorization path as in Python (its q_rest and k0
are compiled in: part of the structure key). Refused (CompiledBackendUnsupported naming it):
controllers other than ABTTC and AJAC, the damped inverse, the projection, square task
Jacobians (m == n: LU).
"""

from __future__ import annotations

import copy
import dataclasses

import casadi as ca
import numpy as np

from adaptive_tracking.compiled.symbolic import as_objects
from adaptive_tracking.controllers.base import jacobian_and_rate_of
from adaptive_tracking.exceptions import CompiledBackendUnsupported
from adaptive_tracking.inverse import RightInverse


class SingularityRecorder:
    """The right inverse's `check`: keeps every symbolic comparison det > tol trace^m."""

    def __init__(self) -> None:
        self.conditions: list = []

    def __call__(self, well_posed) -> None:
        self.conditions.append(ca.SX(well_posed))

    def take(self) -> ca.SX:
        """1 where any recorded test failed (J_hat singular), 0 otherwise; then forget them."""
        flag = ca.SX(0)
        for condition in self.conditions:
            flag = ca.logic_or(flag, ca.logic_not(condition))
        self.conditions = []
        return flag


def check_supported(controller) -> None:
    """CompiledBackendUnsupported for what the compiled laws do not cover (module docstring)."""
    from adaptive_tracking.controllers.abttc import ABTTC
    from adaptive_tracking.controllers.ajac import AJAC

    if type(controller) not in (ABTTC, AJAC):
        raise CompiledBackendUnsupported(f"the controller {type(controller).__name__}")
    if controller.kinematic_bounds is not None or controller.dynamic_bounds is not None:
        raise CompiledBackendUnsupported("the projection (drift protection)")
    if type(controller.inverse) is not RightInverse:
        raise CompiledBackendUnsupported(f"the inverse {controller.inverse!r} (only RightInverse)")
    if controller.m >= controller.n:
        raise CompiledBackendUnsupported("square task Jacobians (as many task axes as joints)")
    if controller.task.orientation:
        raise CompiledBackendUnsupported("pose tasks")


def _resolved(controller):
    return controller.gains.resolve(controller.model)


def gain_vector(controller) -> np.ndarray:
    """The controller's resolved gains, concatenated in field order (the compiled input)."""
    resolved = _resolved(controller)
    return np.concatenate([np.asarray(getattr(resolved, f.name), dtype=float).ravel()
                           for f in dataclasses.fields(resolved)])


def symbolic_controller(controller, model):
    """(copy with symbolic model, gains and inverse; the gain symbols as one SX column;
    the SingularityRecorder)."""
    check_supported(controller)
    resolved = _resolved(controller)
    symbols, values = [], {}
    for field in dataclasses.fields(resolved):
        size = np.asarray(getattr(resolved, field.name)).size
        symbol = ca.SX.sym(field.name, size)
        symbols.append(symbol)
        values[field.name] = as_objects(symbol) if size > 1 else _one(symbol)
    clone = copy.copy(controller)
    clone.model = model
    clone.set_resolved_gains(type(resolved)(**values))
    recorder = SingularityRecorder()
    inverse = copy.copy(controller.inverse)
    inverse.check = recorder
    clone.inverse = inverse
    clone._jacobian_and_rate = jacobian_and_rate_of(model)
    clone._choose_inverse_path()
    return clone, ca.vertcat(*symbols), recorder


def _one(symbol):
    out = np.empty(1, dtype=object)
    out[0] = symbol[0]
    return out
