"""Scenarios on any arm: the TRUE plant versus what the controller KNOWS, and where to track.

A scenario is the experiment a control engineer sets up on a real arm:

- **Truth** (`build_true_plant`): the nominal URDF's Pinocchio model plus a payload (a solid
  sphere of `payload_mass` kg) rigidly held at a tool tip `tool_offset` (m, in the task frame)
  beyond the task frame, optionally with seeded perturbations of the link lengths (a stress test
  of unmodelled dynamics: the dynamic regressor has the nominal geometry built in, so V2 is then
  only approximately a Lyapunov function). Its task point is the tool tip. The plant is edited
  through Pinocchio's model API (a deep copy of the nominal `pin.Model`: payload inertia added
  to the parent joint's inertia, a new frame for the tool tip, joint placements scaled), not by
  rewriting the URDF: the nominal model already has its fixed
  links merged and its locked joints removed, so editing it keeps the joint tree identical to the
  controller's model by construction (the base-parameter maps apply unchanged), is exact (no
  float formatting round trip), and costs microseconds. `adaptive_tracking.model.urdf_edit` writes
  the same truth as a URDF (tool tip, payload, scaled lengths): `run` saves it as
  DIR/true_robot.urdf and its replay draws it; tests/test_urdf_edit.py checks that this edit
  and that URDF give the same dynamics and tool tip.
- **Knowledge** (`nominal_estimates`): the controller is built from the nominal `LoadedRobot`
  only; its initial estimates are the nominal parameters off by `param_error` (seeded,
  multiplicative, physically valid: masses, centre-of-mass offsets and rotational inertias scaled
  by factors in [1 - e, 1 + e]; lengths by [1 - e/3, 1 + e/3] unless told otherwise) and carry no
  payload and no tool: the tool offset is an unknown kinematic parameter
  (`PinocchioControlModel(..., unknown_tool_offset=True)`).
- **Truth for the Lyapunov function**: the true model mapped through the controller model's
  `true_dynamic_parameters` / `true_kinematic_parameters` (only the simulator sees it).
- **Placement** (`place_trajectory`): a rest posture, a trajectory centred on its tool point,
  a check along the whole path (inverse kinematics of the TRUE arm at every sample, on the
  configuration manifold: in reach, within joint limits, smallest singular value of the task
  Jacobian above a threshold), and a start at rest a few centimetres off the path with a smooth
  blend onto it. The rest posture is the robot's ready pose, a user's (`--rest-posture`), or
  found by a seeded search that asks for margins (singularity, joint limits, height above the
  mounting plane). A path the arm cannot follow raises `TrajectoryError` naming the time, the
  point and the reason, before any simulation; when the search centred the path, it also says
  the largest size that fits. A user's path comes from a CSV file (`waypoints.read_waypoints`).
- **Disturbances** (`make_disturbance`): the paper's eq. 57 (exactly, on the space robot; on
  other arms rescaled joint by joint by effective inertia), constant or sinusoidal.

`build_scenario(ScenarioConfig(...))` assembles all of it with the default gains of the
controller registry (`adaptive_tracking.controllers.default_gains`); `Scenario.simulate()` and
`Scenario.metrics(result)` run it.

The package has one module per concern, each importing only those before it:
    truth         TruePlant, build_true_plant (payload, tool, lengths)
    knowledge     perturbed_nominal_model, nominal_estimates
    placement     TaskKinematics (IK through the plant's measure), check_path, place_trajectory
    waypoints     read_waypoints: a user's CSV path, checked line by line
    disturbance   make_disturbance and the paper's eq. 57 scaled by effective inertia
    build         ScenarioConfig, Scenario, build_scenario

Units: SI throughout (m, kg, kg m^2, rad, s).
"""

from adaptive_tracking.model.payload import PAYLOAD_RADIUS, payload_inertia
from adaptive_tracking.scenario.build import (
    Scenario,
    ScenarioConfig,
    build_scenario,
    rest_configuration,
)
from adaptive_tracking.scenario.disturbance import (
    DISTURBANCE_KINDS,
    ScaledPaperDisturbance,
    effective_inertia,
    make_disturbance,
)
from adaptive_tracking.scenario.knowledge import (
    nominal_estimates,
    perturbed_nominal_model,
)
from adaptive_tracking.scenario.placement import (
    IK_TOLERANCE,
    SINGULARITY_FRACTION,
    OutOfReach,
    TRAJECTORY_KINDS,
    PathCheck,
    Placement,
    TaskKinematics,
    check_path,
    comfortable_configuration,
    make_trajectory,
    place_trajectory,
)
from adaptive_tracking.model.truth import (
    TOOL_TIP_FRAME,
    TruePlant,
    build_true_plant,
    default_tool_direction,
    parse_vector3,
    scale_lengths,
    support_joints,
)
from adaptive_tracking.scenario.waypoints import read_waypoints

__all__ = [
    "DISTURBANCE_KINDS", "IK_TOLERANCE", "PAYLOAD_RADIUS", "SINGULARITY_FRACTION",
    "TOOL_TIP_FRAME", "TRAJECTORY_KINDS", "OutOfReach", "PathCheck", "Placement",
    "ScaledPaperDisturbance",
    "Scenario", "ScenarioConfig", "TaskKinematics", "TruePlant", "build_scenario",
    "build_true_plant", "check_path", "comfortable_configuration", "default_tool_direction",
    "effective_inertia", "make_disturbance", "make_trajectory", "nominal_estimates",
    "parse_vector3", "payload_inertia", "perturbed_nominal_model", "place_trajectory",
    "read_waypoints", "rest_configuration",
    "scale_lengths", "support_joints",
]
