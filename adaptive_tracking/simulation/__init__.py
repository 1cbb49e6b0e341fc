"""Closed-loop simulation: the plant seam, the Pinocchio plant, the RK4 / sampled-data loop, and
its log."""

from adaptive_tracking.simulation.log import SimulationResult, load_npz
from adaptive_tracking.simulation.plant import PinocchioPlant
from adaptive_tracking.simulation.protocol import Plant
from adaptive_tracking.simulation.simulator import Truth, simulate

__all__ = ["PinocchioPlant", "Plant", "SimulationResult", "Truth", "load_npz", "simulate"]
