"""Closed-loop simulation: the true plant, the RK4 / sampled-data loop, and its log."""

from adaptive_tracking.simulation.log import SimulationResult, load_npz
from adaptive_tracking.simulation.plant import Plant
from adaptive_tracking.simulation.simulator import Truth, simulate

__all__ = ["Plant", "SimulationResult", "Truth", "load_npz", "simulate"]
