"""Physical validity of a URDF, checked on its text before Pinocchio parses it (so a bad link
is named in one line instead of a traceback from the parser) and on the loaded model: masses,
inertias (positive definite, triangle inequality), joint limits, mimic joints, and that every
joint moves some mass.

Units: kg, kg m^2, rad or m.
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adaptive_tracking.exceptions import PhysicallyInvalidModelError

# Tolerances of the inertia checks: relative to the largest principal moment, with an absolute
# floor (kg m^2) so that an inertia of round-off size (icub's 1e-35) counts as zero. CAD exports
# round their inertias, and physical limits (a point mass, a thin rod) sit exactly on the edge.
_INERTIA_RELATIVE_TOLERANCE = 1e-9
_INERTIA_ABSOLUTE_TOLERANCE = 1e-12


def _number(element, attribute: str, default: float = 0.0) -> float | None:
    """Float value of an XML attribute; None when it does not parse (urdfdom reports that)."""
    if element is None:
        return default
    text = element.get(attribute)
    if text is None:
        return default
    try:
        return float(text)
    except ValueError:
        return None


@dataclass(frozen=True)
class UrdfFacts:
    """What the URDF text says that Pinocchio's model does not keep: mimic joints (URDF names,
    with the joint each follows), the joint types, and warnings about links whose inertia is not
    physically realisable but leaves the dynamics well posed (the triangle inequality)."""

    mimic: dict[str, str]
    joint_types: dict[str, str]
    warnings: tuple[str, ...] = ()


def read_urdf_facts(urdf_path: Path) -> UrdfFacts | None:
    """Check the physical validity of a URDF's links and joints (module docstring) and return
    its mimic joints; None when the text is not parsable XML (Pinocchio then names the problem).

    Refused (PhysicallyInvalidModelError naming the first bad link or joint): a negative or
    non-finite mass or inertia, a principal moment below zero, a lower limit above the upper one.
    A zero mass is fine here (a link that only carries a frame; where mass is needed, the mass
    matrix check after loading names the joint). The triangle inequality of the principal moments
    (I1 + I2 >= I3) is broken by many vendor URDFs (pybullet's xArm6 by 13 %, the Allegro hand,
    PR2, Romeo...) while M(q) stays positive definite, so it gives one warning line, not a refusal.
    """
    try:
        root = ElementTree.parse(urdf_path).getroot()
    except (ElementTree.ParseError, OSError):
        return None
    triangle: list[tuple[str, float]] = []
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        name = link.get("name", "?")
        mass = _number(inertial.find("mass"), "value")
        inertia_element = inertial.find("inertia")
        values = [_number(inertia_element, key) for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")]
        if mass is None or any(v is None for v in values):
            continue  # unparsable numbers: urdfdom's message names them
        ixx, ixy, ixz, iyy, iyz, izz = values
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        if not np.isfinite(mass) or not np.all(np.isfinite(inertia)):
            raise PhysicallyInvalidModelError(f"{urdf_path}: link {name!r} has a non-finite mass or inertia")
        if mass < 0.0:
            raise PhysicallyInvalidModelError(f"{urdf_path}: link {name!r} has a negative mass ({mass:g} kg)")
        principal = np.linalg.eigvalsh(inertia)
        tolerance = max(_INERTIA_RELATIVE_TOLERANCE * float(np.abs(principal).max()),
                        _INERTIA_ABSOLUTE_TOLERANCE)
        moments = ", ".join(f"{p:.6g}" for p in principal)
        if principal[0] < -tolerance:
            raise PhysicallyInvalidModelError(
                f"{urdf_path}: link {name!r} has an inertia that is not positive definite "
                f"(principal moments {moments} kg m^2)"
            )
        excess = principal[2] - principal[0] - principal[1]
        if excess > tolerance:
            triangle.append((name, excess / principal[2]))
    mimic: dict[str, str] = {}
    joint_types: dict[str, str] = {}
    for joint in root.iter("joint"):
        name = joint.get("name", "?")
        kind = joint.get("type", "")
        joint_types[name] = kind
        element = joint.find("mimic")
        if element is not None:
            mimic[name] = element.get("joint", "?")
        if kind in ("revolute", "prismatic"):
            limit = joint.find("limit")
            lower, upper = _number(limit, "lower"), _number(limit, "upper")
            if lower is not None and upper is not None and lower > upper:
                raise PhysicallyInvalidModelError(
                    f"{urdf_path}: joint {name!r} has its lower limit above its upper one "
                    f"({lower:g} > {upper:g})"
                )
    warnings = []
    if triangle:
        worst = max(fraction for _, fraction in triangle)
        warnings.append(
            f"{urdf_path.name}: the inertia of link(s) {', '.join(n for n, _ in triangle)} breaks "
            f"the triangle inequality (largest principal moment above the sum of the other two, by "
            f"up to {100 * worst:.3g} %): not physically realisable, used as given"
        )
    return UrdfFacts(mimic=mimic, joint_types=joint_types, warnings=tuple(warnings))


def check_every_joint_moves_mass(model, urdf_path: Path) -> None:
    """Refuse a model whose mass matrix is singular because a joint moves nothing at all (every
    link it carries is massless): M_ii = 0 for that joint at every configuration tried."""
    import pinocchio as pin

    from adaptive_tracking.model.joint_coordinates import JointCoordinates

    data = model.createData()
    configurations = np.vstack(
        [pin.neutral(model)[None, :], JointCoordinates(model).random_configurations(2, seed=0)]
    )
    diagonal = np.max(
        [np.diag(pin.crba(model, data, q).reshape(model.nv, model.nv)) for q in configurations],
        axis=0,
    )
    scale = max(float(np.abs(diagonal).max()), 1e-300)
    for k in range(1, model.njoints):
        joint = model.joints[k]
        if joint.nv and np.max(diagonal[joint.idx_v:joint.idx_v + joint.nv]) <= 1e-12 * scale:
            raise PhysicallyInvalidModelError(
                f"{urdf_path}: joint {model.names[k]!r} moves no mass (the links it carries are "
                "massless), so the mass matrix is singular: give them a mass or make the joint fixed"
            )
