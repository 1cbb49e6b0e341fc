"""The physical free-floating space robot (base and two links, Table 1) as a Pinocchio model.

`urdf/space_robot_2link_floating.urdf` is loaded with a planar root joint
(`pin.JointModelPlanar()`: nq = 4 as x, y, cos, sin; nv = 3), so its configuration is
(x_base, y_base, cos q0, sin q0, q1, q2) with (x_base, y_base) the base's centre of mass in m.
It serves two purposes: cross-checking the equivalent fixed-base arm (their reduced dynamics
agree, see tests/test_space_robot.py) and drawing the real robot in replays, whose base drifts
as the arm moves so that the system's centre of mass stays at the origin (zero momentum).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.space_robot.parameters import TABLE1, SpaceRobotTable

FLOATING_URDF_NAME = "space_robot_2link_floating.urdf"


def floating_urdf_path() -> Path:
    """Path of the floating-base URDF in the project's urdf/ folder."""
    from adaptive_tracking.model.robots import project_urdf_dir

    return project_urdf_dir() / FLOATING_URDF_NAME


def floating_robot_models(urdf_path: str | Path | None = None):
    """(pin.Model, visual pin.GeometryModel) of the physical robot with a planar root joint.

    nq = 6, nv = 5; no gravity (the robot floats in orbit)."""
    import pinocchio as pin

    from adaptive_tracking.exceptions import RobotLoadError

    path = Path(urdf_path) if urdf_path is not None else floating_urdf_path()
    if not path.is_file():
        raise RobotLoadError(f"floating space-robot URDF not found: {path}")
    try:
        model = pin.buildModelFromUrdf(str(path), pin.JointModelPlanar())
        visual = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.VISUAL)
    except (ValueError, RuntimeError, OSError) as error:
        raise RobotLoadError(f"{path}: not a valid URDF ({str(error).strip()[:200]})") from error
    model.gravity.linear = np.zeros(3)
    return model, visual


def base_position(q_equivalent: np.ndarray, table: SpaceRobotTable = TABLE1) -> np.ndarray:
    """Position (m) of the base's centre of mass that puts the system's centre of mass at the
    origin, for equivalent-arm configurations (3,) or (T, 3) -> (2,) or (T, 2).

    From m0 r0 + m1 r1 + m2 r2 = 0 with r1 = r0 + b0 e0 + a1 e1, r2 = r1 + b1 e1 + a2 e2
    (e_i the unit vector at absolute angle q0 + .. + qi):
    r0 = -[(m1 + m2) b0 e0 + ((m1 + m2) a1 + m2 b1) e1 + m2 a2 e2] / M."""
    q = np.asarray(q_equivalent, dtype=float)
    if q.shape[-1] != 3:
        raise ParameterError(f"space-robot configuration must have 3 entries, got shape {q.shape}")
    p = table
    s = np.cumsum(q, axis=-1)
    lever = np.array(
        [(p.m1 + p.m2) * p.b0, (p.m1 + p.m2) * p.a1 + p.m2 * p.b1, p.m2 * p.a2]
    ) / p.total_mass
    return -np.stack([np.cos(s) @ lever, np.sin(s) @ lever], axis=-1)


def floating_configuration(
    q_equivalent: np.ndarray, table: SpaceRobotTable = TABLE1
) -> np.ndarray:
    """Configuration(s) of the floating model for equivalent-arm configuration(s)
    q = (q0, q1, q2) (rad): (3,) -> (6,), (T, 3) -> (T, 6), as
    (x_base, y_base, cos q0, sin q0, q1, q2) with the system centre of mass at the origin."""
    q = np.asarray(q_equivalent, dtype=float)
    position = base_position(q, table)
    return np.concatenate(
        [position, np.cos(q[..., :1]), np.sin(q[..., :1]), q[..., 1:]], axis=-1
    )
