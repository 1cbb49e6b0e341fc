"""Identification of a robot's base dynamic parameters from a filtered torque log by least squares.

The model is the project's own regressor (`adaptive_tracking.model.dynamics.DynamicRegressor`) with its
per-joint terms (`JointTerms`: armature, viscous and tanh-Coulomb columns), reduced to base
parameters by the same pivoted QR the controllers use, so the identified vector is directly an
initial estimate theta_d_hat(0) of a control model built the same way. For identification the
regressor is evaluated as plain inverse dynamics, v = q' (the Slotine-Li Y_d(q, q', q', q'')
is Pinocchio's `computeJointTorqueRegressor(q, q', q'')` in base parameters, plus the joint
columns q''_i, q'_i and tanh(q'_i / width)):

    tau = Y_b(q, q', q'') theta_b,    theta_b = argmin sum over training rows of norm(Y_b theta - tau)^2

fitted on the first 1 - F of the log and scored on the last F (`validation`), per joint as the
RMS of the measured (resampled, unfiltered) torque minus the prediction. The URDF's own
parameters are scored on the same rows for comparison. A log that leaves base parameters
unexcited (the training regressor numerically rank deficient) is refused, naming them.

Units: SI (N m, kg, kg m, kg m^2, N m s/rad).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from adaptive_tracking.model.dynamics import DynamicRegressor, JointTerms
from adaptive_tracking.exceptions import LogError, ParameterError
from adaptive_tracking.identification.logs import FilteredLog

DEFAULT_VALIDATION = 0.3
# Relative singular value of the column-scaled training regressor below which a direction of
# base parameters counts as not excited (within what the normal equations resolve, ~1e-8).
EXCITATION_TOLERANCE = 1e-6


def rms(values: np.ndarray) -> np.ndarray:
    """RMS per column (N m) of an (N, n) array."""
    return np.sqrt(np.mean(np.square(values), axis=0))


@dataclass
class Identification:
    """Result of `identify_base_parameters`: the base parameters and their scores.

    theta: base parameters (n_base,), named `parameter_names`; training_rms / validation_rms:
    per joint (n,), N m, against the measured torque (validation None when nothing is held
    out); nominal_training_rms, nominal_validation_rms: the same for the URDF's parameters;
    `predicted`: Y_b theta on every row; `split`: index of the first validation row;
    `r_factor`: the upper triangular R with R^T R = Y^T Y for the training regressor Y
    (n_base, n_base), so that a parameter change d raises the training mean squared residual
    by norm(R d)^2 / rows (what the feasible fit weighs); `regressor`: the DynamicRegressor;
    `rows`: Y_b at every row."""

    log: FilteredLog
    regressor: DynamicRegressor
    theta: np.ndarray
    parameter_names: list[str]
    predicted: np.ndarray
    split: int
    training_rms: np.ndarray
    validation_rms: np.ndarray | None
    nominal_training_rms: np.ndarray
    nominal_validation_rms: np.ndarray | None
    r_factor: np.ndarray
    training_rows: int
    condition_number: float
    rows: np.ndarray | None = None  # Y_b at every row, (N, n, n_base)
    extras: dict = field(default_factory=dict)


def stacked_regressor(regressor: DynamicRegressor, log: FilteredLog) -> np.ndarray:
    """Y_b(q, q', q'') at every row of the log, shape (N, n, n_base): inverse dynamics (v = q')."""
    coordinates = regressor.coordinates
    configurations = coordinates.configuration(log.q)
    rows = np.empty((log.t.size, regressor.n, regressor.n_base))
    call = regressor.regressor
    for k in range(log.t.size):
        rows[k] = call(configurations[k], log.dq[k], log.dq[k], log.ddq[k])
    return rows


def identify_base_parameters(loaded, log: FilteredLog, validation: float = DEFAULT_VALIDATION,
                             joint_terms: JointTerms | None = None) -> Identification:
    """Least-squares base parameters of `loaded` (a LoadedRobot) from `log` (module docstring).
    joint_terms: the regressor's per-joint columns (default: armature, viscous, Coulomb at the
    project's default width). LogError when the training part leaves parameters unexcited."""
    import scipy.linalg

    if not 0 <= validation < 1:
        raise ParameterError(f"validation fraction must be in [0, 1), got {validation}")
    names = tuple(loaded.coordinates.joint_names)
    if tuple(log.joint_names) != names:
        raise ParameterError(f"the log's joints {list(log.joint_names)} are not the robot's "
                             f"{list(names)}")
    terms = JointTerms() if joint_terms is None else joint_terms
    regressor = DynamicRegressor(loaded.model, joint_terms=terms)
    rows = stacked_regressor(regressor, log)
    count = log.t.size
    split = count - int(round(validation * count)) if validation > 0 else count
    if split < 2 or (validation > 0 and count - split < 2):
        raise LogError(f"log {log.source}: {count} samples cannot be split {1 - validation:.0%} "
                       f"/ {validation:.0%} into training and validation")
    n, n_base = regressor.n, regressor.n_base
    training = rows[:split].reshape(-1, n_base)
    target = log.tau[:split].reshape(-1)
    # Normal equations on column-scaled data: the base regressor of an exciting log is well
    # conditioned (~60 on the synthetic panda log, so ~4e3 squared), and the (n_base, n_base)
    # Gram matrix costs one pass over the rows instead of a QR of all of them (which, with
    # numpy's threads on shared cores, took seconds).
    scale = np.linalg.norm(training, axis=0)
    scale[scale == 0] = 1.0
    scaled = training / scale
    gram = scaled.T @ scaled
    eigenvalues, eigenvectors = np.linalg.eigh(gram)
    weak_directions = eigenvalues <= EXCITATION_TOLERANCE ** 2 * eigenvalues[-1]
    if weak_directions.any():
        involved = np.abs(eigenvectors[:, weak_directions]).max(axis=1)
        weak = [regressor.parameter_names[k] for k in np.argsort(-involved)[:weak_directions.sum()]]
        raise LogError(f"log {log.source}: the trajectory does not excite {len(weak)} of "
                       f"{n_base} base parameters (mostly {', '.join(weak[:4])}"
                       f"{', ...' if len(weak) > 4 else ''}): it needs richer motion")
    theta = scipy.linalg.solve(gram, scaled.T @ target, assume_a="pos") / scale
    # norm(R d)^2 = d^T Y^T Y d for the unscaled training regressor Y
    r_factor = scipy.linalg.cholesky(gram, lower=False) * scale
    singular_ratio = float(np.sqrt(eigenvalues[-1] / eigenvalues[0]))
    predicted = (rows @ theta).reshape(count, n)
    nominal = regressor.base_parameters()
    nominal_predicted = (rows @ nominal).reshape(count, n)
    measured = log.tau_measured

    def scores(prediction):
        train = rms(prediction[:split] - measured[:split])
        held = rms(prediction[split:] - measured[split:]) if split < count else None
        return train, held

    training_rms, validation_rms = scores(predicted)
    nominal_training, nominal_validation = scores(nominal_predicted)
    return Identification(
        log=log, regressor=regressor, theta=theta,
        parameter_names=list(regressor.parameter_names), predicted=predicted, split=split,
        training_rms=training_rms, validation_rms=validation_rms,
        nominal_training_rms=nominal_training, nominal_validation_rms=nominal_validation,
        r_factor=r_factor, training_rows=int(training.shape[0]),
        condition_number=singular_ratio, rows=rows,
        extras={"nominal_theta": nominal},
    )
