"""Desired task-space trajectories with analytic position, velocity and acceleration.

Every trajectory has `m` (task dimension) and `sample(t) -> Reference(x_d, x_d', x_d'')` in m,
m/s, m/s^2 at time t (s), and `sample_many(times) -> (x_d, x_d', x_d'')`, each (T, m), at many
times at once (the simulators' inputs: the compiled backend samples a whole run before it starts).
All are validated on construction (TrajectoryError naming the value).

    Circle        x_d = c + r (cos(w t + p) u + sin(w t + p) v); the paper's eq. 54 is
                  Circle(center=(0, 0), radius=1.8, omega=1.0)
    FigureEight   x_d = c + a sin(w t) u + (b/2) sin(2 w t) v (a lemniscate of Gerono's shape)
    MinimumJerk   point to point in `duration` with the 10-15-6 quintic, at rest at both ends
    Blend         starts at the robot's position at rest and blends onto another trajectory
                  over `blend_time` with the quintic, so the reference never jumps
    Waypoints     a user's points through a quintic spline, at rest (zero velocity and
                  acceleration) at both ends
"""

from __future__ import annotations

import math

import numpy as np

from adaptive_tracking.controllers.base import Reference
from adaptive_tracking.exceptions import TrajectoryError
from adaptive_tracking.io.validation import positive_number


def _vector(name: str, value, size: int | None = None) -> np.ndarray:
    try:
        array = np.array(value, dtype=float).ravel()
    except (TypeError, ValueError) as error:
        raise TrajectoryError(f"trajectory {name}={value!r} is not a vector of numbers") from error
    if array.size == 0 or (size is not None and array.size != size):
        expected = f"{size} entries" if size is not None else "at least one entry"
        raise TrajectoryError(f"trajectory {name}={value!r} has {array.size} entries, expected {expected}")
    if not np.all(np.isfinite(array)):
        raise TrajectoryError(f"trajectory {name}={value!r} is not finite")
    return array


def _positive(name: str, value) -> float:
    return positive_number(f"trajectory {name}", value, TrajectoryError)


def _finite(name: str, value) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError) as error:
        raise TrajectoryError(f"trajectory {name}={value!r} is not a number") from error
    if not math.isfinite(number):
        raise TrajectoryError(f"trajectory {name}={value!r} must be finite")
    return number


def defining_class(kind: type, attribute: str) -> type | None:
    """The class in kind's method resolution order whose body defines `attribute`."""
    return next((klass for klass in kind.__mro__ if attribute in vars(klass)), None)


