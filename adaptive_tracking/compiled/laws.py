"""The controllers' own laws, evaluated symbolically: one source of truth for both backends.

`symbolic_controller(controller, model)` returns a shallow copy of an ABTTC or AJAC whose model
is a `SymbolicControlModel`, whose gains are SX symbols (through the controller's own
`set_resolved_gains`, so derived constants such as 2 beta or Gamma^-1 are formed by the same
code) and whose right inverse records its singularity test instead of raising. Calling the copy's
`output(...)` / `lyapunov_expression(...)` on object arrays of SX then runs exactly the Python
methods (tracking errors, kinematic_update, virtual_control, estimated_sliding, control_torque,
dynamic_update, and the right inverse with its rate of `adaptive_tracking.controllers.inverse`), and what
they return are the expressions the compiled backend generates C code from.

Gains are inputs (`gain_vector(controller)` packs a controller's resolved gains in the order of
the symbols), so one compiled function serves every gain set of a structure.

The null-space posture runs through the same one-solve path as in Python (its q_rest and k0 are
inputs too, after the gains), and so does the projection (`BoxBounds.project_with`, the box
compiled in), and so do the kinematic law's options (the prediction error's weight and the
excitation-aware leakage's constants compiled in, its state and prior in the controller state;
plain arithmetic). The damped inverse runs its own formula with its zone test and max(d, 0) as
if_else (`choose_symbolically`); a square J_hat (m == n) is solved by an LU with LAPACK's
partial pivoting written in SX (`linear_algebra.lu_solver`), its pivot test recorded like the
right inverse's; J_hat J_hat^T beyond three rows (pose tasks) is inverted by a Cholesky
factorization in SX with LAPACK's test (`linear_algebra.spd_inverse`). Pose tasks run the
tasks' own error formulas (controllers.task) on symbols too (a one-axis task's twist angle by
CasADi's atan2).

The physically consistent law (controllers.physical) runs its own `rate` on symbols: its
numbers (the links' and joint terms' gains and leakages, the prior's inverse pseudo-inertias
and joint terms, the step T, the step limit) are inputs after the gains
(`PhysicalAdaptation.law_inputs` / `with_law_inputs`), its np.minimum, np.maximum and joint-term
floor are if_else forms (`with_operations`; NaN passes through as in numpy), and what it
compiles in is its structure (the regrouping E, the adapted links, whether it has leakage and
whether T > 0: `PhysicalAdaptation.structure`). Composite adaptation (controllers.composite)
runs its filters and prediction error on the symbolic model's momentum regressors (the numeric
formula, `dynamics.momentum_regressors_of`), its lambda and weight inputs too, R = weight / eta
from the symbolic gains. The Lyapunov function's log-det divergence of the physical law is not
in the symbolic V (compiled.loop adds it in numpy).

Refused (CompiledBackendUnsupported naming it): controllers other than ABTTC and AJAC, inverses
other than these two, the damped inverse beyond three task axes.
"""

from __future__ import annotations

import copy
import dataclasses

import casadi as ca
import numpy as np

from adaptive_tracking.compiled.linear_algebra import lu_solver, spd_inverse
from adaptive_tracking.compiled.symbolic import as_objects
from adaptive_tracking.controllers.base import jacobian_and_rate_of
from adaptive_tracking.controllers.inverse import DampedRightInverse, RightInverse
from adaptive_tracking.exceptions import CompiledBackendUnsupported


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
    if type(controller.inverse) not in (RightInverse, DampedRightInverse):
        raise CompiledBackendUnsupported(
            f"the inverse {type(controller.inverse).__name__} (only RightInverse and "
            "DampedRightInverse)")
    if type(controller.inverse) is DampedRightInverse and controller.m > 3:
        raise CompiledBackendUnsupported(
            f"the damped inverse on {controller.m} task axes (its adjugate is written for 3)")


def _resolved(controller):
    return controller.gains.resolve(controller.model)


