"""Inverses of the estimated Jacobian J_hat (m x n, m <= n) and their consistent time derivatives.

ABTTC's virtual control phi = J_hat^+ (x_d' - alpha z1) (eq. 16) and AJAC's q_r' = J_hat^+ x_r'
need a right inverse of J_hat; their rates phi', q_r'' need d/dt(J_hat^+) along q' and
theta_k_hat' (Remark 5: no joint acceleration). Both come from one factorization per step.

    RightInverse           J^+ = J^T (J J^T)^-1 for m < n, by solving with the m x m matrix
                           A = J J^T (closed-form adjugate / det for the task sizes m <= 3 of
                           position tasks, Cholesky via LAPACK potrf/potrs beyond; never an SVD
                           pinv on the per-step path); J^-1 by LU when m == n.
                           J J^+ = I exactly, so every proof that needs J_hat phi = w holds.
    DampedRightInverse     J^# = J^T (J J^T + lambda^2 I)^-1, the singularity-robust inverse of
                           Remark 6; lambda^2 = lambda_max^2 (1 - d/d0)^2 while the squared
                           manipulability d = det(J J^T) is below d0 = w0^2, else 0. The ramp is C1
                           in d, so phi' stays continuous. Away from singularities it IS the right
                           inverse; inside the damped zone J J^# != I (the price of robustness).

For w(t) given with its rate w'(t), `factor(J, J').apply_with_rate(w, w')` returns J^+ w and
d/dt(J^+ w) = (d/dt J^+) w + J^+ w', the derivative of the formula actually used:
    A = J J^T + lambda^2 I,  u = A^-1 w,  phi = J^T u,  r = J'^T u
    d/dt(J^T A^-1 w) = r + J^T A^-1 (w' - J' phi - J r - (lambda^2)' u)
`inverse.solve_with_rate(J, J', w, w')` gives the same pair without keeping the factorization
(the controllers' per-step call when no null-space term needs it).
"""

from __future__ import annotations

import numpy as np

from adaptive_tracking.exceptions import ParameterError, SingularJacobianError

# LAPACK routines by name, fetched on first use: scipy.linalg costs 0.3-0.9 s to import, and
# the position tasks that most runs track (m <= 3) never call it (closed forms below).
_LAPACK: dict = {}


def _lapack(name: str):
    routine = _LAPACK.get(name)
    if routine is None:
        from scipy.linalg import lapack

        routine = _LAPACK[name] = getattr(lapack, name)
    return routine

_SINGULAR = (
    "J_hat is singular (J_hat J_hat^T not numerically positive definite); use "
    "DampedRightInverse or keep the trajectory away from singularities"
)
SQUARE_SINGULAR = "J_hat is singular (square case)"


def require_well_posed(well_posed) -> None:
    """The singularity test of the closed-form inverses below: `well_posed` is the comparison
    det(A) > tolerance * trace(A)^m, raise SingularJacobianError when it fails (NaN fails too).
    The formulas take this check as an argument so that the compiled backend
    (adaptive_tracking.compiled) evaluates the very same formulas on symbolic entries and
    records the comparison as an output instead of branching on it."""
    if not well_posed:
        raise SingularJacobianError(_SINGULAR)


def choose(condition, value, otherwise):
    """`value` where the comparison `condition` holds, else `otherwise()` (called only then):
    the damped inverse's branches. Like `require_well_posed`, an argument of the formulas, so
    that the compiled backend evaluates them on symbolic entries with a choice that selects
    between both values instead of branching."""
    return value if condition else otherwise()


