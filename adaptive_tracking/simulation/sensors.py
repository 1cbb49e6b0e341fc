"""Measurement models between a plant's `measure` and the controller: what a camera gives.

The ideal loop hands the controller the true task position x and velocity x' at every control
tick. A camera gives x only, at its own frame rate, late and noisy; encoders (q, q') still come
at the control rate. `CameraModel` turns the true measurement into that:

- frames are taken at t_k = k / rate (at the first control tick at or after t_k: the frame's
  timestamp is that tick's time), each x + noise, noise ~ N(0, noise^2) per axis (seeded);
- a frame reaches the controller `latency` s after it was taken (a delay line of frames; it is
  delivered at the first control tick at or after t_k + latency);
- x' is estimated from the frames by a constant-velocity Kalman filter per axis (state (x, x'),
  white-acceleration process noise of spectral density `acceleration_noise` (m^2/s^3),
  measurement variance noise^2). At a delivery the filter predicts to the frame's timestamp and
  updates with it (frames arrive in order, so timestamps are monotone); at every control tick the
  controller gets the filter's estimate predicted to the current time,
      x_hat(t) = x_hat(t_k) + x'_hat(t_k) (t - t_k),      x'_hat(t) = x'_hat(t_k),
  which compensates the latency and fills the gaps between frames to first order.
  Why this filter: it is the minimum-variance estimator for a target whose acceleration is
  white noise, it handles the irregular (latency-shifted) timing exactly, its single tuning
  constant trades noise against lag with a known law (bandwidth ~ (q / noise^2)^(1/4)), and it
  costs a 2x2 covariance update per frame; a finite difference of noisy frames would amplify
  the noise by sqrt(2) rate (28 mm/s for 0.2 mm at 100 Hz), a first-order low-pass lags without
  a model of the motion. The default q = 0.01 m^2/s^3 gives ~22 rad/s of bandwidth with 0.2 mm
  at 100 Hz: on a 10 cm circle at 1 rad/s (0.1 m/s^2) the constant-velocity model's lag is
  ~ a / bandwidth^2 ~ 0.2 mm, the velocity noise 7 mm/s, and the position noise, predicted
  10-20 ms ahead, 0.24 mm (0.18 mm without latency). Faster filters (q = 0.05) pass more noise
  (0.33 mm, 13 mm/s) through the latency compensation; slower ones lag more.
- The filter starts at the first call from the true measurement (the camera has watched the arm
  at rest before the run), with the steady covariance of its first frame.
- Position tasks only: on a pose task (x' ending with an angular velocity) it refuses with a
  one-line message (an orientation filter on SO(3) is another model).

Sampled mode only: the simulator applies it at each control tick (`simulate(...,
measurement_model=CameraModel(...))`); in continuous mode there is no tick to take a frame at,
and the simulator refuses it with one line. Defaults are ideal: `camera_model(rate=None)`
returns None (no model).

Units: Hz, s, m, m/s, m^2/s^3.
"""

from __future__ import annotations

import math

import numpy as np

from adaptive_tracking.controllers.base import Measurement
from adaptive_tracking.exceptions import ParameterError

DEFAULT_ACCELERATION_NOISE = 0.01  # m^2/s^3
MINIMUM_NOISE = 1e-7  # m: the filter's standard deviation of noiseless frames


def _non_negative(name: str, value, positive: bool = False) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError) as error:
        raise ParameterError(f"{name}={value!r} is not a number") from error
    if not math.isfinite(number) or number < 0 or (positive and number == 0):
        raise ParameterError(f"{name}={value!r} must be {'> 0' if positive else '>= 0'} and finite")
    return number


