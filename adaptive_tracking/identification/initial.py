"""From identification.json to a controller's initial dynamic estimate theta_d_hat(0).

    theta_d0 = initial_dynamic_estimates("DIR/identification.json", control_model)
    controller = ABTTC(control_model, gains, theta_k0, theta_d0)      # or OnlineController(...)

`run --initial-estimates FILE` (ScenarioConfig.initial_estimates) does the same for a run. The
record must be of the same robot: its joints (names, in order) must be the control model's. Then:

- with a feasible fit (`--feasible`: physically consistent links), the full parameters it
  stored (per body, about the joint frame, and the joint terms) are mapped through the control
  model's own base map, theta_d0 = E theta_full, which works for any joint terms the control
  model has (a term the control model does not model is left out, one it models but the record
  lacks is refused);
- else the least-squares base parameters are used as they are, which needs the control
  model's base parameters to be exactly the identified ones (same names: same robot, locked
  joints and joint terms), refused otherwise with what differs.

The Coulomb entry is the physical friction level F (N m): the identification's columns
tanh(q'/width) and the controller's tanh(q_r'/width) may use different widths.

Errors are `ParameterError`, one line naming the file and what does not match.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from adaptive_tracking.exceptions import ParameterError

# The record's format tag (identification.report writes it; here so that reading a record,
# which scenario.knowledge does, imports nothing else)
IDENTIFICATION_FORMAT = "adaptive_tracking.identification/1"


def read_identification(path) -> dict:
    """The record of an identification.json (ParameterError when unreadable or not one)."""
    path = Path(path)
    try:
        record = json.loads(path.read_text())
    except OSError as error:
        raise ParameterError(f"initial estimates {path}: cannot read it "
                             f"({error.strerror})") from error
    except ValueError as error:
        raise ParameterError(f"initial estimates {path}: not JSON ({error})") from error
    if not isinstance(record, dict) or record.get("format") != IDENTIFICATION_FORMAT:
        raise ParameterError(f"initial estimates {path}: not an identification.json of "
                             f"`adaptive-tracking identify` (format {IDENTIFICATION_FORMAT})")
    return record


def initial_dynamic_estimates(source, control_model, prefer: str = "feasible",
                              same_robot: bool = True) -> np.ndarray:
    """theta_d_hat(0) (control_model.n_dynamic,) from an identification.json (a path or its
    record) for a PinocchioControlModel (module docstring). prefer: "feasible" (the physical
    links when the record has them) or "least_squares"; same_robot: refuse a record of another
    robot name (False: only the joints must match, e.g. for the identified.urdf itself)."""
    if prefer not in ("feasible", "least_squares"):
        raise ParameterError(f"prefer={prefer!r}: use feasible or least_squares")
    record = source if isinstance(source, dict) else read_identification(source)
    where = f"initial estimates {source}" if not isinstance(source, dict) else "initial estimates"
    loaded = getattr(control_model, "loaded", None)
    name = None if loaded is None else loaded.spec.name
    if same_robot and name is not None and record.get("robot") != name:
        raise ParameterError(f"{where}: identified for robot {record.get('robot')!r}, the "
                             f"controller's robot is {name!r}")
    joints = list(control_model.coordinates.joint_names)
    logged = list(record.get("joint_names", []))
    if logged != joints:
        raise ParameterError(f"{where}: identified for joints {logged} of {record.get('robot')!r}, "
                             f"the controller's robot has {joints}")
    dynamic = control_model.dynamic
    full = record.get("feasible", {}).get("full_parameters")
    if prefer == "feasible" and full is not None:
        values = dict(zip(full["names"], full["values"]))
        missing = [name for name in dynamic.full_parameter_names if name not in values]
        if missing:
            raise ParameterError(f"{where}: the controller's model has parameters the record "
                                 f"lacks ({', '.join(missing[:4])}): identify with the same "
                                 "joint terms")
        theta_full = np.array([values[name] for name in dynamic.full_parameter_names])
        return dynamic.E @ theta_full
    base = record["base_parameters"]
    names = list(control_model.dynamic_parameter_names)
    if list(base["names"]) != names:
        differ = sorted(set(names) ^ set(base["names"]))
        raise ParameterError(
            f"{where}: its {len(base['names'])} base parameters are not the controller's "
            f"{len(names)} (differing: {', '.join(differ[:4]) or 'the order'}): identify with "
            "the same robot, locked joints and joint terms, or with --feasible")
    return np.asarray(base["values"], dtype=float)
