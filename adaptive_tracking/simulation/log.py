"""The record of one closed-loop run and its `.npz` file (the format H4's replays read).

Keys (T log samples, n joints, m task axes, nk / nd kinematic / dynamic parameters):
    t (T,) s; q, dq (T, n) rad, rad/s; x, dx, x_d, dx_d (T, m) m, m/s; tau (T, n) N m (the actuator
    torque applied, after any saturation); theta_k_hat (T, nk); theta_d_hat (T, nd);
    lyapunov (T,) (NaN where the truth was not given); meta: a JSON string (robot, urdf path,
    task frame and axes, controller and gains, dt, mode, divergence, ...).
Optional keys: ddx_d (T, m), tau_d (T, n) (disturbance), and controller extras such as mu, nu.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from adaptive_tracking.io.jsonsafe import json_safe

REQUIRED_KEYS = (
    "t", "q", "dq", "x", "dx", "x_d", "dx_d", "tau", "theta_k_hat", "theta_d_hat", "lyapunov",
)


@dataclass
class SimulationResult:
    """Logged signals of one run (decimated), full-rate accumulators, and how the run ended.

    `ise` is the integral of ``|z1|^2 = |x - x_d|^2`` (m^2 s) over the whole run at the integration
    step (trapezoid), `max_abs_tau` the largest applied ``|tau|`` per joint at any step (N m).
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    x: np.ndarray
    dx: np.ndarray
    x_d: np.ndarray
    dx_d: np.ndarray
    tau: np.ndarray
    theta_k_hat: np.ndarray
    theta_d_hat: np.ndarray
    lyapunov: np.ndarray | None
    diverged: bool = False
    diverged_at: float | None = None
    divergence_reason: str | None = None
    wall_time_s: float = 0.0
    ise: float = 0.0
    max_abs_tau: np.ndarray | None = None
    duration: float = 0.0
    dt: float = 1e-3
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    @property
    def error(self) -> np.ndarray:
        """``|x - x_d|`` at each log sample (T,), m."""
        return np.linalg.norm(self.x - self.x_d, axis=1)

    @property
    def simulated_until(self) -> float:
        return float(self.t[-1]) if self.t.size else 0.0

    def arrays(self) -> dict[str, np.ndarray]:
        out = {key: getattr(self, key) for key in REQUIRED_KEYS if key != "lyapunov"}
        out["lyapunov"] = (
            self.lyapunov if self.lyapunov is not None else np.full(self.t.shape, np.nan)
        )
        out.update(self.extras)
        return out

    def full_meta(self) -> dict:
        meta = dict(self.meta)
        meta.update(
            {
                "diverged": bool(self.diverged),
                "diverged_at": self.diverged_at,
                "divergence_reason": self.divergence_reason,
                "wall_time_s": self.wall_time_s,
                "duration": self.duration,
                "dt": self.dt,
                "ise_full_rate": self.ise,
                "max_abs_tau": None if self.max_abs_tau is None else self.max_abs_tau,
            }
        )
        return json_safe(meta)

    def save_npz(self, path) -> Path:
        """Write the log as a compressed `.npz` (keys in the module docstring); returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = self.arrays()
        np.savez_compressed(path, meta=np.array(json.dumps(self.full_meta())), **arrays)
        return path


def load_npz(path) -> SimulationResult:
    """Read a log written by `save_npz` back into a SimulationResult."""
    with np.load(Path(path), allow_pickle=False) as data:
        arrays = {key: data[key] for key in data.files}
    meta = json.loads(str(arrays.pop("meta")))
    core = {key: arrays.pop(key) for key in REQUIRED_KEYS}
    lyapunov = core.pop("lyapunov")
    return SimulationResult(
        **core,
        lyapunov=None if np.all(np.isnan(lyapunov)) else lyapunov,
        diverged=bool(meta.get("diverged", False)),
        diverged_at=meta.get("diverged_at"),
        divergence_reason=meta.get("divergence_reason"),
        wall_time_s=float(meta.get("wall_time_s") or 0.0),
        ise=float(meta.get("ise_full_rate") or 0.0),
        max_abs_tau=None if meta.get("max_abs_tau") is None else np.asarray(meta["max_abs_tau"]),
        duration=float(meta.get("duration") or 0.0),
        dt=float(meta.get("dt") or 1e-3),
        extras=arrays,
        meta=meta,
    )
