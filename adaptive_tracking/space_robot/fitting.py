"""Map parameters between two ControlModels of the same robot by least squares on their
regressors, e.g. the paper's theta_d_hat(0) (6 parameters) onto the URDF model's 7 base
parameters for `paper --model urdf`.

theta_target = argmin sum over random states |Y_target theta_target - Y_source theta_source|^2;
the relative residual |Y_t theta_t - Y_s theta_s| / |Y_s theta_s| says how well the target's
parameterization represents the source's (~1e-15 when it contains it exactly).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adaptive_tracking.model.control_model import ControlModel
from adaptive_tracking.exceptions import ParameterError


def _check_compatible(source: ControlModel, target: ControlModel) -> None:
    if (source.n, source.m) != (target.n, target.m):
        raise ParameterError(
            f"cannot fit parameters between models with (n, m) = {(source.n, source.m)} and "
            f"{(target.n, target.m)}: they must describe the same joints and task axes"
        )


def _parameter_vector(theta: np.ndarray, count: int, label: str) -> np.ndarray:
    theta = np.asarray(theta, dtype=float).reshape(-1)
    if theta.size != count or not np.all(np.isfinite(theta)):
        raise ParameterError(f"{label} must be {count} finite numbers, got {theta.size}")
    return theta


def _joint_ranges(source: ControlModel, target: ControlModel, n: int):
    """Sampling box for q: the joint limits of a Pinocchio-backed model (its `.loaded`), else
    [-pi, pi] per joint."""
    for model in (target, source):
        loaded = getattr(model, "loaded", None)
        if loaded is not None:
            lower = np.array(loaded.model.lowerPositionLimit, dtype=float)
            upper = np.array(loaded.model.upperPositionLimit, dtype=float)
            bad = ~np.isfinite(lower) | ~np.isfinite(upper) | (upper <= lower)
            bad |= np.abs(upper - lower) > 1e6
            lower[bad], upper[bad] = -np.pi, np.pi
            return lower, upper
    return -np.pi * np.ones(n), np.pi * np.ones(n)


def _solve(rows: np.ndarray, rhs: np.ndarray, what: str, count: int) -> tuple[np.ndarray, float]:
    theta, _, rank, _ = np.linalg.lstsq(rows, rhs, rcond=None)
    if rank < count:
        raise ParameterError(
            f"the target model's {what} regressor has rank {rank} < {count} parameters over the "
            "samples: its parameters are not identifiable, the fit is not unique"
        )
    scale = np.linalg.norm(rhs)
    residual = np.linalg.norm(rows @ theta - rhs) / (scale if scale > 0 else 1.0)
    return theta, float(residual)


def _fit_over_random_states(
    source_model: ControlModel,
    theta_source: np.ndarray,
    target_model: ControlModel,
    what: str,
    source_count: int,
    target_count: int,
    seed: int,
    samples: int,
    rows_at,
) -> tuple[np.ndarray, float]:
    """The least-squares fit both public functions share: `samples` random q within the joint
    box, and per state `rows_at(q, rng, theta_source) -> (target regressor rows, source side)`,
    which draws the rest of the state from `rng`."""
    _check_compatible(source_model, target_model)
    theta_source = _parameter_vector(theta_source, source_count, "theta_source")
    n = source_model.n
    rng = np.random.default_rng(seed)
    lower, upper = _joint_ranges(source_model, target_model, n)
    rows, rhs = [], []
    for _ in range(samples):
        q = lower + (upper - lower) * rng.random(n)
        target_rows, source_side = rows_at(q, rng, theta_source)
        rows.append(target_rows)
        rhs.append(source_side)
    return _solve(np.vstack(rows), np.concatenate(rhs), what, target_count)


def fit_dynamic_parameters(
    source_model: ControlModel,
    theta_source: np.ndarray,
    target_model: ControlModel,
    seed: int = 0,
    samples: int = 200,
) -> tuple[np.ndarray, float]:
    """theta_d of `target_model` that best reproduces `Y_d theta_source` of `source_model` over
    `samples` random states (q within limits, q', v, a standard normal in rad/s, rad/s^2).
    Returns (theta_target, relative residual)."""

    def rows_at(q, rng, theta):
        dq, v, a = rng.standard_normal((3, q.size))
        return (target_model.dynamic_regressor(q, dq, v, a),
                source_model.dynamic_regressor(q, dq, v, a) @ theta)

    return _fit_over_random_states(
        source_model, theta_source, target_model, "dynamic",
        source_model.n_dynamic, target_model.n_dynamic, seed, samples, rows_at,
    )


def fit_kinematic_parameters(
    source_model: ControlModel,
    theta_source: np.ndarray,
    target_model: ControlModel,
    seed: int = 0,
    samples: int = 200,
) -> tuple[np.ndarray, float]:
    """theta_k of `target_model` that best reproduces the task velocity
    `Y_k theta_source + J_0 q'` of `source_model` over `samples` random states.
    Returns (theta_target, relative residual)."""

    def rows_at(q, rng, theta):
        dq = rng.standard_normal(q.size)
        source_velocity = (
            source_model.kinematic_regressor(q, dq) @ theta + source_model.known_jacobian(q) @ dq
        )
        return (target_model.kinematic_regressor(q, dq),
                source_velocity - target_model.known_jacobian(q) @ dq)

    return _fit_over_random_states(
        source_model, theta_source, target_model, "kinematic",
        source_model.n_kinematic, target_model.n_kinematic, seed, samples, rows_at,
    )


@dataclass(frozen=True)
class FittedInitialEstimates:
    """The paper's initial estimates (eq. 55) expressed in another model's parameters, with
    the relative residuals of the two fits (0 where the target's parameterization contains
    the paper's; the dynamic one is not exact for the URDF model, see module docstring)."""

    theta_k_hat0: np.ndarray
    theta_d_hat0: np.ndarray
    kinematic_residual: float
    dynamic_residual: float


def fit_paper_initial_estimates(
    target_model: ControlModel, seed: int = 0, samples: int = 200
) -> FittedInitialEstimates:
    """theta_k_hat(0) = (0.8, 1.3, 1.5) and theta_d_hat(0) = (3, 1, 1, 20, 4, 1) of the paper
    (in its parameterization, `SpaceRobotAnalyticModel`) mapped onto `target_model`'s
    parameters by `fit_kinematic_parameters` and `fit_dynamic_parameters`.

    The paper's t2 (c2 terms) and t3 (c12 terms) are independent, whereas in any arm with the
    URDF's fixed lengths t2 / t3 = V1 / V0; (3, 1, 1, 20, 4, 1) has t2 / t3 = 1, so the URDF
    model represents it only approximately (relative residual about 6% with the defaults)."""
    from adaptive_tracking.space_robot.analytic import SpaceRobotAnalyticModel
    from adaptive_tracking.space_robot.parameters import PAPER_EXPERIMENT

    paper = SpaceRobotAnalyticModel()
    theta_k, residual_k = fit_kinematic_parameters(
        paper, PAPER_EXPERIMENT.theta_k_hat0, target_model, seed=seed, samples=samples
    )
    theta_d, residual_d = fit_dynamic_parameters(
        paper, PAPER_EXPERIMENT.theta_d_hat0, target_model, seed=seed, samples=samples
    )
    return FittedInitialEstimates(theta_k, theta_d, residual_k, residual_d)
