"""A whole scenario: `build_scenario(ScenarioConfig(...))` assembles the truth, the knowledge,
the placement, the controller with its default gains (through the controller registry) and the
disturbance; `Scenario.simulate()` and `Scenario.metrics(result)` run and score it.

Units: SI throughout (m, kg, kg m^2, rad, s).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.payload import PAYLOAD_RADIUS
from adaptive_tracking.scenario.disturbance import make_disturbance
from adaptive_tracking.scenario.knowledge import nominal_estimates
from adaptive_tracking.scenario.placement import (
    Placement,
    TaskKinematics,
    place_trajectory,
)
from adaptive_tracking.scenario.truth import TruePlant, build_true_plant


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything that defines a run (SI units). `robot` is a registered name or a URDF path
    (then `frame` is required); None for center means "at the rest posture's tool point"."""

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


@dataclass
class Scenario:
    """A ready-to-run scenario: nominal knowledge, controller, truth, trajectory, start."""

    config: ScenarioConfig
    loaded: Any  # nominal LoadedRobot (what the controller is built from)
    control_model: Any  # PinocchioControlModel of `loaded`
    true_plant: TruePlant
    plant: Any  # simulation.Plant of the truth
    truth: Any  # simulation.Truth (for the Lyapunov function only)
    theta_k0: np.ndarray
    theta_d0: np.ndarray
    controller: Any
    gain_details: dict
    placement: Placement
    disturbance: Any
    meta: dict = field(default_factory=dict)

    def simulate(self, observer=None):
        """Run the closed loop; returns simulation.SimulationResult (kept up to any divergence)."""
        from adaptive_tracking.simulation import simulate

        c = self.config
        return simulate(
            self.plant,
            self.controller,
            self.placement.reference,
            c.duration,
            dt=c.dt,
            mode="sampled" if c.rate else "continuous",
            rate=c.rate,
            disturbance=self.disturbance,
            truth=self.truth,
            q0=self.placement.q0,
            dq0=self.placement.dq0,
            log_every=c.log_every,
            observer=observer,
            meta=self.meta,
        )

    def metrics(self, result) -> dict:
        """compute_metrics' keys plus the effort-limit check (max |tau_i| / limit_i)."""
        from adaptive_tracking.metrics import compute_metrics

        metrics = compute_metrics(result, self.controller)
        limit = self.true_plant.effort_limit
        peak = np.asarray(result.max_abs_tau if result.max_abs_tau is not None else np.zeros(limit.size))
        finite = np.isfinite(limit) & (limit > 0)
        ratio = float(np.max(peak[finite] / limit[finite])) if finite.any() else None
        metrics.update(
            {
                "max_torque_per_joint": peak.tolist(),
                "effort_limit": [float(v) if np.isfinite(v) else None for v in limit],
                "max_torque_ratio": ratio,
                # applied torques are saturated at the limit: reaching it means it clipped
                "within_effort_limits": None if ratio is None else bool(ratio < 1.0 - 1e-9),
            }
        )
        return metrics


def _effort_limit_or_none(limit: np.ndarray):
    limit = np.asarray(limit, dtype=float)
    if limit.size == 0 or not np.all(np.isfinite(limit) & (limit > 0)):
        return None  # a URDF without usable limits: simulate unsaturated
    return limit


def build_scenario(config: ScenarioConfig, loaded=None, control_model=None) -> Scenario:
    """Assemble a scenario. The controller is built from the NOMINAL `loaded` robot and its
    control model only; the truth (payload, tool, lengths) lives in the plant and in `truth`.

    `loaded` / `control_model` may be passed to reuse models built once (bench workers)."""
    from adaptive_tracking import robots
    from adaptive_tracking.controllers import registry
    from adaptive_tracking.pinocchio_model import PinocchioControlModel
    from adaptive_tracking.simulation import PinocchioPlant, Truth

    c = config
    entry = registry.get(c.controller)
    for name, value, low in (("duration", c.duration, 0.0), ("dt", c.dt, 0.0)):
        if not np.isfinite(value) or value <= low:
            raise ParameterError(f"{name} must be > 0 s, got {value}")
    if c.rate is not None and (not np.isfinite(c.rate) or c.rate <= 0):
        raise ParameterError(f"rate must be > 0 Hz, got {c.rate}")
    if loaded is None:
        loaded = robots.load(c.robot, frame=c.frame, task=c.task)
    if control_model is None:
        control_model = PinocchioControlModel(loaded, unknown_tool_offset=True)
    name = loaded.spec.name

    true_plant = build_true_plant(loaded, c.payload, c.tool_offset, c.length_perturbation, c.seed)
    truth = Truth(
        theta_k=np.asarray(
            control_model.true_kinematic_parameters(true_plant.model, true_plant.frame_id)),
        theta_d=np.asarray(control_model.true_dynamic_parameters(true_plant.model)),
    )
    theta_k0, theta_d0 = nominal_estimates(control_model, loaded, c.param_error, c.seed,
                                           c.length_error)

    limit = _effort_limit_or_none(true_plant.effort_limit) if c.effort_limits else None
    plant = PinocchioPlant(true_plant.model, true_plant.frame_id, true_plant.task_rows,
                           effort_limit=limit)
    kinematics = TaskKinematics(plant)
    axes = "".join("xyz"[r] for r in true_plant.task_rows)
    plane = c.plane if len(axes) > 2 else axes[:2]
    placement = place_trajectory(
        kinematics, name, kind=c.trajectory, size=c.size, period=c.period, duration=c.duration,
        center=None if c.center is None else np.asarray(c.center, dtype=float), plane=plane,
        start_offset=c.start_offset, blend_time=c.blend_time, seed=c.seed,
        ready_pose=loaded.spec.ready_pose,
    )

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
        "q_rest": placement.q_rest.tolist(),
        "q0": placement.q0.tolist(),
        "trajectory_center": placement.center.tolist(),
        "path_min_singular_value": placement.path.min_singular_value,
        "gain_rule": details,
        "kinematic_parameter_names": list(control_model.kinematic_parameter_names),
        "dynamic_parameter_names": list(control_model.dynamic_parameter_names),
        "theta_k0": theta_k0.tolist(),
        "theta_d0": theta_d0.tolist(),
    }
    return Scenario(
        config=c, loaded=loaded, control_model=control_model, true_plant=true_plant, plant=plant,
        truth=truth, theta_k0=theta_k0, theta_d0=theta_d0, controller=controller,
        gain_details=details, placement=placement, disturbance=disturbance, meta=meta,
    )
