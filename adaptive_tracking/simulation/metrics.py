"""Scalar metrics of one run, as written to `metrics.json` (JSON-safe; None = not applicable).

    settle_time_1cm, settle_time_1mm   last time (s) |z1| = |x - x_d| exceeded 1 cm / 1 mm
                                       (0.0 if it never did; None if it still does at the end)
    ise                                integral of |z1|^2 (m^2 s), at the integration step
    max_error_tail, rms_error_tail     max and RMS of |z1| (m) over the second half of the run
    max_torque                         largest applied |tau_i| (N m) at any step
    final_error                        |z1| at the end (m)
    diverged, diverged_at              whether the run failed by the one failure rule
                                       (simulation.failure) and when (s) it began
    divergence_reason                  why (one line), None when it did not
    lyapunov_max_increase              largest increase of the Lyapunov function between log
                                       samples (0.0 if it never increased; None without truth)
    theorem1_bound                     V2(0) / alpha (ABTTC, m^2 s): Theorem 1 bounds ise by it
    guaranteed_l2_gain                 gamma that the gains guarantee by eq. 47 with rho = 1 (ABTTC)
    wall_time_s                        wall-clock time of the simulation (s)
    rms_orientation_error_tail,        RMS and max of the orientation error angle (rad) over the
    max_orientation_error_tail         second half, on pose tasks (None on position tasks; the
                                       error keys above always mean position)
    min_joint_limit_margin             smallest distance (rad, or m for a prismatic joint) of any
                                       limited joint to its nearer limit over the logged samples;
                                       negative when a limit was crossed (continuous joints and
                                       joints without limits excluded; None when none has limits
                                       or the controller's model does not say)
    closest_joint_limit_joint          the joint where that happened (its name)
"""

from __future__ import annotations

import math

import numpy as np

from adaptive_tracking.simulation.log import SimulationResult, json_safe

METRIC_KEYS = (
    "settle_time_1cm",
    "settle_time_1mm",
    "ise",
    "max_error_tail",
    "rms_error_tail",
    "max_torque",
    "final_error",
    "diverged",
    "diverged_at",
    "divergence_reason",
    "lyapunov_max_increase",
    "theorem1_bound",
    "guaranteed_l2_gain",
    "wall_time_s",
    "rms_orientation_error_tail",
    "max_orientation_error_tail",
    "min_joint_limit_margin",
    "closest_joint_limit_joint",
)


def settle_time(t: np.ndarray, error: np.ndarray, threshold: float) -> float | None:
    """Last time the error exceeded `threshold`: 0.0 if never, None if it exceeds it at the end."""
    if error.size == 0:
        return None
    above = np.flatnonzero(error > threshold)
    if above.size == 0:
        return 0.0
    if above[-1] == error.size - 1:
        return None
    return float(t[above[-1]])


def joint_limit_margin(angles: np.ndarray, coordinates) -> tuple[float | None, str | None]:
    """(smallest margin, joint name) of logged readable joint coordinates `angles` (samples, n)
    to the limits of a model's `JointCoordinates` (its `limited` joints only): min over samples
    and joints of min(q_i - lower_i, upper_i - q_i), negative past a limit; (None, None) when
    no joint has limits or there is no sample."""
    limited = np.asarray(coordinates.limited, dtype=bool)
    angles = np.asarray(angles, dtype=float)
    if not limited.any() or angles.ndim != 2 or angles.shape[0] == 0 \
            or angles.shape[1] != limited.size:
        return None, None
    margin = np.minimum(angles - coordinates.lower, coordinates.upper - angles)[:, limited]
    margin = np.where(np.isfinite(margin), margin, np.inf)
    per_joint = margin.min(axis=0)
    worst = int(np.argmin(per_joint))
    if not np.isfinite(per_joint[worst]):
        return None, None
    return float(per_joint[worst]), str(np.asarray(coordinates.joint_names)[limited][worst])


def compute_metrics(
    result: SimulationResult,
    controller=None,
    tail_from: float | None = None,
    rho: float = 1.0,
) -> dict:
    """The metrics of `result` (see module docstring). `controller` enables the keys its `capabilities`
    offer (theorem1_bound, guaranteed_l2_gain: ABTTC's); `tail_from` (s) defaults to half the requested duration."""
    t = result.t
    error = result.error
    duration = result.duration or (float(t[-1]) if t.size else 0.0)
    tail_start = 0.5 * duration if tail_from is None else float(tail_from)
    in_tail = t >= tail_start - 1e-9
    tail = error[in_tail] if t.size else error
    angle = result.extras.get("orientation_error")
    angle_tail = None if angle is None else np.asarray(angle)[in_tail]

    lyapunov_increase = None
    if result.lyapunov is not None and result.lyapunov.size >= 2:
        finite = result.lyapunov[np.isfinite(result.lyapunov)]
        if finite.size >= 2:
            lyapunov_increase = max(0.0, float(np.max(np.diff(finite))))

    theorem1 = None
    l2_gain = None
    capabilities = getattr(controller, "capabilities", frozenset())
    if "guaranteed_l2_gain" in capabilities:
        l2_gain = controller.guaranteed_l2_gain(rho)
    if "theorem1_bound" in capabilities and result.lyapunov is not None and result.lyapunov.size \
            and math.isfinite(result.lyapunov[0]):
        theorem1 = controller.theorem1_bound(float(result.lyapunov[0]))

    coordinates = getattr(getattr(controller, "model", None), "coordinates", None)
    margin, closest = (None, None) if coordinates is None else joint_limit_margin(result.q, coordinates)

    metrics = {
        "settle_time_1cm": settle_time(t, error, 0.01),
        "settle_time_1mm": settle_time(t, error, 0.001),
        "ise": float(result.ise),
        "max_error_tail": float(np.max(tail)) if tail.size else None,
        "rms_error_tail": float(np.sqrt(np.mean(tail**2))) if tail.size else None,
        "max_torque": None if result.max_abs_tau is None else float(np.max(result.max_abs_tau)),
        "final_error": float(error[-1]) if error.size else None,
        "diverged": bool(result.diverged),
        "diverged_at": None if result.diverged_at is None else float(result.diverged_at),
        "divergence_reason": result.divergence_reason if result.diverged else None,
        "lyapunov_max_increase": lyapunov_increase,
        "theorem1_bound": theorem1,
        "guaranteed_l2_gain": l2_gain,
        "wall_time_s": float(result.wall_time_s),
        "rms_orientation_error_tail": None if angle_tail is None or not angle_tail.size
        else float(np.sqrt(np.mean(angle_tail**2))),
        "max_orientation_error_tail": None if angle_tail is None or not angle_tail.size
        else float(np.max(angle_tail)),
        "min_joint_limit_margin": margin,
        "closest_joint_limit_joint": closest,
    }
    return json_safe(metrics)
