"""The space robot in the paper's own parameterization, from its formulas with plain numpy.

An independent oracle for the URDF-generic model: it shares no code with Pinocchio or with
`adaptive_tracking.model.pinocchio_model`, and satisfies `adaptive_tracking.model.control_model.ControlModel`
with n = 3 joints (q0 base attitude, q1, q2; rad), m = 2 task axes (end-effector x, y; m),
3 kinematic parameters theta_k = (V0, V1, V2) (m) and 6 dynamic parameters
theta_d = (t1, ..., t6) (kg m^2) as in eq. 56.

    x = sum_i V_i (cos s_i, sin s_i),   s_i = q0 + ... + qi
    M(q) = sum_k t_k f_k(q) P_k          (f_k in {c1, c2, c12, 1}; P_k constant patterns)
    C(q, q') from M by the Christoffel symbols of the first kind, so M' - 2C is skew.
"""

from __future__ import annotations

import math

import numpy as np

from adaptive_tracking.space_robot.parameters import (
    TABLE1,
    SpaceRobotTable,
    paper_dynamic_parameters,
    paper_kinematic_parameters,
)

# Coefficient patterns of H(q) (READING.md): M(q) = sum_k t_k f_k(q) P_k.
_P = np.array(
    [
        [[2, 1, 0], [1, 0, 0], [0, 0, 0]],  # t1 c1
        [[2, 2, 1], [2, 2, 1], [1, 1, 0]],  # t2 c2
        [[2, 1, 1], [1, 0, 0], [1, 0, 0]],  # t3 c12
        [[1, 0, 0], [0, 0, 0], [0, 0, 0]],  # t4
        [[0, 1, 0], [1, 1, 0], [0, 0, 0]],  # t5
        [[0, 0, 1], [0, 0, 1], [1, 1, 1]],  # t6
    ],
    dtype=float,
)


def _floats(values) -> list:
    """The entries of a small vector as Python floats; `tolist` for an array (several times
    cheaper than float() per numpy scalar, on the per-step path)."""
    if type(values) is np.ndarray:
        return values.tolist()
    return [float(v) for v in values]


