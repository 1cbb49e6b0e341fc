"""Disturbances of a scenario, sized by the TRUE arm: the paper's eq. 57 (exactly, on the space
robot; on other arms rescaled joint by joint by effective inertia), constant or sinusoidal.

Units: N m (N for prismatic joints), s, rad/s.
"""

from __future__ import annotations

import numpy as np

from adaptive_tracking.io.choices import DISTURBANCE_KINDS
from adaptive_tracking.exceptions import ParameterError

# Effective inertias 1 / (M^-1)_ii (kg m^2) of the paper's space robot at its initial posture
# q = (0, pi/3, -2 pi/3): the yardstick that sizes the paper's disturbance on other arms.
PAPER_EFFECTIVE_INERTIA = np.array([7.55072746, 1.80132971, 0.92331238])
# Constant and sinusoidal disturbances as an equivalent joint acceleration (rad/s^2).
DISTURBANCE_ACCELERATION = 2.0
DISTURBANCE_FREQUENCY = 10.0  # rad/s


def effective_inertia(model, q: np.ndarray) -> np.ndarray:
    """1 / (M^-1)_ii (kg m^2): the inertia joint i feels with the other joints free."""
    import pinocchio as pin

    M = pin.crba(model, model.createData(), np.asarray(q, dtype=float))
    M = np.triu(M) + np.triu(M, 1).T
    return 1.0 / np.diag(np.linalg.inv(M))


class ScaledPaperDisturbance:
    """The paper's eq. 57 on an n-joint arm with the same severity as on the paper's robot:
    joint i gets component c = i mod 3 times I_eff,i / I_eff,paper,c (effective inertias), so it
    suffers the accelerations the paper's joint c suffered. N m."""

    def __init__(self, scale: np.ndarray) -> None:
        from adaptive_tracking.references.disturbances import PaperDisturbance

        self._paper = PaperDisturbance()
        self.scale = np.asarray(scale, dtype=float)
        self.n = int(self.scale.size)
        self._component = np.arange(self.n) % 3

    def __call__(self, t: float) -> np.ndarray:
        return self._paper(t)[self._component] * self.scale

    def sample_many(self, times) -> np.ndarray:
        """tau_d at each time (s), (T, n), N m: the paper's formula on the vector of times."""
        return self._paper.sample_many(times)[:, self._component] * self.scale

    def describe(self) -> dict:
        return {"disturbance": "paper (scaled by effective inertia)", "scale": self.scale.tolist(),
                "formula": "eq. 57 component (i mod 3) x I_eff,i / I_eff,paper,(i mod 3)"}


def make_disturbance(kind: str, robot_name: str, true_model, q_rest: np.ndarray):
    """None, or tau_d(t) (N m per joint) of `kind`, sized by the TRUE arm's effective inertias at
    the rest posture (a disturbance of the same relative severity on a 7 kg m^2 shoulder and a
    1e-4 kg m^2 wrist; sizing by effort limits would spin light wrists at thousands of rad/s^2):
    'paper' is eq. 57 itself on the paper's space robot, and on other arms eq. 57 rescaled as in
    ScaledPaperDisturbance; 'constant' is DISTURBANCE_ACCELERATION x I_eff; 'sine' that
    amplitude at DISTURBANCE_FREQUENCY."""
    from adaptive_tracking.references import disturbances

    if kind not in DISTURBANCE_KINDS:
        raise ParameterError(f"unknown disturbance {kind!r}: use {', '.join(DISTURBANCE_KINDS)}")
    if kind == "none":
        return None
    if kind == "paper" and robot_name == "space_robot_2link" and true_model.nv == 3:
        return disturbances.PaperDisturbance()
    inertia = effective_inertia(true_model, q_rest)
    if kind == "paper":
        return ScaledPaperDisturbance(inertia / PAPER_EFFECTIVE_INERTIA[np.arange(inertia.size) % 3])
    size = DISTURBANCE_ACCELERATION * inertia
    if kind == "constant":
        return disturbances.ConstantDisturbance(size)
    return disturbances.SinusoidalDisturbance(size, DISTURBANCE_FREQUENCY)
