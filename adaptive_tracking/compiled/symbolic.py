"""Rigid-body algorithms in CasADi SX, rebuilt from constant `pin.Model`s (the `pin` 4.1 wheel has
no `pinocchio.casadi`): forward kinematics of a frame, the recursive Newton-Euler algorithm with
SYMBOLIC inertial parameters (so its Jacobian with respect to them is the joint-torque
regressor), the joint-space inertia matrix and forward dynamics by a Cholesky solve. Tests check
each against Pinocchio's own `framesForwardKinematics`, `computeJointTorqueRegressor`, `crba` and
`aba` to rounding.

Conventions are Pinocchio's: a spatial motion is (linear, angular), a force (force, torque); the
ten dynamic parameters of a body are [m, mc_x, mc_y, mc_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]
(inertia about the joint frame's origin), the order of `toDynamicParameters()`. Only the joint
types the arms use are rebuilt (revolute, continuous and prismatic about x, y, z or an unaligned
axis); any other raises CompiledBackendUnsupported naming the joint. A continuous joint (Pinocchio's
unbounded revolute) takes two configuration entries (cos, sin), used as they are in its rotation
as Pinocchio does; `JointChain.configuration_rate`, `integrate` and `difference` are the maps
between configurations and velocities (Pinocchio's integrate, with its first-order
renormalization, and the SO(2) logarithm).

Numpy object arrays of SX scalars (`as_objects`) carry the symbolic values through the
controllers' own laws, which are written with `*`, `+`, `.dot` and `@` only.

Units: rad, m, kg, kg m, kg m^2, N m, s.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from adaptive_tracking.exceptions import CompiledBackendUnsupported

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def as_objects(matrix) -> np.ndarray:
    """A numpy object array of the SX scalars of `matrix` (a vector -> 1-D, else 2-D)."""
    matrix = ca.SX(matrix)
    rows, cols = matrix.shape
    if cols == 1:
        out = np.empty(rows, dtype=object)
        for i in range(rows):
            out[i] = matrix[i]
        return out
    out = np.empty((rows, cols), dtype=object)
    for i in range(rows):
        for j in range(cols):
            out[i, j] = matrix[i, j]
    return out


def as_sx(values) -> ca.SX:
    """An SX column (1-D object array) or matrix (2-D) of numpy object / float entries."""
    array = np.asarray(values, dtype=object)
    if array.ndim == 0:
        return ca.SX(array.item())
    if array.ndim == 1:
        return ca.vertcat(*[ca.SX(v) for v in array.tolist()]) if array.size else ca.SX(0, 1)
    return ca.vertcat(*[ca.horzcat(*[ca.SX(v) for v in row]) for row in array.tolist()])


def joint_kind(model, joint_id: int) -> tuple[str, np.ndarray]:
    """('revolute' | 'continuous' | 'prismatic', unit axis) of a joint, or
    CompiledBackendUnsupported."""
    joint = model.joints[joint_id]
    short = joint.shortname()
    name = model.names[joint_id]
    if short == "JointModelRevoluteUnboundedUnaligned":
        return "continuous", np.array(joint.extract().axis, dtype=float).ravel()
    if short.startswith("JointModelRUB") and short[len("JointModelRUB"):] in _AXES:
        return "continuous", np.array(_AXES[short[len("JointModelRUB"):]])
    for prefix, kind in (("JointModelR", "revolute"), ("JointModelP", "prismatic")):
        if short.startswith(prefix):
            rest = short[len(prefix):]
            if rest in _AXES:
                return kind, np.array(_AXES[rest])
            if rest in ("evoluteUnaligned", "rismaticUnaligned"):
                return kind, np.array(joint.extract().axis, dtype=float).ravel()
    raise CompiledBackendUnsupported(f"joints of type {short} (joint {name!r})")


def angular_velocity(R, variables, rates) -> ca.SX:
    """World angular velocity (3,) of the rotation R(variables) moving at `rates`: vee of the
    skew part of R' R^T (exactly skew for a rotation)."""
    rate = ca.reshape(ca.jtimes(ca.vec(R), variables, rates), 3, 3)
    W = rate @ R.T
    return 0.5 * ca.vertcat(W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1])


def _skew(v):
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]),
                      ca.horzcat(-v[1], v[0], 0))


def _axis_rotation(axis: np.ndarray, angle=None, cos_sin=None) -> ca.SX:
    """Rotation by `angle` about the unit `axis` (Rodrigues; exact zeros for a coordinate axis),
    or by the (cos, sin) pair `cos_sin` of a continuous joint, used as it is."""
    c, s = (ca.cos(angle), ca.sin(angle)) if cos_sin is None else cos_sin
    x, y, z = (float(a) for a in axis)
    if (x, y, z) == (1.0, 0.0, 0.0):
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
    if (x, y, z) == (0.0, 1.0, 0.0):
        return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    if (x, y, z) == (0.0, 0.0, 1.0):
        return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
    K = _skew(ca.DM(axis))
    return ca.DM.eye(3) + s * K + (1 - c) * (K @ K)