def _plane_basis(name: str, basis, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Two orthonormal vectors of R^m spanning the plane of a planar curve (default e1, e2)."""
    if m < 2:
        raise TrajectoryError(f"a {name} needs at least a 2-D task, this one is {m}-D")
    if basis is None:
        u, v = np.zeros(m), np.zeros(m)
        u[0], v[1] = 1.0, 1.0
        return u, v
    if len(basis) != 2:
        raise TrajectoryError(f"{name} basis must be two vectors (u, v), got {len(basis)}")
    u = _vector(f"{name} basis u", basis[0], m)
    v = _vector(f"{name} basis v", basis[1], m)
    nu, nv = np.linalg.norm(u), np.linalg.norm(v)
    if nu < 1e-12 or nv < 1e-12:
        raise TrajectoryError(f"{name} basis vectors must be non-zero")
    u, v = u / nu, v / nv
    if abs(u @ v) > 1e-9:
        raise TrajectoryError(f"{name} basis vectors u={u.tolist()} and v={v.tolist()} are not orthogonal")
    return u, v


class Trajectory:
    """Base: task dimension `m`, `sample(t)`, a short JSON-safe `describe()`."""

    m: int

    def sample(self, t: float) -> Reference:  # pragma: no cover - abstract
        raise NotImplementedError

    def position(self, t: float) -> np.ndarray:
        return self.sample(t).x

    def positions(self, times) -> np.ndarray:
        """x_d at each time, shape (T, m)."""
        return np.array([self.sample(float(t)).x for t in np.atleast_1d(times)])

    def sample_many(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x_d, x_d', x_d'') at each time of `times` (s), each of shape (T, m).

        A class with a closed form evaluates it on the whole vector (`_sample_times`, the same
        formulas in the same operation order as its `sample`, so the two agree to rounding); a
        subclass that redefines `sample` without `_sample_times` is sampled one time at a time,
        so a vectorized formula never stands in for a `sample` it does not match.
        """
        t = np.atleast_1d(np.asarray(times, dtype=float))
        kind = type(self)
        vectorized = defining_class(kind, "_sample_times")
        if vectorized is not None and vectorized is defining_class(kind, "sample"):
            return self._sample_times(t)
        samples = [self.sample(float(time)) for time in t]
        if not samples:
            empty = np.zeros((0, self.m))
            return empty, empty.copy(), empty.copy()
        return (np.array([r.x for r in samples]), np.array([r.dx for r in samples]),
                np.array([r.ddx for r in samples]))

    def describe(self) -> dict:
        return {"trajectory": type(self).__name__}


class Circle(Trajectory):
    """x_d(t) = center + radius (cos(omega t + phase) u + sin(omega t + phase) v).

    center (m,) in m, radius in m, omega in rad/s (either sign: the direction of travel),
    phase in rad, basis = (u, v) orthogonal vectors of the plane (default the first two axes).
    """

    def __init__(self, center=(0.0, 0.0), radius: float = 1.8, omega: float = 1.0,
                 phase: float = 0.0, basis=None) -> None:
        self.center = _vector("center", center)
        self.m = int(self.center.size)
        self.radius = _positive("radius", radius)
        self.omega = _finite("omega", omega)
        if self.omega == 0.0:
            raise TrajectoryError("trajectory omega=0: a circle needs a non-zero angular rate")
        self.phase = _finite("phase", phase)
        self.u, self.v = _plane_basis("circle", basis, self.m)
        # (c_i, r u_i, r v_i) per axis as Python floats: per sample, x, x', x'' are built from
        # floats, three array constructions in all (cheaper than a (3, 2) @ (2, m) product).
        self._axes = tuple(zip(self.center.tolist(), (self.radius * self.u).tolist(),
                               (self.radius * self.v).tolist()))

    def sample(self, t: float) -> Reference:
        w = self.omega
        angle = w * t + self.phase
        c, s = math.cos(angle), math.sin(angle)
        # x = c + r (cos u + sin v), x' = w r (-sin u + cos v), x'' = -w^2 r (cos u + sin v)
        dc, ds = -w * s, w * c
        ddc, dds = -w * w * c, -w * w * s
        axes = self._axes
        if self.m == 2:  # the paper's planar task, unrolled (a comprehension costs ~0.3 us)
            (cx, ux, vx), (cy, uy, vy) = axes
            return Reference(
                np.array((cx + (c * ux + s * vx), cy + (c * uy + s * vy))),
                np.array((dc * ux + ds * vx, dc * uy + ds * vy)),
                np.array((ddc * ux + dds * vx, ddc * uy + dds * vy)),
            )
        return Reference(
            np.array([center + (c * ru + s * rv) for center, ru, rv in axes]),
            np.array([dc * ru + ds * rv for _, ru, rv in axes]),
            np.array([ddc * ru + dds * rv for _, ru, rv in axes]),
        )

    def _sample_times(self, t: np.ndarray):
        w = self.omega
        angle = w * t + self.phase
        c, s = np.cos(angle), np.sin(angle)
        dc, ds = -w * s, w * c
        ddc, dds = -w * w * c, -w * w * s
        columns = ([], [], [])
        for center, ru, rv in self._axes:
            columns[0].append(center + (c * ru + s * rv))
            columns[1].append(dc * ru + ds * rv)
            columns[2].append(ddc * ru + dds * rv)
        return tuple(np.stack(block, axis=1) for block in columns)

    def describe(self) -> dict:
        return {"trajectory": "circle", "center": self.center.tolist(), "radius": self.radius,
                "omega": self.omega, "phase": self.phase, "u": self.u.tolist(), "v": self.v.tolist()}


class FigureEight(Trajectory):
    """x_d(t) = center + width sin(omega t) u + (height / 2) sin(2 omega t) v, in m.

    Passes `center` at t = 0 heading along u; period 2 pi / omega; spans +-width along u and
    +-height/2 along v.
    """

    def __init__(self, center=(0.0, 0.0), width: float = 0.1, height: float = 0.1,
                 omega: float = 1.0, basis=None) -> None:
        self.center = _vector("center", center)
        self.m = int(self.center.size)
        self.width = _positive("width", width)
        self.height = _positive("height", height)
        self.omega = _finite("omega", omega)
        if self.omega == 0.0:
            raise TrajectoryError("trajectory omega=0: a figure-eight needs a non-zero rate")
        self.u, self.v = _plane_basis("figure-eight", basis, self.m)
        self._basis = np.array([self.width * self.u, 0.5 * self.height * self.v])

    def sample(self, t: float) -> Reference:
        w = self.omega
        s1, c1 = math.sin(w * t), math.cos(w * t)
        s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
        rows = np.array(((s1, s2), (w * c1, 2 * w * c2), (-w * w * s1, -4 * w * w * s2))).dot(self._basis)
        rows[0] += self.center
        return Reference(rows[0], rows[1], rows[2])

    def _sample_times(self, t: np.ndarray):
        w = self.omega
        s1, c1 = np.sin(w * t), np.cos(w * t)
        s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
        basis = self._basis
        return (np.stack((s1, s2), axis=1) @ basis + self.center,
                np.stack((w * c1, 2 * w * c2), axis=1) @ basis,
                np.stack((-w * w * s1, -4 * w * w * s2), axis=1) @ basis)

    def describe(self) -> dict:
        return {"trajectory": "figure8", "center": self.center.tolist(), "width": self.width,
                "height": self.height, "omega": self.omega, "u": self.u.tolist(), "v": self.v.tolist()}


def _quintic(tau: float) -> tuple[float, float, float]:
    """sigma(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1] and its first two derivatives in tau;
    0 before, 1 after (zero velocity and acceleration at both ends)."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = tau * tau
    return (
        t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
        30.0 * t2 * (1.0 - 2.0 * tau + t2),
        60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2),
    )


def _quintic_many(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`_quintic` on a vector of tau, the same formulas and ends."""
    t2 = tau * tau
    sigma = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    dsigma = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    ddsigma = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2)
    before, after = tau <= 0.0, tau >= 1.0
    sigma = np.where(before, 0.0, np.where(after, 1.0, sigma))
    dsigma = np.where(before | after, 0.0, dsigma)
    ddsigma = np.where(before | after, 0.0, ddsigma)
    return sigma, dsigma, ddsigma


