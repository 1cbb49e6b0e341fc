"""The plant seam: what the simulator (and a user's own loop) needs from a true robot.

A plant holds the TRUTH (true inertias, payload, tool, lengths, friction, armature) and answers
four questions: where is the task point (`measure`), how does the robot accelerate under a
joint torque (`acceleration`), how does a configuration move along a velocity (`integrate`), and
what does the truth contain (`describe`). Pinocchio (`PinocchioPlant`) and MuJoCo
(`MujocoPlant`) are two implementations; the simulator's one RK4 step serves both, and it never
reaches into a plant's attributes beyond the ones below.

Coordinates: q is the Pinocchio configuration of the plant's model (nq entries: a continuous
joint is (cos, sin)); q' and every torque have nv = n entries. `joint_angles(q)` gives the
readable coordinates (n entries: rad or m) that logs store.

Units: m, m/s, rad, rad/s, N m (N for prismatic joints), kg m^2.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Plant(Protocol):
    """A true robot the closed loop drives."""

    n: int  # joints (generalized velocities)
    nq: int  # configuration entries (n unless continuous joints)
    m: int  # task dimension: rows of x' (position rows, then 3 angular rows on a pose task)
    m_position: int  # entries of x (m, or m - 3 on a pose task)
    orientation: bool  # a pose task: measure also gives the frame's rotation
    effort_limit: np.ndarray | None  # (n,) N m, or None: no saturation

    def measure(self, q: np.ndarray, dq: np.ndarray) -> tuple:
        """(x, x') of the TRUE task frame along the task axes (fresh arrays); on a pose task
        (x, [x'; omega], R) with the world angular velocity and rotation: the fields of
        `controllers.Measurement` after q and q'."""
        ...

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """The actuator torque after the effort limits."""
        ...

    def acceleration(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q'' under the joint torque tau (actuator after saturation, plus any external
        disturbance); the plant adds its own friction, damping and armature."""
        ...

    def integrate(self, q: np.ndarray, displacement: np.ndarray) -> np.ndarray:
        """The configuration reached from q along the tangent displacement (n,) (q' dt):
        `pin.integrate`, which is q + displacement when nq == n."""
        ...

    def joint_angles(self, q: np.ndarray) -> np.ndarray:
        """Readable joint coordinates (n,) of configuration q (rad or m)."""
        ...

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """True M(q) (n, n), symmetric, armature included (for the Lyapunov monitor)."""
        ...

    def describe(self) -> dict:
        """JSON-safe description of what the truth contains (engine, payload, friction, ...)."""
        ...
