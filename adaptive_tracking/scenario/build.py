"""A whole scenario: `build_scenario(ScenarioConfig(...))` assembles the truth, the knowledge,
the placement, the controller with its default gains (through the controller registry) and the
disturbance; `Scenario.simulate()` and `Scenario.metrics(result)` run and score it.

Units: SI throughout (m, kg, kg m^2, rad, s).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.model.payload import PAYLOAD_RADIUS
from adaptive_tracking.scenario.disturbance import make_disturbance
from adaptive_tracking.scenario.knowledge import initial_estimates
from adaptive_tracking.scenario.placement import (
    Placement,
    TaskKinematics,
    check_path_dynamics,
)
from adaptive_tracking.scenario.placement_cache import cached_placement
from adaptive_tracking.scenario.runs import Scenario, effort_limit_or_none
from adaptive_tracking.model.truth import build_true_plant
from adaptive_tracking.io.choices import ARM_DEFAULTS, CONTROL_COULOMB_WIDTH


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything that defines a run (SI units). `robot` is a registered name or a URDF path
    (then `frame` is required); None for center means "at the rest posture's tool point".

    Two sets of defaults, each by one name: `ScenarioConfig(robot=...)` is the paper's rigid,
    frictionless world (no friction in the truth, the rigid-body regressor, no projection: what
    the paper's equations and the Lyapunov tests assume, and what stored studies meant);
    `ScenarioConfig.for_arm(robot, ...)` is what `adaptive-tracking run ROBOT` runs (the
    URDF's friction in the truth, the model's joint terms, projection on: `ARM_DEFAULTS`).
    """

    robot: str
    frame: str | None = None
    task: str | None = None
    controller: str = "abttc"
    trajectory: str = "circle"
    size: float = 0.1  # m: circle radius, figure-eight half-width, ptp half-stroke
    period: float = 2 * np.pi  # s per cycle (circle at 1 rad/s, like the paper's)
    center: tuple[float, ...] | None = None
    plane: str = "xy"
    duration: float = 20.0  # s
    payload: float = 0.0  # kg
    tool_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, in the task frame
    param_error: float = 0.0  # fraction, inertial parameters (lengths: a third of it)
    length_error: float | None = None  # fraction; default param_error / 3
    # fraction: true link lengths vs the URDF. The dynamic regressor is built on the nominal
    # geometry, so a true plant with other lengths is outside its span: unmodelled dynamics
    # (the Lyapunov "truth" is then only the inertias seen through the nominal geometry).
    length_perturbation: float = 0.0
    disturbance: str = "none"
    rate: float | None = None  # Hz: sampled-data controller; None: continuous
    dt: float = 1e-3  # s
    seed: int = 0
    blend_time: float = 1.0  # s
    start_offset: float = 0.03  # m
    effort_limits: bool = True  # saturate at the URDF's effortLimit
    log_every: float = 0.01  # s
    # (name, value) pairs replacing some of the controller's default gains, e.g.
    # (("eta", 400.0),); validated by the gains dataclass, recorded in the meta block
    gains: tuple[tuple[str, Any], ...] = ()
    # joints off the task chain to control anyway (names, or "all"); None: lock them (robots.load)
    keep_joints: tuple[str, ...] | str | None = None
    gravity: tuple[float, float, float] | None = None  # m/s^2, world frame; None: the robot's
    # raise the smallest principal moment of link inertias that break the triangle inequality
    # (RobotSpec.repair_inertia, --repair-inertia); MuJoCo refuses them unrepaired
    repair_inertia: bool = False
    # readable joint coordinates (n: rad, or m for prismatic joints) of the rest posture; None:
    # the ready pose or the placement search
    rest_posture: tuple[float, ...] | None = None
    # CSV file (t, x, y, z) for trajectory="waypoints"; the path is in world coordinates (m)
    waypoints: str | None = None
    # pose tasks: the desired orientation turns at this rate (rad/s) about this world axis,
    # from the tool's orientation at the rest posture (0: a constant orientation)
    orientation_rate: float = 0.0
    orientation_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    # The physics (scenario.physics.physics_of reads these). The library's defaults keep the
    # rigid, frictionless world of the paper; `run` and `bench` turn on the URDF's friction in
    # the truth, the model's joint terms and the projection (issue 10's defaults for arms).
    plant: str = "pinocchio"  # "pinocchio" | "mujoco"
    friction: str | None = None  # the truth's Coulomb N m [, viscous N m s/rad] (--friction)
    armature: str | None = None  # the truth's armature kg m^2 (--armature)
    truth_friction: str = "none"  # unset friction fields: "urdf" (the URDF's) or "none" (zero)
    model_friction: bool = False  # the model's armature, viscous and Coulomb columns
    # rad/s: the model's smooth sign of the reference velocity (io.choices.CONTROL_COULOMB_WIDTH, 0.01)
    coulomb_width: float = CONTROL_COULOMB_WIDTH
    projection: bool = False  # drift protection on both update laws
    # the dynamic update law: "physical" | "box" | "plain" (scenario.adaptation); None: "box"
    # with the projection, "plain" without
    adaptation: str | None = None
    # composite adaptation (controllers.composite): its filter bandwidth, 1/s; None: off
    composite: float | None = None
    composite_weight: float = 1.0  # R = weight / eta per joint
    # excitation-aware leakage of theta_k_hat toward theta_k0 along unexcited directions
    # (controllers.excitation): "SIGMA[,EPS[,T]]"; None: off
    kinematic_leakage: str | None = None
    # the kinematic prediction error's weight rho in the theta_k law (controllers.abttc); the
    # default kinematic gain is divided by 1 + rho; None or 0: off
    kinematic_prediction: float | None = None
    bounds: tuple[tuple[str, float], ...] = ()  # BoundRule overrides (--bounds)
    camera_rate: float | None = None  # Hz; None: ideal x, x'
    camera_latency: float = 0.0  # s
    camera_noise: float = 0.0  # m, per axis
    # "python" (the readable reference), "compiled" (adaptive_tracking.compiled: the same
    # loop generated as C; what it does not cover is refused, naming the feature), "auto"
    # (compiled where it can, else Python) or None: the default backend (simulation's
    # default_backend: auto unless $ADAPTIVE_TRACKING_BACKEND says otherwise)
    backend: str | None = None
    # identification.json of `adaptive-tracking identify`: the initial dynamic estimates
    # theta_d_hat(0) come from it (identification.initial) instead of the perturbed nominal
    # values; the kinematic ones keep their length error
    initial_estimates: str | None = None

    @classmethod
    def for_arm(cls, robot: str, **fields) -> "ScenarioConfig":
        """The configuration `adaptive-tracking run ROBOT` uses with the same flags: the
        library's defaults with `ARM_DEFAULTS` on top, then `fields` (any ScenarioConfig field,
        e.g. payload=1.0 or projection=False)."""
        return cls(robot=robot, **{**ARM_DEFAULTS, **fields})