def gain_vector(controller) -> np.ndarray:
    """The controller's resolved gains, concatenated in field order, then the null-space
    posture's q_rest and k0 when it has one, the physical law's numbers
    (`PhysicalAdaptation.law_inputs`) and composite adaptation's [lambda, weight] when those
    are on (the compiled input)."""
    resolved = _resolved(controller)
    values = [np.asarray(getattr(resolved, f.name), dtype=float).ravel()
              for f in dataclasses.fields(resolved)]
    if controller.posture is not None:
        values += [np.asarray(controller.posture.q_rest, dtype=float).ravel(),
                   np.asarray(controller.posture.k0, dtype=float).ravel()]
    if controller.physical is not None:
        values.append(controller.physical.law_inputs())
    if controller.composite is not None:
        values.append(np.array([controller.composite.bandwidth, controller.composite.weight]))
    return np.concatenate(values)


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
    if controller.posture is not None:
        # the rest pose and its gain are inputs too: a copy holding their symbols (the frozen
        # dataclass validates numbers only, so its fields are set past __post_init__)
        posture = copy.copy(controller.posture)
        q_rest = ca.SX.sym("q_rest", np.size(posture.q_rest))
        k0 = ca.SX.sym("k0", max(1, np.size(posture.k0)))
        symbols += [q_rest, k0]
        object.__setattr__(posture, "q_rest", as_objects(q_rest) if q_rest.numel() > 1
                           else _one(q_rest))
        # a scalar k0 as a one-entry array: it broadcasts as the scalar does
        object.__setattr__(posture, "k0", as_objects(k0) if k0.numel() > 1 else _one(k0))
        clone.posture = posture
    if controller.physical is not None:
        symbols.append(ca.SX.sym("physical", controller.physical.law_input_size()))
        clone.physical = controller.physical.with_law_inputs(as_objects(symbols[-1])) \
            .with_operations(_minimum_of, _maximum_of, _stop_at_floor)
        # V's divergence term is added in numpy on the logged states (module docstring)
        clone.physical_divergence = _no_divergence
    if controller.composite is not None:
        # lambda and the weight are inputs; R = weight / eta (or K) from the symbolic gains
        bandwidth, weight = ca.SX.sym("composite_bandwidth"), ca.SX.sym("composite_weight")
        symbols += [bandwidth, weight]
        composite = copy.copy(controller.composite)
        composite.bandwidth, composite.weight = _one(bandwidth), _one(weight)
        composite.set_up(model, clone.composite_damping)
        clone.composite = composite
    recorder = SingularityRecorder()
    inverse = copy.copy(controller.inverse)
    inverse.check = recorder
    if isinstance(inverse, RightInverse):  # square J_hat: LU, its pivots chosen by if_else
        inverse.square_solver = lambda J, tolerance: lu_solver(J, tolerance, recorder)
        inverse.spd_inverse = spd_inverse  # J J^T beyond 3 rows: Cholesky in SX
    else:  # the damped inverse's zone test and max(d, 0) select both ways
        inverse.choose = choose_symbolically
    clone.inverse = inverse
    if hasattr(controller.task, "arctan2"):  # a one-axis task's twist angle: CasADi's atan2
        task = copy.copy(controller.task)
        task.arctan2 = _atan2
        clone.task = task
    clone._jacobian_and_rate = jacobian_and_rate_of(model)
    # the posture's pull on continuous joints: the symbolic model's difference, not the numeric
    clone._difference = model.difference if clone.nq != clone.n else None
    for attribute in ("kinematic_bounds", "dynamic_bounds"):
        bounds = getattr(controller, attribute)
        if bounds is not None:
            setattr(clone, attribute, SymbolicBoxBounds(bounds))
    clone.choose_inverse_path()
    return clone, ca.vertcat(*symbols), recorder


def choose_symbolically(condition, value, otherwise):
    """`controllers.inverse.choose` on symbols: if_else(condition, value, otherwise()) for a
    value or a tuple of them, each as a one-entry object array (so it broadcasts as a number
    does through the formulas that follow)."""
    other = otherwise()
    if isinstance(value, tuple):
        return tuple(_select(condition, a, b) for a, b in zip(value, other))
    return _select(condition, value, other)


def _select(condition, a, b):
    return _one(ca.if_else(condition, _scalar(a), _scalar(b)))


def _scalar(value):
    return ca.SX(np.asarray(value, dtype=object).ravel()[0] if isinstance(value, np.ndarray)
                 else value)


def _atan2(y, x) -> np.ndarray:
    return _elementwise(ca.atan2, y, x)


def _elementwise(function, *arrays) -> np.ndarray:
    values = [function(*items) for items in zip(*(np.asarray(a, dtype=object).ravel()
                                                   for a in arrays))]
    out = np.empty(len(values), dtype=object)
    for i, value in enumerate(values):
        out[i] = ca.SX(value)
    return out


def _broadcast(function, *arrays) -> np.ndarray:
    """function applied entry by entry to the broadcast arrays (numbers or SX)."""
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=object) for a in arrays))
    out = np.empty(arrays[0].shape, dtype=object)
    for index in np.ndindex(out.shape):
        out[index] = ca.SX(function(*(a[index] for a in arrays)))
    return out


def _minimum_of(a, b):
    """np.minimum on symbols: the smaller, NaN where either is NaN."""
    return _broadcast(lambda x, y: ca.if_else(x <= y, x, ca.if_else(x > y, y, x + y)), a, b)


def _maximum_of(a, b):
    """np.maximum on symbols: the larger, NaN where either is NaN."""
    return _broadcast(lambda x, y: ca.if_else(x >= y, x, ca.if_else(x < y, y, x + y)), a, b)


def _stop_at_floor(x, r):
    """PhysicalAdaptation.stop_at_floor on symbols: r, 0 where x <= 0 and r < 0."""
    return _broadcast(lambda a, b: ca.if_else(ca.logic_and(a <= 0.0, b < 0.0), 0.0, b), x, r)


def _no_divergence(theta_d_full_true, pi_hat):
    return 0.0


def _where_nonpositive(rate, a, b):
    return _elementwise(lambda r, x, y: ca.if_else(r <= 0.0, x, y), rate, a, b)


def _maximum(x, floor):
    # NaN passes through, as in np.maximum
    return _elementwise(lambda v: ca.if_else(v < floor, floor, v), x)


def _minimum(x, ceiling):
    return _elementwise(lambda v: ca.if_else(v > ceiling, ceiling, v), x)


class SymbolicBoxBounds:
    """A BoxBounds whose `project` is its own `project_with` on symbolic arrays (the box is
    compiled in: part of the structure key)."""

    def __init__(self, bounds) -> None:
        self.bounds = bounds
        self.size = bounds.size

    def project(self, theta, rate):
        return self.bounds.project_with(theta, rate, _where_nonpositive, _maximum, _minimum)


def _one(symbol):
    out = np.empty(1, dtype=object)
    out[0] = symbol[0]
    return out
