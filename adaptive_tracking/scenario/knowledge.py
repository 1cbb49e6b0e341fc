"""What the controller KNOWS in a scenario: the nominal structure and initial estimates off by a
seeded, physically valid error (or, for the dynamics, what an identification found), with no
payload and no tool (the tool offset is then an unknown
kinematic parameter of `PinocchioControlModel(..., unknown_tool_offset=True)`).

Units: SI; errors are fractions.
"""

from __future__ import annotations

import numpy as np

from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.model.truth import scale_lengths, support_joints


def perturbed_nominal_model(
    loaded, inertial_error: float, length_error: float, seed: int
):
    """A copy of the nominal model with seeded multiplicative errors, still physically valid.

    Per body: mass, centre-of-mass offset and rotational inertia about the centre of mass each
    scaled by a factor in [1 - inertial_error, 1 + inertial_error] (a positive scaling of a
    valid rotational inertia keeps it positive definite and the triangle inequalities); per
    support joint placement and the task frame offset: a factor in [1 - length_error,
    1 + length_error]. No payload, no tool.
    """
    import pinocchio as pin

    for value, what in ((inertial_error, "inertial error"), (length_error, "length error")):
        if not np.isfinite(value) or not 0 <= value < 1:
            raise ParameterError(f"{what} must be in [0, 1), got {value}")
    model = pin.Model(loaded.model)
    rng = np.random.default_rng([seed, 0xE57])
    for k in range(1, model.njoints):
        inertia = model.inertias[k]
        f_mass, f_com, f_rot = 1.0 + rng.uniform(-inertial_error, inertial_error, 3)
        model.inertias[k] = pin.Inertia(
            inertia.mass * f_mass, inertia.lever * f_com, inertia.inertia * f_rot
        )
    joints = support_joints(model, loaded.frame_id)
    factors = 1.0 + rng.uniform(-length_error, length_error, len(joints) + 1)
    scale_lengths(model, loaded.frame_id, factors)
    return model


def nominal_full_estimate(control_model, loaded, param_error: float, seed: int = 0,
                          length_error: float | None = None) -> np.ndarray:
    """The full per-link parameters (and joint terms) of the same perturbed nominal model whose
    base parameters `nominal_estimates` returns: E times it is theta_d0 (the physical law's
    start)."""
    length_error = param_error / 3 if length_error is None else length_error
    model = perturbed_nominal_model(loaded, param_error, length_error, seed)
    return np.asarray(control_model.dynamic.full_parameters(model), float)


def nominal_estimates(
    control_model,
    loaded,
    param_error: float,
    seed: int = 0,
    length_error: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Initial estimates (theta_k0, theta_d0): the nominal model's base parameters, off by
    `param_error` on inertial parameters and `length_error` (default param_error / 3) on lengths.
    Built from the nominal `loaded` only: the controller never sees the payload or the tool."""
    if not np.isfinite(param_error) or not 0 <= param_error < 1:
        raise ParameterError(f"parameter error must be in [0, 1), got {param_error}")
    length_error = param_error / 3 if length_error is None else length_error
    model = perturbed_nominal_model(loaded, param_error, length_error, seed)
    theta_k0 = np.asarray(control_model.true_kinematic_parameters(model, loaded.frame_id), float)
    theta_d0 = np.asarray(control_model.true_dynamic_parameters(model), float)
    return theta_k0, theta_d0


def initial_estimates(control_model, loaded, config) -> tuple[np.ndarray, np.ndarray]:
    """(theta_k0, theta_d0) of a ScenarioConfig: `nominal_estimates`, with theta_d0 replaced by
    what `adaptive-tracking identify` found when `config.initial_estimates` names its
    identification.json (`identification.initial.initial_dynamic_estimates`)."""
    theta_k0, theta_d0 = nominal_estimates(control_model, loaded, config.param_error,
                                           config.seed, config.length_error)
    source = getattr(config, "initial_estimates", None)
    if source:
        from adaptive_tracking.identification.initial import initial_dynamic_estimates

        theta_d0 = initial_dynamic_estimates(source, control_model)
    return theta_k0, theta_d0
