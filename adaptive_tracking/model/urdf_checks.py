"""Physical validity of a URDF, checked on its text before Pinocchio parses it (so a bad link
is named in one line instead of a traceback from the parser) and on the loaded model: masses,
inertias (positive definite, triangle inequality), joint limits, mimic joints, and that every
joint moves some mass; and the one repair offered (`repair_link_inertias`, the `--repair-inertia`
option): an inertia that breaks the triangle inequality gets its smallest principal moment
raised until it holds, so that MuJoCo (which refuses such inertias) and Pinocchio simulate the
same, physically realisable robot.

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


def _link_inertia(link):
    """(inertial element, 3x3 rotational inertia about the COM in the inertial frame) of a URDF
    <link> (ElementTree or lxml element), or None when it has none or its numbers do not parse."""
    inertial = link.find("inertial")
    if inertial is None or inertial.find("inertia") is None:
        return None
    values = [_number(inertial.find("inertia"), key)
              for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")]
    if any(v is None for v in values) or not np.all(np.isfinite(values)):
        return None
    ixx, ixy, ixz, iyy, iyz, izz = values
    return inertial, np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def triangle_repair(inertia: np.ndarray) -> np.ndarray | None:
    """The inertia (kg m^2) with its smallest principal moment raised to I3 - I2 (the smallest
    change that satisfies I1 + I2 >= I3, principal axes kept), or None when it already holds
    within the module's tolerance (or is not positive semi-definite: refused elsewhere)."""
    principal, axes = np.linalg.eigh(inertia)
    tolerance = max(_INERTIA_RELATIVE_TOLERANCE * float(np.abs(principal).max()),
                    _INERTIA_ABSOLUTE_TOLERANCE)
    if principal[0] < -tolerance or principal[2] - principal[0] - principal[1] <= tolerance:
        return None
    repaired = principal.copy()
    repaired[0] = principal[2] - principal[1]
    return axes @ np.diag(repaired) @ axes.T


def repair_link_inertias(root) -> list[tuple[str, float, float]]:
    """Repair, in place, every <link> inertia of a parsed URDF `root` (ElementTree or lxml)
    that breaks the triangle inequality (`triangle_repair`); returns (link, smallest principal
    moment before, after) per repaired link, kg m^2."""
    repaired = []
    for link in root.iter("link"):
        found = _link_inertia(link)
        if found is None:
            continue
        inertial, inertia = found
        fixed = triangle_repair(inertia)
        if fixed is None:
            continue
        element = inertial.find("inertia")
        for key, (i, j) in (("ixx", (0, 0)), ("ixy", (0, 1)), ("ixz", (0, 2)),
                            ("iyy", (1, 1)), ("iyz", (1, 2)), ("izz", (2, 2))):
            element.set(key, repr(float(fixed[i, j])))
        before, after = np.linalg.eigvalsh(inertia)[0], np.linalg.eigvalsh(fixed)[0]
        repaired.append((link.get("name", "?"), float(before), float(after)))
    return repaired


def repaired_urdf_text(urdf_path: Path) -> tuple[str, tuple[str, ...]]:
    """The URDF's text with `repair_link_inertias` applied, and one line saying what changed
    (empty when nothing needed it)."""
    tree = ElementTree.parse(urdf_path)
    repaired = repair_link_inertias(tree.getroot())
    return ElementTree.tostring(tree.getroot(), encoding="unicode"), repair_notes(urdf_path, repaired)


def repair_notes(urdf_path: Path, repaired) -> tuple[str, ...]:
    """One line naming the links `repair_link_inertias` changed (or none)."""
    if not repaired:
        return ()
    changes = ", ".join(f"{name} {before:.4g} -> {after:.4g}" for name, before, after in repaired)
    return (f"{Path(urdf_path).name}: --repair-inertia raised the smallest principal moment "
            f"(kg m^2) of link(s) {changes} to satisfy the triangle inequality",)


def triangle_breaking_links(root) -> list[tuple[str, float]]:
    """(link, relative excess (I3 - I1 - I2) / I3) of every <link> of a parsed URDF that breaks
    the triangle inequality."""
    found = []
    for link in root.iter("link"):
        entry = _link_inertia(link)
        if entry is None or triangle_repair(entry[1]) is None:
            continue
        principal = np.linalg.eigvalsh(entry[1])
        found.append((link.get("name", "?"), float((principal[2] - principal[0] - principal[1])
                                                   / principal[2])))
    return found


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
