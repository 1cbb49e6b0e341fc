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

Joint friction and armature in the model (`JointTerms`, optional). Per DoF i, extra columns of
Y_d and entries of theta_d, adapted like every other dynamic parameter:

    <joint>.armature   column a_i e_i                 (kg m^2)     M(q) a  ->  (M(q) + diag(A)) a
    <joint>.viscous    column v_i e_i                 (N m s/rad)  viscous friction F_v at the
                                                                   REFERENCE velocity v
    <joint>.coulomb    column tanh(v_i / width) e_i   (N m)        smooth sign of the reference
                                                                   velocity, `width` in rad/s

so that Y_d theta = (M + A) a + C(q, q') v + g + F_v v + F_c tanh(v / width). Why this is right
for Slotine-Li (the Lyapunov argument, with z = q' - v the velocity error that ABTTC calls z2 and
AJAC s, and a true plant (M + A) q'' + C q' + g + F_v q' + f_c(q') = tau):
- armature: A is constant, so z^T (M + A) z / 2 has the rate z^T (M + A) z' + z^T M' z / 2, the
  skew-symmetry of M' - 2C is untouched and A a is linear in A: exact, like any inertia.
- viscous: the plant's F_v q' = F_v v + F_v z; the model cancels F_v v, the rest adds
  -z^T F_v z <= 0 to V': dissipative, so V' <= (its frictionless bound) - z^T F_v z holds exactly.
- Coulomb: the plant's f_c(q') (sgn, MuJoCo's frictionloss, a tanh of the true velocity) is
  compensated at the reference velocity: z^T (f_c(q') - F_c tanh(v/width)) =
  z^T (f_c(q') - f_c(v)) + z^T (f_c(v) - F_c tanh(v/width)). The first term is >= 0 for any
  monotone f_c (sign, set-valued sign, tanh), so it only dissipates. The second is an
  approximation error, zero when the plant's friction is F_c tanh(q'/width) with the same width,
  otherwise bounded by F_c |z| max|sgn(v) - tanh(v/width)|, nonzero only where |v| < a few
  widths (and for MuJoCo's soft frictionloss, stiction, by its deviation from sgn): a bounded
  disturbance, covered by Theorem 2's L2 gain, not by the exact V' <= 0. So Coulomb is NOT exact.
Base parameters: the viscous and Coulomb columns are independent of every rigid-body column (the
rigid-body part depends on v only through C(q, q') v, bilinear in (q', v)); an armature column is
independent too except on a joint whose link's rotational inertia about the joint axis enters
only that joint's torque (the first joint of a fixed-base arm about a fixed vertical axis), where
`joint1.armature` and `link1.I_zz` regroup into one base parameter. The pivoted QR finds that.

Any joints JointCoordinates supports (revolute, continuous with q as (cos, sin), prismatic):
q has nq entries, every velocity, acceleration and torque n = nv.

This module is long because the rigid-body regressor, its base-parameter reduction and the
per-joint terms share one parameter layout and one per-step path, which must stay together for
Y_d theta = Y_b E theta to hold exactly.

Base parameters: the regressor stacked over seeded random states within the joint limits (valid
configurations from `JointCoordinates.random_configurations`), QR with column pivoting, rank by the relative tolerance max(shape) * eps * |R_00|. The independent
columns, sorted ascending (original order kept), form the base regressor Y_b; the dependent ones
are exact linear combinations of them, Y_dep = Y_b K, so Y theta = Y_b E theta with the regrouping
matrix E = [I | K] (scattered to the original column order): theta_base = E theta_full.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np

from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.model.joint_coordinates import JointCoordinates
from adaptive_tracking.io.validation import positive_number
from adaptive_tracking.model.structure_cache import cached_base_columns, model_digest

INERTIA_PARAMETER_SUFFIXES = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")
DEFAULT_MODEL_COULOMB_WIDTH = 0.05  # rad/s: see JointTerms (identification's default)
JOINT_TERM_KINDS = ("armature", "viscous", "coulomb")


@dataclass(frozen=True)
class JointTerms:
    """Which per-joint friction and armature columns the dynamic regressor adds (module
    docstring): armature (q_r'' column), viscous (q_r' column), Coulomb (tanh(q_r' / width)).

    coulomb_width (rad/s, m/s for prismatic joints): the velocity scale of the smooth sign. Small
    widths approach sgn (less approximation error away from zero) but switch the compensation
    faster as the reference velocity crosses zero. The default here, 0.05 rad/s (within 2 % of
    F_c beyond 0.12 rad/s), is identification's, fitted at the MEASURED velocity of an exciting
    log. The controllers default to io.choices.CONTROL_COULOMB_WIDTH = 0.01 rad/s: on a 10 cm circle at
    1 rad/s the panda's joints peak at 0.02-0.26 rad/s and spend 13-100 % of the time below
    0.05 rad/s, where tanh(v / 0.05) is closer to a viscous column of slope 20 than to a sign,
    so the Coulomb estimate both mis-compensated the friction and traded off against the
    viscous and link parameters (joint 7's sat at its 3 N m bound); at 0.01 the switch still
    lasts ~0.02-0.04 s (reference accelerations ~0.02-0.2 rad/s^2), resolved at 1 kHz
    (docs/guide/learning.md has the measurements). `JointTerms.none()` adds nothing (armature
    columns still appear on DoFs whose model armature is non-zero)."""

    armature: bool = True
    viscous: bool = True
    coulomb: bool = True
    coulomb_width: float = DEFAULT_MODEL_COULOMB_WIDTH

    def __post_init__(self) -> None:
        object.__setattr__(self, "coulomb_width",
                           positive_number("coulomb_width", self.coulomb_width, unit="rad/s"))

    @classmethod
    def none(cls) -> JointTerms:
        return cls(armature=False, viscous=False, coulomb=False)

    @property
    def any(self) -> bool:
        return self.armature or self.viscous or self.coulomb

    def describe(self) -> dict:
        return {"armature": self.armature, "viscous": self.viscous, "coulomb": self.coulomb,
                "coulomb_width_rad_s": self.coulomb_width}


_THREADPOOLS: dict = {}


def single_blas_thread():
    """Context in which BLAS/LAPACK use one thread (threadpoolctl, when installed; else nothing).

    The set-up's dense algebra is small (a 2100 x 70 pivoted QR): on shared cores, OpenBLAS's
    threads cost far more in contention than they gain (FACTS.md: 4.4 ms on one thread against
    110-470 ms with the default pool under load). The limit is restored on exit, so it does not
    leak into the caller's process. The ThreadpoolController (which scans the loaded libraries,
    ~0.4 ms) is made once, after scipy.linalg's import so that its OpenBLAS is among them."""
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:
        return contextlib.nullcontext()
    if "blas" not in _THREADPOOLS:
        import scipy.linalg  # noqa: F401  (loads scipy's own OpenBLAS before the scan)

        _THREADPOOLS["blas"] = ThreadpoolController()
    return _THREADPOOLS["blas"].limit(limits=1, user_api="blas")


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


@dataclass(frozen=True)
class DynamicStructure:
    """How a `DynamicRegressor`'s base columns are made, for code that re-derives Y_d
    symbolically (the compiled backend): base column c < len(base_inertia) is column
    `base_inertia[c]` of the rigid-body torque regressor of `model` (Pinocchio's per-joint
    [m, mc, I] order); for each joint-term kind ("armature", "viscous", "coulomb"), `joint_terms`
    maps it to (DoFs, base column positions) whose entries are a_i, v_i or tanh(v_i / w) with
    1 / w = `coulomb_inverse_width` (s/rad). Read-only."""

    model: object  # pin.Model
    base_inertia: np.ndarray
    joint_terms: dict
    coulomb_inverse_width: float


MOMENTUM_STEP = 1e-5  # s: the central difference of M' q' in `momentum_regressors_of`


def momentum_regressors_of(momentum_at, moving, integrate, q, dq,
                           step: float = MOMENTUM_STEP):
    """(Y_p, Y_r) with tau = d/dt (Y_p theta) + Y_r theta along the motion (numbers, or the
    compiled backend's symbols: one formula for both), from momentum_at(c) = Y_d(c, 0, 0, q') -
    Y_d(c, 0, 0, 0) at a configuration c, moving() = Y_d(q, q', q', 0) and the configuration's
    integrate:

        p = (M + A) q' = Y_p theta,   Y_p = momentum_at(q)
        tau = p' - M' q' + C q' + g + F_v q' + F_c tanh(q' / w)   (M' = C + C^T)
        Y_r = Y_d(q, q', q', 0) - dY_p/dt|_(q' fixed)

    Y_d(q, q', q', 0) holds C q' + g + the viscous and Coulomb columns at the ACTUAL velocity;
    M' q' is the derivative of Y_p along q' with q' held fixed, a central difference over
    `step` seconds on the configuration manifold (the armature, constant, drops out of it)."""
    Y_p = momentum_at(q)
    ahead = integrate(q, step * dq)
    behind = integrate(q, -step * dq)
    rate = (momentum_at(ahead) - momentum_at(behind)) / (2.0 * step)
    return Y_p, moving() - rate


class DynamicRegressor:
    """Slotine-Li regressor Y_d of a constant Pinocchio model, in base parameters.

    Built once (sampling + pivoted QR, a few tens of ms); `regressor(q, dq, v, a)` is the per-step
    call: two `computeJointTorqueRegressor` calls on preallocated Data (the model's and a
    gravity-free copy's), so one instance must not be used from several threads at once.
    Units: q in rad or m, velocities per s, accelerations per s^2, torques in N m or N.
    """

    def __init__(self, model, samples: int = 300, seed: int = 0,
                 joint_terms: JointTerms | None = None) -> None:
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

        terms = JointTerms.none() if joint_terms is None else joint_terms
        if not isinstance(terms, JointTerms):
            raise ParameterError(f"joint_terms must be a JointTerms or None, got {type(terms).__name__}")
        self.joint_terms = terms
        self.coulomb_width = terms.coulomb_width
        inertia_columns = 10 * (model.njoints - 1)
        armature = np.asarray(model.armature, dtype=float)
        every_dof = np.arange(self.n)
        self.armature_dofs = every_dof if terms.armature else np.flatnonzero(armature != 0.0)
        # The extra (per-DoF) columns after the inertias, in the full vector's order:
        # armature, viscous, Coulomb. `_extra` holds (kind, DoFs) per block.
        self._extra = [("armature", self.armature_dofs)]
        if terms.viscous:
            self._extra.append(("viscous", every_dof))
        if terms.coulomb:
            self._extra.append(("coulomb", every_dof))
        self.n_full = inertia_columns + sum(dofs.size for _, dofs in self._extra)

        bodies = _body_names(model)
        names = [f"{body}.{suffix}" for body in bodies for suffix in INERTIA_PARAMETER_SUFFIXES]
        dof_joint = self._dof_joint_names(model)
        for kind, dofs in self._extra:
            names += [f"{dof_joint[i]}.{kind}" for i in dofs]
        self.full_parameter_names: list[str] = names
        # (kind, DoF) of every full column after the inertias
        self._extra_columns = [(kind, int(i)) for kind, dofs in self._extra for i in dofs]

        def factor_sampled_regressor():
            rng = np.random.default_rng(seed)
            configurations = self.coordinates.random_configurations(samples, seed=seed)
            # one draw, the same stream as a velocity then an acceleration draw per sample
            velocities, accelerations = rng.standard_normal(
                (samples, 2, self.n)).transpose(1, 0, 2)
            stacked = self._full_rnea_regressors(configurations, velocities, accelerations)
            with single_blas_thread():
                return pivoted_qr_base_columns(stacked)

        # the selection depends on the model and these settings only: kept on disk per machine
        key = model_digest(model, "dynamic", samples, seed, terms.armature, terms.viscous,
                           terms.coulomb, repr(terms.coulomb_width), self.n_full)
        self.base_indices, self.dependent_indices, self.E = cached_base_columns(
            key, self.n_full, factor_sampled_regressor)
        self.n_base = int(self.base_indices.size)
        self.parameter_names: list[str] = [names[i] for i in self.base_indices]
        # Base columns split by origin: inertia columns come from the torque regressor; the
        # per-DoF columns are a_i e_i, v_i e_i, tanh(v_i / width) e_i, filled by fancy indexing
        # (row DoFs, base column positions) per kind.
        self._base_inertia = self.base_indices[self.base_indices < inertia_columns]
        self._base_extra = {}
        for position in np.flatnonzero(self.base_indices >= inertia_columns):
            kind, dof = self._extra_columns[self.base_indices[position] - inertia_columns]
            self._base_extra.setdefault(kind, ([], []))
            self._base_extra[kind][0].append(dof)
            self._base_extra[kind][1].append(int(position))
        self._base_extra = {kind: (np.array(d), np.array(c))
                            for kind, (d, c) in self._base_extra.items()}
        self._has_base_extra = bool(self._base_extra)
        self._inverse_width = 1.0 / self.coulomb_width
        # Per step with per-DoF columns in the base, Y_d is one `take` from one flat source
        # [torque regressor (n x inertia columns, C order), a, v, tanh(v / width), 0]: entry
        # (i, c) of Y_d reads the regressor's base inertia column, or a_i, v_i, tanh(v_i / w)
        # in the extra column of DoF i, or the trailing 0 (one index map, built here).
        inertia_count = int(self._base_inertia.size)
        regressor_size = self.n * inertia_columns
        offsets = {"armature": regressor_size, "viscous": regressor_size + self.n,
                   "coulomb": regressor_size + 2 * self.n}
        zero_index = regressor_size + 3 * self.n
        index_map = np.full((self.n, self.n_base), zero_index, dtype=np.intp)
        index_map[:, :inertia_count] = (np.arange(self.n)[:, None] * inertia_columns
                                        + self._base_inertia[None, :])
        for kind, (dofs, columns) in self._base_extra.items():
            index_map[dofs, columns] = offsets[kind] + dofs
        self._source_map = index_map
        self._source = np.zeros(zero_index + 1)  # reused: Y_d is a fresh take() from it
        self._coulomb_in_base = "coulomb" in self._base_extra
        # Per-step constants: the model copy without gravity (and its Data) for the polarization's
        # second call, its factor 1/2 as an array (an array-array product costs less than an
        # array-Python float one), and the flat indices of the base inertia columns in the
        # (n, 10 (njoints - 1)) torque regressor, C order, so one take() selects them whatever
        # shape eigenpy returns (1-D when n == 1).
        self._model_without_gravity = model.copy()
        self._model_without_gravity.gravity = pin.Motion.Zero()
        self._data_without_gravity = self._model_without_gravity.createData()
        self._half = np.full(self.n, 0.5)
        self._torque_regressor = pin.computeJointTorqueRegressor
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

    def _full_rnea_regressors(self, configurations: np.ndarray, velocities: np.ndarray,
                              accelerations: np.ndarray) -> np.ndarray:
        """Regressors of rnea(q, v, a) (not Slotine-Li) over the full parameters at each state,
        stacked: (states * n, n_full), one Pinocchio call per state written into one array."""
        n, states = self.n, len(configurations)
        inertia_columns = 10 * (self.model.njoints - 1)
        stacked = np.empty((states * n, self.n_full))
        pin, model, data = self._pin, self.model, self.data
        inertia_rows = stacked.reshape(states, n, self.n_full)[:, :, :inertia_columns]  # a view
        for k in range(states):
            inertia_rows[k] = pin.computeJointTorqueRegressor(
                model, data, configurations[k], velocities[k], accelerations[k]
            ).reshape(n, -1)  # 1-D when n == 1 (eigenpy)
        if self._extra_columns:
            stacked[:, inertia_columns:] = self._extra_block(velocities, accelerations).reshape(
                states * n, -1)
        return stacked

    def _extra_block(self, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """The per-DoF columns (..., n, n_full - inertia columns) for velocity arguments v and
        acceleration arguments a (..., n): a_i e_i, v_i e_i, tanh(v_i / width) e_i."""
        v, a = np.asarray(v, dtype=float), np.asarray(a, dtype=float)
        block = np.zeros(v.shape + (len(self._extra_columns),))
        column = 0
        for kind, dofs in self._extra:
            if kind == "armature":
                values = a
            elif kind == "viscous":
                values = v
            else:
                values = np.tanh(v / self.coulomb_width)
            block[..., dofs, column + np.arange(dofs.size)] = values[..., dofs]
            column += dofs.size
        return block

    @property
    def joint_term_columns(self) -> list[tuple[str, int]]:
        """(kind, DoF) of each full-parameter column after the 10 per-body inertial ones, in
        order ("armature", "viscous" or "coulomb"); empty without joint terms."""
        return self._extra_columns

    @property
    def structure(self) -> DynamicStructure:
        """The base columns' origin (see `DynamicStructure`)."""
        return DynamicStructure(self.model, self._base_inertia, dict(self._base_extra),
                                self._inverse_width)

    def full_regressor(
        self, q: np.ndarray, dq: np.ndarray, v: np.ndarray, a: np.ndarray
    ) -> np.ndarray:
        """Slotine-Li Y_d(q, q', v, a) over the full parameters, shape (n, n_full)."""
        zero = self._zero
        pin = self._pin

        def torque(u, b):
            return pin.computeJointTorqueRegressor(self.model, self.data, q, u, b).reshape(self.n, -1)

        result = torque(zero, a) + 0.25 * (torque(dq + v, zero) - torque(dq - v, zero))
        if not self._extra_columns:
            return result
        # the per-DoF columns are evaluated at the reference arguments v, a themselves (they are
        # not quadratic in the velocity, so they are not polarized)
        return np.hstack([result, self._extra_block(v, a)])

    # ------------------------------------------------------------------ per-step path

    def regressor(self, q: np.ndarray, dq: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Slotine-Li Y_d(q, q', v, a) over the base parameters, shape (n, n_base):
        Y_d theta_base = M(q) a + C(q, q') v + g(q)."""
        # Two calls instead of three: with Q(u) = C(q, u) u, Y(q, u, b) = M b + Q(u) + g and
        # Y_0 the same without gravity, for p = (q' + v)/2 and q' - p = (q' - v)/2,
        #   Y(q, p, a) - Y_0(q, q' - p, 0) = M a + (Q(q'+v) - Q(q'-v))/4 + g = M a + C(q, q') v + g,
        # the same polarization as full_regressor's three-call form (tests compare them).
        # The first call returns a fresh array, updated in place.
        p = dq + v
        p *= self._half
        total = self._torque_regressor(self.model, self.data, q, p, a)
        total -= self._torque_regressor(
            self._model_without_gravity, self._data_without_gravity, q, dq - p, self._zero)
        return self._base_columns(total, v, a)

    def _base_columns(self, total: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """The base-parameter regressor (a fresh array) of Pinocchio's torque regressor `total`
        over the inertias, with the joint-term columns of reference arguments v, a."""
        if not self._has_base_extra:
            return total.take(self._take_base)
        source, n = self._source, self.n
        end = total.size
        source[:end] = total.ravel()
        source[end:end + n] = a
        source[end + n:end + 2 * n] = v
        if self._coulomb_in_base:
            np.tanh(v * self._inverse_width, out=source[end + 2 * n:end + 3 * n])
        return source.take(self._source_map)

    # ------------------------------------------------------------------ composite adaptation

    def momentum_regressors(self, q: np.ndarray, dq: np.ndarray,
                            step: float = MOMENTUM_STEP) -> tuple[np.ndarray, np.ndarray]:
        """(Y_p, Y_r) over the base parameters with tau = d/dt (Y_p theta) + Y_r theta along
        the motion, no joint acceleration needed (the filtered-regressor trick of composite
        adaptation, Slotine and Li 1989; `momentum_regressors_of`, the formula). Four Pinocchio
        calls: Y_d(q, 0, 0, a) - Y_d(q, 0, 0, 0), the regressor of M(q) a and A a, is one call on
        the gravity-free model (no gravity terms to cancel), and Y_d(q, q', q', 0) is one call
        with gravity (its polarized second call vanishes at zero speed and acceleration)."""
        zero = self._zero

        def momentum_at(configuration):  # Y_d(., 0, 0, q') - Y_d(., 0, 0, 0) there
            return self._base_columns(self._torque_regressor(
                self._model_without_gravity, self._data_without_gravity, configuration, zero, dq),
                zero, dq)

        def moving():  # Y_d(q, q', q', 0)
            return self._base_columns(self._torque_regressor(self.model, self.data, q, dq, zero),
                                      dq, zero)

        return momentum_regressors_of(momentum_at, moving, self.coordinates.integrate, q, dq,
                                      step)

    # ------------------------------------------------------------------ parameters

    def check_structure(self, model) -> None:
        """Raise ParameterError unless `model` has the same joint tree as the regressor's."""
        if joint_tree_signature(model) != self._signature:
            raise ParameterError(
                "the model's joint tree (names, types, parents, DoFs) differs from the regressor's model"
            )

    def full_parameters(self, model=None, friction=None) -> np.ndarray:
        """Full parameter vector of `model` (default: the regressor's own), shape (n_full,):
        the stacked inertias[k].toDynamicParameters(), then the armature, viscous and Coulomb
        entries. friction: a `simulation.friction.JointFriction` (resolved on `model`) or its
        `ResolvedFriction` (a plant's `.friction`): the truth's armature, viscous and Coulomb
        values; None: the model's own `armature`, `damping` and `friction` fields (what
        Pinocchio parsed from the URDF's <dynamics damping friction>). Terms of a given
        friction that have no column here (unmodelled) are left out."""
        model = self.model if model is None else model
        self.check_structure(model)
        inertias = [model.inertias[k].toDynamicParameters() for k in range(1, model.njoints)]
        if friction is None:
            values = {"armature": np.asarray(model.armature, dtype=float),
                      "viscous": np.asarray(model.damping, dtype=float),
                      "coulomb": np.asarray(model.friction, dtype=float)}
        else:
            if hasattr(friction, "resolve"):
                friction = friction.resolve(model)
            values = {kind: np.asarray(getattr(friction, kind), dtype=float).ravel()
                      for kind in JOINT_TERM_KINDS}
            for kind, array in values.items():
                if array.size != self.n:
                    raise ParameterError(f"friction {kind} has {array.size} entries, the robot "
                                         f"has {self.n} joints")
        armature = values["armature"]
        extra = np.flatnonzero(armature != 0.0)
        # A given friction's terms without columns here are unmodelled dynamics: the truth in
        # this parameterization is the part the model can represent. A model's own armature
        # without columns is a mistake in building the regressor: refused.
        unexpected = np.setdiff1d(extra, self.armature_dofs) if friction is None else extra[:0]
        if unexpected.size:
            names = self._dof_joint_names(model)
            raise ParameterError(
                "the model has rotor armature on "
                + ", ".join(names[i] for i in unexpected)
                + " but the regressor's model has none there: build the regressor from a model "
                "with (any) non-zero armature on those DoFs"
            )
        blocks = [np.concatenate(inertias) if inertias else np.zeros(0)]
        blocks += [values[kind][dofs] for kind, dofs in self._extra]
        return np.concatenate(blocks)

    def base_parameters(self, model=None, friction=None) -> np.ndarray:
        """Base parameters theta_base = E theta_full of `model` (default: the regressor's own);
        friction as in `full_parameters`."""
        return self.E @ self.full_parameters(model, friction)
