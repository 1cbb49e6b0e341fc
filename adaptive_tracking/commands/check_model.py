"""`adaptive-tracking check-model`: verify a robot's regressors and Jacobians against Pinocchio.

The check a user runs on their own URDF before trusting a controller with it. It builds the
generic control model (base dynamic and kinematic parameters) and compares, over fresh random
states within the joint limits (a different seed from the one that chose the base parameters):

    regressor_residual   max |Y_d(q, q', v, a) theta_d - (M a + C(q, q') v + g)|   N m (or N)
                         reference: pin.crba, pin.computeCoriolisMatrix, pin.computeGeneralizedGravity
    kinematic_residual   max |Y_k(q, q') theta_k + J_0(q) q' - J(q) q'|            m/s
                         reference: pin.computeFrameJacobian (LOCAL_WORLD_ALIGNED, task rows)
    jacobian_residual    max |J_hat(q, theta_k nominal) - J(q)|                     m (per rad)

    joint_terms_residual max |Y_d theta_d - (M_A a + C v + g + F_v v + F_c tanh(v / width))|
                         the model with per-joint armature, viscous and Coulomb columns
                         (dynamics.JointTerms) on a synthetic truth with armature A = 0.05,
                         F_v = 0.3, F_c = 0.7 on every joint (M_A = crba with that armature)
    mujoco_mass_matrix_residual, mujoco_bias_residual (with --plant mujoco): MuJoCo's M and
                         bias against crba and rnea on the same truth, relative

theta_d, theta_k are the nominal URDF's own base parameters. The report gives the dynamic
parameter counts without and with the joint terms (`dynamic_base_parameters_with_joint_terms`). The states are valid configurations
(a continuous joint's (cos, sin) on the unit circle). Joints off the task chain are locked at
their neutral position unless `--keep-joints` names them (or says `all`); the report lists the
joints locked (`locked_joints`, `auto_locked_joints`) and any warning about the URDF. Exit 0 when every residual is below
1e-9 relative to the reference's magnitude (at least 1e-9 absolute), 1 otherwise; user errors
(missing file, malformed URDF, unknown frame, bad axes or gravity) exit 2 with one line.
"""

from __future__ import annotations

import argparse
import json

from adaptive_tracking.exceptions import RobotLoadError

