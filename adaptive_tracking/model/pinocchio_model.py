"""The URDF-generic control model: any loaded robot as a `ControlModel` for ABTTC and AJAC.

`PinocchioControlModel` wraps a `LoadedRobot` (constant Pinocchio model, task frame, task axes)
into the controller's view: the Slotine-Li dynamic regressor in base parameters
(`adaptive_tracking.model.dynamics.DynamicRegressor`) and the kinematic regressor with the estimated
Jacobian and its rate (`adaptive_tracking.model.kinematics.KinematicRegressor`). It also reads the
parameters of *other* models with the same joint tree (the true plant with a payload merged,
perturbed lengths, a tool offset) in the same parameterization, which is what the simulator and
the scenario builders need to evaluate Lyapunov functions and parameter errors; controllers use
only the ControlModel members.
"""

from __future__ import annotations

import numpy as np

from adaptive_tracking.model.dynamics import DynamicRegressor, JointTerms
from adaptive_tracking.model.kinematics import KinematicRegressor
from adaptive_tracking.model.robots import LoadedRobot


class PinocchioControlModel:
    """ControlModel of a loaded robot, built once (sampling + two pivoted QRs, ~0.1 s).

    Base parameters keep their original order (the independent columns, sorted ascending).
    q is the model's Pinocchio configuration (nq entries: a continuous joint is (cos, sin));
    q', v, a and torques have n entries. `coordinates` (JointCoordinates) converts to and from
    readable joint angles.
    Units: q in rad or m, theta_k in m, theta_d in kg, kg m, kg m^2, torques in N m or N.
    """

    def __init__(
        self,
        loaded: LoadedRobot,
        kinematics: str = "structured",
        unknown_tool_offset: bool = False,
        samples: int = 300,
        seed: int = 0,
        joint_terms: JointTerms | None = None,
    ) -> None:
        self.loaded = loaded
        model = loaded.model
        # joint_terms: per-joint armature / viscous / Coulomb columns of Y_d (dynamics.JointTerms;
        # None: none, the rigid-body regressor only, as the paper's model)
        self.dynamic = DynamicRegressor(model, samples=samples, seed=seed, joint_terms=joint_terms)
        self.joint_terms = self.dynamic.joint_terms
        self.kinematic = KinematicRegressor(
            model,
            loaded.frame_id,
            loaded.task_rows,
            mode=kinematics,
            unknown_tool_offset=unknown_tool_offset,
            samples=samples,
            seed=seed,
        )
        self.coordinates = self.dynamic.coordinates
        self.n = int(model.nv)
        self.nq = int(model.nq)
        self.m = int(loaded.task_rows.size)
        # A pose task: the last three Jacobian rows are the frame's world angular velocity
        # (exact: no length enters them; see controllers.task).
        self.orientation = bool(np.any(np.asarray(loaded.task_rows) >= 3))
        # the world rotation axes the task tracks ('xyz' on a pose task; a subset such as 'z'
        # keeps fewer task rows than velocity rows: m_task <= m, see controllers.task)
        self.rotation_axes = getattr(loaded, "rotation_axes", "xyz" if self.orientation else "")
        self.m_task = int(np.count_nonzero(np.asarray(loaded.task_rows) < 3)) + len(
            self.rotation_axes)
        self.n_kinematic = self.kinematic.n_base
        self.n_dynamic = self.dynamic.n_base
        self.dynamic_parameter_names: list[str] = list(self.dynamic.parameter_names)
        self.kinematic_parameter_names: list[str] = list(self.kinematic.parameter_names)
        # The per-step calls go straight to the regressors' methods (the methods below document
        # them): one Python call less each, three per controller evaluation.
        self.kinematic_regressor = self.kinematic.regressor
        self.jacobian_and_rate = self.kinematic.jacobian_and_rate
        self.dynamic_regressor = self.dynamic.regressor

    # ------------------------------------------------------------------ ControlModel

    def difference(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """Tangent vector (n,) from configuration q0 to q1: pin.difference (q1 - q0 when flat)."""
        return self.coordinates.difference(q0, q1)

    def kinematic_regressor(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Y_k(q, q'), shape (m, n_kinematic): x' = Y_k theta_k + J_0(q) q' (m/s)."""
        return self.kinematic.regressor(q, dq)

    def known_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J_0(q), shape (m, n): zero unless prismatic joints are on the task frame's support."""
        return self.kinematic.known_jacobian(q)

    def jacobian(self, q: np.ndarray, theta_k: np.ndarray) -> np.ndarray:
        """J(q, theta_k), shape (m, n)."""
        return self.kinematic.jacobian(q, theta_k)

    def jacobian_rate(
        self, q: np.ndarray, dq: np.ndarray, theta_k: np.ndarray, dtheta_k: np.ndarray
    ) -> np.ndarray:
        """d/dt J(q, theta_k) along q' and theta_k' (no joint acceleration), shape (m, n)."""
        return self.kinematic.jacobian_rate(q, dq, theta_k, dtheta_k)

    def jacobian_and_rate(
        self, q: np.ndarray, dq: np.ndarray, theta_k: np.ndarray, dtheta_k: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(J, J') in one pass (cheaper than `jacobian` then `jacobian_rate`)."""
        return self.kinematic.jacobian_and_rate(q, dq, theta_k, dtheta_k)

    def dynamic_regressor(
        self, q: np.ndarray, dq: np.ndarray, v: np.ndarray, a: np.ndarray
    ) -> np.ndarray:
        """Y_d(q, q', v, a), shape (n, n_dynamic): M(q) a + C(q, q') v + g(q) = Y_d theta_d."""
        return self.dynamic.regressor(q, dq, v, a)

    # ------------------------------------------------------------------ parameters

    def true_dynamic_parameters(self, model, friction=None) -> np.ndarray:
        """Base theta_d of any pin.Model with the same joint tree (e.g. the true plant with a
        payload merged into its inertias). friction: the truth's JointFriction or a plant's
        `.friction` (ResolvedFriction) for the armature / viscous / Coulomb entries; None: the
        model's own armature, damping and friction fields. Raises ParameterError on a
        different tree."""
        return self.dynamic.base_parameters(model, friction)

    def true_kinematic_parameters(self, model, frame_id: int) -> np.ndarray:
        """Base theta_k of `model`'s placements and the offset of its frame `frame_id` (which must
        hang on the same joint as the task frame). Raises ParameterError naming any non-zero
        translation component outside the unknown set, or on a different joint tree."""
        return self.kinematic.base_parameters(model, frame_id)

    def nominal_dynamic_parameters(self) -> np.ndarray:
        """Base theta_d of the nominal URDF (friction entries: the URDF's damping, friction)."""
        return self.dynamic.base_parameters()

    def nominal_kinematic_parameters(self) -> np.ndarray:
        """Base theta_k of the nominal URDF (m)."""
        return self.kinematic.base_parameters()
