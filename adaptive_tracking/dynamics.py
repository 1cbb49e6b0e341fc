"""Slotine-Li dynamic regressor of any Pinocchio model, reduced to its base (identifiable) parameters.

    Y_d(q, q', v, a) theta = M(q) a + C(q, q') v + g(q)        C: the Christoffel factorization

Pinocchio's `computeJointTorqueRegressor(q, v, a)` gives the regressor of `rnea(q, v, a) =
M a + C(q, v) v + g`, i.e. the Coriolis term with the *same* velocity on both sides, which is not
the Slotine-Li term `C(q, q') v`. Because `u -> C(q, u) u` is a quadratic form whose symmetric
bilinear form is `(u, w) -> C(q, u) w` for the Christoffel C, the polarization identity gives the
right regressor from three plain calls (READING.md):

    Y_d = Y(q, 0, a) + (Y(q, q' + v, 0) - Y(q, q' - v, 0)) / 4

and the per-step path folds the first call into the others (same identity, two calls), the second
on a model copy without gravity (Y_0), so that g appears once and no output needs scaling:

    Y_d = Y(q, (q' + v) / 2, a) - Y_0(q, (q' - v) / 2, 0)

Full parameters: per joint k = 1..njoints-1, `model.inertias[k].toDynamicParameters()` =
[m, mc_x, mc_y, mc_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz] (kg, kg m, kg m^2; inertia about the
joint frame origin), in the regressor's column order. The regressor omits rotor armature
(`rnea = Y theta + armature * a`): for every DoF whose armature is non-zero in the model the full
vector gets one extra parameter `<joint>.armature` (kg m^2 or kg) with regressor column `a_i e_i`,
so the identity stays exact; URDFs carry no armature, so for them the full vector is just the
inertias.

Any joints JointCoordinates supports (revolute, continuous with q as (cos, sin), prismatic):
q has nq entries, every velocity, acceleration and torque n = nv.

Base parameters: the regressor stacked over seeded random states within the joint limits (valid
configurations from `JointCoordinates.random_configurations`), QR with column pivoting, rank by the relative tolerance max(shape) * eps * |R_00|. The independent
columns, sorted ascending (original order kept), form the base regressor Y_b; the dependent ones
are exact linear combinations of them, Y_dep = Y_b K, so Y theta = Y_b E theta with the regrouping
matrix E = [I | K] (scattered to the original column order): theta_base = E theta_full.
"""

from __future__ import annotations

import contextlib

import numpy as np

from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.joint_coordinates import JointCoordinates

INERTIA_PARAMETER_SUFFIXES = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")


def single_blas_thread():
    """Context in which BLAS/LAPACK use one thread (threadpoolctl, when installed; else nothing).

    The set-up's dense algebra is small (a 2100 x 70 pivoted QR): on shared cores, OpenBLAS's
    threads cost far more in contention than they gain (FACTS.md: 4.4 ms on one thread against
    110-470 ms with the default pool under load)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def pivoted_qr_base_columns(
    stacked: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Independent columns of a stacked regressor and the regrouping matrix.

    Returns (base, dependent, E): `base` the independent column indices sorted ascending,
    `dependent` the others (ascending), E of shape (len(base), ncols) with
    `stacked @ theta == stacked[:, base] @ (E @ theta)` for every theta. Deterministic for a given
    matrix. Rank by the relative tolerance max(shape) * eps * |R_00|.
    """
    import scipy.linalg

    rows, cols = stacked.shape
    if cols == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros((0, 0))
    _, r_factor, permutation = scipy.linalg.qr(stacked, mode="economic", pivoting=True)
    diagonal = np.abs(np.diag(r_factor))
    if diagonal.size == 0 or diagonal[0] == 0.0:
        return np.zeros(0, dtype=int), np.arange(cols), np.zeros((0, cols))
    tolerance = max(rows, cols) * np.finfo(float).eps * diagonal[0]
    rank = int(np.sum(diagonal > tolerance))
    independent = permutation[:rank]
    dependent_pivoted = permutation[rank:]
    # stacked[:, P[:r]] = Q R11, stacked[:, P[r:]] = Q R12  =>  Y_dep = Y_indep R11^-1 R12
    combination = scipy.linalg.solve_triangular(
        r_factor[:rank, :rank], r_factor[:rank, rank:], lower=False
    )
    # No rounding of small entries: URDF rotations such as rpy = 1.5708 make genuine 1e-11
    # coefficients, and zeroing them breaks Y theta == Y_b E theta at the 1e-12 level.
    order = np.argsort(independent)
    base = independent[order]
    regrouping = np.zeros((rank, cols))
    regrouping[np.arange(rank), base] = 1.0
    regrouping[:, dependent_pivoted] = combination[order, :]
    return base, np.sort(dependent_pivoted), regrouping


