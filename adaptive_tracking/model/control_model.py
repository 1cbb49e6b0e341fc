"""The seam between robots and controllers: what ABTTC and AJAC need to know about a robot.

Both the URDF-generic model (`adaptive_tracking.model.pinocchio_model.PinocchioControlModel`) and the
analytic model of the paper (`adaptive_tracking.space_robot.analytic.SpaceRobotAnalyticModel`)
satisfy this protocol, so the controllers are tested against an oracle that shares no code
with the generic path. Controllers must use nothing but these members: no Pinocchio, no truth.

Conventions (SI units throughout):
    n            joints (generalized velocities), rad or m
    nq           configuration entries: q is the Pinocchio configuration (a continuous joint is
                 (cos, sin)), so nq = n + (number of continuous joints); q', torques have n
    m            task dimension (task position x, in m, along the task axes)
    n_kinematic  kinematic parameters theta_k (m: placement translations, tool offset)
    n_dynamic    dynamic (base) parameters theta_d (kg, kg m, kg m^2 combinations)

    x' = J(q, theta_k) q' = Y_k(q, q') theta_k + J_0(q) q'        (affine in theta_k)
    Y_d(q, q', v, a) theta_d = M(q) a + C(q, q') v + g(q)          (Slotine-Li, M' - 2C skew)
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class ControlModel(Protocol):
    """Structure of a robot as the controller knows it: regressors and estimated kinematics."""

    n: int
    nq: int
    m: int
    n_kinematic: int
    n_dynamic: int

    def difference(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """Tangent vector (n,) from configuration q0 to q1 (q1 - q0 when nq == n; on the circle,
        the short way round, for a continuous joint): what a posture error must use."""
        ...

    def kinematic_regressor(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Y_k(q, q'), shape (m, n_kinematic): x' = Y_k theta_k + J_0(q) q'."""
        ...

    def known_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J_0(q), shape (m, n): the part of the Jacobian that carries no unknown parameter
        (prismatic joints' own sliding); zeros for an all-revolute arm."""
        ...

    def jacobian(self, q: np.ndarray, theta_k: np.ndarray) -> np.ndarray:
        """J(q, theta_k), shape (m, n), for the given kinematic parameters (J_hat when they are
        the estimates)."""
        ...

    def jacobian_rate(
        self, q: np.ndarray, dq: np.ndarray, theta_k: np.ndarray, dtheta_k: np.ndarray
    ) -> np.ndarray:
        """d/dt J(q, theta_k) along q' and theta_k' (no joint acceleration), shape (m, n)."""
        ...

    def dynamic_regressor(
        self, q: np.ndarray, dq: np.ndarray, v: np.ndarray, a: np.ndarray
    ) -> np.ndarray:
        """Y_d(q, q', v, a), shape (n, n_dynamic): M(q) a + C(q, q') v + g(q) = Y_d theta_d."""
        ...
