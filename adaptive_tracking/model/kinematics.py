"""Kinematic regressor and estimated Jacobian of a task frame of any Pinocchio model.

The unknown kinematic parameters theta_k are translations (m): the placement of every joint on
the task frame's support, in its parent joint's frame (from the root), then the task frame's own
offset from its parent joint. The frame's world position is

    p = sum_i R_parent(i) t_i + (prismatic sliding terms) + R_jf t_frame

so its velocity is affine in the translations:

    x' = Y_k(q, q') theta_k + J_0(q) q'       (task axes only)

where the column block of translation t_i is skew(w_p) R_p (R_p, w_p: world rotation and world
angular velocity of the parent joint's frame; rotations never depend on translations) and J_0 is
the Jacobian with every placement translation set to zero (the prismatic joints' own sliding;
zero for an all-revolute arm).

Modes: "structured" makes unknown only the components that are non-zero in the nominal model
(the paper's assumption: known directions, unknown lengths; 3 parameters for the space robot);
"full" makes every component unknown. `unknown_tool_offset=True` makes all three components of
the frame offset unknown in either mode (a tool of unknown geometry). Components outside the
unknown set are known to be zero. The identifiable (base) subset is chosen by the same pivoted QR
as the dynamic regressor, sorted ascending, with theta_base = E theta_full.

Estimated kinematics J(q, theta_base) is that of the base-consistent full vector (base entries =
theta_base, dependent entries = 0), which gives the same J for every q because the dependent
columns are combinations of the base ones. Per step it is evaluated on one constant "estimate
model": the nominal tree with every support translation zeroed and, in its place, one virtual
prismatic joint per base parameter (along that parameter's axis, in its parent joint's frame).
Its configuration is [q, theta_base] (interleaved), so the estimate costs no placement writes,
and one Jacobian time-variation pass along the velocity [q', v_theta] gives
    real columns of the frame Jacobian        J(q, theta_base)
    real columns of its time variation        (dJ/dq) q' + (dJ/dtheta) v_theta
    virtual columns of its time variation     d/dt (R_p e_c) = skew(w_p) R_p e_c = columns of Y_k
(prismatic joints do not rotate, so the virtual columns do not depend on v_theta). With
v_theta = theta' that is the rate of Remark 5, which needs no joint acceleration.

Continuous joints (nq = 2 per joint, q as (cos, sin)) are copied into the estimate model as they
are, so its configuration interleaves nq-sized q slots (`idx_q`) and its velocity nv-sized ones
(`idx_v`); the virtual prismatic joints take one entry in each. Set-up samples are valid
configurations (`JointCoordinates.random_configurations`).

This module is long because the estimate model's construction (virtual joints, index sets), the
regressor, J_hat with its rate and the true-parameter readers share one set of index maps, and
`KinematicStructure` exposes them for the compiled backend.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adaptive_tracking.model.dynamics import (
    joint_tree_signature,
    pivoted_qr_base_columns,
    single_blas_thread,
)
from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.model.joint_coordinates import JointCoordinates
from adaptive_tracking.model.structure_cache import cached_base_columns, model_digest

KINEMATIC_MODES = ("structured", "full")
_AXIS_NAMES = ("x", "y", "z")
# A nominal translation component at or below this (m) counts as structurally zero.
STRUCTURAL_ZERO = 1e-12
# Joint placement rotations of a "same structure" model must agree to this.
_ROTATION_TOLERANCE = 1e-9


@dataclass(frozen=True)
class KinematicStructure:
    """The estimate model behind a `KinematicRegressor`, for code that re-derives x(q, theta_k)
    symbolically (the compiled backend): the task position is frame `estimate_frame` of
    `estimate_model` at the configuration whose entries `real_q` hold q and `virtual_q` hold
    theta_k (the virtual prismatic joints carrying the unknown lengths, m), rows `task_rows`.
    Read-only: the regressor's own per-step path uses these very objects."""

    estimate_model: object  # pin.Model
    estimate_frame: int
    real_q: np.ndarray
    virtual_q: np.ndarray
    task_rows: np.ndarray


