"""Choosing the physics engine of the truth: `make_plant("pinocchio" | "mujoco", ...)` builds
either plant from the same scenario truth (a module of its own, so the two plant modules do
not import each other).
"""

from __future__ import annotations

from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.simulation.friction import JointFriction
from adaptive_tracking.simulation.plant import PinocchioPlant

PLANT_ENGINES = ("pinocchio", "mujoco")


def make_plant(engine: str, loaded, true_plant, effort_limit=None, *,
               friction: JointFriction | None = None, urdf_path=None):
    """The plant of a scenario's truth (`scenario.TruePlant`, built from the nominal `loaded`)
    on `engine` ("pinocchio" or "mujoco"), with the same effort limits and friction.
    urdf_path: where the MuJoCo plant writes the true robot's URDF (default: a temporary file).
    ParameterError for an unknown engine or a missing `mujoco` package."""
    if engine == "pinocchio":
        return PinocchioPlant.from_truth(true_plant, effort_limit, friction=friction)
    if engine == "mujoco":
        from adaptive_tracking.simulation.mujoco_plant import MujocoPlant

        return MujocoPlant.from_truth(loaded, true_plant, effort_limit, friction=friction,
                                      urdf_path=urdf_path)
    raise ParameterError(f"unknown plant {engine!r}: use {', '.join(PLANT_ENGINES)}")
