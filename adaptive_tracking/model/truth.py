"""The TRUE robot of a scenario (a model edit, so it lives in the model layer; scenarios, plants
and the URDF writer all build on it): the nominal Pinocchio model plus a payload (a solid sphere of
`payload_mass` kg) rigidly held at a tool tip `tool_offset` (m, in the task frame) beyond the task
frame, optionally with seeded perturbations of the link lengths.

The plant is edited through Pinocchio's model API (a deep copy of the nominal `pin.Model`:
payload inertia added to the parent joint's inertia, a new frame for the tool tip, joint
placements scaled), not by rewriting the URDF: the nominal model already has its
fixed links merged and its locked joints removed, so editing it keeps the joint tree identical to
the controller's model by construction (the base-parameter maps apply unchanged), is exact (no
float formatting round trip), and costs microseconds. `adaptive_tracking.model.urdf_edit` writes the
same truth as a URDF (lxml), and tests/test_urdf_edit.py checks the two agree.

Units: SI (m, kg, kg m^2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.model.payload import PAYLOAD_RADIUS, payload_inertia

__all__ = ["PAYLOAD_RADIUS", "TOOL_TIP_FRAME", "TruePlant", "build_true_plant",
           "default_tool_direction", "parse_vector3", "payload_inertia", "scale_lengths",
           "support_joints"]

TOOL_TIP_FRAME = "true_tool_tip"


@dataclass
class TruePlant:
    """The truth: a Pinocchio model (payload merged) and its task point (the tool tip)."""

    model: Any  # pinocchio.Model
    frame_id: int  # the tool-tip frame in `model`
    task_rows: np.ndarray
    payload_mass: float  # kg
    tool_offset: np.ndarray  # (3,) m, in the nominal task frame
    length_factors: np.ndarray  # multiplicative factors of the support's joint placements
    effort_limit: np.ndarray  # (n,) N m (or N), from the URDF

    @property
    def n(self) -> int:
        return int(self.model.nv)


def parse_vector3(text: str | tuple | list | np.ndarray, what: str) -> np.ndarray:
    """'x,y,z' (or a 3-sequence) as a finite (3,) array; ParameterError naming `what`."""
    values = text.split(",") if isinstance(text, str) else list(np.asarray(text).ravel())
    try:
        vector = np.array([float(v) for v in values], dtype=float)
    except ValueError as error:
        raise ParameterError(f"bad {what} {text!r}: expected three numbers x,y,z") from error
    if vector.shape != (3,) or not np.all(np.isfinite(vector)):
        raise ParameterError(f"bad {what} {text!r}: expected three finite numbers x,y,z")
    return vector


def support_joints(model, frame_id: int) -> list[int]:
    """Joints from the root to the task frame's parent (universe excluded), root first."""
    parent = model.frames[frame_id].parentJoint
    return [int(j) for j in model.supports[parent]][1:]


def scale_lengths(model, frame_id: int, factors: np.ndarray) -> None:
    """Scale the translations of the support's joint placements (factors[:-1]) and of the task
    frame's offset (factors[-1]) in place."""
    joints = support_joints(model, frame_id)
    for joint, factor in zip(joints, factors[:-1]):
        placement = model.jointPlacements[joint].copy()
        placement.translation = placement.translation * factor
        model.jointPlacements[joint] = placement
    frame = model.frames[frame_id]
    placement = frame.placement.copy()
    placement.translation = placement.translation * factors[-1]
    frame.placement = placement
    model.frames[frame_id] = frame


def default_tool_direction(loaded) -> np.ndarray:
    """Unit vector (in the task frame) pointing away from the task frame's parent joint: the
    natural axis of a tool held by the task frame (z for panda and ur5, x for z1 and the space
    robot); z when the frame sits on its joint's origin."""
    placement = loaded.model.frames[loaded.frame_id].placement
    outward = placement.rotation.T @ placement.translation
    norm = float(np.linalg.norm(outward))
    return outward / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])


def build_true_plant(
    loaded,
    payload_mass: float = 0.0,
    tool_offset: np.ndarray | tuple = (0.0, 0.0, 0.0),
    length_perturbation: float = 0.0,
    seed: int = 0,
) -> TruePlant:
    """The true robot: nominal model + payload sphere at the tool tip + perturbed lengths.

    `payload_mass` kg at `tool_offset` (m, expressed in the nominal task frame) beyond the task
    frame; `length_perturbation` f scales each support joint placement (and the task frame's
    offset) by a seeded factor in [1 - f, 1 + f]. The payload's spatial inertia, expressed in the
    parent joint's frame (`Inertia.se3Action` of the tool-tip placement), is added to that
    joint's inertia, exactly as a rigidly held body would be merged by the URDF parser.
    """
    import pinocchio as pin

    if not np.isfinite(payload_mass) or payload_mass < 0:
        raise ParameterError(f"payload mass must be >= 0 kg, got {payload_mass}")
    if not 0 <= length_perturbation < 1:
        raise ParameterError(f"length perturbation must be in [0, 1), got {length_perturbation}")
    offset = parse_vector3(tool_offset, "tool offset")
    model = pin.Model(loaded.model)  # deep copy: the nominal model stays untouched
    rng = np.random.default_rng([seed, 0x7A0E])
    joints = support_joints(model, loaded.frame_id)
    factors = 1.0 + rng.uniform(-length_perturbation, length_perturbation, len(joints) + 1)
    scale_lengths(model, loaded.frame_id, factors)
    task_frame = model.frames[loaded.frame_id]
    parent = task_frame.parentJoint
    tip_in_parent = task_frame.placement * pin.SE3(np.eye(3), offset)
    tip_frame = pin.Frame(TOOL_TIP_FRAME, parent, loaded.frame_id, tip_in_parent,
                          pin.FrameType.OP_FRAME)
    tip_id = model.addFrame(tip_frame, False)
    if payload_mass > 0:
        model.inertias[parent] = model.inertias[parent] + payload_inertia(payload_mass).se3Action(
            tip_in_parent
        )
    return TruePlant(
        model=model,
        frame_id=int(tip_id),
        task_rows=np.asarray(loaded.task_rows, dtype=int).copy(),
        payload_mass=float(payload_mass),
        tool_offset=offset,
        length_factors=factors,
        effort_limit=np.array(model.effortLimit, dtype=float).copy(),
    )