class SpaceRobotAnalyticModel:
    """ControlModel of the paper's space robot (eqs. 54-56), analytic, no Pinocchio.

    The regressors do not depend on the robot's parameters; `table` only sets the true
    parameters returned by `true_kinematic_parameters` / `true_dynamic_parameters`.
    """

    n = 3
    nq = 3  # all three joints revolute: q is the joint angles
    m = 2
    n_kinematic = 3
    n_dynamic = 6
    kinematic_parameter_names = ["theta_k1", "theta_k2", "theta_k3"]
    dynamic_parameter_names = [f"theta_d{i}" for i in range(1, 7)]

    def __init__(self, table: SpaceRobotTable = TABLE1) -> None:
        self.table = table
        self._known_jacobian = np.zeros((2, 3))
        self._known_jacobian.setflags(write=False)

    @staticmethod
    def difference(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """Tangent vector from q0 to q1 (rad): q1 - q0 (revolute joints, nq = n)."""
        return np.asarray(q1, dtype=float) - np.asarray(q0, dtype=float)

    # ------------------------------------------------------------------ truth of the table

    def true_kinematic_parameters(self) -> np.ndarray:
        """theta_k of `table`, m (eq. 56)."""
        return paper_kinematic_parameters(self.table)

    def true_dynamic_parameters(self) -> np.ndarray:
        """theta_d of `table`, kg m^2 (eq. 56)."""
        return paper_dynamic_parameters(self.table)

    # ------------------------------------------------------------------ kinematics
    # Scalar code on purpose: these run every control step and a 3-joint arm is cheaper in
    # floats than in tiny numpy arrays.

    @staticmethod
    def _angles(q: np.ndarray) -> tuple[float, float, float]:
        s0 = float(q[0])
        s1 = s0 + float(q[1])
        return s0, s1, s1 + float(q[2])

    def forward_kinematics(self, q: np.ndarray, theta_k: np.ndarray) -> np.ndarray:
        """x = h(q, theta_k), m, (2,): end-effector position relative to the system's centre
        of mass, x = sum_i V_i (cos s_i, sin s_i)."""
        s = self._angles(q)
        V = [float(t) for t in theta_k]
        return np.array(
            [sum(Vi * math.cos(si) for Vi, si in zip(V, s)),
             sum(Vi * math.sin(si) for Vi, si in zip(V, s))]
        )

    def kinematic_regressor(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Y_k(q, q'), (2, 3): column i = s_i' (-sin s_i, cos s_i)."""
        s0, s1, s2 = self._angles(q)
        w0, w1, w2 = self._angles(dq)
        return np.array(
            [
                [-w0 * math.sin(s0), -w1 * math.sin(s1), -w2 * math.sin(s2)],
                [w0 * math.cos(s0), w1 * math.cos(s1), w2 * math.cos(s2)],
            ]
        )

    def known_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J_0 = 0 (2, 3): every joint is revolute, all of x' carries theta_k."""
        return self._known_jacobian

    def jacobian(self, q: np.ndarray, theta_k: np.ndarray) -> np.ndarray:
        """J(q, theta_k), (2, 3): column j = sum_{i >= j} V_i (-sin s_i, cos s_i)."""
        s0, s1, s2 = self._angles(q)
        V0, V1, V2 = (float(t) for t in theta_k)
        x2, y2 = V2 * math.cos(s2), V2 * math.sin(s2)
        x1, y1 = x2 + V1 * math.cos(s1), y2 + V1 * math.sin(s1)
        x0, y0 = x1 + V0 * math.cos(s0), y1 + V0 * math.sin(s0)
        return np.array([[-y0, -y1, -y2], [x0, x1, x2]])

    def _jacobian_and_rate_rows(self, q, dq, theta_k, dtheta_k):
        """Rows of J (as in `jacobian`) and of its rate (as in `jacobian_rate`), in floats:
        J column j = sum_{i >= j} V_i (-sin s_i, cos s_i), rate column j = sum_{i >= j}
        [V_i' (-sin s_i, cos s_i) - V_i s_i' (cos s_i, sin s_i)], summed from the last link."""
        q0, q1, q2 = _floats(q)
        dq0, dq1, dq2 = _floats(dq)
        V0, V1, V2 = _floats(theta_k)
        dV0, dV1, dV2 = _floats(dtheta_k)
        s0, w0 = q0, dq0
        s1, w1 = s0 + q1, w0 + dq1
        s2, w2 = s1 + q2, w1 + dq2
        c0, n0 = math.cos(s0), math.sin(s0)
        c1, n1 = math.cos(s1), math.sin(s1)
        c2, n2 = math.cos(s2), math.sin(s2)
        x2, y2 = V2 * c2, V2 * n2
        x1, y1 = x2 + V1 * c1, y2 + V1 * n1
        x0, y0 = x1 + V0 * c0, y1 + V0 * n0
        rate_x2 = -dV2 * n2 - V2 * w2 * c2
        rate_y2 = dV2 * c2 - V2 * w2 * n2
        rate_x1 = rate_x2 + (-dV1 * n1 - V1 * w1 * c1)
        rate_y1 = rate_y2 + (dV1 * c1 - V1 * w1 * n1)
        rate_x0 = rate_x1 + (-dV0 * n0 - V0 * w0 * c0)
        rate_y0 = rate_y1 + (dV0 * c0 - V0 * w0 * n0)
        return (
            [[-y0, -y1, -y2], [x0, x1, x2]],
            [[rate_x0, rate_x1, rate_x2], [rate_y0, rate_y1, rate_y2]],
        )

    def jacobian_rate(
        self, q: np.ndarray, dq: np.ndarray, theta_k: np.ndarray, dtheta_k: np.ndarray
    ) -> np.ndarray:
        """d/dt J along q' and theta_k', (2, 3): column j = sum_{i >= j}
        [V_i' (-sin s_i, cos s_i) - V_i s_i' (cos s_i, sin s_i)]."""
        return np.array(self._jacobian_and_rate_rows(q, dq, theta_k, dtheta_k)[1])

    def jacobian_and_rate(
        self, q: np.ndarray, dq: np.ndarray, theta_k: np.ndarray, dtheta_k: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(J(q, theta_k), its rate along q' and theta_k'), both (2, 3), from one pass over the
        angles (what the controllers call per step, through `jacobian_and_rate_of`)."""
        J, rate = self._jacobian_and_rate_rows(q, dq, theta_k, dtheta_k)
        return np.array(J), np.array(rate)

    # ------------------------------------------------------------------ dynamics

    @staticmethod
    def _shape_functions(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """f_k(q) (6,) and their gradients df_k/dq (6, 3)."""
        q1, q2 = float(q[1]), float(q[2])
        c1, s1 = np.cos(q1), np.sin(q1)
        c2, s2 = np.cos(q2), np.sin(q2)
        c12, s12 = np.cos(q1 + q2), np.sin(q1 + q2)
        f = np.array([c1, c2, c12, 1.0, 1.0, 1.0])
        grad = np.zeros((6, 3))
        grad[0, 1] = -s1
        grad[1, 2] = -s2
        grad[2, 1] = grad[2, 2] = -s12
        return f, grad

    def mass_matrix(self, q: np.ndarray, theta_d: np.ndarray) -> np.ndarray:
        """M(q) = H(q), kg m^2, (3, 3)."""
        f, _ = self._shape_functions(np.asarray(q, dtype=float))
        return np.einsum("k,kij->ij", np.asarray(theta_d, dtype=float) * f, _P)

    def coriolis_matrix(self, q: np.ndarray, dq: np.ndarray, theta_d: np.ndarray) -> np.ndarray:
        """Christoffel C(q, q'), (3, 3):
        C_ij = 1/2 sum_l (dM_ij/dq_l + dM_il/dq_j - dM_jl/dq_i) q'_l."""
        _, grad = self._shape_functions(np.asarray(q, dtype=float))
        dq = np.asarray(dq, dtype=float)
        theta_d = np.asarray(theta_d, dtype=float)
        dM = np.einsum("k,kij,kl->ijl", theta_d, _P, grad)  # dM_ij / dq_l
        return 0.5 * (
            np.einsum("ijl,l->ij", dM, dq)
            + np.einsum("ilj,l->ij", dM, dq)
            - np.einsum("jli,l->ij", dM, dq)
        )

    def dynamic_regressor(
        self, q: np.ndarray, dq: np.ndarray, v: np.ndarray, a: np.ndarray
    ) -> np.ndarray:
        """Y_d(q, q', v, a), (3, 6): Y_d theta_d = M(q) a + C(q, q') v (no gravity).

        For M_k = f_k(q) P_k with gradient g_k, the Christoffel term is
        C_k v = 1/2 [(g_k . q') P_k v + (P_k q')(g_k . v) - g_k ((P_k q') . v)],
        written out below per pattern (c1, c2, c12, constants) in scalars."""
        q1, q2 = float(q[1]), float(q[2])
        d0, d1, d2 = float(dq[0]), float(dq[1]), float(dq[2])
        v0, v1, v2 = float(v[0]), float(v[1]), float(v[2])
        a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
        c1, s1 = math.cos(q1), math.sin(q1)
        c2, s2 = math.cos(q2), math.sin(q2)
        c12, s12 = math.cos(q1 + q2), math.sin(q1 + q2)
        Y = np.zeros((3, 6))
        # t1: f = c1, P x = (2 x0 + x1, x0, 0), g = (0, -s1, 0)
        gd, gv = -s1 * d1, -s1 * v1
        w = (2.0 * d0 + d1) * v0 + d0 * v1
        Y[0, 0] = c1 * (2.0 * a0 + a1) + 0.5 * (gd * (2.0 * v0 + v1) + gv * (2.0 * d0 + d1))
        Y[1, 0] = c1 * a0 + 0.5 * (gd * v0 + gv * d0 + s1 * w)
        # t2: f = c2, P x = (2 x0 + 2 x1 + x2, 2 x0 + 2 x1 + x2, x0 + x1), g = (0, 0, -s2)
        gd, gv = -s2 * d2, -s2 * v2
        Pa, Pv, Pd = 2.0 * (a0 + a1) + a2, 2.0 * (v0 + v1) + v2, 2.0 * (d0 + d1) + d2
        w = Pd * (v0 + v1) + (d0 + d1) * v2
        Y[0, 1] = Y[1, 1] = c2 * Pa + 0.5 * (gd * Pv + gv * Pd)
        Y[2, 1] = c2 * (a0 + a1) + 0.5 * (gd * (v0 + v1) + gv * (d0 + d1) + s2 * w)
        # t3: f = c12, P x = (2 x0 + x1 + x2, x0, x0), g = (0, -s12, -s12)
        gd, gv = -s12 * (d1 + d2), -s12 * (v1 + v2)
        Pd = 2.0 * d0 + d1 + d2
        w = Pd * v0 + d0 * (v1 + v2)
        Y[0, 2] = c12 * (2.0 * a0 + a1 + a2) + 0.5 * (gd * (2.0 * v0 + v1 + v2) + gv * Pd)
        Y[1, 2] = Y[2, 2] = c12 * a0 + 0.5 * (gd * v0 + gv * d0 + s12 * w)
        # t4, t5, t6: constant patterns, no Coriolis part
        Y[0, 3] = a0
        Y[0, 4], Y[1, 4] = a1, a0 + a1
        Y[0, 5] = Y[1, 5] = a2
        Y[2, 5] = a0 + a1 + a2
        return Y
