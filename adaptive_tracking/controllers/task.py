"""The task error z1 of ABTTC and AJAC for position tasks and for pose tasks (position and
orientation of the task frame), written so that the paper's derivation holds unchanged.

Both controllers need, at each instant, the task error z1, its measured rate z1', and a
"desired rate" r with its rate r', such that along the true robot

    z1' = J_task(q) q' + Y_k th_k~ - r                                    (eq. 13, corrected)

For position rows this is the paper's own case: z1 = x - x_d, J_task = J_hat, r = x_d',
r' = x_d''. Everything downstream (eqs. 10, 11, 16, 17, 27, 30 and AJAC's laws) then only
replaces x_d' by r and x_d'' by r', so every step of both proofs is kept.

Orientation rows (pose tasks). R (world) and omega (world angular velocity) are the measured
orientation of the TRUE task frame, R_d, omega_d, omega_d' the desired ones. With the error
rotation R_e = R R_d^T, whose world angular velocity is omega_e = omega - R_e omega_d
(R_e' = S(omega_e) R_e), the orientation error is the vector part of R_e's skew part,

    z1_o  = vee(R_e - R_e^T) / 2                 (= sin(theta) n for a rotation theta about n)
    z1_o' = E(R_e) omega_e,     E(R_e) = (tr(R_e) I - R_e) / 2

because vee(S(w) A + A^T S(w)) = (tr(A) I - A) w for any matrix A. The angular Jacobian J_w
carries no unknown length, so omega = J_w q' exactly and

    z1_o' = E J_w q' - E R_e omega_d      so  J_task,o = E J_w,  r_o = E R_e omega_d,
    r_o'  = E' R_e omega_d + E R_e' omega_d + E R_e omega_d',   E' = (tr(R_e') I - R_e') / 2,
    J_task,o' = E' J_w + E J_w'

all from measured signals (omega_e from the measured omega), no joint acceleration (Remark 5).
The kinematic regressor's orientation rows are zero (Y_k th_k~ has no orientation part), and
1/2 |z1|^2 in V2 (eq. 14) is 1/2 (|z1_p|^2 + sin^2 theta). E(R_e) has the eigenvalue cos(theta)
along the rotation axis, so the error map is valid while the orientation error stays below
90 degrees; there J_task loses rank and the run stops as a singular J_hat would.

Units of the orientation rows. z1 mixes metres and radians, so every orientation row is
weighted by a length l (`ORIENTATION_SCALE`, m/rad): z1_o = l vee(R_e - R_e^T)/2, and E, E'
above carry the same factor. This is a change of units of the task (the derivation is
unchanged): an orientation error of 0.01 rad counts as a 1 mm position error. Without it, the
angular rows (about 1 rad/s per rad/s) would dominate beta J^T J on light wrist joints, and
the default-gain rule's step-stability cap would lower every joint gain to serve them.

Subsets of the rotation axes (`--task xyrz`, `xyzrz`, `rxry`, ...). The measured and desired
signals are those of the full pose task (omega and J_w keep their three rows); the task keeps
only some orientation rows, so m_task = m_position + (number of rotation axes), and the
derivation is unchanged as long as z1_o' = G omega_e for a known G (then J_task,o = G J_w,
r_o = G R_e omega_d, r_o' = G' R_e omega_d + G R_e' omega_d + G R_e omega_d').

- Two rotation axes (world axes a, b; c the third): the rows a, b of the three-axis error,
  z1_o = P vee(R_e - R_e^T)/2, G = P E. Within the 90 degree region they vanish exactly when
  R_e is a rotation about the untracked world axis c (the skew part of R_e is along c): e.g.
  `rxry` keeps the tool's tilt and leaves its heading free.
- One rotation axis a (a planar arm's or a SCARA's yaw): the twist angle of R_e about the world
  axis a, theta_a = 2 atan2(a . sigma, D) with sigma = vee(R_e - R_e^T)/2, D = (1 + tr R_e)/2
  (the quaternion form 2 atan2(a . v, w), both scaled by 2w > 0). On a rotation about a it is
  the rotation angle itself; its zero set is the rotations about axes perpendicular to a. Its
  rate: D' = -omega_e . sigma and sigma' = E omega_e give theta_a' = g . omega_e with
  g = 2 (D E^T a + (a . sigma) sigma) / ((a . sigma)^2 + D^2) (= a on a rotation about a), and
  g' follows from the same rates. Valid below half a turn (D > 0).

Measurement and Reference of a pose task: x, x_d hold the position rows (m_p entries);
dx, dx_d, ddx_d hold the velocity-level rows [position rows; omega] (m = m_p + 3 entries, the
rows of J); `rotation` holds R (measurement) or R_d (reference), and the reference's angular
acceleration is the last three entries of ddx.

Units: m, m/s, rad, rad/s.
"""

