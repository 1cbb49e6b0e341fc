"""Seeded random serial-chain URDFs for tests: random joint axes, placement rotations, fixed,
prismatic and continuous joints, physically valid random inertias and finite limits.

Reusable by any test (pytest puts tests/ on sys.path): `from random_chains import
random_chain_urdf, write_random_chain`. The task frame is the link `tool`, reached from the last
moving link through a fixed joint with a random offset, so both the placement and the frame-offset
parts of the kinematic parameters are exercised. Some placement components are exactly zero so
the "structured" kinematic mode has structure to find. Same seed -> same URDF text; with
`continuous_probability=0` (the default) the text is what it was before continuous joints existed,
so older tests keep their chains. `continuous_as_revolute=True` writes the same chain with every
continuous joint as a revolute one with limits +-pi (same draws): the two must agree.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

TOOL_FRAME = "tool"


def _rotation_matrix(rpy: np.ndarray) -> np.ndarray:
    roll, pitch, yaw = rpy
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _random_inertia(rng: np.random.Generator) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass kg, centre of mass m, rotational inertia about it kg m^2), triangle inequality kept."""
    mass = float(rng.uniform(0.3, 3.0))
    com = rng.uniform(-0.1, 0.1, 3)
    # Principal moments of a random box: always physically valid.
    sides = rng.uniform(0.03, 0.3, 3)
    principal = mass / 12.0 * np.array(
        [sides[1] ** 2 + sides[2] ** 2, sides[0] ** 2 + sides[2] ** 2, sides[0] ** 2 + sides[1] ** 2]
    )
    rotation = _rotation_matrix(rng.uniform(-np.pi, np.pi, 3))
    return mass, com, rotation @ np.diag(principal) @ rotation.T


def _axis(rng: np.random.Generator) -> np.ndarray:
    """A joint axis: half the time a signed coordinate axis, else a random unit vector."""
    if rng.random() < 0.5:
        axis = np.zeros(3)
        axis[rng.integers(3)] = rng.choice([-1.0, 1.0])
        return axis
    axis = rng.standard_normal(3)
    return axis / np.linalg.norm(axis)


def _placement(rng: np.random.Generator, rotate: bool) -> tuple[np.ndarray, np.ndarray]:
    xyz = rng.uniform(-0.3, 0.3, 3)
    xyz[rng.random(3) < 0.4] = 0.0  # exact zeros: structure for the "structured" mode
    rpy = rng.uniform(-np.pi, np.pi, 3) if rotate else np.zeros(3)
    return xyz, rpy


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def random_chain_urdf(
    seed: int,
    joints: int = 5,
    prismatic_probability: float = 0.25,
    fixed_probability: float = 0.25,
    rotation_probability: float = 0.6,
    name: str | None = None,
    continuous_probability: float = 0.0,
    continuous_as_revolute: bool = False,
) -> str:
    """URDF text of a seeded random serial chain with `joints` moving joints (revolute,
    continuous or prismatic), fixed joints inserted at random between them, and a `tool` frame
    at the end.

    At least one joint rotates. Limits: revolute +-pi rad, prismatic +-0.3 m, continuous none.
    Each rotating joint is continuous with probability `continuous_probability`.
    """
    rng = np.random.default_rng(seed)
    name = name or f"random_chain_{seed}"
    lines = ['<?xml version="1.0"?>', f'<robot name="{name}">', '  <link name="base"/>']
    parent = "base"
    kinds = ["prismatic" if rng.random() < prismatic_probability else "revolute"
             for _ in range(joints)]
    if "revolute" not in kinds:
        kinds[0] = "revolute"
    if continuous_probability > 0.0:  # no draw otherwise: older chains stay as they were
        kinds = ["continuous" if kind == "revolute" and rng.random() < continuous_probability
                 else kind for kind in kinds]
    link_count = 0

    def add_link(link: str) -> None:
        mass, com, inertia = _random_inertia(rng)
        lines.extend(
            [
                f'  <link name="{link}">',
                "    <inertial>",
                f'      <origin xyz="{_fmt(com)}" rpy="0 0 0"/>',
                f'      <mass value="{float(mass)!r}"/>',
                '      <inertia '
                + " ".join(
                    f'{key}="{float(inertia[i, j])!r}"'
                    for key, (i, j) in (("ixx", (0, 0)), ("ixy", (0, 1)), ("ixz", (0, 2)),
                                        ("iyy", (1, 1)), ("iyz", (1, 2)), ("izz", (2, 2)))
                )
                + "/>",
                "    </inertial>",
                "  </link>",
            ]
        )

    for index, kind in enumerate(kinds):
        if index > 0 and rng.random() < fixed_probability:
            link_count += 1
            link = f"link{link_count}"
            add_link(link)
            xyz, rpy = _placement(rng, rng.random() < rotation_probability)
            lines.extend(
                [
                    f'  <joint name="fixed{link_count}" type="fixed">',
                    f'    <parent link="{parent}"/>',
                    f'    <child link="{link}"/>',
                    f'    <origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>',
                    "  </joint>",
                ]
            )
            parent = link
        link_count += 1
        link = f"link{link_count}"
        add_link(link)
        xyz, rpy = _placement(rng, rng.random() < rotation_probability)
        limit = 0.3 if kind == "prismatic" else float(np.pi)
        written = "revolute" if kind == "continuous" and continuous_as_revolute else kind
        limit_line = (
            '    <limit effort="100.0" velocity="10.0"/>' if written == "continuous" else
            f'    <limit lower="{-limit!r}" upper="{limit!r}" effort="100.0" velocity="10.0"/>'
        )
        lines.extend(
            [
                f'  <joint name="joint{index + 1}" type="{written}">',
                f'    <parent link="{parent}"/>',
                f'    <child link="{link}"/>',
                f'    <origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>',
                f'    <axis xyz="{_fmt(_axis(rng))}"/>',
                limit_line,
                "  </joint>",
            ]
        )
        parent = link
    tool_offset = rng.uniform(-0.2, 0.2, 3)
    tool_offset[rng.random(3) < 0.3] = 0.0
    tool_rpy = rng.uniform(-np.pi, np.pi, 3)
    lines.extend(
        [
            f'  <link name="{TOOL_FRAME}"/>',
            '  <joint name="tool_joint" type="fixed">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{TOOL_FRAME}"/>',
            f'    <origin xyz="{_fmt(tool_offset)}" rpy="{_fmt(tool_rpy)}"/>',
            "  </joint>",
            "</robot>",
        ]
    )
    return "\n".join(lines) + "\n"


def write_random_chain(directory: str | Path, seed: int, **options) -> Path:
    """Write `random_chain_urdf(seed, **options)` to `directory/random_chain_<seed>.urdf`."""
    path = Path(directory) / f"random_chain_{seed}.urdf"
    path.write_text(random_chain_urdf(seed, **options))
    return path


def random_chain_model(seed: int, gravity=(0.0, 0.0, -9.81), **options):
    """(pin.Model, tool frame id) of a random chain, built from the URDF text."""
    import pinocchio as pin

    model = pin.buildModelFromXML(random_chain_urdf(seed, **options))
    model.gravity.linear = np.asarray(gravity, dtype=float)
    return model, model.getFrameId(TOOL_FRAME)