class KinematicRegressor:
    """Y_k, J_0, J(q, theta) and its rate for one task frame and task axes of a constant model.

    Built once (sampling + pivoted QR); the per-step methods reuse preallocated Data and model
    copies, so one instance must not be used from several threads at once.
    Units: q the model's configuration (nq: rad, m, or (cos, sin) for a continuous joint),
    q' (n) per s, theta in m, velocities in m/s.
    """

    def __init__(
        self,
        model,
        frame_id: int,
        task_rows,
        mode: str = "structured",
        unknown_tool_offset: bool = False,
        samples: int = 300,
        seed: int = 0,
    ) -> None:
        import pinocchio as pin

        if mode not in KINEMATIC_MODES:
            raise ParameterError(
                f"bad kinematics mode {mode!r}: use one of {', '.join(KINEMATIC_MODES)}"
            )
        if not 0 <= frame_id < model.nframes:
            raise ParameterError(f"frame id {frame_id} is not in the model ({model.nframes} frames)")
        # The per-step model below copies joint models one by one; a mimic joint would then
        # follow the wrong joint. robots.load never builds them (it locks URDF mimic joints off
        # the task chain and refuses them on it), so only hand-built models can trip this.
        mimic = [model.names[j] for j in range(1, model.njoints)
                 if "Mimic" in model.joints[j].shortname()]
        if mimic:
            raise ParameterError(f"mimic joints are not supported: {', '.join(mimic)}")
        self._pin = pin
        self.model = model
        self.data = model.createData()
        self.coordinates = JointCoordinates(model)  # refuses unsupported joints, naming them
        self.frame_id = int(frame_id)
        self.task_rows = np.asarray(task_rows, dtype=int)
        self.mode = mode
        self.unknown_tool_offset = bool(unknown_tool_offset)
        self.n = int(model.nv)
        self.m = int(self.task_rows.size)
        # Rows of the 6 x n frame Jacobian to return: a plain slice (a view, no copy) when the
        # task axes are consecutive (x, xy, xyz, yz...), else the index array.
        first = int(self.task_rows[0]) if self.m else 0
        consecutive = np.array_equal(self.task_rows, np.arange(first, first + self.m))
        self._rows = slice(first, first + self.m) if consecutive else self.task_rows
        self._signature = joint_tree_signature(model)
        self._world_aligned = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

        frame = model.frames[self.frame_id]
        self.parent_joint = int(frame.parentJoint)
        # Slots: the joints on the support (root first), then the frame offset (slot -1).
        self.support_joints = [int(j) for j in list(model.supports[self.parent_joint])[1:]]
        self.slot_names = [model.names[j] for j in self.support_joints] + [frame.name]
        self.slot_parents = np.array(
            [int(model.parents[j]) for j in self.support_joints] + [self.parent_joint], dtype=int
        )
        # Slots whose parent is a joint (not the world, whose frame never moves).
        self._moving_slots = np.flatnonzero(self.slot_parents != 0)
        self._moving_parents = [int(p) for p in self.slot_parents[self._moving_slots]]
        nominal = self._slot_translations(model, self.frame_id)

        unknown_mask = np.ones_like(nominal, dtype=bool) if mode == "full" else (
            np.abs(nominal) > STRUCTURAL_ZERO
        )
        if self.unknown_tool_offset:
            unknown_mask[-1, :] = True
        slots, components = np.nonzero(unknown_mask)
        self.full_slots = slots.astype(int)
        self.full_components = components.astype(int)
        self.n_full = int(slots.size)
        self.full_parameter_names: list[str] = [
            self._parameter_name(s, c) for s, c in zip(self.full_slots, self.full_components)
        ]
        self._unknown_mask = unknown_mask

        # Constant model copy for J_0 (all translations zero).
        self._zero_model = self._copy_with_zero_translations(model)
        self._zero_data = self._zero_model.createData()
        self._zero_jacobian = np.zeros((self.m, self.n))
        # Joints that translate their child (prismatic, helical) make J_0 non-zero; detect them
        # numerically so every joint type Pinocchio offers is covered.
        self._has_prismatic = True  # so known_jacobian really computes while probing
        probes = self.coordinates.random_configurations(3, seed=seed + 1)
        self._has_prismatic = any(np.abs(self.known_jacobian(q)).max() > 0.0 for q in probes)

        # Base (identifiable) set from seeded random states within the limits.
        if self.n_full:
            def factor_sampled_regressor():
                rng = np.random.default_rng(seed)
                configurations = self.coordinates.random_configurations(samples, seed=seed)
                # one (samples, n) draw is the same stream as one (n,) draw per sample
                velocities = rng.standard_normal((samples, self.n))
                stacked = self._full_regressors(configurations, velocities).reshape(
                    -1, self.n_full)
                with single_blas_thread():
                    return pivoted_qr_base_columns(stacked)

            # the selection depends on the model and these settings only: kept on disk
            key = model_digest(model, "kinematic", self.frame_id, self.task_rows.tolist(), mode,
                               self.unknown_tool_offset, samples, seed, self.n_full)
            self.base_indices, self.dependent_indices, self.E = cached_base_columns(
                key, self.n_full, factor_sampled_regressor)
        else:
            self.base_indices = np.zeros(0, dtype=int)
            self.dependent_indices = np.zeros(0, dtype=int)
            self.E = np.zeros((0, 0))
        self.n_base = int(self.base_indices.size)
        self.parameter_names: list[str] = [self.full_parameter_names[i] for i in self.base_indices]
        base_slots = self.full_slots[self.base_indices]
        self._base_components = self.full_components[self.base_indices]
        self._build_estimate_model(base_slots)

    def _build_estimate_model(self, base_slots: np.ndarray) -> None:
        """The constant per-step model (module docstring): the nominal joints in their order, the
        support translations zeroed, one virtual prismatic joint per base parameter inserted
        between the slot's parent and the slot's joint (or the task frame), then index maps
        between its [q, theta] / [q', theta'] vectors and the Jacobian columns."""
        pin, model = self._pin, self.model
        estimate = pin.Model()
        estimate.gravity = model.gravity
        prismatic = (pin.JointModelPX, pin.JointModelPY, pin.JointModelPZ)
        virtual_joints = [0] * self.n_base
        new_id = {0: 0}

        def add_virtual(parent: int, slot: int) -> int:
            for i in np.flatnonzero(base_slots == slot):
                parent = estimate.addJoint(
                    parent, prismatic[int(self._base_components[i])](), pin.SE3.Identity(),
                    f"theta_k[{i}]:{self.parameter_names[i]}",
                )
                virtual_joints[i] = parent
            return parent

        slot_of_joint = {j: slot for slot, j in enumerate(self.support_joints)}
        for j in range(1, model.njoints):
            parent = new_id[int(model.parents[j])]
            placement = pin.SE3(model.jointPlacements[j])
            if j in slot_of_joint:
                parent = add_virtual(parent, slot_of_joint[j])
                placement.translation = np.zeros(3)
            new_id[j] = estimate.addJoint(parent, model.joints[j], placement, model.names[j])
        frame = model.frames[self.frame_id]
        parent = add_virtual(new_id[self.parent_joint], len(self.support_joints))
        frame_placement = pin.SE3(frame.placement)
        frame_placement.translation = np.zeros(3)
        self._estimate_frame = estimate.addFrame(
            pin.Frame(frame.name, parent, 0, frame_placement, pin.FrameType.OP_FRAME)
        )
        self._estimate_model = estimate
        self._estimate_data = estimate.createData()
        self._regressor_data = estimate.createData()

        def span(joint_id: int, kind: str) -> np.ndarray:
            joint = estimate.joints[joint_id]
            start = joint.idx_q if kind == "q" else joint.idx_v
            return np.arange(start, start + (joint.nq if kind == "q" else joint.nv))

        # The nominal model's q and q' are ordered by joint id; so are the real joints here.
        real = [new_id[j] for j in range(1, model.njoints)]
        self._real_q = np.concatenate([span(j, "q") for j in real] + [np.zeros(0)]).astype(int)
        self._real_v = np.concatenate([span(j, "v") for j in real] + [np.zeros(0)]).astype(int)
        self._virtual_q = np.array([estimate.joints[j].idx_q for j in virtual_joints], dtype=int)
        self._virtual_v = np.array([estimate.joints[j].idx_v for j in virtual_joints], dtype=int)
        # Reused [q, theta] and [q', theta'] buffers (Pinocchio only reads them).
        self._q_estimate = np.zeros(estimate.nq)
        self._v_estimate = np.zeros(estimate.nv)
        self._q_regressor = np.zeros(estimate.nq)
        self._v_regressor = np.zeros(estimate.nv)
        # Flat indices into a 6 x nv frame Jacobian (C order) of its task rows and real columns
        # (-> J, m x n) and of its task rows and virtual columns (-> Y_k, m x n_base): one take()
        # each, whatever the row set, also when eigenpy returns a 1-D array (nv == 1).
        rows = self.task_rows[:, None] * estimate.nv
        self._take_real = rows + self._real_v[None, :]
        self._take_virtual = rows + self._virtual_v[None, :]
        self._theta_shape = (self.n_base,)

    # ------------------------------------------------------------------ set-up helpers

    def _parameter_name(self, slot: int, component: int) -> str:
        kind = "offset" if slot == len(self.support_joints) else "placement"
        return f"{self.slot_names[slot]}.{kind}_{_AXIS_NAMES[component]}"

    def _slot_translations(self, model, frame_id: int) -> np.ndarray:
        """Translations of the support joints' placements and of the frame offset, (slots, 3)."""
        rows = [np.array(model.jointPlacements[j].translation) for j in self.support_joints]
        rows.append(np.array(model.frames[frame_id].placement.translation))
        return np.vstack(rows)

    def _copy_with_zero_translations(self, model):
        copy = model.copy()
        for j in self.support_joints:
            copy.jointPlacements[j].translation = np.zeros(3)
        copy.frames[self.frame_id].placement.translation = np.zeros(3)
        return copy

    def _full_regressors(self, configurations: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """Y_k over the full unknown set at each state, (states, m, n_full); used at set-up (300
        states) and in tests. Straight from the definition (world omega, cross products); the
        per-step regressor uses an equivalent faster form, and the tests compare the two.
        Block of slot s: skew(w_p) R_p, column c = w_p x (R_p e_c). Pinocchio runs once per state;
        the algebra runs once for all states and slots (per-state numpy calls cost ~17 ms of
        panda's set-up, one cross per slot ~40 ms)."""
        pin, model, data = self._pin, self.model, self.data
        parents = self._moving_parents
        states = len(configurations)
        rotations = np.empty((states, len(parents), 3, 3))
        local_omegas = np.empty((states, len(parents), 3))
        blocks = np.zeros((states, len(self.slot_names), 3, 3))
        if parents:  # else only the world's (fixed) frame is on the support: Y_k = 0
            for k in range(states):
                pin.forwardKinematics(model, data, configurations[k], velocities[k])
                placements, motions = data.oMi, data.v
                rotations[k] = [placements[p].rotation for p in parents]
                local_omegas[k] = [motions[p].angular for p in parents]
            omegas = np.einsum("ksij,ksj->ksi", rotations, local_omegas)
            # rows of R^T are the columns R e_c: cross each with w, then back to columns
            blocks[:, self._moving_slots] = np.cross(
                omegas[:, :, None, :], rotations.transpose(0, 1, 3, 2)).transpose(0, 1, 3, 2)
        # advanced indices around a slice: (n_full, states, 3) -> (states, 3, n_full)
        full = blocks[:, self.full_slots, :, self.full_components].transpose(1, 2, 0)
        # Lengths move the task point, never the frame's orientation: angular rows are zero.
        six_rows = np.concatenate((full, np.zeros((states, 3, self.n_full))), axis=1)
        return six_rows[:, self.task_rows]

    @property
    def structure(self) -> KinematicStructure:
        """The estimate model and its index sets (see `KinematicStructure`)."""
        return KinematicStructure(self._estimate_model, self._estimate_frame, self._real_q,
                                  self._virtual_q, self.task_rows)

    def full_regressor(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Y_k(q, q') over the full unknown set, shape (m, n_full)."""
        q = np.asarray(q, float)
        dq = np.asarray(dq, float)
        return self._full_regressors(q[None, :], dq[None, :])[0]

    # ------------------------------------------------------------------ per-step path

    def regressor(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Y_k(q, q') over the base parameters, shape (m, n_base):
        x' = Y_k theta_base + J_0(q) q' (m/s)."""
        pin, model, data = self._pin, self._estimate_model, self._regressor_data
        # Y_k depends on neither theta nor theta' (virtual columns: skew(w_p) R_p e_c): own
        # buffers, whose theta entries stay 0.
        configuration, velocity = self._q_regressor, self._v_regressor
        configuration[self._real_q] = q
        velocity[self._real_v] = dq
        pin.computeJointJacobiansTimeVariation(model, data, configuration, velocity)
        return pin.getFrameJacobianTimeVariation(
            model, data, self._estimate_frame, self._world_aligned
        ).take(self._take_virtual)

    def known_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J_0(q), shape (m, n): the Jacobian with all placement translations zero (only
        prismatic joints contribute)."""
        if not self._has_prismatic:
            return self._zero_jacobian.copy()
        jacobian = self._pin.computeFrameJacobian(
            self._zero_model, self._zero_data, q, self.frame_id, self._world_aligned
        )
        return jacobian.reshape(6, self.n)[self._rows]

    def _check_theta(self, theta: np.ndarray, name: str) -> np.ndarray:
        if type(theta) is np.ndarray and theta.shape == self._theta_shape:
            return theta  # the per-step case, checked in a fraction of np.asarray's time
        theta = np.asarray(theta, dtype=float)
        if theta.shape != self._theta_shape:
            raise ParameterError(
                f"{name} has shape {theta.shape}; expected ({self.n_base},) kinematic parameters"
            )
        return theta

    def jacobian(self, q: np.ndarray, theta_base: np.ndarray) -> np.ndarray:
        """J(q, theta_base), shape (m, n), task rows of the frame's LOCAL_WORLD_ALIGNED Jacobian."""
        configuration = self._q_estimate
        configuration[self._virtual_q] = self._check_theta(theta_base, "theta_k")
        configuration[self._real_q] = q
        return self._pin.computeFrameJacobian(
            self._estimate_model, self._estimate_data, configuration, self._estimate_frame,
            self._world_aligned,
        ).take(self._take_real)

    def jacobian_and_rate(
        self, q: np.ndarray, dq: np.ndarray, theta_base: np.ndarray, dtheta_base: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(J(q, theta), d/dt J along q' and theta'), both (m, n); one pass for both."""
        pin, model, data = self._pin, self._estimate_model, self._estimate_data
        configuration, velocity = self._q_estimate, self._v_estimate
        shape = self._theta_shape
        # _check_theta's fast case inline (the controllers' hottest model call)
        if type(theta_base) is not np.ndarray or theta_base.shape != shape:
            theta_base = self._check_theta(theta_base, "theta_k")
        if type(dtheta_base) is not np.ndarray or dtheta_base.shape != shape:
            dtheta_base = self._check_theta(dtheta_base, "theta_k rate")
        configuration[self._virtual_q] = theta_base
        velocity[self._virtual_v] = dtheta_base
        configuration[self._real_q] = q
        velocity[self._real_v] = dq
        pin.computeJointJacobiansTimeVariation(model, data, configuration, velocity)
        frame, world_aligned, take = self._estimate_frame, self._world_aligned, self._take_real
        return (
            pin.getFrameJacobian(model, data, frame, world_aligned).take(take),
            pin.getFrameJacobianTimeVariation(model, data, frame, world_aligned).take(take),
        )

    def jacobian_rate(
        self, q: np.ndarray, dq: np.ndarray, theta_base: np.ndarray, dtheta_base: np.ndarray
    ) -> np.ndarray:
        """d/dt J(q, theta) along q' and theta' (no joint acceleration), shape (m, n), 1/s."""
        return self.jacobian_and_rate(q, dq, theta_base, dtheta_base)[1]

    # ------------------------------------------------------------------ parameters

    def full_parameters(self, model=None, frame_id: int | None = None) -> np.ndarray:
        """Full unknown translations (m) of `model`'s placements and frame offset, (n_full,).

        `model` must have the same joint tree and joint placement rotations as the nominal one,
        and the frame must hang on the same joint. Raises ParameterError if a component outside
        the unknown set is non-zero (the regressor could not represent that model).
        """
        model = self.model if model is None else model
        frame_id = self.frame_id if frame_id is None else int(frame_id)
        if joint_tree_signature(model) != self._signature:
            raise ParameterError(
                "the model's joint tree (names, types, parents, DoFs) differs from the nominal model's"
            )
        if not 0 <= frame_id < model.nframes:
            raise ParameterError(f"frame id {frame_id} is not in the model ({model.nframes} frames)")
        frame = model.frames[frame_id]
        if int(frame.parentJoint) != self.parent_joint:
            raise ParameterError(
                f"frame {frame.name!r} hangs on joint {model.names[frame.parentJoint]!r}, but the "
                f"task frame hangs on {self.model.names[self.parent_joint]!r}"
            )
        for j in self.support_joints:
            difference = model.jointPlacements[j].rotation - self.model.jointPlacements[j].rotation
            if np.abs(difference).max() > _ROTATION_TOLERANCE:
                raise ParameterError(
                    f"the placement rotation of joint {model.names[j]!r} differs from the nominal "
                    "model's: kinematic parameters cover translations only"
                )
        translations = self._slot_translations(model, frame_id)
        outside = (~self._unknown_mask) & (np.abs(translations) > STRUCTURAL_ZERO)
        if outside.any():
            listed = ", ".join(
                f"{self._parameter_name(slot, component)} = {translations[slot, component]:.6g} m"
                for slot, component in zip(*np.nonzero(outside))
            )
            raise ParameterError(
                f"the model (task frame {frame.name!r}) has non-zero translation component(s) "
                f"outside the unknown set: {listed} (use kinematics='full' or "
                "unknown_tool_offset=True)"
            )
        return translations[self.full_slots, self.full_components]

    def base_parameters(self, model=None, frame_id: int | None = None) -> np.ndarray:
        """Identifiable parameters theta_base = E theta_full of `model` (default: nominal), m."""
        return self.E @ self.full_parameters(model, frame_id)
