"""Physically consistent link parameters from identified base parameters: an LMI / SDP fit.

A set of link parameters is physically consistent when every body's pseudo-inertia

    J = [[Sigma, h], [h^T, m]],   Sigma = tr(I_O) / 2 * 1 - I_O      (4 x 4, about the joint frame)

is positive definite (Wensing, Kim & Slotine, "Linear matrix inequalities for physically
consistent inertial parameter identification", RA-L 2017: the density-weighted covariance of a
body with positive mass; it implies m > 0 and the triangle inequalities of the rotational
inertia about the CoM) and the joint terms are armature >= 0, viscous >= 0, Coulomb >= 0. The
full parameters are linear in the J's, and the base parameters are E theta_full
(`dynamics.DynamicRegressor.E`), so both problems below are convex (cvxpy, solved by its bundled
open-source Clarabel, else SCS):

- `check_consistency(result)`: does ANY physical set reproduce the least-squares base
  parameters? min norm(R (E theta - theta_LS))^2 / rows over physical theta, with R the training
  regressor's triangular factor, so the optimum is how much the training mean squared torque
  residual must grow for the parameters to be physical; consistent when that costs less than
  `CONSISTENCY_TOLERANCE` N m RMS (1e-3: far below any torque sensor's noise, far above the
  solvers' accuracy).
- `feasible_fit(result, regularization)`: the physical set closest to the data,

      min  norm(R (E theta - theta_LS))^2 / rows             data: growth of the training MSE
           + lambda sum_k d(J_k, J_k_URDF)                  pull toward the URDF's links
           + lambda sum_i (x_i - x_i_URDF)^2 / (1 unit)^2    and joint terms

  where d(J, J0) = -log det(J J0^-1) + tr(J0^-1 J) - 4 is the Bregman (log-det) divergence of
  Lee, Wensing & Park (it is invariant to the body's frame and units, infinite on the boundary
  of the physical set, so the solution is strictly physical), and lambda = regularization x the
  least-squares training MSE (default 1e-3): small enough that the identifiable directions follow
  the data, while the directions the data cannot see (E's null space: regrouped, unexcited
  parameters) stay at the URDF's values instead of wherever the solver lands.

Units: SI; the data term is in N m^2 (mean squared torque), lambda likewise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adaptive_tracking.exceptions import ParameterError

DEFAULT_REGULARIZATION = 1e-3
CONSISTENCY_TOLERANCE = 1e-3  # N m of training RMS a physical set may cost and still "reproduce"


def cvxpy_available() -> bool:
    try:
        import cvxpy  # noqa: F401
    except ImportError:
        return False
    return True


def import_cvxpy():
    """cvxpy, or a one-line ParameterError saying which extra to install."""
    try:
        import cvxpy
    except ImportError as error:
        raise ParameterError("--feasible needs cvxpy: pip install 'adaptive_tracking[identify]' "
                             "(or pip install cvxpy)") from error
    return cvxpy


def _solve(problem, cp):
    """Clarabel if installed (interior point: accurate), else SCS."""
    solvers = cp.installed_solvers()
    for solver in ("CLARABEL", "SCS"):
        if solver in solvers:
            try:
                problem.solve(solver=solver)
            except cp.error.SolverError:
                continue
            if problem.status in ("optimal", "optimal_inaccurate"):
                return solver
    raise ParameterError(f"the physical-consistency problem could not be solved (status "
                         f"{problem.status}; solvers tried: CLARABEL, SCS)")


def _inertia_of(J, cp):
    """[m, h_x, h_y, h_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz] (Pinocchio's order, about the joint
    frame) as affine expressions of a pseudo-inertia J: I_O = tr(Sigma) 1 - Sigma."""
    s = J[:3, :3]
    return cp.hstack([J[3, 3], J[0, 3], J[1, 3], J[2, 3], s[1, 1] + s[2, 2], -s[0, 1],
                      s[0, 0] + s[2, 2], -s[0, 2], -s[1, 2], s[0, 0] + s[1, 1]])


def pseudo_inertia(parameters: np.ndarray) -> np.ndarray:
    """The 4 x 4 pseudo-inertia of one body's 10 dynamic parameters (Pinocchio's order)."""
    m, hx, hy, hz, ixx, ixy, iyy, ixz, iyz, izz = parameters
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    sigma = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    J = np.zeros((4, 4))
    J[:3, :3] = sigma
    J[:3, 3] = J[3, :3] = (hx, hy, hz)
    J[3, 3] = m
    return J


class _Problem:
    """The shared part of both programs: variables, theta_full and the data term."""

    def __init__(self, result, cp, log_det: bool) -> None:
        regressor = result.regressor
        self.regressor = regressor
        self.bodies = regressor.model.njoints - 1
        self.extra = regressor.n_full - 10 * self.bodies
        if log_det:
            self.J = [cp.Variable((4, 4), symmetric=True) for _ in range(self.bodies)]
        else:
            self.J = [cp.Variable((4, 4), PSD=True) for _ in range(self.bodies)]
        self.x = cp.Variable(self.extra, nonneg=True) if self.extra else None
        parts = [_inertia_of(J, cp) for J in self.J] + ([self.x] if self.extra else [])
        self.theta_full = cp.hstack(parts)
        weight = result.r_factor / np.sqrt(result.training_rows)
        self.data = cp.sum_squares(weight @ (regressor.E @ self.theta_full - result.theta))

    def values(self) -> np.ndarray:
        return np.asarray(self.theta_full.value, dtype=float)


def check_consistency(result) -> dict:
    """Whether some physical parameter set reproduces the least-squares base parameters (module
    docstring): {"consistent", "extra_training_rms_Nm", "solver"}."""
    cp = import_cvxpy()
    problem = _Problem(result, cp, log_det=False)
    program = cp.Problem(cp.Minimize(problem.data))
    solver = _solve(program, cp)
    extra = float(np.sqrt(max(program.value, 0.0)))
    return {"consistent": bool(extra < CONSISTENCY_TOLERANCE), "extra_training_rms_Nm": extra,
            "tolerance_Nm": CONSISTENCY_TOLERANCE, "solver": solver,
            "test": "min norm(R (E theta - theta_LS)) / sqrt(rows) over pseudo-inertias >= 0 and "
                    "joint terms >= 0"}


@dataclass
class FeasibleFit:
    """A physically consistent fit: theta_full (n_full,), theta_base = E theta_full, `links`
    ({link: mass, com, inertia about the CoM in the link frame}), `joint_terms` ({joint:
    {armature, viscous, coulomb}}), the smallest eigenvalue of each pseudo-inertia, and the
    fit's torque scores (N m)."""

    theta_full: np.ndarray
    theta_base: np.ndarray
    links: dict
    joint_terms: dict
    min_eigenvalues: dict
    physical: bool
    predicted: np.ndarray
    training_rms: np.ndarray
    validation_rms: np.ndarray | None
    regularization: float
    weight: float
    solver: str
    full_names: list | None = None

    def describe(self) -> dict:
        return {
            "base_parameters": [float(v) for v in self.theta_base],
            # per body about its joint frame (Pinocchio's order), then the joint terms: what
            # `identification.initial` maps through a control model's own base map
            "full_parameters": {"names": list(self.full_names or []),
                                "values": [float(v) for v in self.theta_full]},
            "training_rms": [float(v) for v in self.training_rms],
            "validation_rms": None if self.validation_rms is None
            else [float(v) for v in self.validation_rms],
            "pseudo_inertia_min_eigenvalue": self.min_eigenvalues,
            "regularization": self.regularization,
            "regularization_weight_Nm2": self.weight,
            "solver": self.solver,
            "method": "LMI/SDP: pseudo-inertias positive definite, joint terms >= 0; data term "
                      "norm(R (E theta - theta_LS))^2 / rows plus weight x (log-det divergence to "
                      "the URDF's pseudo-inertias + squared joint-term deviation)",
        }


