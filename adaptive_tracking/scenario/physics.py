"""The physics a scenario runs in, as objects: which plant (Pinocchio or MuJoCo), the truth's
friction and armature, the model's per-joint terms, the projection bounds and the camera.

`Physics` gathers the settings (each a value the command line states in one flag);
`apply_physics(scenario, physics)` returns a copy of a built `Scenario` (from `build_scenario`)
with them wired in: the control model rebuilt with the model's joint terms, the plant made on
the chosen engine with the truth's friction, the truth (for the Lyapunov log) and the initial
estimates extended to the new parameters, the default gains and bounds recomputed from what the
controller knows, and the camera placed between the plant and the controller. Nothing here
touches the controller's knowledge with the truth: bounds and gains come from the nominal
model and the initial estimates only.

    scenario = apply_physics(build_scenario(config), Physics(plant="mujoco",
                             friction=JointFriction(coulomb=1.0, viscous=0.5, armature=0.1)))
    result = scenario.simulate()

Units: SI (N m, N m s/rad, kg m^2, Hz, s, m).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from adaptive_tracking.controllers.default_gains import DEFAULT_BOUND_RULE, BoundRule, default_bounds
from adaptive_tracking.io.choices import CONTROL_COULOMB_WIDTH
from adaptive_tracking.model.dynamics import JointTerms
from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.scenario.runs import Scenario, effort_limit_or_none
from adaptive_tracking.scenario.knowledge import initial_estimates


@dataclass(frozen=True)
class Physics:
    """plant: "pinocchio" or "mujoco"; friction: the truth's JointFriction (None: frictionless,
    the model's armature); model_terms: the model's JointTerms (None: the rigid-body regressor,
    as the paper's); projection: drift protection on both update laws with `bounds` (a
    BoundRule); camera: a simulation.sensors.CameraModel or None (ideal x, x')."""

    plant: str = "pinocchio"
    friction: Any = None
    model_terms: JointTerms | None = None
    projection: bool = False
    bounds: BoundRule = DEFAULT_BOUND_RULE
    camera: Any = None
    # the dynamic update law (scenario.adaptation): "physical", "box" or "plain"; None: "box"
    # with the projection on, "plain" without
    adaptation: str | None = None
    # composite adaptation (controllers.composite): the filter bandwidth in 1/s, None: off
    composite: float | None = None
    composite_weight: float = 1.0  # R = weight / eta (controllers.composite)
    # excitation-aware leakage of theta_k_hat (controllers.excitation): "SIGMA[,EPS[,T]]", None: off
    kinematic_leakage: str | None = None
    # the kinematic prediction error's weight rho in the theta_k law (controllers.abttc,
    # controllers.ajac; the default kinematic gain is divided by 1 + rho); None or 0: off
    kinematic_prediction: float | None = None

    @property
    def law(self) -> str:
        from adaptive_tracking.scenario.adaptation import adaptation_of

        return adaptation_of(self)

    def describe(self) -> dict:
        return {
            "plant": self.plant,
            "model_terms": None if self.model_terms is None else self.model_terms.describe(),
            "projection": dataclasses.asdict(self.bounds) if self.projection else None,
            "camera": None if self.camera is None else self.camera.describe(),
            "adaptation": self.law,
            "composite_bandwidth_1_s": self.composite,
            "composite_weight": self.composite_weight if self.composite is not None else None,
            "kinematic_prediction": self.kinematic_prediction or None,
            "kinematic_leakage": None if self.kinematic_leakage is None
            else self.leakage().describe(),
        }

    def leakage(self):
        """The ExcitationLeakage of `kinematic_leakage`, or None."""
        if self.kinematic_leakage is None:
            return None
        from adaptive_tracking.controllers.excitation import ExcitationLeakage

        return ExcitationLeakage.from_text(self.kinematic_leakage)


# The defaults the issue asks for: model terms and projection on for `run` / `bench` on arms,
# off for `paper` (whose numbers must not move).
ARM_DEFAULT = Physics(model_terms=JointTerms(coulomb_width=CONTROL_COULOMB_WIDTH),
                      projection=True)
PAPER_DEFAULT = Physics()


def physics_of(config, paper: bool = False) -> Physics:
    """The Physics a ScenarioConfig states through its (optional) fields, each read with its
    default when absent, so a config without them gives today's behaviour on the Pinocchio plant
    apart from the arm defaults:

        plant: str = "pinocchio"              --plant pinocchio|mujoco
        friction: str | None = None           --friction C[,V]   (JointFriction.from_text)
        armature: str | None = None           --armature A
        truth_friction: str = "urdf"          "urdf": unset fields take the URDF's values
                                              (JointFriction()); "none": frictionless truth
        model_friction: bool | None = None    --model-friction / --no-model-friction
                                              (None: on for arms, off when paper=True)
        coulomb_width: float = 0.01           --coulomb-width (model's smooth sign, rad/s;
                                              io.choices.CONTROL_COULOMB_WIDTH)
        projection: bool | None = None        --projection / --no-projection (None: as above)
        bounds: tuple = ()                    --bounds name=value,... (BoundRule fields)
        camera_rate: float | None = None      --camera-rate HZ
        camera_latency: float = 0.0           --camera-latency S
        camera_noise: float = 0.0             --camera-noise M
        adaptation: str | None = None         --adaptation physical|box|plain
        composite: float | None = None        --composite [LAMBDA]  (filter bandwidth, 1/s)
        composite_weight: float = 1.0         --composite-weight W
        kinematic_leakage: str | None = None  --kinematic-leakage SIGMA[,EPS[,T]] | off
        kinematic_prediction: float | None    --kinematic-prediction RHO (0: off)
    """
    from adaptive_tracking.controllers.default_gains import BoundRule
    from adaptive_tracking.simulation.friction import JointFriction
    from adaptive_tracking.simulation.sensors import camera_model

    def get(name, default):
        return getattr(config, name, default)

    friction_text, armature_text = get("friction", None), get("armature", None)
    source = get("truth_friction", "urdf")
    if source not in ("urdf", "none"):
        raise ParameterError(f"truth_friction={source!r}: use urdf or none")
    if friction_text is None and armature_text is None:
        friction = JointFriction() if source == "urdf" else None
    else:
        friction = JointFriction.from_text(friction_text, armature_text)
        if source == "none":  # unset fields are zero rather than the URDF's
            friction = JointFriction(
                coulomb=0.0 if friction.coulomb is None else friction.coulomb,
                viscous=0.0 if friction.viscous is None else friction.viscous,
                armature=0.0 if friction.armature is None else friction.armature)
    model_friction = get("model_friction", None)
    model_friction = (not paper) if model_friction is None else bool(model_friction)
    projection = get("projection", None)
    projection = (not paper) if projection is None else bool(projection)
    rule = BoundRule()
    overrides = dict(get("bounds", ()) or ())
    if overrides:
        known = {f.name for f in dataclasses.fields(BoundRule)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ParameterError(f"--bounds: unknown {', '.join(unknown)}; known: "
                                 f"{', '.join(sorted(known))}")
        rule = dataclasses.replace(rule, **{k: float(v) for k, v in overrides.items()})
    return Physics(
        plant=get("plant", "pinocchio"),
        friction=friction,
        model_terms=(JointTerms(coulomb_width=get("coulomb_width", CONTROL_COULOMB_WIDTH))
                     if model_friction else None),
        projection=projection,
        bounds=rule,
        camera=camera_model(get("camera_rate", None), get("camera_latency", 0.0),
                            get("camera_noise", 0.0), seed=get("seed", 0)),
        adaptation=get("adaptation", None),
        composite=get("composite", None),
        composite_weight=get("composite_weight", 1.0),
        kinematic_leakage=None if str(get("kinematic_leakage", None)).lower() in ("none", "off")
        else get("kinematic_leakage", None),
        kinematic_prediction=get("kinematic_prediction", None),
    )


@dataclass
class PhysicalScenario(Scenario):
    """A Scenario whose simulate() also applies the measurement model (camera)."""

    measurement_model: Any = None
    physics: Physics = field(default_factory=Physics)

    def simulate(self, observer=None, duration: float | None = None):
        from adaptive_tracking.simulation import simulate

        c = self.config
        if self.measurement_model is not None and not c.rate:
            raise ParameterError("a camera needs a sampled-data controller: give --rate HZ")
        return simulate(
            self.plant, self.controller, self.placement.reference,
            c.duration if duration is None else duration, dt=c.dt,
            mode="sampled" if c.rate else "continuous", rate=c.rate,
            disturbance=self.disturbance, truth=self.truth, q0=self.placement.q0,
            dq0=self.placement.dq0, log_every=c.log_every, observer=observer, meta=self.meta,
            measurement_model=self.measurement_model,
            backend=c.backend,
        )


def slower_kinematic_gain(gains, factor: float):
    """`gains` with the kinematic adaptation gain (ABTTC's gamma_k, AJAC's l_k) divided by
    `factor` (what the kinematic prediction error's weight rho asks: factor 1 + rho)."""
    name = "gamma_k" if hasattr(gains, "gamma_k") else "l_k"
    value = np.asarray(getattr(gains, name), dtype=float) / factor
    return dataclasses.replace(gains, **{name: float(value) if value.ndim == 0
                                         else tuple(value.tolist())})


def apply_physics(scenario: Scenario, physics: Physics, controller: str | None = None,
                  control_model=None) -> PhysicalScenario:
    """`scenario` with `physics` wired in (module docstring). controller: another registered
    controller name than the scenario's (e.g. "ajac" for the same truth and start);
    control_model: a PinocchioControlModel with `physics.model_terms` to reuse."""
    from adaptive_tracking.controllers import registry
    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel
    from adaptive_tracking.simulation import Truth
    from adaptive_tracking.simulation.engines import make_plant

    c = scenario.config
    loaded = scenario.loaded
    terms = physics.model_terms
    if control_model is None:
        current = getattr(scenario.control_model, "joint_terms", None)
        wanted = JointTerms.none() if terms is None else terms
        if current == wanted:
            control_model = scenario.control_model
        else:
            control_model = PinocchioControlModel(loaded, unknown_tool_offset=True,
                                                  joint_terms=terms)
    true_plant = scenario.true_plant
    limit = effort_limit_or_none(true_plant.effort_limit) if c.effort_limits else None
    plant = make_plant(physics.plant, loaded, true_plant, limit, friction=physics.friction)
    full_truth = np.asarray(control_model.dynamic.full_parameters(true_plant.model,
                                                                   plant.friction))
    truth = Truth(
        theta_k=np.asarray(control_model.true_kinematic_parameters(true_plant.model,
                                                                   true_plant.frame_id)),
        theta_d=np.asarray(control_model.dynamic.E @ full_truth),
        theta_d_full=full_truth,
    )
    theta_k0, theta_d0 = initial_estimates(control_model, loaded, c)
    entry = registry.get(controller or c.controller)
    step = 1.0 / c.rate if c.rate else c.dt
    gains, posture, details = entry.default_gains(
        control_model, scenario.placement.q_rest, theta_k0, theta_d0, step)
    rho = physics.kinematic_prediction or 0.0
    if rho:  # the same learning rate of th_k~, 1 + rho times less of the dynamic residual
        gains = slower_kinematic_gain(gains, 1.0 + rho)
    gains = registry.with_overrides(gains, dict(c.gains), "--gains")
    law = physics.law
    bounds = {}
    if physics.projection or law == "box":
        kinematic, dynamic = default_bounds(control_model, physics.bounds)
        if physics.projection:
            bounds["kinematic_bounds"] = kinematic
        if law == "box":
            bounds["dynamic_bounds"] = dynamic
    if law == "physical":
        from adaptive_tracking.scenario.adaptation import default_physical_law
        from adaptive_tracking.scenario.knowledge import nominal_full_estimate

        resolved = gains.resolve(control_model)
        damping = resolved.eta if hasattr(resolved, "eta") else resolved.k
        bounds["physical"] = default_physical_law(
            control_model, nominal_full_estimate(control_model, loaded, c.param_error, c.seed,
                                                 c.length_error),
            damping, scenario.placement.q_rest, step=(1.0 / c.rate) if c.rate else 0.0)
        theta_d0 = bounds["physical"].base(bounds["physical"].pi0)
    if physics.composite is not None:
        from adaptive_tracking.controllers.composite import CompositeAdaptation

        bounds["composite"] = CompositeAdaptation(bandwidth=physics.composite,
                                                  weight=physics.composite_weight)
    if physics.kinematic_leakage is not None:
        bounds["excitation"] = physics.leakage()
    if rho:
        bounds["kinematic_prediction"] = rho
    built = entry.build(control_model, gains, theta_k0, None if law == "physical" else theta_d0,
                        posture=posture, **bounds)
    meta = {
        **scenario.meta,
        "controller_name": entry.name,
        "physics": physics.describe(),
        "plant": plant.describe(),
        "gain_rule": details,
        "dynamic_parameter_names": list(control_model.dynamic_parameter_names),
        "theta_k0": theta_k0.tolist(),
        "theta_d0": theta_d0.tolist(),
    }
    fields = {f.name: getattr(scenario, f.name) for f in dataclasses.fields(Scenario)}
    fields.update(control_model=control_model, plant=plant, truth=truth, theta_k0=theta_k0,
                  theta_d0=theta_d0, controller=built, gain_details=details, meta=meta)
    return PhysicalScenario(**fields, measurement_model=physics.camera, physics=physics)


__all__ = ["ARM_DEFAULT", "PAPER_DEFAULT", "Physics", "PhysicalScenario", "apply_physics",
           "physics_of"]