def lu_solver(J: np.ndarray, tolerance: float):
    """b -> J^-1 b for a square J by LAPACK's LU with partial pivoting (getrf here, getrs per
    solve), or SingularJacobianError when a pivot |u_kk| is at most `tolerance` times the
    largest. The compiled backend gives its copy of the inverse its own solver of this
    signature (the same pivoting, on symbolic entries)."""
    lu, piv, info = _lapack("dgetrf")(J)
    diag = np.abs(np.diagonal(lu))
    if info != 0 or diag.min() <= tolerance * max(diag.max(), 1e-300):
        raise SingularJacobianError(SQUARE_SINGULAR)
    getrs = _lapack("dgetrs")
    return lambda b: getrs(lu, piv, b)[0]


def _adjugate_symmetric(a: np.ndarray) -> np.ndarray:
    """adj(A) of a small symmetric matrix (m <= 3 closed form; det * inv beyond)."""
    m = a.shape[0]
    if m == 1:
        return np.ones((1, 1))
    if m == 2:
        return np.array([[a[1, 1], -a[0, 1]], [-a[0, 1], a[0, 0]]])
    if m == 3:
        a00, a01, a02 = a[0, 0], a[0, 1], a[0, 2]
        a11, a12, a22 = a[1, 1], a[1, 2], a[2, 2]
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        c11 = a00 * a22 - a02 * a02
        c12 = a01 * a02 - a00 * a12
        c22 = a00 * a11 - a01 * a01
        return np.array([[c00, c01, c02], [c01, c11, c12], [c02, c12, c22]])
    return np.linalg.det(a) * np.linalg.inv(a)


def spd_inverse(a: np.ndarray, tolerance: float, check=require_well_posed) -> np.ndarray:
    """A^-1 of a symmetric positive definite m x m matrix, or SingularJacobianError when
    det(A) <= tolerance * trace(A)^m (for m <= 3: the adjugate over the determinant, read in
    scalars, far cheaper than any LAPACK call on a 2x2; Cholesky beyond). `check` receives
    the comparison (`require_well_posed`)."""
    m = a.shape[0]
    if m == 2:
        (a00, a01), (_, a11) = a.tolist()  # Python floats: numpy scalars are 5x slower here
        det = a00 * a11 - a01 * a01
        trace = a00 + a11
        check(det > tolerance * trace * trace)
        return np.array(((a11 / det, -a01 / det), (-a01 / det, a00 / det)))
    if m == 3:
        (a00, a01, a02), (_, a11, a12), (_, _, a22) = a.tolist()
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        det = a00 * c00 + a01 * c01 + a02 * c02
        trace = a00 + a11 + a22
        check(det > tolerance * trace * trace * trace)
        c11 = (a00 * a22 - a02 * a02) / det
        c12 = (a01 * a02 - a00 * a12) / det
        c22 = (a00 * a11 - a01 * a01) / det
        c00, c01, c02 = c00 / det, c01 / det, c02 / det
        return np.array(((c00, c01, c02), (c01, c11, c12), (c02, c12, c22)))
    if m == 1:
        check(a[0, 0] > 0.0)
        return 1.0 / a
    chol, info = _lapack("dpotrf")(a)
    if info != 0 or np.diagonal(chol).min() ** 2 <= tolerance * np.trace(a):
        raise SingularJacobianError(_SINGULAR)
    inverse, _ = _lapack("dpotri")(chol)  # upper triangle of A^-1
    return np.triu(inverse) + np.triu(inverse, 1).T


def _apply_with_rate(J, Jdot, a_inverse, w, wdot, damping_rate):
    """(J^T A^-1 w, its rate) for m < n, A^-1 given (module docstring):
    u = A^-1 w, phi = J^T u, r = J'^T u, phi' = r + J^T A^-1 (w' - J' phi - J r - (lambda^2)' u)."""
    # ndarray.dot: half the call overhead of @ on these tiny operands; v.dot(J) is J^T v
    u = a_inverse.dot(w)
    phi = u.dot(J)
    r = u.dot(Jdot)
    rhs = wdot - Jdot.dot(phi) - J.dot(r)
    if not (isinstance(damping_rate, float) and damping_rate == 0.0):  # symbols: always
        rhs -= damping_rate * u
    return phi, r + a_inverse.dot(rhs).dot(J)


