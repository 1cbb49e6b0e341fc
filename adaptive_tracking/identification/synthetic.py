"""Synthetic robot logs with a known truth, written the way a real robot writes them, so that
identification can be measured against the truth (tests, benchmarks/identification.py, the guide).

`generate_log(loaded, ...)` simulates a true plant (`make_plant`: MuJoCo or Pinocchio, with
Coulomb, viscous friction and armature, a payload at the tool) along an exciting joint-space
trajectory (`ExcitingTrajectory`: a rest, then a finite Fourier series per joint, the usual
excitation for identification, faded in by a quintic so it starts at rest) tracked by a
PD + feedforward controller (the NOMINAL model's inverse dynamics along the reference, joint
PD gains from the nominal mass matrix: 30 rad/s, critically damped). The control loop is
uneven like a real one: its ticks are 1 ms apart with +-0.3 ms jitter and, at 1 % of the
ticks, a gap of 2-8.8 ms; the torque of a tick is held until the next (zero-order hold) and the
plant is integrated by RK4 in sub-steps of at most `dt` over each gap, so every logged
(t, q, q', tau) is exact. Then the log is made to look real (`SyntheticLog.with_sensor_noise`):
torque noise (0.05 N m), encoder noise on q and q' (small), the first samples repeated with the
same time stamp, and no accelerations.

`write_log_csv` / `write_log_npz` write the formats `identification.logs.read_log` reads.

Units: SI (s, rad, N m, kg, kg m^2).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from adaptive_tracking.exceptions import ParameterError

TORQUE_NOISE = 0.05  # N m: the torque sensor noise of the synthetic logs
POSITION_NOISE = 1e-5  # rad
VELOCITY_NOISE = 1e-3  # rad/s


@dataclass(frozen=True)
class ExcitingTrajectory:
    """q_d(t) = q_c + s(t) sum_j (a_ij sin(j w t) + b_ij (cos(j w t) - 1)), per joint i, with
    s the quintic fade-in from `rest` s to `rest + fade` s (so q_d, q_d', q_d'' start at q_c at
    rest). center (n,), sine / cosine (n, harmonics), base frequency w in rad/s."""

    center: np.ndarray
    sine: np.ndarray
    cosine: np.ndarray
    frequency: float
    rest: float = 0.3
    fade: float = 1.0

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_d, q_d', q_d'') at time t (s)."""
        harmonics = np.arange(1, self.sine.shape[1] + 1) * self.frequency
        phase = harmonics * t
        sin, cos = np.sin(phase), np.cos(phase)
        f = self.sine @ sin + self.cosine @ (cos - 1.0)
        df = self.sine @ (harmonics * cos) - self.cosine @ (harmonics * sin)
        ddf = -self.sine @ (harmonics ** 2 * sin) - self.cosine @ (harmonics ** 2 * cos)
        u = np.clip((t - self.rest) / self.fade, 0.0, 1.0)
        s = u ** 3 * (10 - 15 * u + 6 * u ** 2)
        ds = 30 * u ** 2 * (1 - u) ** 2 / self.fade if 0 < u < 1 else 0.0
        dds = 60 * u * (1 - u) * (1 - 2 * u) / self.fade ** 2 if 0 < u < 1 else 0.0
        return (self.center + s * f, ds * f + s * df, dds * f + 2 * ds * df + s * ddf)


def exciting_trajectory(coordinates, center, seed: int = 0, harmonics: int = 5,
                        period: float = 10.0, amplitude: float = 0.6, max_speed: float = 1.5
                        ) -> ExcitingTrajectory:
    """A seeded Fourier excitation around `center` (readable coordinates, n), each joint's
    excursion scaled to `amplitude` of its distance to the nearer limit (at most 1 rad) and its
    speed to at most `max_speed` rad/s (checked on a fine grid of one period)."""
    center = np.asarray(center, dtype=float)
    n = center.size
    rng = np.random.default_rng([seed, 0x1D])
    sine = rng.standard_normal((n, harmonics)) / np.arange(1, harmonics + 1)
    cosine = rng.standard_normal((n, harmonics)) / np.arange(1, harmonics + 1)
    frequency = 2 * np.pi / period
    room = np.minimum(center - coordinates.lower, coordinates.upper - center)
    room = np.where(np.isfinite(room), room, np.pi)
    reach = np.minimum(amplitude * room, 1.0)
    if np.any(reach <= 0):
        raise ParameterError("the excitation's centre is at a joint limit")
    probe = ExcitingTrajectory(np.zeros(n), sine, cosine, frequency, rest=0.0, fade=1e-9)
    times = np.linspace(0.0, period, 2001)
    samples = [probe.sample(t) for t in times]
    excursion = np.max(np.abs([s[0] for s in samples]), axis=0)
    speed = np.max(np.abs([s[1] for s in samples]), axis=0)
    scale = np.minimum(reach / excursion, max_speed / speed)
    return ExcitingTrajectory(center, sine * scale[:, None], cosine * scale[:, None], frequency)


