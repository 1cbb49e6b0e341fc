"""The paper's 2-link free-floating space robot: Table 1, the parameters it implies (eq. 56),
its dynamically equivalent fixed-base arm, and the settings of the section-4 experiment.

Everything numeric is derived here from Table 1 by the virtual-manipulator formulas of
READING.md, never typed in: the kinematic parameters theta_k = (V0, V1, V2), the dynamic
parameters theta_d = (t1, ..., t6) of the reduced inertia H(q), and the link masses and centres
of mass of the equivalent planar 3R arm in `urdf/space_robot_2link.urdf`. SI units throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from adaptive_tracking.exceptions import ParameterError


@dataclass(frozen=True)
class SpaceRobotTable:
    """Physical parameters of the planar space robot (Table 1 of the paper).

    m_i in kg, I_i in kg m^2 (about the body's centre of mass, axis normal to the plane),
    a_i in m (joint i to the centre of mass of link i), b_i in m (that centre of mass to the
    next joint; b0 from the base's centre of mass to joint 1; b2 reaches the end effector).
    """

    m0: float = 40.0
    I0: float = 6.667
    b0: float = 0.5
    m1: float = 4.0
    I1: float = 0.333
    a1: float = 0.5
    b1: float = 0.5
    m2: float = 3.0
    I2: float = 0.25
    a2: float = 0.5
    b2: float = 0.5

    def __post_init__(self) -> None:
        for name in ("m0", "I0", "m1", "I1", "m2", "I2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ParameterError(f"space robot parameter {name} = {value!r} must be positive")
        for name in ("b0", "a1", "b1", "a2", "b2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ParameterError(f"space robot length {name} = {value!r} must be >= 0")

    @property
    def total_mass(self) -> float:
        """M = m0 + m1 + m2, kg."""
        return self.m0 + self.m1 + self.m2


TABLE1 = SpaceRobotTable()
"""Table 1 of the paper as printed."""


@dataclass(frozen=True)
class EquivalentArm:
    """The dynamically equivalent fixed-base planar 3R arm, pivoting at the system centre of
    mass (lengths in m, masses in kg, inertias in kg m^2 about each link's centre of mass).

    Joint 1 sits at V0 along link 0, joint 2 at V1 along link 1, the end effector at V2 along
    link 2; link i's centre of mass lies at `com_i` from its joint along its x axis. Link 0's
    mass never enters the dynamics (it stays at the fixed pivot, no gravity).
    """

    V0: float
    V1: float
    V2: float
    mass1: float
    mass2: float
    com1: float
    com2: float
    I0: float
    I1: float
    I2: float


def equivalent_arm_parameters(p: SpaceRobotTable = TABLE1) -> EquivalentArm:
    """Virtual-manipulator lengths and equivalent link masses (READING.md, section 2-link robot):
    V0 = m0 b0/M, V1 = ((m0+m1) b1 + m0 a1)/M, V2 = (M b2 + (m0+m1) a2)/M,
    m1' = m1 M^2/(m0 (m0+m1)), m2' = m2 M^2/((m0+m1) M), centres a1 m0/M and a2 (m0+m1)/M."""
    M = p.total_mass
    return EquivalentArm(
        V0=p.m0 * p.b0 / M,
        V1=((p.m0 + p.m1) * p.b1 + p.m0 * p.a1) / M,
        V2=(M * p.b2 + (p.m0 + p.m1) * p.a2) / M,
        mass1=p.m1 * M**2 / (p.m0 * (p.m0 + p.m1)),
        mass2=p.m2 * M**2 / ((p.m0 + p.m1) * M),
        com1=p.a1 * p.m0 / M,
        com2=p.a2 * (p.m0 + p.m1) / M,
        I0=p.I0,
        I1=p.I1,
        I2=p.I2,
    )


def paper_kinematic_parameters(p: SpaceRobotTable = TABLE1) -> np.ndarray:
    """theta_k = (V0, V1, V2) in m, eq. 56: x = sum_i V_i (cos(q0+..+qi), sin(q0+..+qi))."""
    arm = equivalent_arm_parameters(p)
    return np.array([arm.V0, arm.V1, arm.V2])


def paper_dynamic_parameters(p: SpaceRobotTable = TABLE1) -> np.ndarray:
    """theta_d = (t1, ..., t6), eq. 56, the coefficients of the reduced inertia

        H11 = t4 + 2 t1 c1 + 2 t2 c2 + 2 t3 c12,  H12 = t5 + t1 c1 + 2 t2 c2 + t3 c12,
        H13 = t6 + t2 c2 + t3 c12,  H22 = t5 + 2 t2 c2,  H23 = t6 + t2 c2,  H33 = t6,

    obtained by expanding the kinetic energy of the equivalent 3R arm (kg m^2):
    t1 = V0 (m1' r1 + m2' V1), t2 = m2' V1 r2, t3 = m2' V0 r2,
    t4 = I0 + I1 + I2 + m1' (V0^2 + r1^2) + m2' (V0^2 + V1^2 + r2^2),
    t5 = I1 + I2 + m1' r1^2 + m2' (V1^2 + r2^2), t6 = I2 + m2' r2^2 (r_i: centres of mass)."""
    e = equivalent_arm_parameters(p)
    r1, r2 = e.com1, e.com2
    return np.array(
        [
            e.V0 * (e.mass1 * r1 + e.mass2 * e.V1),
            e.mass2 * e.V1 * r2,
            e.mass2 * e.V0 * r2,
            e.I0 + e.I1 + e.I2 + e.mass1 * (e.V0**2 + r1**2)
            + e.mass2 * (e.V0**2 + e.V1**2 + r2**2),
            e.I1 + e.I2 + e.mass1 * r1**2 + e.mass2 * (e.V1**2 + r2**2),
            e.I2 + e.mass2 * r2**2,
        ]
    )


@dataclass(frozen=True)
class PaperExperiment:
    """Settings of the paper's section 4 (READING.md; Table 2; AJAC gains of its ref. [9]).

    Angles in rad, velocities in rad/s, lengths in m, torques in N m, times in s. Gains are
    scalars times identity of the right size (READING.md: AJAC's 2x2 diagonals read that way).
    Case 2 adds tau_d_i(t) = offset_i + amplitude_i trig_i(frequency_i t)
    + decay_amplitude_i exp(-decay_rate_i t), with trig = (cos, sin, sin).
    """

    q0: tuple[float, float, float] = (0.0, math.pi / 3.0, -2.0 * math.pi / 3.0)
    dq0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    circle_radius: float = 1.8  # x_d = 1.8 (cos t, sin t), eq. 54
    circle_angular_rate: float = 1.0  # rad/s
    circle_center: tuple[float, float] = (0.0, 0.0)
    duration: float = 40.0
    theta_k_hat0: tuple[float, float, float] = (0.8, 1.3, 1.5)  # eq. 55
    theta_d_hat0: tuple[float, ...] = (3.0, 1.0, 1.0, 20.0, 4.0, 1.0)  # eq. 55
    # ABTTC, Table 2
    mu0: float = 1.0
    nu0: float = 0.01
    gamma_k: float = 2.0
    gamma_d: float = 4.0
    alpha: float = 1.5
    beta: float = 15.0
    eta: float = 100.0
    # AJAC, section 4 (Cheah, Liu and Slotine 2006)
    ajac_k_v: float = 2.0
    ajac_k_p: float = 10.0
    ajac_k: float = 8.0
    ajac_l_k: float = 0.2
    ajac_l_d: float = 0.5
    ajac_alpha: float = 0.01
    # case-2 disturbance tau_d (N m), section 4.2
    disturbance_offset: tuple[float, float, float] = (20.0, 15.0, 15.0)
    disturbance_amplitude: tuple[float, float, float] = (5.0, 5.0, 5.0)
    disturbance_frequency: tuple[float, float, float] = (20.0, 30.0, 40.0)  # rad/s
    disturbance_trig: tuple[str, str, str] = ("cos", "sin", "sin")
    disturbance_decay_amplitude: tuple[float, float, float] = (5.0, 5.0, 5.0)
    disturbance_decay_rate: tuple[float, float, float] = (3.0, 2.0, 1.0)  # 1/s

    def desired_position(self, t: float) -> np.ndarray:
        """x_d(t), m (eq. 54)."""
        w = self.circle_angular_rate
        return np.asarray(self.circle_center) + self.circle_radius * np.array(
            [math.cos(w * t), math.sin(w * t)]
        )

    def disturbance_torque(self, t: float) -> np.ndarray:
        """Case 2's tau_d(t), N m, (3,)."""
        trig = {"cos": math.cos, "sin": math.sin}
        return np.array(
            [
                offset + amp * trig[kind](freq * t) + decay_amp * math.exp(-rate * t)
                for offset, amp, freq, kind, decay_amp, rate in zip(
                    self.disturbance_offset,
                    self.disturbance_amplitude,
                    self.disturbance_frequency,
                    self.disturbance_trig,
                    self.disturbance_decay_amplitude,
                    self.disturbance_decay_rate,
                )
            ]
        )


PAPER_EXPERIMENT = PaperExperiment()
"""The paper's section-4 experiment (both cases)."""
