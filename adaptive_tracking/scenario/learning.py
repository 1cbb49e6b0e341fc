"""What a run learned, for metrics.json (`learning_metrics`): the base-parameter error over time,
the torque prediction error of the final estimates, the payload read off the physical law's
per-link estimates, and what cannot be identified.

Torque prediction error. The log has no joint acceleration, so the estimate is scored the way
composite adaptation scores it (controllers.composite): through the first-order filter
f = lambda / (s + lambda) (lambda = 10 1/s), f[tau] = W theta with the filtered regressor W built
from q and q' only (dynamics.DynamicRegressor.momentum_regressors), applied to the logged q, q'
and applied (saturated) torque; the filter is discretized exactly for inputs held over each log
period. epsilon = W theta_hat - f[tau] (N m), RMS per joint over the last quarter of the run.
The filter starts FILTER_WARM_UP time constants before that quarter from a zero state: what it
leaves out weighs at most exp(-FILTER_WARM_UP) ~ 2e-9 of the filtered values, and a long run
pays for the scored quarter only, not for its whole log (the regressors are the cost).

Payload (physical law only: it logs the full per-link estimates). Assumption: the payload is a
point mass at the tool point (the task frame's nominal placement plus the estimated tool offset
where it is a base parameter), and everything the holding link's estimate gained since the start
is that mass: least squares of [dm; dh] = m [1; p] gives m = (dm + p . dh) / (1 + |p|^2).

Units: kg, m, N m, s.
"""

from __future__ import annotations

import numpy as np

FILTER_BANDWIDTH = 10.0  # 1/s
FILTER_WARM_UP = 20.0  # time constants of the filter run before the scored window (2 s)

NOT_IDENTIFIABLE = (
    "Only the base parameters (regrouped combinations of link parameters, joint terms) are "
    "identifiable from joint torques; the individual link parameters, among them every link "
    "mass and so the payload mass, are not: the physical law's per-link estimates are one "
    "physically consistent point among all with the same base parameters, so the payload "
    "estimate holds only under its stated assumption. Base directions the path does not excite "
    "are not identified by the run either (their error stays near its start).")


def _relative_series(t, errors, norm, points=21):
    index = np.unique(np.linspace(0, len(t) - 1, points).round().astype(int))
    return [[float(t[i]), float(errors[i] / norm)] for i in index]


def torque_prediction_rms(control_model, result, theta_d, bandwidth=FILTER_BANDWIDTH):
    """Per joint, the RMS (N m) of the filtered prediction error of `theta_d` (module docstring)
    over the last quarter of the log."""
    return torque_prediction_rms_of(control_model, result, [theta_d], bandwidth)[0]


def torque_prediction_rms_of(control_model, result, estimates, bandwidth=FILTER_BANDWIDTH):
    """`torque_prediction_rms` of each estimate in `estimates`, the filtered regressor built
    once (the prediction error is linear in the estimate: epsilon = W theta - f[tau]); a list
    of per-joint lists, or of None when the log is too short."""
    t = np.asarray(result.t)
    if t.size < 4:
        return [None for _ in estimates]
    coordinates = control_model.coordinates
    nb = int(control_model.n_dynamic)
    n = int(control_model.n)
    F_p = np.zeros((n, nb))
    F_r = np.zeros((n, nb))
    F_tau = np.zeros(n)
    start = int(0.75 * (t.size - 1))
    first = int(np.searchsorted(t, t[start] - FILTER_WARM_UP / bandwidth))
    W = np.empty((t.size - start, n, nb))
    filtered_tau = np.empty((t.size - start, n))
    for k in range(first, t.size):
        q = coordinates.configuration(result.q[k])
        Y_p, Y_r = control_model.dynamic.momentum_regressors(q, result.dq[k])
        if k > first:
            decay = np.exp(-bandwidth * (t[k] - t[k - 1]))
            F_p = decay * F_p + (1 - decay) * previous[0]
            F_r = decay * F_r + (1 - decay) * previous[1]
            F_tau = decay * F_tau + (1 - decay) * previous[2]
        previous = (Y_p, Y_r, result.tau[k])
        if k >= start:
            W[k - start] = bandwidth * (Y_p - F_p) + F_r
            filtered_tau[k - start] = F_tau
    return [np.sqrt(np.mean(np.square(W @ np.asarray(theta, dtype=float) - filtered_tau),
                            axis=0)).tolist() for theta in estimates]


def payload_estimate(scenario, result):
    """(kg, assumption) from the physical law's per-link estimates, or (None, why not)."""
    full = result.extras.get("full_dynamic_hat") if result.extras else None
    law = getattr(scenario.controller, "physical", None)
    if full is None or law is None or len(full) < 2:
        return None, "needs the physical law (--adaptation physical): base parameters hold no link mass"
    loaded = scenario.loaded
    frame = loaded.model.frames[loaded.frame_id]
    holder = int(frame.parentJoint) - 1
    point = np.array(frame.placement.translation, dtype=float)
    names = list(scenario.control_model.kinematic_parameter_names)
    for axis, suffix in enumerate("xyz"):
        for j, name in enumerate(names):
            if name.endswith(".offset_" + suffix):
                point[axis] += float(result.theta_k_hat[-1][j])
    change = np.asarray(full[-1][10 * holder: 10 * holder + 4]) - np.asarray(
        full[0][10 * holder: 10 * holder + 4])
    mass = float((change[0] + point @ change[1:4]) / (1.0 + point @ point))
    return mass, ("a point mass at the estimated tool point, all of the holding link's change in "
                  "mass and first moment since the start (least squares)")


def learning_metrics(scenario, result) -> dict:
    """The `learning` block of metrics.json (module docstring)."""
    truth = np.asarray(scenario.truth.theta_d, dtype=float)
    estimates = np.asarray(result.theta_d_hat, dtype=float)
    norm = max(float(np.linalg.norm(truth)), 1e-300)
    errors = np.linalg.norm(estimates - truth, axis=1)
    mass, assumption = payload_estimate(scenario, result)
    full = result.extras.get("full_dynamic_hat") if result.extras else None
    law = getattr(scenario.controller, "physical", None)
    physical_every_tick = None
    if full is not None and law is not None:
        physical_every_tick = bool(all(law.physical(p) for p in full))
    final_rms, initial_rms = torque_prediction_rms_of(scenario.control_model, result,
                                                      [estimates[-1], estimates[0]])
    return {
        "base_parameter_error": {
            "start": float(errors[0]), "end": float(errors[-1]),
            "relative_start": float(errors[0] / norm), "relative_end": float(errors[-1] / norm),
            # start / end; None when either is 0 (nothing to learn, or learned exactly)
            "fall_factor": (float(errors[0] / errors[-1]) if errors[-1] > 0 and errors[0] > 0
                            else None),
            "relative_over_time": _relative_series(result.t, errors, norm),
        },
        "torque_prediction_rms_n_m": {
            "final_estimate": final_rms,
            "initial_estimate": initial_rms,
            "filter_bandwidth_1_s": FILTER_BANDWIDTH,
            "window": "last quarter of the run",
        },
        "payload_estimate_kg": mass,
        "payload_assumption": assumption,
        "payload_true_kg": float(getattr(scenario.config, "payload", 0.0)),
        "estimates_physical_every_logged_tick": physical_every_tick,
        "not_identifiable": NOT_IDENTIFIABLE,
    }


__all__ = ["NOT_IDENTIFIABLE", "learning_metrics", "payload_estimate", "torque_prediction_rms",
           "torque_prediction_rms_of"]