RESIDUAL_TOLERANCE = 1e-9


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("robot", metavar="ROBOT", help="a registered robot name or a URDF path")
    parser.add_argument("--frame", help="task frame (required for a URDF path)")
    parser.add_argument("--task", help="task axes, e.g. xy or xyz (default: the robot's)")
    parser.add_argument("--gravity", help="gravity gx,gy,gz in m/s^2 (default: the robot's)")
    parser.add_argument(
        "--kinematics",
        choices=("structured", "full"),
        default="structured",
        help="structured: only translation components non-zero in the URDF are unknown "
        "(default); full: every component",
    )
    parser.add_argument(
        "--unknown-tool-offset",
        action="store_true",
        help="make all three components of the task frame's offset unknown",
    )
    parser.add_argument(
        "--keep-joints",
        metavar="NAMES",
        help="joints off the task chain to control anyway, comma-separated, or 'all' "
        "(default: lock them at their neutral position)",
    )
    parser.add_argument("--states", type=int, default=50,
                        help="fresh random states to check (default 50)")
    parser.add_argument("--samples", type=int, default=300,
                        help="random states used to choose the base parameters (default 300)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the base-parameter samples; the check uses seed + 1")
    parser.add_argument("--repair-inertia", action="store_true",
                        help="raise the smallest principal moment of link inertias that break the "
                             "triangle inequality until it holds (MuJoCo refuses them as given)")
    parser.add_argument("--plant", choices=("pinocchio", "mujoco"), default="pinocchio",
                        help="mujoco: also compare MuJoCo's mass matrix and bias with Pinocchio's "
                        "on the same truth (needs the mujoco package)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def check_model(
    robot: str,
    frame: str | None = None,
    task: str | None = None,
    gravity: str | None = None,
    kinematics: str = "structured",
    unknown_tool_offset: bool = False,
    states: int = 50,
    samples: int = 300,
    seed: int = 0,
    keep_joints: str | None = None,
    plant: str = "pinocchio",
    repair_inertia: bool = False,
) -> dict:
    """Build the control model of `robot` and measure its residuals; returns the report dict."""
    import numpy as np
    import pinocchio as pin

    from adaptive_tracking.exceptions import ParameterError
    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel
    from adaptive_tracking.model.robots import load

    if states < 1:
        raise ParameterError(f"--states must be at least 1, got {states}")
    if samples < 1:
        raise ParameterError(f"--samples must be at least 1, got {samples}")
    loaded = load(robot, frame=frame, task=task, gravity=gravity, keep_joints=keep_joints,
                  repair_inertia=repair_inertia)
    spec = loaded.spec
    try:
        control = PinocchioControlModel(
            loaded, kinematics=kinematics, unknown_tool_offset=unknown_tool_offset,
            samples=samples, seed=seed,
        )
        model = loaded.model
        data = model.createData()
        theta_d = control.nominal_dynamic_parameters()
        theta_k = control.nominal_kinematic_parameters()
        rng = np.random.default_rng(seed + 1)
        worst = {"regressor": 0.0, "kinematic": 0.0, "jacobian": 0.0}
        scale = {"regressor": 0.0, "kinematic": 0.0, "jacobian": 0.0}
        for q in control.coordinates.random_configurations(states, seed=seed + 1):
            dq, v, a = rng.standard_normal((3, model.nv))
            inertia = pin.crba(model, data, q).reshape(model.nv, model.nv)
            inertia = np.triu(inertia) + np.triu(inertia, 1).T
            coriolis = pin.computeCoriolisMatrix(model, data, q, dq).reshape(model.nv, model.nv)
            gravity_torque = pin.computeGeneralizedGravity(model, data, q)
            torque = inertia @ a + coriolis @ v + gravity_torque
            frame_jacobian = pin.computeFrameJacobian(
                model, data, q, loaded.frame_id, pin.LOCAL_WORLD_ALIGNED
            ).reshape(6, model.nv)[:3][loaded.task_rows]
            velocity = frame_jacobian @ dq
            predicted_torque = control.dynamic_regressor(q, dq, v, a) @ theta_d
            predicted_velocity = (
                control.kinematic_regressor(q, dq) @ theta_k + control.known_jacobian(q) @ dq
            )
            estimated_jacobian = control.jacobian(q, theta_k)
            for key, reference, value in (
                ("regressor", torque, predicted_torque),
                ("kinematic", velocity, predicted_velocity),
                ("jacobian", frame_jacobian, estimated_jacobian),
            ):
                worst[key] = max(worst[key], float(np.abs(value - reference).max()))
                scale[key] = max(scale[key], float(np.abs(reference).max()))
        joint_terms_residual, joint_terms_scale, extended = _joint_terms_check(
            loaded, samples, seed, states)
    except (RuntimeError, ValueError) as error:
        # Pinocchio reports model problems as RuntimeError/ValueError: one line, no traceback.
        text = str(error).strip().splitlines()
        raise RobotLoadError(
            f"{spec.urdf_path}: Pinocchio failed on this model ({text[0] if text else type(error).__name__})"
        ) from error

    worst["joint_terms"], scale["joint_terms"] = joint_terms_residual, joint_terms_scale
    passed = all(worst[k] <= RESIDUAL_TOLERANCE * max(1.0, scale[k]) for k in worst)
    mujoco = {}
    if plant == "mujoco":
        from adaptive_tracking.simulation.mujoco_plant import (
            MujocoPlant,
            mujoco_bias_residual,
            mujoco_mass_matrix_residual,
        )

        engine = MujocoPlant.from_loaded(loaded)
        mujoco = {"mujoco_mass_matrix_residual": mujoco_mass_matrix_residual(engine, states, seed + 1),
                  "mujoco_bias_residual": mujoco_bias_residual(engine, states, seed + 1)}
        passed = passed and all(v <= RESIDUAL_TOLERANCE for v in mujoco.values())
    elif plant != "pinocchio":
        raise ParameterError(f"unknown plant {plant!r}: use pinocchio or mujoco")
    return {
        "robot": spec.name,
        "urdf": str(spec.urdf_path),
        "frame": spec.task_frame,
        "task_axes": spec.task_axes,
        "gravity": list(spec.gravity),
        "kinematics": kinematics,
        "unknown_tool_offset": bool(unknown_tool_offset),
        "joints": int(model.nv),
        "nq": int(model.nq),
        "joint_names": list(control.coordinates.joint_names),
        "joint_kinds": list(control.coordinates.kinds),
        "locked_joints": list(loaded.locked_joints),
        "auto_locked_joints": list(loaded.auto_locked_joints),
        "notice": loaded.notice,
        "warnings": list(loaded.warnings),
        "states": int(states),
        "dynamic_full_parameters": int(control.dynamic.n_full),
        "dynamic_base_parameters": int(control.n_dynamic),
        "dynamic_full_parameters_with_joint_terms": int(extended.dynamic.n_full),
        "dynamic_base_parameters_with_joint_terms": int(extended.n_dynamic),
        "joint_terms": extended.joint_terms.describe(),
        "kinematic_full_parameters": int(control.kinematic.n_full),
        "kinematic_base_parameters": int(control.n_kinematic),
        "regressor_residual": worst["regressor"],
        "kinematic_residual": worst["kinematic"],
        "jacobian_residual": worst["jacobian"],
        "joint_terms_residual": worst["joint_terms"],
        **mujoco,
        "residual_scales": {
            "regressor": scale["regressor"],
            "kinematic": scale["kinematic"],
            "jacobian": scale["jacobian"],
            "joint_terms": scale["joint_terms"],
        },
        "passed": passed,
        "dynamic_parameters": dict(zip(control.dynamic_parameter_names, theta_d.tolist())),
        "kinematic_parameters": dict(zip(control.kinematic_parameter_names, theta_k.tolist())),
    }