class MinimumJerk(Trajectory):
    """Point to point from `start` to `goal` (m) in `duration` (s) starting at `t0` (s), with the
    minimum-jerk quintic: at rest at both ends, holding `start` before and `goal` after."""

    def __init__(self, start, goal, duration: float, t0: float = 0.0) -> None:
        self.start = _vector("start", start)
        self.m = int(self.start.size)
        self.goal = _vector("goal", goal, self.m)
        self.duration = _positive("duration", duration)
        self.t0 = _finite("t0", t0)
        self._delta = self.goal - self.start

    def sample(self, t: float) -> Reference:
        T = self.duration
        sigma, dsigma, ddsigma = _quintic((t - self.t0) / T)
        delta = self._delta
        return Reference(self.start + sigma * delta, (dsigma / T) * delta, (ddsigma / (T * T)) * delta)

    def _sample_times(self, t: np.ndarray):
        T = self.duration
        sigma, dsigma, ddsigma = _quintic_many((t - self.t0) / T)
        delta = self._delta
        return (self.start + sigma[:, None] * delta, (dsigma / T)[:, None] * delta,
                (ddsigma / (T * T))[:, None] * delta)

    def describe(self) -> dict:
        return {"trajectory": "ptp", "start": self.start.tolist(), "goal": self.goal.tolist(),
                "duration": self.duration, "t0": self.t0}


class Blend(Trajectory):
    """Starts at `start` (the robot's task position, at rest) and blends onto `trajectory`:
    x_r = (1 - sigma) start + sigma x_traj(t), sigma = quintic(t / blend_time), so
    x_r(0) = start, x_r'(0) = 0, and x_r = x_traj from t = blend_time on."""

    def __init__(self, trajectory: Trajectory, start, blend_time: float) -> None:
        if not isinstance(trajectory, Trajectory):
            raise TrajectoryError(f"blend needs a trajectory, got {type(trajectory).__name__}")
        self.trajectory = trajectory
        self.m = trajectory.m
        self.start = _vector("blend start", start, self.m)
        self.blend_time = _positive("blend_time", blend_time)

    def sample(self, t: float) -> Reference:
        target = self.trajectory.sample(t)
        T = self.blend_time
        if t >= T:
            return target
        sigma, dsigma, ddsigma = _quintic(t / T)
        dsigma /= T
        ddsigma /= T * T
        offset = target.x - self.start
        return Reference(
            self.start + sigma * offset,
            dsigma * offset + sigma * target.dx,
            ddsigma * offset + (2.0 * dsigma) * target.dx + sigma * target.ddx,
        )

    def _sample_times(self, t: np.ndarray):
        target = self.trajectory.sample_many(t)
        T = self.blend_time
        blending = t < T
        if not blending.any():
            return target
        x, dx, ddx = target
        sigma, dsigma, ddsigma = _quintic_many(t / T)
        dsigma = dsigma / T
        ddsigma = ddsigma / (T * T)
        offset = x - self.start
        s, d, dd = sigma[:, None], dsigma[:, None], ddsigma[:, None]
        blended = (self.start + s * offset, d * offset + s * dx,
                   dd * offset + (2.0 * d) * dx + s * ddx)
        keep = blending[:, None]
        return tuple(np.where(keep, new, old) for new, old in zip(blended, target))

    def describe(self) -> dict:
        return {"trajectory": "blend", "start": self.start.tolist(), "blend_time": self.blend_time,
                "onto": self.trajectory.describe()}