def _body_names(model) -> list[str]:
    """Name of the link carried by each joint k >= 1 (its first BODY frame), else the joint name."""
    import pinocchio as pin

    names = []
    for joint_id in range(1, model.njoints):
        body = next(
            (
                frame.name
                for frame in model.frames
                if frame.type == pin.FrameType.BODY and frame.parentJoint == joint_id
            ),
            None,
        )
        names.append(body if body is not None else model.names[joint_id])
    return names


def joint_tree_signature(model) -> tuple:
    """What must agree for two models to share one regressor structure: joint names, types,
    parents, velocity indices (placements and inertias may differ)."""
    return tuple(
        (model.names[k], model.joints[k].shortname(), int(model.parents[k]),
         int(model.joints[k].idx_q), int(model.joints[k].nq),
         int(model.joints[k].idx_v), int(model.joints[k].nv))
        for k in range(1, model.njoints)
    )


class DynamicRegressor:
    """Slotine-Li regressor Y_d of a constant Pinocchio model, in base parameters.

    Built once (sampling + pivoted QR, a few tens of ms); `regressor(q, dq, v, a)` is the per-step
    call: two `computeJointTorqueRegressor` calls on preallocated Data (the model's and a
    gravity-free copy's), so one instance must not be used from several threads at once.
    Units: q in rad or m, velocities per s, accelerations per s^2, torques in N m or N.
    """

    def __init__(self, model, samples: int = 300, seed: int = 0) -> None:
        import pinocchio as pin

        if samples < 1:
            raise ParameterError(f"samples must be positive, got {samples}")
        self.model = model
        self.data = model.createData()
        self.coordinates = JointCoordinates(model)  # refuses unsupported joints, naming them
        self.n = int(model.nv)
        self._signature = joint_tree_signature(model)
        self._pin = pin
        self._zero = np.zeros(self.n)

        inertia_columns = 10 * (model.njoints - 1)
        armature = np.asarray(model.armature, dtype=float)
        self.armature_dofs = np.flatnonzero(armature != 0.0)
        self.n_full = inertia_columns + self.armature_dofs.size

        bodies = _body_names(model)
        names = [f"{body}.{suffix}" for body in bodies for suffix in INERTIA_PARAMETER_SUFFIXES]
        dof_joint = self._dof_joint_names(model)
        names += [f"{dof_joint[i]}.armature" for i in self.armature_dofs]
        self.full_parameter_names: list[str] = names

        rng = np.random.default_rng(seed)
        configurations = self.coordinates.random_configurations(samples, seed=seed)
        rows = []
        for q in configurations:
            dq = rng.standard_normal(self.n)
            ddq = rng.standard_normal(self.n)
            rows.append(self._full_rnea_regressor(q, dq, ddq))
        stacked = np.vstack(rows)
        with single_blas_thread():
            self.base_indices, self.dependent_indices, self.E = pivoted_qr_base_columns(stacked)
        self.n_base = int(self.base_indices.size)
        self.parameter_names: list[str] = [names[i] for i in self.base_indices]
        # Base columns split by origin: inertia columns come from the torque regressor, armature
        # columns are a_i e_i.
        self._base_inertia = self.base_indices[self.base_indices < inertia_columns]
        base_armature = self.base_indices[self.base_indices >= inertia_columns] - inertia_columns
        self._base_armature_dofs = self.armature_dofs[base_armature]
        self._base_armature_columns = np.flatnonzero(self.base_indices >= inertia_columns)
        # Per-step constants: the model copy without gravity (and its Data) for the polarization's
        # second call, its factor 1/2 as an array (an array-array product costs less than an
        # array-Python float one), and the flat indices of the base inertia columns in the
        # (n, 10 (njoints - 1)) torque regressor, C order, so one take() selects them whatever
        # shape eigenpy returns (1-D when n == 1).
        self._model_without_gravity = model.copy()
        self._model_without_gravity.gravity = pin.Motion.Zero()
        self._data_without_gravity = self._model_without_gravity.createData()
        self._half = np.full(self.n, 0.5)
        self._take_base = (
            np.arange(self.n)[:, None] * inertia_columns + self._base_inertia[None, :]
        )

    @staticmethod
    def _dof_joint_names(model) -> list[str]:
        names = [""] * model.nv
        for k in range(1, model.njoints):
            joint = model.joints[k]
            for i in range(joint.idx_v, joint.idx_v + joint.nv):
                names[i] = model.names[k]
        return names

    # ------------------------------------------------------------------ full regressors

    def _full_rnea_regressor(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Regressor of rnea(q, v, a) (not Slotine-Li) over the full parameters, (n, n_full)."""
        torque = self._pin.computeJointTorqueRegressor(self.model, self.data, q, v, a)
        torque = torque.reshape(self.n, -1)  # 1-D when n == 1 (eigenpy)
        if self.armature_dofs.size == 0:
            return torque
        armature = np.zeros((self.n, self.armature_dofs.size))
        armature[self.armature_dofs, np.arange(self.armature_dofs.size)] = a[self.armature_dofs]
        return np.hstack([torque, armature])

    def full_regressor(
        self, q: np.ndarray, dq: np.ndarray, v: np.ndarray, a: np.ndarray
    ) -> np.ndarray:
        """Slotine-Li Y_d(q, q', v, a) over the full parameters, shape (n, n_full)."""
        zero = self._zero
        result = self._full_rnea_regressor(q, zero, a)
        result = result + 0.25 * (
            self._full_rnea_regressor(q, dq + v, zero) - self._full_rnea_regressor(q, dq - v, zero)
        )
        return result

    # ------------------------------------------------------------------ per-step path

    def regressor(self, q: np.ndarray, dq: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Slotine-Li Y_d(q, q', v, a) over the base parameters, shape (n, n_base):
        Y_d theta_base = M(q) a + C(q, q') v + g(q)."""
        pin = self._pin
        # Two calls instead of three: with Q(u) = C(q, u) u, Y(q, u, b) = M b + Q(u) + g and
        # Y_0 the same without gravity, for p = (q' + v)/2 and q' - p = (q' - v)/2,
        #   Y(q, p, a) - Y_0(q, q' - p, 0) = M a + (Q(q'+v) - Q(q'-v))/4 + g = M a + C(q, q') v + g,
        # the same polarization as full_regressor's three-call form (tests compare them).
        # The first call returns a fresh array, updated in place.
        p = (dq + v) * self._half
        total = pin.computeJointTorqueRegressor(self.model, self.data, q, p, a)
        total -= pin.computeJointTorqueRegressor(
            self._model_without_gravity, self._data_without_gravity, q, dq - p, self._zero)
        inertia_part = total.take(self._take_base)
        if self._base_armature_columns.size == 0:
            return inertia_part
        result = np.empty((self.n, self.n_base))
        inertia_count = self._base_inertia.size
        result[:, :inertia_count] = inertia_part
        result[:, inertia_count:] = 0.0
        result[self._base_armature_dofs, self._base_armature_columns] = a[self._base_armature_dofs]
        return result

    # ------------------------------------------------------------------ parameters

    def check_structure(self, model) -> None:
        """Raise ParameterError unless `model` has the same joint tree as the regressor's."""
        if joint_tree_signature(model) != self._signature:
            raise ParameterError(
                "the model's joint tree (names, types, parents, DoFs) differs from the regressor's model"
            )

    def full_parameters(self, model=None) -> np.ndarray:
        """Full parameter vector of `model` (default: the regressor's own), shape (n_full,):
        the stacked inertias[k].toDynamicParameters(), then the armature entries."""
        model = self.model if model is None else model
        self.check_structure(model)
        inertias = [model.inertias[k].toDynamicParameters() for k in range(1, model.njoints)]
        armature = np.asarray(model.armature, dtype=float)
        extra = np.flatnonzero(armature != 0.0)
        unexpected = np.setdiff1d(extra, self.armature_dofs)
        if unexpected.size:
            names = self._dof_joint_names(model)
            raise ParameterError(
                "the model has rotor armature on "
                + ", ".join(names[i] for i in unexpected)
                + " but the regressor's model has none there: build the regressor from a model "
                "with (any) non-zero armature on those DoFs"
            )
        return np.concatenate(
            [np.concatenate(inertias) if inertias else np.zeros(0), armature[self.armature_dofs]]
        )

    def base_parameters(self, model=None) -> np.ndarray:
        """Base parameters theta_base = E theta_full of `model` (default: the regressor's own)."""
        return self.E @ self.full_parameters(model)
