"""adaptive_tracking: adaptive task-space trajectory tracking for robot arms whose kinematics
and dynamics are only partly known.

    import adaptive_tracking as at

    loaded = at.load("panda")                                  # URDF + task frame + axes
    model = at.PinocchioControlModel(loaded)                   # what the controller knows
    controller = at.ABTTC(model, at.ABTTCGains(), theta_k0, theta_d0)
    online = at.OnlineController(controller, rate=1000.0)      # in your own 1 kHz loop
    tau = online.step(t, at.Measurement(q, dq, x, dx), trajectory.sample(t))

Everything a user needs is importable from here; each name is imported from its module on
first use (PEP 562), so `import adaptive_tracking` costs no numpy or Pinocchio import.

Layers, one package each, lowest first (each imports only its own layer and those below;
tests/test_structure.py checks it):
    exceptions, io  the library's errors; validation, JSON, run directories, terminal formatting
    model           URDF + task frame + axes + gravity -> Pinocchio model (registry of named
                    robots), the dynamic regressor Y_d (base parameters), the kinematic regressor
                    Y_k and J_hat, the TRUE robot of a scenario, URDF editing, the ControlModel seam
    space_robot     the paper's 2-link free-floating space robot (analytic oracle, floating model)
    controllers     ABTTC (the paper) and AJAC (the baseline), written against `ControlModel`;
                    gains and their default rules, the right inverses, OnlineController for a
                    user's loop, the controller registry
    references      desired trajectories (position, orientation) and disturbances
    simulation      the plant seam, true plants (Pinocchio, MuJoCo), one RK4 step, the closed
                    loop, logs and metrics; compiled: the same loop generated as C (CasADi)
    identification  base parameters (and physically consistent links) from a robot's torque log
    scenario        truth vs knowledge on any arm, trajectory placement, physics
    viz             meshcat scenes, replays, figures, the HTTP server of runs
    experiments     the paper's section 4 and the shared run writer; study: studies on Dask
    commands, cli   the `adaptive-tracking` commands

Where a new piece goes: a robot-model feature in model/, a trajectory in references/, a
controller in controllers/ (and its registry entry), a plant in simulation/, an output format
in io/ or viz/, a command in commands/.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# public name -> module that defines it
_EXPORTS = {
    # robots
    "load": "adaptive_tracking.model.robots",
    "load_robot": "adaptive_tracking.model.robots",
    "resolve_robot": "adaptive_tracking.model.robots",
    "registered_robots": "adaptive_tracking.model.robots",
    "RobotSpec": "adaptive_tracking.model.robots",
    "LoadedRobot": "adaptive_tracking.model.robots",
    # the control model
    "ControlModel": "adaptive_tracking.model.control_model",
    "PinocchioControlModel": "adaptive_tracking.model.pinocchio_model",
    # controllers and gains
    "ABTTC": "adaptive_tracking.controllers.abttc",
    "AJAC": "adaptive_tracking.controllers.ajac",
    "Controller": "adaptive_tracking.controllers.base",
    "Measurement": "adaptive_tracking.controllers.base",
    "Reference": "adaptive_tracking.controllers.base",
    "NullSpacePosture": "adaptive_tracking.controllers.base",
    "OnlineController": "adaptive_tracking.controllers.online",
    "ABTTCGains": "adaptive_tracking.controllers.gains",
    "AJACGains": "adaptive_tracking.controllers.gains",
    "RightInverse": "adaptive_tracking.controllers.inverse",
    "DampedRightInverse": "adaptive_tracking.controllers.inverse",
    # simulation
    "Plant": "adaptive_tracking.simulation.protocol",
    "PinocchioPlant": "adaptive_tracking.simulation.plant",
    "PlantStepper": "adaptive_tracking.simulation.integrator",
    "simulate": "adaptive_tracking.simulation.simulator",
    "Truth": "adaptive_tracking.simulation.simulator",
    "SimulationResult": "adaptive_tracking.simulation.log",
    "load_npz": "adaptive_tracking.simulation.log",
    "json_safe": "adaptive_tracking.io.jsonsafe",
    "compute_metrics": "adaptive_tracking.simulation.metrics",
    # trajectories and disturbances
    "Circle": "adaptive_tracking.references.trajectories",
    "FigureEight": "adaptive_tracking.references.trajectories",
    "MinimumJerk": "adaptive_tracking.references.trajectories",
    "Blend": "adaptive_tracking.references.trajectories",
    "PaperDisturbance": "adaptive_tracking.references.disturbances",
    "ConstantDisturbance": "adaptive_tracking.references.disturbances",
    "SinusoidalDisturbance": "adaptive_tracking.references.disturbances",
    # scenarios on any arm
    "ScenarioConfig": "adaptive_tracking.scenario",
    "build_scenario": "adaptive_tracking.scenario",
    # errors: every class of adaptive_tracking.exceptions
    "AdaptiveTrackingError": "adaptive_tracking.exceptions",
    "RobotLoadError": "adaptive_tracking.exceptions",
    "FrameNotFoundError": "adaptive_tracking.exceptions",
    "TaskSpecError": "adaptive_tracking.exceptions",
    "GainError": "adaptive_tracking.exceptions",
    "TrajectoryError": "adaptive_tracking.exceptions",
    "ParameterError": "adaptive_tracking.exceptions",
    "LogError": "adaptive_tracking.exceptions",
    "SimulationDiverged": "adaptive_tracking.exceptions",
    "ServeError": "adaptive_tracking.exceptions",
    "SingularJacobianError": "adaptive_tracking.exceptions",
    "MeasurementError": "adaptive_tracking.exceptions",
    "ControllerTimingError": "adaptive_tracking.exceptions",
    "ControllerOutputError": "adaptive_tracking.exceptions",
    "CheckpointError": "adaptive_tracking.exceptions",
    "PhysicallyInvalidModelError": "adaptive_tracking.exceptions",
    "OutputError": "adaptive_tracking.exceptions",
    "StudySpecError": "adaptive_tracking.exceptions",
    "StudyError": "adaptive_tracking.exceptions",
    "CompiledBackendUnsupported": "adaptive_tracking.exceptions",
}
# public name -> a whole module
_MODULES = {"controller_registry": "adaptive_tracking.controllers.registry"}

__all__ = sorted([*_EXPORTS, *_MODULES])


def __getattr__(name: str):
    if name in _MODULES:
        value = importlib.import_module(_MODULES[name])
    elif name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
    else:
        raise AttributeError(f"module 'adaptive_tracking' has no attribute {name!r}")
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