from __future__ import annotations

import numpy as np

# m/rad: the weight of the orientation rows of a pose task (see the module docstring).
ORIENTATION_SCALE = 0.1


class PositionTask:
    """The paper's task: z1 = x - x_d, J_task = J_hat (no extra work per step)."""

    orientation = False
    rotation_axes = ""

    def __init__(self, m: int) -> None:
        self.m = self.m_position = self.m_task = int(m)

    @staticmethod
    def kinematic_rows(Y_k):
        """Y_k's rows of the task (all of them)."""
        return Y_k

    def errors(self, measurement, reference):
        """(z1, z1', r, r', aux): eq. 7, the measured z1', the desired rate x_d' and x_d''."""
        return (measurement.x - reference.x, measurement.dx - reference.dx, reference.dx,
                reference.ddx, None)

    @staticmethod
    def jacobian(J, J_rate, aux):
        return J, J_rate

    @staticmethod
    def jacobian_only(J, measurement, reference):
        return J


def _vee_skew_part(R: np.ndarray) -> np.ndarray:
    """vee(R - R^T) / 2."""
    return 0.5 * np.array((R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]))


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array(((0.0, -w[2], w[1]), (w[2], 0.0, -w[0]), (-w[1], w[0], 0.0)))


def _error_map(R_e: np.ndarray) -> np.ndarray:
    """E(R_e) = (tr(R_e) I - R_e) / 2."""
    E = -0.5 * R_e
    half_trace = 0.5 * (R_e[0, 0] + R_e[1, 1] + R_e[2, 2])
    for i in range(3):  # entry by entry: the compiled backend's symbols go through as numbers
        E[i, i] += half_trace
    return E


def _rotation_error(measurement, reference, o):
    """(R_e = R R_d^T, omega_d, omega_e = omega - R_e omega_d, R_e' = [omega_e]x R_e) of a pose
    measurement against its reference; o: the angular rows of x'."""
    R_e = measurement.rotation @ reference.rotation.T
    omega_d = reference.dx[o]
    omega_e = measurement.dx[o] - R_e @ omega_d
    return R_e, omega_d, omega_e, _skew(omega_e) @ R_e


def _pose_errors(p, o, measurement, reference, rotation, value, M, M_rate):
    """(z1, z1', r, r') of a pose task whose orientation rows are `value` with rate M omega_e
    (M: the full task's E or a subset's G, and its rate M', both scaled): the position rows
    p as on a position task, r = M R_e omega_d and r' its derivative."""
    R_e, omega_d, omega_e, R_e_rate = rotation
    R_e_omega_d = R_e @ omega_d
    z1 = np.concatenate((measurement.x - reference.x, value))
    dz1 = np.concatenate((measurement.dx[p] - reference.dx[p], M @ omega_e))
    r = np.concatenate((reference.dx[p], M @ R_e_omega_d))
    dr = np.concatenate((
        reference.ddx[p],
        M_rate @ R_e_omega_d + M @ (R_e_rate @ omega_d) + M @ (R_e @ reference.ddx[o]),
    ))
    return z1, dz1, r, dr