def with_orientation(placement: Placement, plant, config) -> Placement:
    """A pose task's placement: the position reference joined to a desired orientation that
    starts at the tool's orientation in q0 (at rest) and blends, over the position's blend
    time, onto the orientation at the rest posture, turning at `orientation_rate` about
    `orientation_axis` (orientation.OrientationReference)."""
    import dataclasses

    from adaptive_tracking.references.orientation import OrientationReference, PoseTrajectory

    at_rest = np.zeros(plant.n)
    R_rest = plant.measure(placement.q_rest, at_rest)[2]
    R_start = plant.measure(placement.q0, at_rest)[2]
    orientation = OrientationReference(
        R_rest, axis=config.orientation_axis, rate=config.orientation_rate, start=R_start,
        blend_time=config.blend_time if config.blend_time > 0 else 1.0)
    return dataclasses.replace(placement, reference=PoseTrajectory(placement.reference, orientation))


def rest_configuration(kinematics: TaskKinematics, angles) -> np.ndarray:
    """The configuration (nq) of a rest posture given as readable joint coordinates (n: rad, or
    m for prismatic joints); ParameterError naming the joint when a value is outside its limits
    or the count is wrong."""
    coordinates = kinematics.coordinates
    values = np.asarray(angles, dtype=float).ravel()
    names = coordinates.joint_names
    if values.size != coordinates.n:
        raise ParameterError(
            f"rest posture has {values.size} values, the robot has {coordinates.n} joints "
            f"({', '.join(names)})")
    for v, (value, kind) in enumerate(zip(values, coordinates.kinds)):
        unit = "m" if kind == "prismatic" else "rad"
        if not np.isfinite(value):
            raise ParameterError(f"rest posture of joint {names[v]!r} is not finite: {value}")
        if kind != "continuous" and not (
                coordinates.lower[v] - 1e-9 <= value <= coordinates.upper[v] + 1e-9):
            raise ParameterError(
                f"rest posture of joint {names[v]!r} is {value:g} {unit}, outside its limits "
                f"[{coordinates.lower[v]:g}, {coordinates.upper[v]:g}] {unit}")
    return coordinates.configuration(values)


