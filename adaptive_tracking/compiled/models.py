"""The robot model and the plant in CasADi, from the very objects the Python path uses: a
`PinocchioControlModel` (what the controller knows: its estimate model with virtual prismatic
joints for theta_k, its base-parameter selection and joint terms) and a `PinocchioPlant` (the
truth's constant pin.Model, task frame, friction, effort limits).

`SymbolicControlModel` answers the ControlModel calls the controllers make (kinematic_regressor,
jacobian, jacobian_and_rate, dynamic_regressor, and composite adaptation's momentum_regressors,
by the numeric model's own formula) on numpy object arrays of SX scalars, so the controllers'
own laws run on it unchanged. `SymbolicPlant` gives the measurement, the saturation,
the forward dynamics and M(q) with the truth's inertial parameters, armature, viscous and
Coulomb friction (tanh, or soft with stiction: `compiled.friction`) and effort limits as INPUTS
(one compiled function serves every payload and friction level; which Coulomb model is
structure).

Continuous joints: q is the robot's configuration ((cos, sin) for each), the Jacobians are
with respect to q' through `JointChain.configuration_rate`, and the plant moves q with its own
`integrate` (Pinocchio's, rebuilt in `JointChain`).

Pose tasks: the control model's angular rows are the estimate frame's world angular velocity
(`symbolic.angular_velocity`), the plant measures the true frame's rotation and angular
velocity as well (`SymbolicPlant.measure_pose`).

Refused here (CompiledBackendUnsupported naming it): the MuJoCo plant, control models other
than the URDF-generic one (the paper's analytic model).

Units: those of the Python path (rad, m, kg, N m, s).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from adaptive_tracking.compiled.friction import soft_coulomb_solver
from adaptive_tracking.compiled.symbolic import (
    JointChain,
    angular_velocity,
    as_objects,
    as_sx,
    cholesky_solve,
    dynamic_parameters,
)
from adaptive_tracking.exceptions import CompiledBackendUnsupported
from adaptive_tracking.model.dynamics import momentum_regressors_of


def _jacobian_rate(matrix: ca.SX, variables: ca.SX, rates: ca.SX) -> ca.SX:
    """d/dt matrix along variables' = rates, same shape (one forward-mode sweep: jtimes)."""
    rows, cols = matrix.shape
    return ca.reshape(ca.jtimes(ca.vec(matrix), variables, rates), rows, cols)


def check_model_supported(control_model) -> None:
    """CompiledBackendUnsupported unless the control model is the URDF-generic one."""
    if getattr(control_model, "kinematic", None) is None or getattr(
            control_model, "dynamic", None) is None:
        raise CompiledBackendUnsupported(
            f"the control model {type(control_model).__name__} (only the URDF model)")