class JointChain:
    """The constant structure of a pin.Model: per joint its parent, placement (R, p), kind and
    axis, and velocity index; `transforms(q)` gives each joint's placement in its parent.

    `kinds` says 'revolute' for continuous joints too (the dynamics see one rotation rate);
    `continuous` marks those whose configuration is (cos, sin)."""

    def __init__(self, model) -> None:
        self.model = model
        self.njoints = int(model.njoints)
        self.nq, self.nv = int(model.nq), int(model.nv)
        self.parents = [int(model.parents[j]) for j in range(self.njoints)]
        self.kinds, self.axes, self.idx_q, self.idx_v = [None], [None], [0], [0]
        self.continuous = [False]
        self.rotations, self.translations = [None], [None]
        for j in range(1, self.njoints):
            kind, axis = joint_kind(model, j)
            joint = model.joints[j]
            if joint.nq != (2 if kind == "continuous" else 1) or joint.nv != 1:
                raise CompiledBackendUnsupported(f"multi-DoF joints (joint {model.names[j]!r})")
            self.continuous.append(kind == "continuous")
            kind = "revolute" if kind == "continuous" else kind
            self.kinds.append(kind)
            self.axes.append(axis)
            self.idx_q.append(int(joint.idx_q))
            self.idx_v.append(int(joint.idx_v))
            placement = model.jointPlacements[j]
            self.rotations.append(ca.DM(np.array(placement.rotation)))
            self.translations.append(ca.DM(np.array(placement.translation).ravel()))

    def relative(self, j: int, q) -> tuple[ca.SX, ca.SX]:
        """(R, p): joint j's frame in its parent's at configuration q (SX column)."""
        angle = q[self.idx_q[j]]
        R0, p0 = self.rotations[j], self.translations[j]
        if self.continuous[j]:
            cos_sin = (angle, q[self.idx_q[j] + 1])
            return R0 @ _axis_rotation(self.axes[j], cos_sin=cos_sin), ca.SX(p0)
        if self.kinds[j] == "revolute":
            return R0 @ _axis_rotation(self.axes[j], angle), ca.SX(p0)
        return ca.SX(R0), p0 + R0 @ (ca.DM(self.axes[j]) * angle)

    @property
    def flat(self) -> bool:
        """No continuous joint: configurations and velocities are the same vector space."""
        return not any(self.continuous)

    def configuration_rate(self, q, dq) -> ca.SX:
        """q-dot (nq,) of the configuration moving at velocity dq (nv,): (-sin, cos) times the
        rate for a continuous joint, the rate itself for the others."""
        if self.flat:
            return dq
        rate = [None] * self.nq
        for j in range(1, self.njoints):
            i, v = self.idx_q[j], dq[self.idx_v[j]]
            if self.continuous[j]:
                rate[i], rate[i + 1] = -q[i + 1] * v, q[i] * v
            else:
                rate[i] = v
        return ca.vertcat(*rate)

    def integrate(self, q, v) -> ca.SX:
        """pin.integrate(model, q, v): q + v, a continuous joint's (cos, sin) turned by its
        angle and renormalized to first order as Pinocchio does (out * (3 - |out|^2) / 2)."""
        if self.flat:
            return q + v
        out = [None] * self.nq
        for j in range(1, self.njoints):
            i, angle = self.idx_q[j], v[self.idx_v[j]]
            if self.continuous[j]:
                c, s = q[i], q[i + 1]
                cos, sin = ca.cos(angle), ca.sin(angle)
                turned_c, turned_s = cos * c - sin * s, sin * c + cos * s
                scale = (3.0 - (turned_c * turned_c + turned_s * turned_s)) / 2.0
                out[i], out[i + 1] = turned_c * scale, turned_s * scale
            else:
                out[i] = q[i] + angle
        return ca.vertcat(*out)

    def difference(self, q0, q1) -> ca.SX:
        """The tangent vector (nv,) from q0 to q1 (pin.difference): q1 - q0, for a continuous
        joint the angle of R0^T R1 in (-pi, pi] by atan2 (Pinocchio's acos/asin branches give
        the same angle to 3e-11 on unit pairs)."""
        if self.flat:
            return q1 - q0
        out = [None] * self.nv
        for j in range(1, self.njoints):
            i = self.idx_q[j]
            if self.continuous[j]:
                c0, s0, c1, s1 = q0[i], q0[i + 1], q1[i], q1[i + 1]
                out[self.idx_v[j]] = ca.atan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)
            else:
                out[self.idx_v[j]] = q1[i] - q0[i]
        return ca.vertcat(*out)

    def world_placements(self, q) -> list[tuple[ca.SX, ca.SX]]:
        """(R, p) of every joint frame in the world (index 0: the universe)."""
        placements = [(ca.SX.eye(3), ca.SX.zeros(3))]
        for j in range(1, self.njoints):
            R_parent, p_parent = placements[self.parents[j]]
            R, p = self.relative(j, q)
            placements.append((R_parent @ R, p_parent + R_parent @ p))
        return placements

    def frame_position(self, q, frame_id: int, offset=None) -> ca.SX:
        """World position (3,) of frame `frame_id` at configuration q; `offset` (3,) replaces
        the frame's translation in its joint's frame (a symbol: the tool as an input)."""
        return self.frame_placement(q, frame_id, offset)[1]

    def frame_placement(self, q, frame_id: int, offset=None) -> tuple[ca.SX, ca.SX]:
        """(world rotation (3, 3), world position (3,)) of frame `frame_id` (`offset` as in
        `frame_position`)."""
        frame = self.model.frames[frame_id]
        R, p = self.world_placements(q)[int(frame.parentJoint)]
        if offset is None:
            offset = ca.DM(np.array(frame.placement.translation).ravel())
        return R @ ca.DM(np.array(frame.placement.rotation)), p + R @ offset

    def frame_angular_velocity(self, q, dq, frame_id: int) -> ca.SX:
        """World angular velocity (3,) of frame `frame_id` at velocity dq: vee(R' R^T) of its
        world rotation R along the configuration's rate (Pinocchio's LOCAL_WORLD_ALIGNED
        angular part)."""
        R = self.frame_placement(q, frame_id)[0]
        return angular_velocity(R, q, self.configuration_rate(q, dq))

    def rnea(self, q, v, a, parameters, gravity) -> ca.SX:
        """Joint torques (nv,) of the recursive Newton-Euler algorithm with the dynamic
        parameters `parameters` (10 per joint, SX or numbers) and the gravity vector (3,)
        (None: no gravity). Linear in `parameters`."""
        return self.rnea_difference(q, (v, a, gravity), None, parameters)

    def rnea_difference(self, q, first, second, parameters) -> ca.SX:
        """rnea(q, *first) - rnea(q, *second) (each (v, a, gravity)) with ONE backward pass:
        the body forces are subtracted before they are carried to the joints (the backward
        pass is linear), which the polarized Slotine-Li regressor needs at half the cost."""
        relative = [None] + [self.relative(j, q) for j in range(1, self.njoints)]
        forces = self._body_forces(relative, *first, parameters)
        if second is not None:
            other = self._body_forces(relative, *second, parameters)
            forces = [None] + [(fl - gl, fn - gn) for (fl, fn), (gl, gn) in
                               zip(forces[1:], other[1:])]
        return self._backward(relative, forces)

    def regressor_difference(self, q, first, second) -> ca.SX:
        """The joint-torque regressor of `rnea_difference` (nv x 10 (njoints - 1)), built
        directly: body j's force is K_j pi_j (K_j = d f_j / d pi_j, a 6 x 10 matrix of its own
        velocities and accelerations), and torque i sees it through the motion subspace of
        joint i carried down to body j, s_ij = X_(j<-i) S_i, so Y[i, block j] = s_ij^T K_j
        (force-motion duality). Cheaper than differentiating the RNEA: each block is formed
        once, from quantities the two forward passes already have."""
        relative = [None] + [self.relative(j, q) for j in range(1, self.njoints)]
        local = ca.SX.sym("pi_j", 10)
        motions = self._motions(relative, *first)
        others = None if second is None else self._motions(relative, *second)
        blocks = [None] * self.njoints
        for j in range(1, self.njoints):
            fl, fn = _body_force(local, *motions[j])
            if others is not None:
                gl, gn = _body_force(local, *others[j])
                fl, fn = fl - gl, fn - gn
            blocks[j] = ca.jacobian(ca.vertcat(fl, fn), local)  # 6 x 10, linear in pi_j
        children = [[] for _ in range(self.njoints)]
        for j in range(1, self.njoints):
            if self.parents[j] > 0:
                children[self.parents[j]].append(j)
        rows = [[ca.SX.zeros(1, 10) for _ in range(self.njoints - 1)] for _ in range(self.nv)]
        for i in range(1, self.njoints):
            axis = ca.DM(self.axes[i])
            zero = ca.DM.zeros(3)
            start = (zero, axis) if self.kinds[i] == "revolute" else (axis, zero)
            stack = [(i, start)]
            while stack:
                j, (sl, sw) = stack.pop()
                rows[self.idx_v[i]][j - 1] = ca.vertcat(sl, sw).T @ blocks[j]
                for child in children[j]:
                    R, p = relative[child]
                    stack.append((child, (R.T @ (sl + ca.cross(sw, p)), R.T @ sw)))
        return ca.vertcat(*[ca.horzcat(*row) for row in rows])

    def _motions(self, relative, v, a, gravity) -> list:
        """(velocity, acceleration) of every body in its own frame, the RNEA's forward pass."""
        n = self.njoints
        velocity = [(ca.SX.zeros(3), ca.SX.zeros(3))] + [None] * (n - 1)
        base = ca.SX.zeros(3) if gravity is None else -ca.DM(np.asarray(gravity, float))
        acceleration = [(ca.SX(base), ca.SX.zeros(3))] + [None] * (n - 1)
        for j in range(1, n):
            R, p = relative[j]
            vl, vw = velocity[self.parents[j]]
            al, aw = acceleration[self.parents[j]]
            # parent motion seen in this joint's frame: R^T (v + w x p), R^T w
            vl, vw = R.T @ (vl + ca.cross(vw, p)), R.T @ vw
            al, aw = R.T @ (al + ca.cross(aw, p)), R.T @ aw
            axis = ca.DM(self.axes[j])
            qd, qdd = v[self.idx_v[j]], a[self.idx_v[j]]
            if self.kinds[j] == "revolute":
                sl, sw = ca.DM.zeros(3), axis
            else:
                sl, sw = axis, ca.DM.zeros(3)
            vl, vw = vl + sl * qd, vw + sw * qd
            # a + S qdd + v x (S qd)
            jl, jw = sl * qd, sw * qd
            al = al + sl * qdd + ca.cross(vw, jl) + ca.cross(vl, jw)
            aw = aw + sw * qdd + ca.cross(vw, jw)
            velocity[j], acceleration[j] = (vl, vw), (al, aw)
        return [None] + list(zip(velocity[1:], acceleration[1:]))

    def _body_forces(self, relative, v, a, gravity, parameters) -> list:
        motions = self._motions(relative, v, a, gravity)
        return [None] + [_body_force(parameters[10 * (j - 1): 10 * j], *motions[j])
                         for j in range(1, self.njoints)]

    def _backward(self, relative, forces) -> ca.SX:
        n = self.njoints
        forces = list(forces)
        tau = [None] * self.nv
        for j in range(n - 1, 0, -1):
            fl, fn = forces[j]
            if self.kinds[j] == "revolute":
                tau[self.idx_v[j]] = ca.dot(ca.DM(self.axes[j]), fn)
            else:
                tau[self.idx_v[j]] = ca.dot(ca.DM(self.axes[j]), fl)
            parent = self.parents[j]
            if parent > 0:
                R, p = relative[j]
                pl, pn = forces[parent]
                rl = R @ fl
                forces[parent] = (pl + rl, pn + R @ fn + ca.cross(p, rl))
        return ca.vertcat(*tau)