SYNTHETIC_FRICTION = {"armature": 0.05, "viscous": 0.3, "coulomb": 0.7}


def _joint_terms_check(loaded, samples: int, seed: int, states: int):
    """(max residual, reference scale, extended model) of the model with joint terms against
    crba (with armature) + Coriolis + gravity + viscous + tanh Coulomb on a synthetic truth."""
    import numpy as np
    import pinocchio as pin

    from adaptive_tracking.model.dynamics import JointTerms
    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel
    from adaptive_tracking.simulation.friction import JointFriction

    extended = PinocchioControlModel(loaded, samples=samples, seed=seed, joint_terms=JointTerms())
    friction = JointFriction(**SYNTHETIC_FRICTION)
    truth = pin.Model(loaded.model)
    truth.armature = np.full(truth.nv, SYNTHETIC_FRICTION["armature"])
    data = truth.createData()
    theta = extended.true_dynamic_parameters(loaded.model, friction)
    width = extended.joint_terms.coulomb_width
    rng = np.random.default_rng(seed + 2)
    worst = scale = 0.0
    for q in extended.coordinates.random_configurations(states, seed=seed + 2):
        dq, v, a = rng.standard_normal((3, truth.nv))
        inertia = pin.crba(truth, data, q).reshape(truth.nv, truth.nv)
        inertia = np.triu(inertia) + np.triu(inertia, 1).T
        coriolis = pin.computeCoriolisMatrix(truth, data, q, dq).reshape(truth.nv, truth.nv)
        reference = (inertia @ a + coriolis @ v + pin.computeGeneralizedGravity(truth, data, q)
                     + SYNTHETIC_FRICTION["viscous"] * v
                     + SYNTHETIC_FRICTION["coulomb"] * np.tanh(v / width))
        predicted = extended.dynamic_regressor(q, dq, v, a) @ theta
        worst = max(worst, float(np.abs(predicted - reference).max()))
        scale = max(scale, float(np.abs(reference).max()))
    return worst, scale, extended