class SymbolicControlModel:
    """The ControlModel members a controller calls, on object arrays of SX (module docstring)."""

    def __init__(self, control_model) -> None:
        check_model_supported(control_model)
        kinematic, dynamic = control_model.kinematic, control_model.dynamic
        self.orientation = bool(getattr(control_model, "orientation", False))
        self.rotation_axes = getattr(control_model, "rotation_axes", "")
        self.n = int(control_model.n)
        self.m_task = int(getattr(control_model, "m_task", control_model.m))
        self.nq = int(getattr(control_model, "nq", self.n))
        self.m = int(control_model.m)
        self.n_kinematic = int(control_model.n_kinematic)
        self.n_dynamic = int(control_model.n_dynamic)
        n, nk = self.n, self.n_kinematic
        q, dq = ca.SX.sym("q", self.nq), ca.SX.sym("dq", n)
        theta, dtheta = ca.SX.sym("theta_k", nk), ca.SX.sym("dtheta_k", nk)
        # q is a configuration of the robot's own model (continuous joints as (cos, sin)):
        # its rate along q' and the tangent map give the Jacobians with respect to q'
        robot = JointChain(dynamic.structure.model)
        self._robot = robot
        q_rate = robot.configuration_rate(q, dq)

        # Kinematics: the frame position of the estimate model at [q, theta] (kinematics.py).
        structure = kinematic.structure
        estimate = structure.estimate_model
        chain = JointChain(estimate)
        entries = [None] * estimate.nq
        for i, index in enumerate(structure.real_q):
            entries[int(index)] = q[i]
        for i, index in enumerate(structure.virtual_q):
            entries[int(index)] = theta[i]
        configuration = ca.vertcat(*entries)
        rows = [int(r) for r in structure.task_rows]
        R_frame, p_frame = chain.frame_placement(configuration, structure.estimate_frame)
        # pose tasks: the angular rows (3, 4, 5) are the frame's world angular velocity, which
        # no length moves (the virtual joints are prismatic)
        omega = angular_velocity(R_frame, q, q_rate) if any(r >= 3 for r in rows) else None
        J_rows, Y_k_rows = [], []
        for r in rows:
            if r < 3:
                position = p_frame[r]
                row = ca.jacobian(position, q)
                if not robot.flat:  # d position / d q times dq / d q' (constant in q')
                    row = row @ ca.jacobian(q_rate, dq)
                J_rows.append(row)
                # Y_k: the rate of d position / d theta along q' (virtual prismatic columns
                # depend on q only), as the virtual columns of Pinocchio's Jacobian time
                # variation
                Y_k_rows.append(_jacobian_rate(ca.jacobian(position, theta), q, q_rate))
            else:
                J_rows.append(ca.jacobian(omega[r - 3], dq))
                Y_k_rows.append(ca.SX.zeros(1, nk))
        J, Y_k = ca.vertcat(*J_rows), ca.vertcat(*Y_k_rows)
        J_rate = _jacobian_rate(J, ca.vertcat(q, theta), ca.vertcat(q_rate, dtheta))
        self._Y_k = ca.Function("Y_k", [q, dq], [Y_k])
        self._J = ca.Function("J", [q, theta], [J])
        self._J_and_rate = ca.Function("J_and_rate", [q, dq, theta, dtheta], [J, J_rate])

        # Dynamics: Y(q, p, a) - Y_0(q, q' - p, 0), p = (q' + v) / 2 (dynamics.py), base columns.
        v, a = ca.SX.sym("v", n), ca.SX.sym("a", n)
        columns = dynamic.structure
        model = columns.model
        half = (dq + v) * 0.5
        gravity = np.array(model.gravity.linear)
        zeros = ca.SX.zeros(n)
        inertia_count = int(columns.base_inertia.size)
        extra_count = self.n_dynamic - inertia_count

        def base_columns(regressor, v, a):
            """The base-parameter regressor of a joint-torque regressor over the inertias, with
            the joint-term columns of reference arguments v, a."""
            inertia_columns = regressor[:, [int(c) for c in columns.base_inertia]]
            if not extra_count:
                return inertia_columns
            extra = ca.SX.zeros(n, extra_count)
            for kind, (dofs, positions) in columns.joint_terms.items():
                for dof, column in zip(dofs.tolist(), positions.tolist()):
                    value = {"armature": a[dof], "viscous": v[dof]}.get(kind)
                    if value is None:
                        value = ca.tanh(v[dof] * columns.coulomb_inverse_width)
                    extra[dof, column - inertia_count] = value
            return ca.horzcat(inertia_columns, extra)

        Y_d = base_columns(robot.regressor_difference(q, (half, a, gravity), (dq - half, zeros,
                                                                               None)), v, a)
        self._Y_d = ca.Function("Y_d", [q, dq, v, a], [Y_d])
        # composite adaptation's momentum regressors, the numeric model's formula with the same
        # pieces: Y_d(c, 0, 0, q') - Y_d(c, 0, 0, 0) as one gravity-free regressor, Y_d(q, q',
        # q', 0) as one with gravity; a never-inlined function of (q, q') (its C apart from the
        # stage's)
        configuration = ca.SX.sym("c", self.nq)
        momentum_at = ca.Function("momentum_at", [configuration, dq], [base_columns(
            robot.regressor_difference(configuration, (zeros, dq, None), None), zeros, dq)])
        moving = base_columns(robot.regressor_difference(q, (dq, zeros, gravity), None), dq,
                              zeros)
        momentum = momentum_regressors_of(lambda c: momentum_at(c, dq), lambda: moving,
                                          robot.integrate, q, dq)
        self._momentum = ca.Function("at_momentum", [q, dq], list(momentum),
                                     {"never_inline": True})

    # ------------------------------------------------------------------ ControlModel

    def kinematic_regressor(self, q, dq):
        return as_objects(self._Y_k(as_sx(q), as_sx(dq)))

    def jacobian(self, q, theta_k):
        return as_objects(self._J(as_sx(q), as_sx(theta_k)))

    def jacobian_and_rate(self, q, dq, theta_k, dtheta_k):
        J, J_rate = self._J_and_rate(as_sx(q), as_sx(dq), as_sx(theta_k), as_sx(dtheta_k))
        return as_objects(J), as_objects(J_rate)

    def dynamic_regressor(self, q, dq, v, a):
        return as_objects(self._Y_d(as_sx(q), as_sx(dq), as_sx(v), as_sx(a)))

    def momentum_regressors(self, q, dq):
        """(Y_p, Y_r) of composite adaptation (controllers.composite): the numeric model's own
        formula (`dynamics.momentum_regressors_of`, its central difference of M' q' included)
        on this model's Y_d and the robot's integrate."""
        Y_p, Y_r = self._momentum(as_sx(q), as_sx(dq))
        return as_objects(Y_p), as_objects(Y_r)

    def difference(self, q0, q1):
        """The tangent vector from configuration q0 to q1 (the model's `difference`: the
        null-space posture's pull on continuous joints goes the short way round)."""
        return as_objects(self._robot.difference(as_sx(q0), as_sx(q1)))