def _body_force(pi, velocity, acceleration):
    """I a + v x* (I v) for the spatial inertia of dynamic parameters pi (10,)."""
    m = pi[0]
    mc = ca.vertcat(pi[1], pi[2], pi[3])
    inertia = ca.vertcat(ca.horzcat(pi[4], pi[5], pi[7]), ca.horzcat(pi[5], pi[6], pi[8]),
                         ca.horzcat(pi[7], pi[8], pi[9]))

    def apply(motion):
        linear, angular = motion
        return m * linear - ca.cross(mc, angular), ca.cross(mc, linear) + inertia @ angular

    hl, hw = apply(velocity)
    fl, fw = apply(acceleration)
    vl, vw = velocity
    return fl + ca.cross(vw, hl), fw + ca.cross(vw, hw) + ca.cross(vl, hl)


def dynamic_parameters(model) -> np.ndarray:
    """The stacked `toDynamicParameters()` of joints 1..njoints-1 of a pin.Model."""
    return np.concatenate([np.asarray(model.inertias[k].toDynamicParameters()).ravel()
                           for k in range(1, model.njoints)])


def cholesky_solve(M: ca.SX, b: ca.SX) -> ca.SX:
    """M^-1 b for a symmetric positive definite SX matrix, by an unrolled Cholesky factorization
    (n <= 7 here: a few hundred operations, no pivoting needed)."""
    n = M.shape[0]
    L = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            total = M[i, j]
            for k in range(j):
                total = total - L[i][k] * L[j][k]
            L[i][j] = ca.sqrt(total) if i == j else total / L[j][j]
    y = [None] * n
    for i in range(n):
        total = b[i]
        for k in range(i):
            total = total - L[i][k] * y[k]
        y[i] = total / L[i][i]
    x = [None] * n
    for i in range(n - 1, -1, -1):
        total = y[i]
        for k in range(i + 1, n):
            total = total - L[k][i] * x[k]
        x[i] = total / L[i][i]
    return ca.vertcat(*x)