def check_trajectory(trajectory, m: int, orientation: bool = False) -> None:
    """Refuse a trajectory whose dimension is not the task's (m position axes, plus an
    orientation on a pose task), or that is not finite at t = 0."""
    if not hasattr(trajectory, "sample"):
        raise TrajectoryError(f"{type(trajectory).__name__} is not a trajectory (no sample(t))")
    if int(getattr(trajectory, "m", -1)) != m:
        raise TrajectoryError(
            f"trajectory is {getattr(trajectory, 'm', '?')}-D but the task has {m} axes"
        )
    if bool(getattr(trajectory, "orientation", False)) != orientation:
        raise TrajectoryError(
            "the task tracks an orientation: use an orientation.PoseTrajectory" if orientation
            else "the trajectory has an orientation but the task tracks position only")
    reference = trajectory.sample(0.0)
    rates = m + 3 if orientation else m
    for name, size in (("x", m), ("dx", rates), ("ddx", rates)):
        value = np.asarray(getattr(reference, name))
        if value.shape != (size,) or not np.all(np.isfinite(value)):
            raise TrajectoryError(f"trajectory {name}(0)={value!r} is not a finite {size}-vector")


class Waypoints(Trajectory):
    """A user's path through waypoints x_i (m) at times t_i (s, strictly increasing, t_0 >= 0):
    the quintic interpolating spline (degree 5, C4) with zero velocity AND zero acceleration at
    both ends, holding the first point before t_0 and the last after t_N.

    Why a quintic with four end conditions rather than a clamped cubic: both pass through every
    point with continuous acceleration, but a clamped cubic stops with a non-zero acceleration,
    which jumps to zero when the path holds its end (a torque step the controller would chase);
    the quintic's acceleration and jerk are continuous on the whole time line. With two points
    it is exactly the minimum-jerk stroke (`MinimumJerk`'s 10-15-6 quintic). The spline is
    `scipy.interpolate.make_interp_spline(k=5)`, turned once into per-segment polynomials
    (Taylor coefficients at each waypoint), so `sample` costs a few microseconds.
    """

    def __init__(self, times, points) -> None:
        from scipy.interpolate import make_interp_spline

        t = np.asarray(times, dtype=float).ravel()
        x = np.atleast_2d(np.asarray(points, dtype=float))
        if x.shape[0] != t.size:
            raise TrajectoryError(f"waypoints: {t.size} times but {x.shape[0]} points")
        if t.size < 2:
            raise TrajectoryError(f"waypoints: {t.size} point(s); at least 2 are needed")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
            raise TrajectoryError("waypoints must be finite")
        if t[0] < 0:
            raise TrajectoryError(f"waypoint times must start at t >= 0 s, got {t[0]:g} s")
        if np.any(np.diff(t) <= 0):
            k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise TrajectoryError(f"waypoint times must increase: t[{k}]={t[k]:g} s after "
                                  f"t[{k - 1}]={t[k - 1]:g} s")
        self.times, self.points = t, x
        self.m = int(x.shape[1])
        zero = np.zeros(self.m)
        spline = make_interp_spline(t, x, k=5, bc_type=([(1, zero), (2, zero)],
                                                        [(1, zero), (2, zero)]))
        # coefficients[i, j] = (d^j x / dt^j)(t_i) / j! for segment i: derivatives 0..4 are
        # continuous at the knots; the 5th is constant on a segment, read at its middle
        middles = 0.5 * (t[:-1] + t[1:])
        factorials = np.array([1.0, 1.0, 2.0, 6.0, 24.0, 120.0])
        derivatives = [spline(t[:-1], nu=j) for j in range(5)] + [spline(middles, nu=5)]
        self._coefficients = np.stack(derivatives, axis=1) / factorials[None, :, None]
        self.end_time = float(t[-1])
        self.center = 0.5 * (x.min(axis=0) + x.max(axis=0))

    def sample(self, t: float) -> Reference:
        times = self.times
        if t <= times[0]:
            return Reference(self.points[0].copy(), np.zeros(self.m), np.zeros(self.m))
        if t >= times[-1]:
            return Reference(self.points[-1].copy(), np.zeros(self.m), np.zeros(self.m))
        i = int(np.searchsorted(times, t, side="right")) - 1
        c = self._coefficients[i]
        h = t - times[i]
        # Horner on x = sum_j c_j h^j and its first two derivatives
        x = c[0] + h * (c[1] + h * (c[2] + h * (c[3] + h * (c[4] + h * c[5]))))
        dx = c[1] + h * (2 * c[2] + h * (3 * c[3] + h * (4 * c[4] + h * 5 * c[5])))
        ddx = 2 * c[2] + h * (6 * c[3] + h * (12 * c[4] + h * 20 * c[5]))
        return Reference(x, dx, ddx)

    def describe(self) -> dict:
        return {"trajectory": "waypoints", "points": int(self.times.size),
                "t_first": float(self.times[0]), "t_last": self.end_time}