# Undamped J^+ w and its rate for the task sizes of position tasks (m = 2, 3), in scalars: the
# same formula as _apply_with_rate with A^-1 as adjugate / det, but A = J J^T and B = J' J^T come
# from one product with [J; J'], the m-vectors u = A^-1 w and v = A^-1 (w' - (B + B^T) u) are
# Python floats (J' phi + J r = (B + B^T) u), and [phi; phi'] = [[u, 0], [v, u]] [J; J'] is one
# more product: 3 numpy calls instead of 12 (the controllers' hottest step).


def _right_inverse_with_rate_2(J, Jdot, w, wdot, tolerance, check=require_well_posed):
    stacked = np.concatenate((J, Jdot))
    (a00, a01), (_, a11), (b00, b01), (b10, b11) = stacked.dot(J.T).tolist()
    det = a00 * a11 - a01 * a01
    trace = a00 + a11
    check(det > tolerance * trace * trace)  # spd_inverse's test
    w0, w1 = w.tolist()
    d0, d1 = wdot.tolist()
    u0 = (a11 * w0 - a01 * w1) / det
    u1 = (a00 * w1 - a01 * w0) / det
    e01 = b01 + b10
    r0 = d0 - 2.0 * b00 * u0 - e01 * u1
    r1 = d1 - e01 * u0 - 2.0 * b11 * u1
    v0 = (a11 * r0 - a01 * r1) / det
    v1 = (a00 * r1 - a01 * r0) / det
    both = np.array(((u0, u1, 0.0, 0.0), (v0, v1, u0, u1))).dot(stacked)
    return both[0], both[1]  # indexing: a third of the cost of unpacking the rows


def _right_inverse_with_rate_3(J, Jdot, w, wdot, tolerance, check=require_well_posed):
    stacked = np.concatenate((J, Jdot))
    (a00, a01, a02), (_, a11, a12), (_, _, a22), (b00, b01, b02), (b10, b11, b12), (
        b20, b21, b22) = stacked.dot(J.T).tolist()
    c00 = a11 * a22 - a12 * a12  # adjugate of A (symmetric)
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    trace = a00 + a11 + a22
    check(det > tolerance * trace * trace * trace)  # spd_inverse's test
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    w0, w1, w2 = w.tolist()
    d0, d1, d2 = wdot.tolist()
    u0 = (c00 * w0 + c01 * w1 + c02 * w2) / det
    u1 = (c01 * w0 + c11 * w1 + c12 * w2) / det
    u2 = (c02 * w0 + c12 * w1 + c22 * w2) / det
    e01, e02, e12 = b01 + b10, b02 + b20, b12 + b21
    r0 = d0 - 2.0 * b00 * u0 - e01 * u1 - e02 * u2
    r1 = d1 - e01 * u0 - 2.0 * b11 * u1 - e12 * u2
    r2 = d2 - e02 * u0 - e12 * u1 - 2.0 * b22 * u2
    v0 = (c00 * r0 + c01 * r1 + c02 * r2) / det
    v1 = (c01 * r0 + c11 * r1 + c12 * r2) / det
    v2 = (c02 * r0 + c12 * r1 + c22 * r2) / det
    both = np.array(((u0, u1, u2, 0.0, 0.0, 0.0), (v0, v1, v2, u0, u1, u2))).dot(stacked)
    return both[0], both[1]


_SMALL_RIGHT_INVERSE_WITH_RATE = {2: _right_inverse_with_rate_2, 3: _right_inverse_with_rate_3}


