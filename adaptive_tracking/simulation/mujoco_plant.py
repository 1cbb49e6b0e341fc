"""The MuJoCo implementation of the plant seam (`simulation.protocol.Plant`): the same truth as
`PinocchioPlant` (URDF, payload, tool, perturbed lengths, friction, armature), simulated by an
independent physics engine (PyPI `mujoco`, the optional extra `adaptive_tracking[mujoco]`).

Conversion (`mujoco_model_from_urdf`): the TRUE robot's URDF (`urdf_edit.write_true_plant_urdf`
of the scenario's `TruePlant`: tool tip link, payload link, scaled joint origins) is imported by
MuJoCo's own URDF parser after three edits with lxml:
- visual and collision geometry removed (its `package://` meshes do not resolve in MuJoCo, and a
  controller study needs no contacts);
- locked joints (every joint the Pinocchio truth locks, `LoadedRobot.locked_joints`: the spec's
  `locked_joints`, e.g. the panda's fingers, mimic or not, and those locked automatically off
  the task chain, e.g. pybullet's panda fingers) made fixed at their reference value, as
  Pinocchio's `buildReducedModel` does;
- a link inertia that breaks the triangle inequality (I1 + I2 >= I3, which MuJoCo refuses and
  Pinocchio accepts) refused in one line naming the links, or, with the robot's
  `repair_inertia` (`--repair-inertia`), repaired as Pinocchio's model of the same spec was
  (`urdf_checks.repair_link_inertias`: the smallest principal moment raised to I3 - I2);
- `<mujoco><compiler discardvisual="true" fusestatic="false" balanceinertia="false"
  inertiafromgeom="false"/></mujoco>`: by default MuJoCo merges fixed bodies (the tool tip would
  disappear) and may alter inertias; with these the inertias are the URDF's, to rounding.
Then gravity is the Pinocchio model's, the timestep 1 ms with RK4 (only for a user who steps the
MjModel: this plant never calls mj_step), contacts and joint limits are disabled (the Pinocchio
truth has neither: the URDF's ranges become a limit constraint in MuJoCo), warm start is off, so
that q'' is a function of (q, q', tau) alone, not of the previous call, and the constraint
solver's tolerance is 1e-12 instead of 1e-8: at the default, MuJoCo's Newton solver stops one
step short of the frictionloss solution at some stick-slip transitions (~1e-10 in q''), which a
closed loop with Coulomb friction amplifies to 3e-9 m within 1.5 s; at 1e-12 it lands on the
exact solution and the two plants agree to 1e-15 m over 3 s.

Joints are matched by name to the Pinocchio truth (order, qpos and qvel addresses); a Pinocchio
continuous joint (cos, sin) is a MuJoCo hinge angle atan2(sin, cos). The task point is the body
of the URDF link `tool_tip`; its world position and the linear part of its body Jacobian times q'
are the measurement, and on a pose task also its world rotation (xmat) and world angular
velocity (the rotational part of the body Jacobian times q'), as the Pinocchio plant's
LOCAL_WORLD_ALIGNED velocity gives them.

Physics per call: `acceleration` sets qpos, qvel and qfrc_applied = tau and runs `mj_forward`;
q'' is `qacc`: M^-1 (tau - bias + passive damping + constraint forces), armature in M.
Friction, damping and armature come from a `JointFriction`, resolved on the Pinocchio truth
exactly as `PinocchioPlant` does, and written into the MjModel's `dof_frictionloss`,
`dof_damping` and `dof_armature` (MuJoCo's importer had put the URDF's damping and friction
there; they are overwritten by the resolved values either way). Coulomb friction "soft" is
MuJoCo's own `frictionloss` constraint with its softness set explicitly to the values the
Pinocchio plant reproduces; "tanh" is applied as a joint torque, frictionloss off.

`mujoco_mass_matrix_residual` and `mujoco_bias_residual` compare MuJoCo's M and bias (C q' + g)
with Pinocchio's `crba` and `rnea(q, q', 0)` on the same truth, relative, over seeded random
configurations within the joint limits (check-model fails above 1e-9; ~1e-15 is expected).

`mujoco` is imported lazily. Units: SI (m, rad, N m, kg m^2).

This module is long because the URDF-to-MuJoCo conversion (geometry stripped, locked
joints fixed, joints matched by name, continuous joints mapped) and the residual checks that
prove it exact belong with the plant they build.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from adaptive_tracking.exceptions import ParameterError, RobotLoadError
from adaptive_tracking.simulation.friction import (
    SOFT_DMAX,
    SOFT_DMIN,
    SOFT_TIME_CONSTANT,
    JointFriction,
)
from adaptive_tracking.simulation.plant import truth_description

TASK_BODY = "tool_tip"  # urdf_edit.TOOL_TIP_LINK: the true robot's task point
TIMESTEP = 1e-3  # s, for a user stepping the MjModel; this plant only evaluates q''
SOLVER_TOLERANCE = 1e-12  # MuJoCo's default 1e-8 stops short of the frictionloss solution
COMPILER = {"discardvisual": "true", "fusestatic": "false", "balanceinertia": "false",
            "inertiafromgeom": "false"}
# Joint sub-elements that make no sense on a joint made fixed.
_MOVING_JOINT_ELEMENTS = ("axis", "limit", "mimic", "dynamics", "calibration", "safety_controller")


def import_mujoco():
    """The mujoco module, or a one-line ParameterError saying how to install it."""
    try:
        import mujoco
    except ImportError as error:
        raise ParameterError("the MuJoCo plant needs the 'mujoco' package: pip install "
                             "'adaptive_tracking[mujoco]' (or pip install mujoco)") from error
    return mujoco


# --------------------------------------------------------------------------- conversion


def _rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _fix_joint(joint, value: float) -> None:
    """Make a URDF <joint> fixed at `value` (rad or m): origin <- origin * motion(value)."""
    import pinocchio as pin

    kind = joint.get("type")
    if kind not in ("revolute", "continuous", "prismatic", "fixed"):
        raise RobotLoadError(f"locked joint {joint.get('name')!r} is a {kind} joint: only "
                             "revolute, continuous and prismatic joints can be locked")
    if kind != "fixed" and value != 0.0:
        axis_element = joint.find("axis")
        axis = np.array([1.0, 0.0, 0.0]) if axis_element is None else np.array(
            [float(v) for v in axis_element.get("xyz", "1 0 0").split()])
        origin = joint.find("origin")
        xyz = [0.0, 0.0, 0.0] if origin is None else [float(v) for v in origin.get("xyz", "0 0 0").split()]
        rpy = [0.0, 0.0, 0.0] if origin is None else [float(v) for v in origin.get("rpy", "0 0 0").split()]
        placement = pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz))
        if kind == "prismatic":
            motion = pin.SE3(np.eye(3), axis / np.linalg.norm(axis) * value)
        else:
            motion = pin.SE3(_rotation_about(axis, value), np.zeros(3))
        placement = placement * motion
        if origin is None:
            from lxml import etree

            origin = etree.SubElement(joint, "origin")
        origin.set("xyz", " ".join(repr(float(v)) for v in placement.translation))
        origin.set("rpy", " ".join(repr(float(v)) for v in pin.rpy.matrixToRpy(placement.rotation)))
    joint.set("type", "fixed")
    for tag in _MOVING_JOINT_ELEMENTS:
        for element in joint.findall(tag):
            joint.remove(element)


def mujoco_xml_from_urdf(urdf_path, locked_joints=(), locked_values=None,
                         repair_inertia: bool = False, source: str | None = None) -> str:
    """The URDF text MuJoCo imports (see the module docstring): no geometry, locked joints fixed
    at `locked_values` (name -> rad or m, default 0), inertias that break the triangle
    inequality repaired (`repair_inertia`) or refused in one line (naming `source`, the URDF
    the user gave, default the file itself), the compiler element added."""
    from lxml import etree

    from adaptive_tracking.model.urdf_checks import repair_link_inertias, triangle_breaking_links

    path = Path(urdf_path)
    try:
        root = etree.parse(str(path), etree.XMLParser(remove_blank_text=True)).getroot()
    except (OSError, etree.XMLSyntaxError) as error:
        raise RobotLoadError(f"{path}: cannot read the URDF for MuJoCo ({error})") from error
    if repair_inertia:
        repair_link_inertias(root)
    else:
        broken = triangle_breaking_links(root)
        if broken:
            names = ", ".join(f"{name} ({100 * excess:.3g} %)" for name, excess in broken)
            raise RobotLoadError(
                f"{source or path.name}: MuJoCo refuses the inertia of link(s) {names}: the largest "
                "principal moment exceeds the sum of the other two; fix <inertia> in the URDF, "
                "pass --repair-inertia (raises the smallest moment until I1 + I2 >= I3, on both "
                "plants) or run on --plant pinocchio")
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    joints = {joint.get("name"): joint for joint in root.findall("joint")}
    values = dict(locked_values or {})
    for name in locked_joints:
        if name not in joints:
            raise RobotLoadError(f"{path}: no joint {name!r} to lock")
        _fix_joint(joints[name], float(values.get(name, 0.0)))
    for element in root.findall("mujoco"):
        root.remove(element)
    extension = etree.SubElement(root, "mujoco")
    etree.SubElement(extension, "compiler", **COMPILER)
    return etree.tostring(root, encoding="unicode")


def mujoco_model_from_urdf(urdf_path, gravity, locked_joints=(), locked_values=None,
                           repair_inertia: bool = False, source: str | None = None):
    """MjModel of a URDF (see `mujoco_xml_from_urdf`), gravity (3,) m/s^2 set, 1 ms RK4, no
    contacts, no joint limits, no warm start, solver tolerance 1e-12."""
    mujoco = import_mujoco()
    xml = mujoco_xml_from_urdf(urdf_path, locked_joints, locked_values, repair_inertia, source)
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as error:
        detail = str(error).strip().splitlines()[0] if str(error).strip() else "rejected"
        raise RobotLoadError(f"{urdf_path}: MuJoCo cannot import it ({detail})") from error
    model.opt.gravity[:] = np.asarray(gravity, dtype=float)
    model.opt.timestep = TIMESTEP
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    model.opt.tolerance = SOLVER_TOLERANCE
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT
                                  | mujoco.mjtDisableBit.mjDSBL_LIMIT
                                  | mujoco.mjtDisableBit.mjDSBL_WARMSTART)
    return model


def _locked_values(loaded) -> dict:
    """Reference values (rad or m) of every joint the loaded robot locked (explicit and off the
    task chain), from the full model's neutral configuration that `robots.load_robot` locked
    them at (angle of a continuous joint)."""
    spec = loaded.spec
    reference = np.asarray(loaded.q_locked_reference, dtype=float)
    if not loaded.locked_joints or reference.size == 0:
        return {}
    from adaptive_tracking.model.robots import build_pinocchio_model

    full = build_pinocchio_model(Path(spec.urdf_path), spec.repair_inertia)
    values = {}
    for name in loaded.locked_joints:
        joint = full.joints[full.getJointId(name)]
        q = reference[joint.idx_q: joint.idx_q + joint.nq]
        values[name] = float(np.arctan2(q[1], q[0])) if joint.nq == 2 else float(q[0])
    return values


# --------------------------------------------------------------------------- the plant


class MujocoPlant:
    """Truth of a closed loop simulated by MuJoCo.

    mj_model: the MjModel of the TRUE robot (from `mujoco_model_from_urdf`); pin_model,
    frame_id, task_rows: the same truth in Pinocchio (joint names, configuration layout, and the
    reference for the residual checks); task_body: the MuJoCo body of the task point;
    effort_limit, friction, description: as `PinocchioPlant`. Raises ParameterError when the two
    models do not have the same joints.
    """

    engine = "mujoco"

    def __init__(self, mj_model, pin_model, frame_id: int, task_rows, *, task_body: str = TASK_BODY,
                 effort_limit=None, friction: JointFriction | None = None,
                 description: dict | None = None) -> None:
        import pinocchio as pin

        from adaptive_tracking.simulation.plant import PinocchioPlant

        mujoco = import_mujoco()
        self._mujoco = mujoco
        self._pin = pin
        # The Pinocchio twin carries the validated task rows, effort limits and friction, so
        # both engines resolve them identically (and its model is the residual reference).
        self.reference = PinocchioPlant(pin_model, frame_id, task_rows, effort_limit=effort_limit,
                                        friction=friction)
        self.friction = self.reference.friction
        self.pin_model = self.reference.model  # armature included
        self.frame_id = self.reference.frame_id
        self.task_rows = self.reference.task_rows
        # pose tasks: the body's world rotation (xmat) and world angular velocity (the
        # rotational body Jacobian times q'), the conventions of PinocchioPlant.measure
        self.orientation = self.reference.orientation
        self.position_rows = self.reference.position_rows
        self.m = self.reference.m
        self.m_position = self.reference.m_position
        self.n = self.reference.n
        self.nq = self.reference.nq
        self.effort_limit = self.reference.effort_limit
        self._flat = self.nq == self.n
        self._description = dict(description or {})
        self.mj_model = mj_model
        self.mj_data = mujoco.MjData(mj_model)
        self._map_joints(mujoco, pin_model)
        body = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, task_body)
        if body < 0:
            raise ParameterError(f"the MuJoCo model has no body {task_body!r} for the task point")
        self.task_body = task_body
        self._body = int(body)
        self._apply_friction()
        self._jacp = np.zeros((3, mj_model.nv))
        self._jacr = np.zeros((3, mj_model.nv)) if self.orientation else None
        self._full_mass = np.zeros((mj_model.nv, mj_model.nv))
        self._forward = mujoco.mj_forward
        self._kinematics = mujoco.mj_kinematics
        self._com_pos = mujoco.mj_comPos
        self._jac_body = mujoco.mj_jacBody

    # ---------------------------------------------------------------- construction

    @classmethod
    def from_truth(cls, loaded, true_plant, effort_limit=None, *,
                   friction: JointFriction | None = None,
                   urdf_path: str | os.PathLike | None = None) -> MujocoPlant:
        """Plant of a scenario's `TruePlant` built from the nominal `loaded`: its URDF is
        written by `urdf_edit.write_true_plant_urdf` (to `urdf_path`, e.g. a run's
        DIR/true_robot.urdf, or a temporary file) and imported as described above."""
        from adaptive_tracking.model.urdf_edit import write_true_plant_urdf

        import_mujoco()  # refuse before writing anything
        if urdf_path is None:
            with tempfile.TemporaryDirectory(prefix="adaptive_tracking_mujoco_") as directory:
                return cls.from_truth(loaded, true_plant, effort_limit, friction=friction,
                                      urdf_path=Path(directory) / "true_robot.urdf")
        spec = write_true_plant_urdf(loaded, true_plant, urdf_path)
        mj_model = mujoco_model_from_urdf(spec.urdf_path, true_plant.model.gravity.linear,
                                          loaded.locked_joints, _locked_values(loaded),
                                          loaded.spec.repair_inertia,
                                          source=Path(loaded.spec.urdf_path).name)
        return cls(mj_model, true_plant.model, true_plant.frame_id, true_plant.task_rows,
                   effort_limit=effort_limit, friction=friction,
                   description=truth_description(true_plant))

    @classmethod
    def from_loaded(cls, loaded, effort_limit=None, *, friction: JointFriction | None = None
                    ) -> MujocoPlant:
        """Plant of a nominal robot (no payload, no tool: the task point is the task frame)."""
        from adaptive_tracking.model.truth import build_true_plant

        return cls.from_truth(loaded, build_true_plant(loaded), effort_limit, friction=friction)

    def _map_joints(self, mujoco, pin_model) -> None:
        """Index maps between Pinocchio's (q, v) and MuJoCo's (qpos, qvel), by joint name."""
        m = self.mj_model
        if m.nv != pin_model.nv or m.njnt != pin_model.njoints - 1:
            raise ParameterError(
                f"the MuJoCo model has {m.njnt} joints / {m.nv} dofs, the Pinocchio truth "
                f"{pin_model.njoints - 1} / {pin_model.nv}: lock the same joints in both")
        angle_q, angle_adr, cos_q, sin_q, cont_adr = [], [], [], [], []
        dof_of_v = np.empty(self.n, dtype=int)
        hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
        for k in range(1, pin_model.njoints):
            name, joint = str(pin_model.names[k]), pin_model.joints[k]
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0:
                raise ParameterError(f"joint {name!r} of the Pinocchio truth is not in the MuJoCo model")
            kind = int(m.jnt_type[j])
            if joint.nv != 1 or kind not in (hinge, slide):
                raise ParameterError(f"joint {name!r}: only 1-dof revolute, continuous and "
                                     "prismatic joints convert to MuJoCo")
            dof_of_v[joint.idx_v] = m.jnt_dofadr[j]
            if joint.nq == 2:  # continuous: (cos, sin) -> hinge angle
                cos_q.append(joint.idx_q), sin_q.append(joint.idx_q + 1)
                cont_adr.append(m.jnt_qposadr[j])
            else:
                angle_q.append(joint.idx_q), angle_adr.append(m.jnt_qposadr[j])
        self._angle_q, self._angle_adr = np.array(angle_q, int), np.array(angle_adr, int)
        self._cos_q, self._sin_q = np.array(cos_q, int), np.array(sin_q, int)
        self._cont_adr = np.array(cont_adr, int)
        self._dof = dof_of_v  # MuJoCo dof of Pinocchio velocity i
        # The common case (same order, no continuous joint): plain slice copies per step.
        self._identity = (not cont_adr and np.array_equal(self._angle_adr, self._angle_q)
                          and np.array_equal(self._angle_q, np.arange(self.nq))
                          and np.array_equal(dof_of_v, np.arange(self.n)))

    def _apply_friction(self) -> None:
        """The resolved friction into the MjModel (overwriting what the importer set)."""
        m, f = self.mj_model, self.friction
        tanh = f.has_coulomb and f.coulomb_model == "tanh"
        m.dof_frictionloss[self._dof] = 0.0 if tanh else f.coulomb
        # the softness the Pinocchio plant's "soft" model assumes (MuJoCo's defaults), stated
        m.dof_solref[:] = (SOFT_TIME_CONSTANT, 1.0)
        m.dof_solimp[:, :2] = (SOFT_DMIN, SOFT_DMAX)
        m.dof_damping[self._dof] = f.viscous
        m.dof_armature[self._dof] = f.armature
        self._tanh_coulomb = f.coulomb if tanh else None
        self._inverse_width = 1.0 / f.coulomb_width
        # mj_setConst recomputes what depends on the armature (dof_invweight0 scales the
        # frictionloss constraint's softness).
        self._mujoco.mj_setConst(m, self.mj_data)

    # ---------------------------------------------------------------- per step

    def _set_state(self, q: np.ndarray, dq: np.ndarray) -> None:
        d = self.mj_data
        if self._identity:
            d.qpos[:] = q
            d.qvel[:] = dq
            return
        d.qpos[self._angle_adr] = q[self._angle_q]
        if self._cont_adr.size:
            d.qpos[self._cont_adr] = np.arctan2(q[self._sin_q], q[self._cos_q])
        d.qvel[self._dof] = dq

    def measure(self, q: np.ndarray, dq: np.ndarray) -> tuple:
        """(x, x') of the true task point (the `tool_tip` body), m and m/s, task axes only; on
        a pose task (x, [x'; omega], R) as `PinocchioPlant.measure` (LOCAL_WORLD_ALIGNED): the
        body's world angular velocity omega (rad/s, rotational body Jacobian times q') and its
        world rotation R (xmat, the URDF link's frame: MuJoCo's body frame is the link's, its
        inertial frame is separate)."""
        m, d = self.mj_model, self.mj_data
        self._set_state(q, dq)
        # Only what the body Jacobian needs: positions (mj_kinematics) and the com-based dof
        # motions (mj_comPos), not the whole forward pass.
        self._kinematics(m, d)
        self._com_pos(m, d)
        self._jac_body(m, d, self._jacp, self._jacr, self._body)
        rows = self.position_rows
        x = d.xpos[self._body][rows]  # fancy indexing copies out of MuJoCo's buffer
        if not self.orientation:
            return x, self._jacp[rows] @ d.qvel
        return (x, np.concatenate((self._jacp[rows] @ d.qvel, self._jacr @ d.qvel)),
                d.xmat[self._body].reshape(3, 3).copy())

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """Actuator torque after the effort limits (the input unchanged when there are none)."""
        if self.effort_limit is None:
            return tau
        return np.clip(tau, -self.effort_limit, self.effort_limit)

    def acceleration(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q'' under the total joint torque tau (applied as qfrc_applied), from mj_forward:
        MuJoCo's damping, armature and frictionloss included."""
        m, d = self.mj_model, self.mj_data
        self._set_state(q, dq)
        if self._tanh_coulomb is not None:
            tau = tau - self._tanh_coulomb * np.tanh(dq * self._inverse_width)
        if self._identity:
            d.qfrc_applied[:] = tau
            self._forward(m, d)
            return d.qacc.copy()
        d.qfrc_applied[self._dof] = tau
        self._forward(m, d)
        return d.qacc[self._dof]

    @property
    def model(self):
        """The Pinocchio model of the same truth (placement and IK run on it)."""
        return self.pin_model

    def integrate(self, q: np.ndarray, displacement: np.ndarray) -> np.ndarray:
        """Configuration reached from q along the tangent displacement (n,): pin.integrate."""
        if self._flat:
            return q + displacement
        return self._pin.integrate(self.pin_model, q, displacement)

    def joint_angles(self, q: np.ndarray) -> np.ndarray:
        """Readable joint coordinates (n,): the angle atan2(sin, cos) of a continuous joint."""
        return self.reference.joint_angles(q)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """MuJoCo's true M(q) (kg m^2), armature included, in Pinocchio's joint order."""
        m, d = self.mj_model, self.mj_data
        self._set_state(q, np.zeros(self.n))
        self._kinematics(m, d)
        self._com_pos(m, d)
        self._mujoco.mj_makeM(m, d)  # composite rigid body inertia plus armature, into qM
        self._mujoco.mj_fullM(m, d, self._full_mass)
        dof = self._dof
        return self._full_mass[np.ix_(dof, dof)]

    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """MuJoCo's C(q, q') q' + g(q) (N m) in Pinocchio's joint order (qfrc_bias)."""
        m, d = self.mj_model, self.mj_data
        self._set_state(q, dq)
        d.qfrc_applied[:] = 0.0
        self._forward(m, d)
        return d.qfrc_bias[self._dof]

    def describe(self) -> dict:
        """What this truth contains (JSON-safe): as `PinocchioPlant.describe`, plus MuJoCo's
        version, timestep and integrator (used only if a user steps the MjModel)."""
        reference = self.reference.describe()
        m = self.mj_model
        # the moving mass, as PinocchioPlant counts it (bodies welded to the world excluded)
        total_mass = float(np.sum(m.body_mass[m.body_weldid != 0]))
        return {
            **self._description,
            **{k: v for k, v in reference.items() if k not in ("engine", "friction", "mass_kg")},
            "engine": self.engine,
            "mujoco_version": self._mujoco.__version__,
            "task_body": self.task_body,
            "mass_kg": total_mass,
            "friction": self.friction.describe(),
        }


# --------------------------------------------------------------------------- check-model


def _samples(plant: MujocoPlant, samples: int, seed: int):
    """Seeded (q, q') within the joint limits of the truth ([-pi, pi] where unlimited), q' in
    [-1, 1] rad/s."""
    from adaptive_tracking.model.robots import sample_configurations

    model = plant.pin_model
    rng = np.random.default_rng([seed, 0x3C0])
    angles = sample_configurations(model, samples, seed) if plant._flat else None
    for k in range(samples):
        if angles is not None:
            q = angles[k]
        else:  # continuous joints: a random point on the configuration manifold
            q = plant._pin.integrate(model, plant._pin.neutral(model), rng.uniform(-np.pi, np.pi, model.nv))
        yield q, rng.uniform(-1.0, 1.0, model.nv)


def mujoco_mass_matrix_residual(plant: MujocoPlant, samples: int = 20, seed: int = 0) -> float:
    """max over seeded samples of max|M_mujoco - M_crba| / max|M_crba| (armature included)."""
    pin = plant._pin
    model, data = plant.pin_model, plant.pin_model.createData()
    worst = 0.0
    for q, _ in _samples(plant, samples, seed):
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        worst = max(worst, float(np.max(np.abs(plant.mass_matrix(q) - M)) / np.max(np.abs(M))))
    return worst


def mujoco_bias_residual(plant: MujocoPlant, samples: int = 20, seed: int = 0) -> float:
    """max over seeded samples of |b_mujoco - rnea(q, q', 0)|_inf / |rnea(q, q', 0)|_inf."""
    pin = plant._pin
    model, data = plant.pin_model, plant.pin_model.createData()
    worst = 0.0
    for q, dq in _samples(plant, samples, seed):
        b = pin.rnea(model, data, q, dq, np.zeros(model.nv))
        scale = max(float(np.max(np.abs(b))), 1e-300)
        worst = max(worst, float(np.max(np.abs(plant.bias(q, dq) - b)) / scale))
    return worst


__all__ = [
    "TASK_BODY",
    "MujocoPlant",
    "mujoco_bias_residual",
    "mujoco_mass_matrix_residual",
    "mujoco_model_from_urdf",
    "mujoco_xml_from_urdf",
]