def format_report(report: dict) -> str:
    """Human-readable table of a `check_model` report."""
    lines = [
        f"check-model {report['robot']}: frame {report['frame']}, task {report['task_axes']}, "
        f"gravity {','.join(f'{g:g}' for g in report['gravity'])} m/s^2, "
        f"{report['joints']} joints, kinematics {report['kinematics']}"
        + (" (+ unknown tool offset)" if report["unknown_tool_offset"] else ""),
        f"  urdf {report['urdf']}",
    ]
    kinds = report.get("joint_kinds", [])
    continuous = kinds.count("continuous")
    prismatic = kinds.count("prismatic")
    if continuous or prismatic:
        lines.append(
            f"  joints: {len(kinds) - continuous - prismatic} revolute, {continuous} continuous, "
            f"{prismatic} prismatic (q has {report['nq']} entries)"
        )
    if report.get("notice"):
        lines.append(f"  {report['notice']}")
    explicit = [j for j in report.get("locked_joints", []) if j not in report.get("auto_locked_joints", [])]
    if explicit:
        lines.append(f"  locked by the robot's definition: {', '.join(explicit)}")
    for warning in report.get("warnings", []):
        lines.append(f"  warning: {warning}")
    lines += [
        "",
        f"  {'parameters':<34}{'full':>6}{'base':>6}",
        f"  {'dynamic (inertial)':<34}{report['dynamic_full_parameters']:>6}"
        f"{report['dynamic_base_parameters']:>6}",
        f"  {'dynamic + armature, friction':<34}"
        f"{report['dynamic_full_parameters_with_joint_terms']:>6}"
        f"{report['dynamic_base_parameters_with_joint_terms']:>6}",
        f"  {'kinematic (translations)':<34}{report['kinematic_full_parameters']:>6}"
        f"{report['kinematic_base_parameters']:>6}",
        "",
        f"  residuals over {report['states']} fresh random states (max abs; reference scale)",
    ]
    rows = (
        ("Y_d theta_d vs M a + C v + g", "regressor_residual", "regressor", "N m"),
        ("Y_k theta_k + J_0 q' vs J q'", "kinematic_residual", "kinematic", "m/s"),
        ("J_hat(theta_k) vs frame Jacobian", "jacobian_residual", "jacobian", "m"),
        ("Y_d theta_d, armature + friction", "joint_terms_residual", "joint_terms", "N m"),
    )
    for label, key, scale_key, unit in rows:
        lines.append(
            f"  {label:<34}{report[key]:>10.2e} {unit:<4} (scale {report['residual_scales'][scale_key]:.3g})"
        )
    for key, label in (("mujoco_mass_matrix_residual", "MuJoCo M vs crba (relative)"),
                       ("mujoco_bias_residual", "MuJoCo bias vs rnea (relative)")):
        if key in report:
            lines.append(f"  {label:<34}{report[key]:>10.2e}")
    lines.append(f"  {'result':<34}{'PASS' if report['passed'] else 'FAIL'}")
    for title, key, unit in (
        ("base dynamic parameters (nominal)", "dynamic_parameters", ""),
        ("base kinematic parameters (nominal)", "kinematic_parameters", " m"),
    ):
        lines += ["", f"  {title}"]
        for name, value in report[key].items():
            lines.append(f"    {name:<40}{value:>14.6g}{unit}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    report = check_model(
        args.robot,
        frame=args.frame,
        task=args.task,
        gravity=args.gravity,
        kinematics=args.kinematics,
        unknown_tool_offset=args.unknown_tool_offset,
        states=args.states,
        samples=args.samples,
        seed=args.seed,
        keep_joints=args.keep_joints,
        plant=getattr(args, "plant", "pinocchio"),
        repair_inertia=getattr(args, "repair_inertia", False),
    )
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_report(report))
    return 0 if report["passed"] else 1