@dataclass(frozen=True)
class SyntheticLog:
    """An exact simulated log: t (N,), q, dq, tau (N, n) readable coordinates and torques;
    `truth`: base parameters of the true plant in `parameter_names` order (for the joint terms
    of `JointTerms()`), `describe`: how it was made (JSON-safe)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    joint_names: tuple[str, ...]
    truth: np.ndarray
    parameter_names: list[str]
    description: dict

    def with_sensor_noise(self, torque: float = TORQUE_NOISE, position: float = POSITION_NOISE,
                          velocity: float = VELOCITY_NOISE, repeated: int = 5, seed: int = 0
                          ) -> SyntheticLog:
        """The log as a real robot reports it: Gaussian noise of the given standard deviations
        on tau, q and q', and the first `repeated` samples logged twice with the same stamp."""
        rng = np.random.default_rng([seed, 0x5E])
        tau = self.tau + torque * rng.standard_normal(self.tau.shape)
        q = self.q + position * rng.standard_normal(self.q.shape)
        dq = self.dq + velocity * rng.standard_normal(self.dq.shape)
        order = np.concatenate([np.repeat(np.arange(repeated), 2),
                                np.arange(repeated, self.t.size)])
        return replace(self, t=self.t[order], q=q[order], dq=dq[order], tau=tau[order],
                       description={**self.description, "torque_noise_Nm": torque,
                                    "position_noise_rad": position,
                                    "velocity_noise_rad_s": velocity,
                                    "repeated_samples": repeated})


def uneven_ticks(duration: float, seed: int = 0, period: float = 1e-3, jitter: float = 3e-4,
                 dropout: float = 0.01, longest: float = 8.8e-3) -> np.ndarray:
    """Control tick times from 0 to `duration` s: gaps of period +- jitter, and at a fraction
    `dropout` of the ticks a gap drawn between 2 periods and `longest` s."""
    rng = np.random.default_rng([seed, 0x71C])
    count = int(duration / period * 1.1) + 10
    gaps = period + rng.uniform(-jitter, jitter, count)
    dropped = rng.random(count) < dropout
    gaps[dropped] = rng.uniform(2 * period, longest, int(dropped.sum()))
    ticks = np.concatenate([[0.0], np.cumsum(gaps)])
    return ticks[ticks <= duration]


