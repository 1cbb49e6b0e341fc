"""What `adaptive-tracking identify` writes: identification.json, identified.urdf, the torque plot.

- `identification_record(loaded, result, feasible, consistency)`: the JSON-safe record
  (format `IDENTIFICATION_FORMAT`): robot, joints, log facts, per-joint training and validation
  RMS (N m) of the least-squares fit and of the URDF's own parameters, the torque noise
  estimate, the base parameters (names, values), `physically_consistent`, and with a feasible
  fit its `links` ({link: mass kg, com m, inertia kg m^2 about the CoM, in the link frame})
  and `joint_terms` ({joint: armature, viscous, coulomb}).
- `write_identified_urdf`: the robot's URDF with every moving body's <inertial> replaced by
  the identified link (a link that Pinocchio merges into a moving joint's body, a fixed child
  or a locked joint's subtree, loses its <inertial>: its share is in the identified body) and
  each joint's <dynamics damping friction> set to the identified viscous and Coulomb terms;
  armature has no URDF element, so it stays in the JSON. Edited with lxml (the URDF's other
  elements kept verbatim), mesh paths made absolute.
- `write_torque_plot`: measured vs predicted torque per joint, validation part shaded (Agg).

Units: SI (N m, kg, m, kg m^2).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adaptive_tracking.identification.initial import IDENTIFICATION_FORMAT

JSON_NAME = "identification.json"
URDF_NAME = "identified.urdf"
PLOT_NAME = "torques.png"


def _rms_list(values):
    return None if values is None else [float(v) for v in values]


def identification_record(loaded, result, settings: dict, consistency: dict | None = None,
                          feasible=None) -> dict:
    """The identification.json record (module docstring). settings: how it was run (validation
    fraction, preprocessing, joint terms); consistency: `feasible.check_consistency` of the
    least-squares solution (None: not checked); feasible: a `feasible.FeasibleFit` or None."""
    from adaptive_tracking.io.jsonsafe import json_safe

    log = result.log
    spec = loaded.spec
    validation = result.validation_rms
    record = {
        "format": IDENTIFICATION_FORMAT,
        "robot": spec.name,
        "urdf_path": str(spec.urdf_path),
        "frame": spec.task_frame,
        "joint_names": list(loaded.coordinates.joint_names),
        "locked_joints": list(loaded.locked_joints),
        "settings": settings,
        "log": {"path": log.source, "duration_s": float(log.t[-1] - log.t[0]),
                "samples_used": int(log.t.size), "training_samples": int(result.split),
                "validation_samples": int(log.t.size - result.split), **log.facts},
        "training_rms": _rms_list(result.training_rms),
        "validation_rms": _rms_list(validation),
        "mean_training_rms": float(np.mean(result.training_rms)),
        "mean_validation_rms": None if validation is None else float(np.mean(validation)),
        "nominal_training_rms": _rms_list(result.nominal_training_rms),
        "nominal_validation_rms": _rms_list(result.nominal_validation_rms),
        "torque_noise_estimate": _rms_list(log.noise),
        "condition_number": result.condition_number,
        "base_parameters": {"names": list(result.parameter_names),
                            "values": [float(v) for v in result.theta]},
        "nominal_base_parameters": [float(v) for v in result.extras["nominal_theta"]],
        "physically_consistent": None if consistency is None else bool(consistency["consistent"]),
        "least_squares_consistency": consistency,
    }
    if feasible is not None:
        record["physically_consistent"] = bool(feasible.physical)
        record["links"] = feasible.links
        record["joint_terms"] = feasible.joint_terms
        record["feasible"] = feasible.describe()
    return json_safe(record)


def write_identification_json(directory: Path, record: dict) -> Path:
    import json

    from adaptive_tracking.io.outputs import atomic_write_text

    return atomic_write_text(Path(directory) / JSON_NAME, json.dumps(record, indent=1) + "\n")


def write_identified_urdf(loaded, links: dict, joint_terms: dict, out_path) -> Path:
    """The URDF of `loaded` with the identified links and joint friction (module docstring)."""
    import pinocchio as pin
    from lxml import etree

    from adaptive_tracking.exceptions import RobotLoadError
    from adaptive_tracking.io.outputs import atomic_write_bytes
    from adaptive_tracking.model.urdf_edit import resolve_mesh_filename

    source = Path(loaded.spec.urdf_path)
    try:
        document = etree.parse(str(source), etree.XMLParser(remove_blank_text=False))
    except (OSError, etree.XMLSyntaxError) as error:
        raise RobotLoadError(f"cannot read the URDF {source}: {error}") from error
    root = document.getroot()
    link_elements = {link.get("name"): link for link in root.findall("link")}
    model = loaded.model
    merged = set()
    for frame in model.frames:
        if frame.type == pin.FrameType.BODY and frame.parentJoint > 0 and frame.name not in links:
            merged.add(frame.name)
    # links of locked joints' subtrees are not frames of the reduced model's moving bodies
    # unless Pinocchio kept their frames: every URDF link that is not an identified body and
    # hangs (through fixed or locked joints) below one is merged into it
    children: dict[str, list[str]] = {}
    locked = set(loaded.locked_joints)
    for joint in root.findall("joint"):
        parent = joint.find("parent").get("link")
        child = joint.find("child").get("link")
        rigid = joint.get("type") == "fixed" or joint.get("name") in locked
        if rigid:
            children.setdefault(parent, []).append(child)
    stack = list(links)
    while stack:
        for child in children.get(stack.pop(), []):
            if child not in links:
                merged.add(child)
                stack.append(child)
    for name, values in links.items():
        element = link_elements.get(name)
        if element is None:
            raise RobotLoadError(f"the URDF {source} has no link {name!r} to write its "
                                 "identified inertia into")
        for old in element.findall("inertial"):
            element.remove(old)
        inertial = etree.Element("inertial")
        com = values["com"]
        etree.SubElement(inertial, "origin", xyz=" ".join(repr(float(v)) for v in com),
                         rpy="0 0 0")
        etree.SubElement(inertial, "mass", value=repr(float(values["mass"])))
        inertia = np.asarray(values["inertia"], dtype=float)
        etree.SubElement(inertial, "inertia", **{
            key: repr(float(inertia[i, j])) for key, (i, j) in (
                ("ixx", (0, 0)), ("ixy", (0, 1)), ("ixz", (0, 2)), ("iyy", (1, 1)),
                ("iyz", (1, 2)), ("izz", (2, 2)))})
        element.insert(0, inertial)
    for name in merged:
        element = link_elements.get(name)
        if element is not None:
            for old in element.findall("inertial"):
                element.remove(old)
    for joint in root.findall("joint"):
        terms = joint_terms.get(joint.get("name"))
        if terms is None:
            continue
        dynamics = joint.find("dynamics")
        if dynamics is None:
            dynamics = etree.SubElement(joint, "dynamics")
        dynamics.set("damping", repr(float(terms.get("viscous", 0.0))))
        dynamics.set("friction", repr(float(terms.get("coulomb", 0.0))))
    for mesh in root.iter("mesh"):
        if mesh.get("filename"):
            mesh.set("filename", resolve_mesh_filename(mesh.get("filename"), source,
                                                       loaded.spec.package_dirs))
    root.addprevious(etree.Comment(
        f" Identified by adaptive_tracking from {source}: identified inertials on the moving "
        "bodies, merged links without inertial, joint damping and friction identified; "
        "armature in identification.json. "))
    data = etree.tostring(document, xml_declaration=True, encoding="utf-8", pretty_print=True)
    return atomic_write_bytes(Path(out_path), data)


def write_torque_plot(result, out_path, feasible_prediction=None) -> Path:
    """Measured (resampled) vs predicted torque per joint, the validation part shaded."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    log = result.log
    n = log.tau.shape[1]
    stride = max(1, log.t.size // 4000)
    t = log.t[::stride]
    figure = Figure(figsize=(10, 1.6 * n + 0.8), dpi=100)
    FigureCanvasAgg(figure)
    axes = figure.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    split_time = log.t[result.split] if result.split < log.t.size else None
    for j, ax in enumerate(axes):
        ax.plot(t, log.tau_measured[::stride, j], color="0.6", lw=0.8, label="measured")
        ax.plot(t, result.predicted[::stride, j], color="C0", lw=0.9, label="least squares")
        if feasible_prediction is not None:
            ax.plot(t, feasible_prediction[::stride, j], color="C3", lw=0.8, ls="--",
                    label="physical (feasible)")
        if split_time is not None:
            ax.axvspan(split_time, log.t[-1], color="C1", alpha=0.08, lw=0)
        ax.set_ylabel(f"{log.joint_names[j]}\nN m", fontsize=8)
        ax.tick_params(labelsize=8)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[-1].set_xlabel("t (s); shaded: validation")
    figure.suptitle("Joint torques: measured vs predicted by the identified model")
    figure.tight_layout()
    out = Path(out_path)
    figure.savefig(out)
    return out