class PoseTask:
    """Position rows (m_p) followed by the three orientation rows (see the module docstring),
    weighted by `scale` (m/rad). `m` counts the velocity rows (m_p + 3: the measurement's
    x' and the Jacobian's rows); `rotation_axes` the world rotation axes tracked ("xyz";
    "z" or "xy" for a subset: `SubsetPoseTask`), `m_task` the task's rows."""

    orientation = True
    rotation_axes = "xyz"

    def __init__(self, m: int, scale: float = ORIENTATION_SCALE) -> None:
        self.scale = float(scale)
        self.m = int(m)
        self.m_position = self.m - 3
        self.m_task = self.m
        self._p = slice(0, self.m_position)
        self._o = slice(self.m_position, self.m)

    @staticmethod
    def kinematic_rows(Y_k):
        """Y_k's rows of the task (all of them; the orientation rows are zero)."""
        return Y_k

    def errors(self, measurement, reference):
        """(z1, z1', r, r', aux) with the orientation rows of the module docstring;
        aux = (E, E') for `jacobian`."""
        scale = self.scale
        rotation = _rotation_error(measurement, reference, self._o)
        R_e, _, _, R_e_rate = rotation
        E = scale * _error_map(R_e)
        E_rate = scale * _error_map(R_e_rate)
        return (*_pose_errors(self._p, self._o, measurement, reference, rotation,
                              scale * _vee_skew_part(R_e), E, E_rate), (E, E_rate))

    def jacobian(self, J, J_rate, aux):
        """(J_task, J_task'): orientation rows E J_w and E' J_w + E J_w'."""
        E, E_rate = aux
        o = self._o
        J_task, J_task_rate = J.copy(), J_rate.copy()
        J_task[o] = E @ J[o]
        J_task_rate[o] = E_rate @ J[o] + E @ J_rate[o]
        return J_task, J_task_rate

    def jacobian_only(self, J, measurement, reference):
        """J_task without rates (for logging and the Lyapunov function)."""
        R_e = measurement.rotation @ reference.rotation.T
        J_task = J.copy()
        J_task[self._o] = (self.scale * _error_map(R_e)) @ J[self._o]
        return J_task


_AXIS = {"x": 0, "y": 1, "z": 2}