class Factorization:
    """One step's factorization of J (and J'): apply J^+ and its rate to any number of vectors.

    Holds A^-1 (m x m, A = J J^T + lambda^2 I), so each application is a few small
    matrix-vector products: J^+ w = J^T (A^-1 w)."""

    __slots__ = ("J", "Jdot", "a_inverse", "damping", "damping_rate", "_square")

    def __init__(self, J, Jdot, a_inverse=None, damping=0.0, damping_rate=0.0, square=None):
        self.J = J
        self.Jdot = Jdot
        self.a_inverse = a_inverse
        self.damping = damping  # lambda^2
        self.damping_rate = damping_rate  # d/dt lambda^2
        self._square = square  # b -> J^-1 b (`lu_solver`) for the undamped square case

    def apply(self, w: np.ndarray) -> np.ndarray:
        """J^+ w, shape (n,)."""
        if self._square is not None:
            return self._square(w)
        return self.a_inverse.dot(w).dot(self.J)  # J^T A^-1 w

    def apply_with_rate(self, w: np.ndarray, wdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(J^+ w, d/dt(J^+ w)) for w with rate wdot; needs the J' given to `factor`."""
        J, Jdot = self.J, self.Jdot
        if self._square is not None:
            # Square: phi = J^-1 w, phi' = J^-1 (w' - J' phi).
            phi = self._square(w)
            return phi, self._square(wdot - Jdot.dot(phi))
        return _apply_with_rate(J, Jdot, self.a_inverse, w, wdot, self.damping_rate)

    def nullspace_with_rate(
        self, p: np.ndarray, pdot: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """((I - J^+ J) p, its time derivative) for a joint-space vector p with rate pdot.
        J times the first is 0 (exactly, for the undamped inverse): it leaves J phi unchanged."""
        J = self.J
        v = J @ p
        vdot = self.Jdot @ p + J @ pdot
        projected, projected_rate = self.apply_with_rate(v, vdot)
        return p - projected, pdot - projected_rate

    def matrix(self) -> np.ndarray:
        """J^+ as an explicit (n, m) matrix."""
        if self._square is not None:
            m = self.J.shape[0]
            return np.column_stack([self.apply(e) for e in np.eye(m)])
        return self.J.T.dot(self.a_inverse)


class RightInverse:
    """J^+ = J^T (J J^T)^-1 (m < n) or J^-1 (m == n). Raises SingularJacobianError when J J^T is
    numerically singular: det(J J^T) <= tolerance * trace(J J^T)^m (m < n), or a relative LU
    pivot below `tolerance` (m == n)."""

    def __init__(self, tolerance: float = 1e-12) -> None:
        self.tolerance = float(tolerance)
        # the singularity test's handler (`require_well_posed`: raise), the square solver
        # (`lu_solver`) and the SPD inverse (`spd_inverse`: LAPACK beyond 3 task rows); the
        # compiled backend gives a copy symbolic ones that record the comparison instead
        self.check = require_well_posed
        self.square_solver = lu_solver
        self.spd_inverse = spd_inverse  # (A, tolerance, check) -> A^-1, J J^T of m < n

    def describe(self) -> dict:
        return {"inverse": "right", "tolerance": self.tolerance}

    def factor(self, J: np.ndarray, Jdot: np.ndarray | None = None) -> Factorization:
        m, n = J.shape
        if m < n:
            return Factorization(J, Jdot, self.spd_inverse(J.dot(J.T), self.tolerance,
                                                           self.check))
        if m > n:
            raise SingularJacobianError(
                f"J_hat is {m}x{n}: the task has more axes than the robot has joints"
            )
        return Factorization(J, Jdot, square=self.square_solver(J, self.tolerance))

    def solve_with_rate(
        self, J: np.ndarray, Jdot: np.ndarray, w: np.ndarray, wdot: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(J^+ w, d/dt(J^+ w)): `factor(J, Jdot).apply_with_rate(w, wdot)` without building the
        Factorization (the controllers' per-step call when they need nothing else from it)."""
        m, n = J.shape
        if m < n:
            small = _SMALL_RIGHT_INVERSE_WITH_RATE.get(m)
            if small is not None:
                return small(J, Jdot, w, wdot, self.tolerance, self.check)
            a_inverse = self.spd_inverse(J.dot(J.T), self.tolerance, self.check)
            return _apply_with_rate(J, Jdot, a_inverse, w, wdot, 0.0)
        return self.factor(J, Jdot).apply_with_rate(w, wdot)

    def __repr__(self) -> str:
        return f"RightInverse(tolerance={self.tolerance:g})"


class DampedRightInverse:
    """Singularity-robust J^# = J^T (J J^T + lambda^2 I)^-1 (Remark 6).

    lambda^2 = lambda_max^2 (1 - d / w0^2)^2 for d = det(J J^T) < w0^2, else 0; w0 is the
    manipulability (sqrt det(J J^T), m^m for a length-m task) below which damping starts and
    lambda_max (m) the damping at a singularity. d' = tr(adj(J J^T) (J J^T)'), valid at d = 0 too.
    Also used for square J (m == n), where it is J^-1 away from singularities.
    """

    def __init__(self, w0: float = 0.05, lambda_max: float = 0.05) -> None:
        if not (np.isfinite(w0) and w0 > 0 and np.isfinite(lambda_max) and lambda_max > 0):
            raise ParameterError(f"damping needs positive finite w0 and lambda_max, got {w0}, {lambda_max}")
        self.w0 = float(w0)
        self.lambda_max = float(lambda_max)
        self._d0 = self.w0**2
        # the branches and the singularity test (`choose`, `require_well_posed`); the compiled
        # backend gives a copy symbolic ones (adaptive_tracking.compiled.laws)
        self.choose = choose
        self.check = require_well_posed

    def describe(self) -> dict:
        return {"inverse": "damped", "w0": self.w0, "lambda_max": self.lambda_max}

    def damping(self, J: np.ndarray, Jdot: np.ndarray | None = None) -> tuple[float, float]:
        """(lambda^2, d/dt lambda^2) at J (and J')."""
        a = J @ J.T
        adjugate = _adjugate_symmetric(a)
        d = a[0] @ adjugate[0]  # det by cofactors along row 0 (adj is symmetric)
        return self.choose(d >= self._d0, (0.0, 0.0),
                           lambda: self._damping_in_zone(d, J, Jdot, adjugate))

    def _damping_in_zone(self, d, J, Jdot, adjugate):
        """(lambda^2, its rate) where d = det(J J^T) < d0: the ramp of the class docstring."""
        ramp = 1.0 - self.choose(d < 0.0, 0.0, lambda: d) / self._d0  # max(d, 0)
        lam2 = self.lambda_max**2 * ramp * ramp
        if Jdot is None:
            return lam2, 0.0
        adot = Jdot @ J.T
        adot = adot + adot.T
        ddot = np.sum(adjugate * adot)
        return lam2, -2.0 * self.lambda_max**2 * ramp * ddot / self._d0

    def factor(self, J: np.ndarray, Jdot: np.ndarray | None = None) -> Factorization:
        m, n = J.shape
        if m > n:
            raise SingularJacobianError(
                f"J_hat is {m}x{n}: the task has more axes than the robot has joints"
            )
        a = J @ J.T
        lam2, lam2_rate = self.damping(J, Jdot)
        # outside the damped zone lam2 is 0.0: the diagonal (sums of squares, >= +0) is unchanged
        a.flat[:: m + 1] += lam2
        return Factorization(J, Jdot, spd_inverse(a, 1e-300, self.check), damping=lam2,
                             damping_rate=lam2_rate)

    def solve_with_rate(
        self, J: np.ndarray, Jdot: np.ndarray, w: np.ndarray, wdot: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(J^# w, d/dt(J^# w)), the same as `factor(J, Jdot).apply_with_rate(w, wdot)`."""
        return self.factor(J, Jdot).apply_with_rate(w, wdot)

    def __repr__(self) -> str:
        return f"DampedRightInverse(w0={self.w0:g}, lambda_max={self.lambda_max:g})"