class CameraModel:
    """A camera measuring the task position (module docstring): rate (Hz), latency (s), noise
    (m, standard deviation per axis), seed, acceleration_noise (m^2/s^3, the filter's q).
    Call `model(t, measurement)` once per control tick, in time order; `reset()` restarts it."""

    def __init__(self, rate: float, latency: float = 0.0, noise: float = 0.0, seed: int = 0,
                 acceleration_noise: float = DEFAULT_ACCELERATION_NOISE) -> None:
        self.rate = _non_negative("camera rate", rate, positive=True)
        self.latency = _non_negative("camera latency", latency)
        self.noise = _non_negative("camera noise", noise)
        self.acceleration_noise = _non_negative("camera filter acceleration noise",
                                                acceleration_noise, positive=True)
        self.seed = int(seed)
        self.period = 1.0 / self.rate
        # the filter's measurement variance: noiseless frames count as 0.1 um (a camera always
        # quantizes), which keeps the gains finite and makes the filter follow them closely
        self._variance = max(self.noise, MINIMUM_NOISE) ** 2
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng([self.seed, 0xCA3])
        self._queue: list[tuple[float, float, np.ndarray]] = []  # (deliver at, taken at, x)
        self._next_frame = self._start = 0.0
        self._frames = 0
        self._x = None  # filter state at time self._t: position, velocity (per axis)
        self._v = None
        self._t = 0.0
        self._P = None  # 2x2 covariance (the same for every axis: same noise, same timing)

    def describe(self) -> dict:
        return {"rate_hz": self.rate, "latency_s": self.latency, "noise_m": self.noise,
                "filter": "constant-velocity Kalman filter per axis",
                "acceleration_noise_m2_s3": self.acceleration_noise, "seed": self.seed}

    # ------------------------------------------------------------------ filter

    def _predict(self, dt: float) -> None:
        if dt <= 0:
            return
        self._x = self._x + dt * self._v
        q = self.acceleration_noise
        p00, p01, p11 = self._P
        # F P F^T + Q for F = [[1, dt], [0, 1]], Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]
        self._P = (p00 + 2 * dt * p01 + dt * dt * p11 + q * dt**3 / 3,
                   p01 + dt * p11 + q * dt**2 / 2,
                   p11 + q * dt)
        self._t += dt

    def _update(self, z: np.ndarray) -> None:
        p00, p01, p11 = self._P
        s = p00 + self._variance
        k0, k1 = p00 / s, p01 / s
        innovation = z - self._x
        self._x = self._x + k0 * innovation
        self._v = self._v + k1 * innovation
        self._P = ((1 - k0) * p00, (1 - k0) * p01, p11 - k1 * p01)

    # ------------------------------------------------------------------ per tick

    def __call__(self, t: float, measurement: Measurement) -> Measurement:
        x_true = measurement.x
        if measurement.rotation is not None or measurement.dx.size != x_true.size:
            raise ParameterError("the camera model measures positions only: not for pose tasks")
        if self._x is None:  # the arm at rest before the run: the filter starts on it
            self._x = np.array(x_true, dtype=float)
            self._v = np.array(measurement.dx, dtype=float)
            self._t = float(t)
            r = self._variance
            self._P = (r, 0.0, r * self.rate**2 + self.acceleration_noise * self.period)
            self._next_frame = self._start = float(t)
        if t >= self._next_frame - 1e-12:  # a frame is taken at this tick
            frame = x_true + self.noise * self._rng.standard_normal(x_true.size)
            self._queue.append((t + self.latency, t, frame))
            self._frames += 1
            self._next_frame = self._start + self._frames * self.period
        while self._queue and self._queue[0][0] <= t + 1e-12:  # frames arriving now
            _, taken, frame = self._queue.pop(0)
            self._predict(taken - self._t)
            self._update(frame)
        ahead = t - self._t
        return Measurement(measurement.q, measurement.dq, self._x + ahead * self._v,
                           self._v.copy(), None)


def camera_model(rate=None, latency: float = 0.0, noise: float = 0.0, seed: int = 0,
                 acceleration_noise: float = DEFAULT_ACCELERATION_NOISE) -> CameraModel | None:
    """A CameraModel, or None (ideal measurements) when rate is None and latency, noise are 0;
    latency or noise without a rate is refused (they belong to a camera)."""
    if rate is None:
        if latency or noise:
            raise ParameterError("camera latency and noise need a camera rate (--camera-rate HZ)")
        return None
    return CameraModel(rate, latency, noise, seed, acceleration_noise)


__all__ = ["CameraModel", "DEFAULT_ACCELERATION_NOISE", "camera_model"]