def check_plant_supported(plant) -> None:
    """CompiledBackendUnsupported unless the plant is a PinocchioPlant the backend covers."""
    if getattr(plant, "engine", None) != "pinocchio" or not hasattr(plant, "model"):
        raise CompiledBackendUnsupported(
            f"the {getattr(plant, 'engine', type(plant).__name__)} plant (only Pinocchio's)")


class SymbolicPlant:
    """The truth in SX: measure, saturate, acceleration, mass_matrix (module docstring).

    Its parameters are one input vector (`parameter_vector(plant)`):
    [dynamic parameters (10 per joint), armature (n), viscous (n), Coulomb (n), effort limit (n,
    inf for none), the task frame's offset in its joint's frame (3: the tool), the soft Coulomb
    model's R per joint (n)]. `soft` (the truth's Coulomb model is "soft") is structure."""

    def __init__(self, plant) -> None:
        check_plant_supported(plant)
        friction = plant.friction
        model = plant.model
        self.n = n = int(plant.n)
        self.nq = int(plant.nq)  # a continuous joint's configuration is (cos, sin)
        self.m = int(plant.m)
        self.nb = int(model.njoints - 1)
        self.size = 10 * self.nb + 5 * n + 3
        self.chain = JointChain(model)
        self.gravity = np.array(model.gravity.linear, dtype=float)
        self.frame_id = int(plant.frame_id)
        self.rows = [int(r) for r in plant.position_rows]  # all task rows on a position task
        self.inverse_width = float(1.0 / friction.coulomb_width)
        self.soft = bool(plant.soft_coulomb)
        self._build()
        self.orientation = bool(plant.orientation)
        if self.orientation:
            self._build_pose()

    @staticmethod
    def parameter_vector(plant) -> np.ndarray:
        """The numeric plant input of `plant` (layout in the class docstring)."""
        n = plant.n
        friction = plant.friction
        limit = np.full(n, np.inf) if plant.effort_limit is None else plant.effort_limit
        viscous = friction.viscous if friction.has_viscous else np.zeros(n)
        coulomb = friction.coulomb if friction.has_coulomb else np.zeros(n)
        offset = np.array(plant.model.frames[plant.frame_id].placement.translation).ravel()
        return np.concatenate((dynamic_parameters(plant.model),
                               np.asarray(plant.model.armature, dtype=float), viscous, coulomb,
                               limit, offset, plant.soft_regularization)).astype(float)

    def split(self, parameters):
        k = 10 * self.nb
        n = self.n
        return (parameters[:k], parameters[k:k + n], parameters[k + n:k + 2 * n],
                parameters[k + 2 * n:k + 3 * n], parameters[k + 3 * n:k + 4 * n],
                parameters[k + 4 * n:k + 4 * n + 3], parameters[k + 4 * n + 3:k + 5 * n + 3])

    def _build(self) -> None:
        """Functions of fresh symbols (CasADi differentiates only with respect to symbols), called
        on expressions by the methods below."""
        n = self.n
        q, dq, tau = ca.SX.sym("q", self.nq), ca.SX.sym("dq", n), ca.SX.sym("tau", n)
        parameters = ca.SX.sym("plant", self.size)
        offset = self.split(parameters)[5]
        position = self.chain.frame_position(q, self.frame_id, offset)
        velocity = ca.jtimes(position, q, self.chain.configuration_rate(q, dq))
        self._measure = ca.Function("measure", [q, dq, parameters],
                                    [position[self.rows], velocity[self.rows]])
        inertias, armature, viscous, coulomb = self.split(parameters)[:4]
        if self.soft:
            # one function called at every acceleration (never inlined): the generated C holds
            # the ~17k-operation solve once, not once per RK4 stage and plant sub-step
            self._soft_solve = soft_coulomb_solver(n)
        a = ca.SX.sym("a", n)
        M = ca.jacobian(self.chain.rnea(q, ca.SX.zeros(n), a, inertias, None), a)
        M = ca.substitute(M, a, ca.SX.zeros(n)) + ca.diag(armature)  # M is constant in a
        self._mass = ca.Function("mass", [q, parameters], [M])
        torque = tau - viscous * dq
        if not self.soft:
            torque = torque - coulomb * ca.tanh(dq * self.inverse_width)
        bias = self.chain.rnea(q, dq, ca.SX.zeros(n), inertias, self.gravity)
        if self.soft:
            acceleration = self._soft_solve(M, torque - bias, dq, self.split(parameters)[6],
                                            coulomb)
        else:
            acceleration = cholesky_solve(M, torque - bias)
        self._acceleration = ca.Function("acceleration", [q, dq, tau, parameters],
                                         [acceleration])

    def _build_pose(self) -> None:
        """A pose task's extra measurement: the true frame's world angular velocity and
        rotation (row by row), which the tool offset (a translation) does not change."""
        q, dq = ca.SX.sym("q", self.nq), ca.SX.sym("dq", self.n)
        rotation = self.chain.frame_placement(q, self.frame_id)[0]
        self._measure_pose = ca.Function(
            "measure_pose", [q, dq], [self.chain.frame_angular_velocity(q, dq, self.frame_id),
                                      ca.vec(rotation.T)])

    def measure_pose(self, q, dq):
        """(omega (3,), R row by row (9,)) of the true task frame, SX columns."""
        return self._measure_pose(q, dq)

    def integrate(self, q, v):
        """The configuration reached from q along the tangent v (the plant's `integrate`)."""
        return self.chain.integrate(q, v)

    def measure(self, q, dq, parameters):
        """(x, x') of the true task frame, SX columns."""
        return self._measure(q, dq, parameters)

    def saturate(self, tau, parameters):
        """np.clip(tau, -limit, limit), NaN passing through as it does in numpy."""
        limit = self.split(parameters)[4]
        return ca.if_else(tau > limit, limit, ca.if_else(tau < -limit, -limit, tau))

    def mass_matrix(self, q, parameters):
        """True M(q) + diag(armature)."""
        return self._mass(q, parameters)

    def acceleration(self, q, dq, tau, parameters):
        """q'' = (M + diag(A))^-1 (tau - D q' - F_c tanh(q'/w) - b(q, q')); with the soft
        Coulomb model, `compiled.friction`'s minimizer for M + diag(A) and
        tau - D q' - b(q, q')."""
        return self._acceleration(q, dq, tau, parameters)
