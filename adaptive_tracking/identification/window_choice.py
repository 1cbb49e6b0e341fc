"""The Savitzky-Golay window chosen from the log itself (`identify --window auto`, the default).

A torque log has no acceleration channel, so q'' comes from the filter (`logs.preprocess`),
and the window decides what the fit sees: too short and q'' carries the differentiated sensor
noise (on a 1 kHz panda log with a 41 ms window, joints 2-4's predictions stay 1.7x above the
torque noise floor), too long and the filter flattens real motion (bias). The best window
depends on the robot, the trajectory and the sensors, so it is chosen by cross-validation on
the log's training part only (the user's held-out fraction is never looked at):

1. the training part (the first 1 - F of the log's time span) is split in time: the first
   `FIT_FRACTION` is fitted, the rest scored;
2. for each candidate window (`CANDIDATE_WINDOWS`; a window whose half is shorter than the
   log's largest gap is skipped, as `preprocess` would refuse it) the part is preprocessed,
   the project's base regressor with its joint terms fitted by least squares on the fit rows,
   and scored on the score rows as the mean over joints of the RMS of measured torque minus
   prediction (N m). Fit and score rows are the same instants for every window (the largest
   window's half trimmed from each side of both ranges), so the scores compare;
3. the window with the lowest score is chosen.

This is the criterion the fit is judged by (prediction of measured torques on unseen rows),
applied before the judgement: noise in q'' and smoothing bias both raise it.

Units: s, N m.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from adaptive_tracking.exceptions import LogError
from adaptive_tracking.identification.least_squares import rms, stacked_regressor
from adaptive_tracking.identification.logs import Preprocessing, RobotLog, preprocess
from adaptive_tracking.model.dynamics import DynamicRegressor, JointTerms

CANDIDATE_WINDOWS = (0.021, 0.041, 0.061, 0.081, 0.121, 0.161)  # s
FIT_FRACTION = 0.7  # of the training part, in time; the rest scores the windows


@dataclass(frozen=True)
class WindowChoice:
    """The chosen window (s) and every candidate's score (mean RMS, N m) or why it was
    skipped; `describe()` is JSON-safe for identification.json."""

    window: float
    scores: dict[float, float]
    skipped: dict[float, str]

    def describe(self) -> dict:
        return {
            "method": "cross-validation on the training part (first 70 % fitted, the rest "
                      "scored by mean RMS torque prediction error); the validation part unseen",
            "chosen_s": self.window,
            "candidates": [
                {"window_s": window, "score_rms_n_m": self.scores.get(window),
                 **({"skipped": self.skipped[window]} if window in self.skipped else {})}
                for window in sorted({*self.scores, *self.skipped})],
        }


def _part(log: RobotLog, end: float) -> RobotLog:
    keep = log.t <= end
    return dataclasses.replace(log, t=log.t[keep], q=log.q[keep],
                               dq=None if log.dq is None else log.dq[keep], tau=log.tau[keep])


def choose_window(loaded, log: RobotLog, validation: float, joint_terms: JointTerms | None = None,
                  settings: Preprocessing | None = None, continuous=None,
                  candidates=CANDIDATE_WINDOWS) -> WindowChoice:
    """The window (module docstring) for identifying `loaded` (a LoadedRobot) from `log`, whose
    last `validation` fraction is held out; LogError when no candidate can be scored."""
    settings = Preprocessing() if settings is None else settings
    start, end = float(log.t[0]), float(log.t[-1])
    training_end = start + (1.0 - validation) * (end - start)
    part = _part(log, training_end)
    fit_end = start + FIT_FRACTION * (training_end - start)
    pad = 0.5 * max(candidates)
    regressor = DynamicRegressor(loaded.model,
                                 joint_terms=JointTerms() if joint_terms is None else joint_terms)
    scores, skipped = {}, {}
    for window in candidates:
        try:
            filtered = preprocess(part, dataclasses.replace(settings, window=window), continuous)
        except LogError as refusal:
            skipped[window] = str(refusal).split(": ", 1)[-1]
            continue
        fit = (filtered.t >= start + pad) & (filtered.t <= fit_end - pad)
        score = (filtered.t >= fit_end + pad) & (filtered.t <= training_end - pad)
        if fit.sum() < 10 or score.sum() < 10:
            skipped[window] = "the training part is too short to score windows"
            continue
        used = filtered.slice(fit | score)  # the regressor only where it is needed
        rows = stacked_regressor(regressor, used)
        fit, score = fit[fit | score], score[fit | score]
        design = rows[fit].reshape(-1, regressor.n_base)
        scale = np.linalg.norm(design, axis=0)
        scale[scale == 0] = 1.0
        theta = np.linalg.lstsq(design / scale, used.tau[fit].reshape(-1), rcond=None)[0] / scale
        predicted = rows[score] @ theta
        scores[window] = float(np.mean(rms(predicted - used.tau_measured[score])))
    if not scores:
        reasons = "; ".join(f"{w * 1e3:.0f} ms: {why}" for w, why in skipped.items())
        raise LogError(f"log {log.source}: no filter window could be scored ({reasons})")
    best = min(scores, key=scores.get)
    return WindowChoice(best, scores, skipped)