def generate_log(loaded, duration: float = 20.0, *, plant: str = "mujoco", payload: float = 1.0,
                 tool_offset=(0.0, 0.0, 0.0), friction=None, seed: int = 0, dt: float = 1e-3,
                 trajectory: ExcitingTrajectory | None = None, bandwidth: float = 30.0,
                 ticks: np.ndarray | None = None) -> SyntheticLog:
    """Simulate the true plant of `loaded` (payload kg at the tool offset, `friction` a
    JointFriction, default Coulomb 1 N m, viscous 0.5 N m s/rad, armature 0.1 kg m^2) on
    `plant` along an exciting trajectory (module docstring); exact, noise-free log."""
    import pinocchio as pin

    from adaptive_tracking.model.dynamics import DynamicRegressor, JointTerms
    from adaptive_tracking.model.truth import build_true_plant
    from adaptive_tracking.simulation.engines import make_plant
    from adaptive_tracking.simulation.friction import JointFriction

    if friction is None:
        friction = JointFriction(coulomb=1.0, viscous=0.5, armature=0.1)
    true_plant = build_true_plant(loaded, payload, tool_offset, 0.0, seed)
    physics = make_plant(plant, loaded, true_plant, None, friction=friction)
    coordinates = loaded.coordinates
    if trajectory is None:
        ready = loaded.spec.ready_pose
        if ready is not None and len(ready) == coordinates.n:
            center = np.asarray(ready, dtype=float)
        else:  # the middle of each joint's range
            center = 0.5 * (np.clip(coordinates.lower, -np.pi, np.pi)
                            + np.clip(coordinates.upper, -np.pi, np.pi))
        trajectory = exciting_trajectory(coordinates, center, seed=seed)
    nominal = loaded.model
    data = nominal.createData()
    q_center = coordinates.configuration(trajectory.center)
    inertia = np.diag(pin.crba(nominal, data, q_center)) + np.asarray(physics.friction.armature)
    kp, kd = inertia * bandwidth ** 2, inertia * 2 * bandwidth

    ticks = uneven_ticks(duration, seed) if ticks is None else np.asarray(ticks, dtype=float)
    angles = trajectory.center.copy()
    velocity = np.zeros(coordinates.n)
    q_log, dq_log, tau_log = [], [], []

    def acceleration(a, v, tau):
        return physics.acceleration(coordinates.configuration(a), v, tau)

    for k, t in enumerate(ticks):
        q_d, dq_d, ddq_d = trajectory.sample(float(t))
        feedforward = pin.rnea(nominal, data, coordinates.configuration(q_d), dq_d, ddq_d)
        tau = feedforward + kp * (q_d - angles) + kd * (dq_d - velocity)
        q_log.append(angles.copy())
        dq_log.append(velocity.copy())
        tau_log.append(tau)
        if k + 1 == ticks.size:
            break
        gap = ticks[k + 1] - t
        steps = int(np.ceil(gap / dt - 1e-9))
        h = gap / steps
        for _ in range(steps):  # RK4 on readable coordinates (flat joints: q = angles)
            k1v = acceleration(angles, velocity, tau)
            k2v = acceleration(angles + 0.5 * h * velocity, velocity + 0.5 * h * k1v, tau)
            k3v = acceleration(angles + 0.5 * h * (velocity + 0.5 * h * k1v),
                               velocity + 0.5 * h * k2v, tau)
            k4v = acceleration(angles + h * (velocity + 0.5 * h * k2v), velocity + h * k3v, tau)
            angles = angles + h * velocity + h * h / 6 * (k1v + k2v + k3v)
            velocity = velocity + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        if not np.all(np.isfinite(velocity)):
            raise ParameterError(f"the synthetic log's simulation diverged at t = {t:g} s")
    regressor = DynamicRegressor(nominal, joint_terms=JointTerms())
    truth = regressor.base_parameters(true_plant.model, physics.friction)
    description = {
        "robot": loaded.spec.name, "plant": plant, "payload_kg": float(payload),
        "tool_offset_m": [float(v) for v in tool_offset], "duration_s": float(ticks[-1]),
        "friction": physics.friction.describe(), "seed": seed,
        "excitation": {"harmonics": int(trajectory.sine.shape[1]),
                       "period_s": float(2 * np.pi / trajectory.frequency),
                       "center": trajectory.center.tolist()},
        "controller": f"PD + nominal feedforward, {bandwidth:g} rad/s critically damped",
    }
    return SyntheticLog(ticks, np.array(q_log), np.array(dq_log), np.array(tau_log),
                        tuple(coordinates.joint_names), truth, list(regressor.parameter_names),
                        description)


def write_log_csv(log: SyntheticLog, path, velocities: bool = True) -> Path:
    """The log as CSV: t, q:<joint>..., dq:<joint>... (unless velocities=False), tau:<joint>..."""
    path = Path(path)
    names = log.joint_names
    header = ["t", *(f"q:{j}" for j in names)]
    columns = [log.t[:, None], log.q]
    if velocities:
        header += [f"dq:{j}" for j in names]
        columns.append(log.dq)
    header += [f"tau:{j}" for j in names]
    columns.append(log.tau)
    np.savetxt(path, np.hstack(columns), delimiter=",", header=",".join(header), comments="",
               fmt="%.9g")
    return path


def write_log_npz(log: SyntheticLog, path) -> Path:
    """The log as NPZ: t, q, dq, tau, joint_names."""
    path = Path(path)
    np.savez(path, t=log.t, q=log.q, dq=log.dq, tau=log.tau, joint_names=np.array(log.joint_names))
    return path