def feasible_fit(result, regularization: float | None = None) -> FeasibleFit:
    """The physical parameter set closest to the data, regularized toward the URDF (module
    docstring)."""
    import pinocchio as pin

    from adaptive_tracking.identification.least_squares import rms

    cp = import_cvxpy()
    regularization = DEFAULT_REGULARIZATION if regularization is None else float(regularization)
    if not np.isfinite(regularization) or regularization < 0:
        raise ParameterError(f"regularization must be >= 0, got {regularization}")
    problem = _Problem(result, cp, log_det=True)
    regressor = result.regressor
    nominal_full = regressor.full_parameters()
    mse = float(np.mean(result.training_rms ** 2))
    weight = regularization * mse
    prior = 0
    for k, J in enumerate(problem.J):
        J0 = pseudo_inertia(nominal_full[10 * k:10 * k + 10])
        J0 += 1e-9 * max(np.trace(J0), 1e-12) * np.eye(4)  # a point-mass URDF link
        J0_inverse = np.linalg.inv(J0)
        # d(J, J0) = -log det J + tr(J0^-1 J) + constants (log det J0, -4)
        prior = prior - cp.log_det(J) + cp.trace(J0_inverse @ J)
    if problem.extra:
        nominal_terms = np.maximum(nominal_full[10 * problem.bodies:], 0.0)
        prior = prior + cp.sum_squares(problem.x - nominal_terms)
    program = cp.Problem(cp.Minimize(problem.data + weight * prior))
    solver = _solve(program, cp)
    theta_full = problem.values()
    theta_base = regressor.E @ theta_full

    model = regressor.model
    inertia_names = regressor.full_parameter_names[:10 * problem.bodies]
    bodies = [name.rsplit(".", 1)[0] for name in inertia_names[::10]]
    links, eigenvalues = {}, {}
    for k, body in enumerate(bodies):
        parameters = theta_full[10 * k:10 * k + 10]
        eigenvalues[body] = float(np.linalg.eigvalsh(pseudo_inertia(parameters)).min())
        inertia = pin.Inertia.FromDynamicParameters(parameters)
        frame = model.frames[model.getFrameId(body)] if model.existFrame(body) else None
        if frame is not None and frame.parentJoint == k + 1:
            inertia = inertia.se3ActionInverse(frame.placement)  # joint frame -> link frame
        links[body] = {"mass": float(inertia.mass), "com": [float(v) for v in inertia.lever],
                       "inertia": np.asarray(inertia.inertia, dtype=float).tolist()}
    joint_terms: dict = {}
    names = regressor.full_parameter_names[10 * problem.bodies:]
    for name, value in zip(names, theta_full[10 * problem.bodies:]):
        joint, kind = name.rsplit(".", 1)
        joint_terms.setdefault(joint, {})[kind] = float(max(value, 0.0))
    log = result.log
    predicted = (result.rows @ theta_base).reshape(log.t.size, -1)
    split = result.split
    training = rms(predicted[:split] - log.tau_measured[:split])
    validation = rms(predicted[split:] - log.tau_measured[split:]) if split < log.t.size else None
    extras_ok = problem.extra == 0 or bool(np.all(theta_full[10 * problem.bodies:] >= -1e-9))
    physical = bool(min(eigenvalues.values()) > 0 and extras_ok)
    return FeasibleFit(theta_full, theta_base, links, joint_terms, eigenvalues, physical,
                       predicted, training, validation, regularization, weight, solver,
                       list(regressor.full_parameter_names))