def build_scenario(config: ScenarioConfig, loaded=None, control_model=None) -> Scenario:
    """Assemble a scenario. The controller is built from the NOMINAL `loaded` robot and its
    control model only; the truth (payload, tool, lengths) lives in the plant and in `truth`.

    `loaded` / `control_model` may be passed to reuse models built once (bench workers)."""
    from adaptive_tracking.model import robots
    from adaptive_tracking.controllers import registry
    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel
    from adaptive_tracking.simulation import PinocchioPlant, Truth

    c = config
    entry = registry.get(c.controller)
    for name, value, low in (("duration", c.duration, 0.0), ("dt", c.dt, 0.0)):
        if not np.isfinite(value) or value <= low:
            raise ParameterError(f"{name} must be > 0 s, got {value}")
    if c.rate is not None and (not np.isfinite(c.rate) or c.rate <= 0):
        raise ParameterError(f"rate must be > 0 Hz, got {c.rate}")
    if loaded is None:
        loaded = robots.load(c.robot, frame=c.frame, task=c.task, gravity=c.gravity,
                             keep_joints=c.keep_joints, repair_inertia=c.repair_inertia)
    from adaptive_tracking.scenario.physics import PAPER_DEFAULT, apply_physics, physics_of

    physics = physics_of(c, paper=True)
    if control_model is None:  # with the physics' joint terms: apply_physics then reuses it
        control_model = PinocchioControlModel(loaded, unknown_tool_offset=True,
                                              joint_terms=physics.model_terms)
    name = loaded.spec.name

    true_plant = build_true_plant(loaded, c.payload, c.tool_offset, c.length_perturbation, c.seed)
    truth = Truth(
        theta_k=np.asarray(
            control_model.true_kinematic_parameters(true_plant.model, true_plant.frame_id)),
        theta_d=np.asarray(control_model.true_dynamic_parameters(true_plant.model)),
    )
    theta_k0, theta_d0 = initial_estimates(control_model, loaded, c)

    limit = effort_limit_or_none(true_plant.effort_limit) if c.effort_limits else None
    plant = PinocchioPlant(true_plant.model, true_plant.frame_id, true_plant.task_rows,
                           effort_limit=limit)
    kinematics = TaskKinematics(plant)
    axes = "".join("xyz"[r] for r in plant.position_rows)
    if len(axes) < 3 and c.plane not in ("xy", axes[:2]):
        raise ParameterError(f"plane {c.plane!r} is not used: the task's position axes are "
                             f"{axes!r}, so the path lies in them; drop --plane")
    if not plant.orientation and (c.orientation_rate != 0.0
                                  or tuple(c.orientation_axis) != (0.0, 0.0, 1.0)):
        raise ParameterError("--rotation-rate and --rotation-axis turn a pose task's orientation: "
                             f"the task of {name} has no orientation axes (give --task pose)")
    plane = c.plane if len(axes) > 2 else axes[:2]
    q_rest = None if c.rest_posture is None else rest_configuration(kinematics, c.rest_posture)
    waypoints = None
    if c.trajectory == "waypoints":
        from adaptive_tracking.scenario.waypoints import read_waypoints

        if c.waypoints is None:
            raise ParameterError("trajectory 'waypoints' needs a waypoint file (--waypoints FILE.csv)")
        waypoints = read_waypoints(c.waypoints, axes)
    elif c.waypoints is not None:
        raise ParameterError(f"a waypoint file is only read with trajectory 'waypoints', "
                             f"not {c.trajectory!r}")
    # the same arm and path as a run before: its placement from the cache (placement_cache)
    placement = cached_placement(
        kinematics, name, kind=c.trajectory, size=c.size, period=c.period, duration=c.duration,
        center=None if c.center is None else np.asarray(c.center, dtype=float), plane=plane,
        start_offset=c.start_offset, blend_time=c.blend_time, seed=c.seed,
        ready_pose=loaded.spec.ready_pose, q_rest=q_rest,
        trajectory=None if waypoints is None else waypoints.trajectory,
    )

    path_dynamics = check_path_dynamics(kinematics, placement.reference, placement.path, name,
                                        effort_limits=c.effort_limits)
    pose_path = None
    if plant.orientation:
        placement = with_orientation(placement, plant, c)
        if loaded.m_task == plant.n:  # square: the reference fixes the joint path
            from adaptive_tracking.scenario.pose_path import check_pose_path

            pose_path = check_pose_path(kinematics, placement.reference, c.duration,
                                        placement.q0, loaded.rotation_axes, name)

    step = 1.0 / c.rate if c.rate else c.dt
    gains, posture, details = entry.default_gains(
        control_model, placement.q_rest, theta_k0, theta_d0, step)
    gains = registry.with_overrides(gains, dict(c.gains), "--gains")
    if c.gains:
        details = {**details, "overrides": {k: v for k, v in c.gains}}
    controller = entry.build(control_model, gains, theta_k0, theta_d0, posture=posture)
    disturbance = make_disturbance(c.disturbance, name, true_plant.model, placement.q_rest)
    meta = {
        "robot": name,
        "urdf_path": str(loaded.spec.urdf_path),
        "task_frame": loaded.spec.task_frame,
        "task_axes": axes,
        "case": "run",
        "dt": c.dt,
        "scenario": {
            k: (list(v) if isinstance(v, tuple) else v) for k, v in c.__dict__.items()
        },
        "payload_kg": c.payload,
        "payload_radius_m": PAYLOAD_RADIUS,
        "tool_offset_m": true_plant.tool_offset.tolist(),
        "length_factors": true_plant.length_factors.tolist(),
        # readable joint coordinates (rad, or m for prismatic joints; n entries), what a person
        # reads and what --rest-posture takes; the configurations (nq) are in "*_configuration"
        "q_rest": kinematics.angles(placement.q_rest).tolist(),
        "q0": kinematics.angles(placement.q0).tolist(),
        "q_rest_configuration": placement.q_rest.tolist(),
        "q0_configuration": placement.q0.tolist(),
        "joint_names": list(kinematics.coordinates.joint_names),
        "joint_kinds": list(kinematics.coordinates.kinds),
        "locked_joints": list(loaded.locked_joints),
        "auto_locked_joints": list(loaded.auto_locked_joints),
        "placement_search": dict(placement.search),
        "waypoints": None if waypoints is None else waypoints.describe(),
        # one-line notes for the person running it (run prints them): what was ignored
        "notes": [] if waypoints is None else list(waypoints.notes),
        "trajectory_center": placement.center.tolist(),
        "path_min_singular_value": placement.path.min_singular_value,
        "path_dynamics": path_dynamics,  # largest joint speed and torque / their limits
        # square tasks with orientation: the pose path's smallest singular value (pose_path)
        "pose_path": pose_path,
        "gain_rule": details,
        "kinematic_parameter_names": list(control_model.kinematic_parameter_names),
        "dynamic_parameter_names": list(control_model.dynamic_parameter_names),
        "theta_k0": theta_k0.tolist(),
        "theta_d0": theta_d0.tolist(),
        "initial_estimates": c.initial_estimates,
    }
    scenario = Scenario(
        config=c, loaded=loaded, control_model=control_model, true_plant=true_plant, plant=plant,
        truth=truth, theta_k0=theta_k0, theta_d0=theta_d0, controller=controller,
        gain_details=details, placement=placement, disturbance=disturbance, meta=meta,
    )
    if physics == PAPER_DEFAULT:
        return scenario  # the rigid, frictionless world: nothing to rebuild
    return apply_physics(scenario, physics)
