"""Closed-loop simulation: the plant seam (`protocol`), the Pinocchio and MuJoCo plants, joint
friction, sensors, the RK4 / sampled-data loop, its log and the metrics computed from it
(`metrics`). A new plant goes here, behind the `Plant` protocol."""

from adaptive_tracking.simulation.log import SimulationResult, load_npz
from adaptive_tracking.simulation.plant import PinocchioPlant
from adaptive_tracking.simulation.protocol import Plant
from adaptive_tracking.simulation.simulator import Truth, simulate

__all__ = ["PinocchioPlant", "Plant", "SimulationResult", "Truth", "load_npz", "simulate"]