class SubsetPoseTask(PoseTask):
    """Position rows and a subset (one or two) of the world rotation axes (module docstring:
    two axes keep those rows of the three-axis error, one axis its twist angle)."""

    def __init__(self, m: int, rotation_axes: str, scale: float = ORIENTATION_SCALE) -> None:
        super().__init__(m, scale)
        axes = str(rotation_axes)
        if not axes or len(set(axes)) != len(axes) or any(a not in _AXIS for a in axes) \
                or len(axes) == 3:
            raise ValueError(f"rotation axes {rotation_axes!r}: one or two of x, y, z")
        self.rotation_axes = "".join(sorted(axes))
        self._selected = [_AXIS[a] for a in self.rotation_axes]
        self.m_task = self.m_position + len(self._selected)
        self._axis = np.eye(3)[self._selected[0]]
        # the one-axis twist angle's atan2 (elementwise on one-entry arrays); the compiled
        # backend gives its copy of the task CasADi's
        self.arctan2 = np.arctan2

    def kinematic_rows(self, Y_k):
        """Y_k's task rows: the position rows and as many (zero) orientation rows as tracked."""
        return Y_k[:self.m_task]

    def _gradient_and_rate(self, R_e, omega_e, R_e_rate):
        """(G, G', sigma-row value): z1_o = scale * value, z1_o' = scale * G omega_e."""
        sigma = _vee_skew_part(R_e)
        E = _error_map(R_e)
        E_rate = _error_map(R_e_rate)
        if len(self._selected) == 2:
            rows = self._selected
            return E[rows], E_rate[rows], sigma[rows]
        # the scalars N, D, Q and their rates as one-entry arrays (the same operations): the
        # compiled backend's symbols then broadcast as numbers do
        a = self._axis[None, :]
        N = a @ sigma
        D = 0.5 * (1.0 + R_e[0:1, 0] + R_e[1:2, 1] + R_e[2:3, 2])
        Q = N * N + D * D
        sigma_rate = E @ omega_e
        N_rate = a @ sigma_rate
        D_rate = (-omega_e)[None, :] @ sigma
        Q_rate = 2.0 * (N * N_rate + D * D_rate)
        g = 2.0 * (D * (E.T @ a[0]) + N * sigma) / Q
        g_rate = 2.0 * (D_rate * (E.T @ a[0]) + D * (E_rate.T @ a[0]) + N_rate * sigma
                        + N * sigma_rate) / Q - g * (Q_rate / Q)
        return g[None, :], g_rate[None, :], 2.0 * self.arctan2(N, D)

    def errors(self, measurement, reference):
        """(z1, z1', r, r', aux) of the subset (module docstring); aux = (G, G') scaled."""
        scale = self.scale
        rotation = _rotation_error(measurement, reference, self._o)
        R_e, _, omega_e, R_e_rate = rotation
        G, G_rate, value = self._gradient_and_rate(R_e, omega_e, R_e_rate)
        G, G_rate = scale * G, scale * G_rate
        return (*_pose_errors(self._p, self._o, measurement, reference, rotation, scale * value,
                              G, G_rate), (G, G_rate))

    def jacobian(self, J, J_rate, aux):
        """(J_task, J_task'): position rows, then G J_w and G' J_w + G J_w'."""
        G, G_rate = aux
        p, o = self._p, self._o
        return (np.concatenate((J[p], G @ J[o])),
                np.concatenate((J_rate[p], G_rate @ J[o] + G @ J_rate[o])))

    def jacobian_only(self, J, measurement, reference):
        """J_task without rates (for logging and the Lyapunov function)."""
        R_e = measurement.rotation @ reference.rotation.T
        at_rest = np.zeros(3)  # no rates needed: G alone
        G, _, _ = self._gradient_and_rate(R_e, at_rest, _skew(at_rest) @ R_e)
        return np.concatenate((J[self._p], self.scale * G @ J[self._o]))


def task_of(model):
    """The task of a ControlModel: a pose task when it says `orientation` (its last three
    Jacobian rows are angular; `rotation_axes` may name a subset of them), else the paper's
    position task."""
    m = int(model.m)
    if not getattr(model, "orientation", False):
        return PositionTask(m)
    axes = getattr(model, "rotation_axes", "xyz") or "xyz"
    return PoseTask(m) if len(axes) == 3 else SubsetPoseTask(m, axes)


def orientation_error_angle(R: np.ndarray, R_d: np.ndarray, rotation_axes: str = "xyz") -> float:
    """The orientation error (rad) of R against R_d on the tracked world rotation axes: the
    angle of R R_d^T (all three, from its trace, robust near 0 and pi); for one axis a the
    absolute twist angle about a; for two axes the angle of the swing left once the twist
    about the untracked axis c is removed, 2 atan2(|sigma - (c . sigma) c|,
    sqrt(D^2 + (c . sigma)^2)) (module docstring's sigma, D)."""
    R_e = R @ R_d.T
    sigma = _vee_skew_part(R_e)
    if len(rotation_axes) == 3:
        cosine = 0.5 * (R_e[0, 0] + R_e[1, 1] + R_e[2, 2] - 1.0)
        return float(np.arctan2(float(np.linalg.norm(sigma)), cosine))
    D = 0.5 * (1.0 + R_e[0, 0] + R_e[1, 1] + R_e[2, 2])
    if len(rotation_axes) == 1:
        return float(abs(2.0 * np.arctan2(sigma[_AXIS[rotation_axes]], D)))
    (free,) = set("xyz") - set(rotation_axes)
    along = sigma[_AXIS[free]]
    across = np.sqrt(max(float(sigma @ sigma) - along * along, 0.0))
    return float(2.0 * np.arctan2(across, np.sqrt(D * D + along * along)))
