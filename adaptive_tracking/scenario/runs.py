"""A built scenario and how it runs: `Scenario` holds the truth, the knowledge, the controller
and the placement (`build_scenario` makes one), simulates them and scores the result.

Units: SI throughout.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from adaptive_tracking.scenario.placement import Placement
from adaptive_tracking.model.truth import TruePlant


@dataclass
class Scenario:
    """A ready-to-run scenario: nominal knowledge, controller, truth, trajectory, start."""

    config: Any  # scenario.build.ScenarioConfig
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

    def simulate(self, observer=None, duration: float | None = None):
        """Run the closed loop (for the configured duration, or `duration` s: a probe); returns
        simulation.SimulationResult (kept up to any divergence)."""
        from adaptive_tracking.simulation import simulate

        c = self.config
        return simulate(
            self.plant,
            self.controller,
            self.placement.reference,
            c.duration if duration is None else duration,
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
            backend=c.backend,
        )

    def metrics(self, result) -> dict:
        """compute_metrics' keys plus the effort-limit check (max |tau_i| / limit_i)."""
        from adaptive_tracking.simulation.metrics import compute_metrics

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
        if getattr(self.control_model, "dynamic", None) is not None and len(result.t) > 1:
            from adaptive_tracking.scenario.learning import learning_metrics

            metrics["learning"] = learning_metrics(self, result)
        return metrics


def effort_limit_or_none(limit: np.ndarray):
    limit = np.asarray(limit, dtype=float)
    if limit.size == 0 or not np.all(np.isfinite(limit) & (limit > 0)):
        return None  # a URDF without usable limits: simulate unsaturated
    return limit
