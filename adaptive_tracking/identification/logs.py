"""Robot torque logs for identification: reading a CSV or NPZ log, refusing one that cannot be
identified, and turning an uneven, noisy stream into q, q', q'' and tau on a uniform grid.

Formats (joints named as in the URDF; readable coordinates: rad, or m for prismatic joints):

- CSV with a header row: ``t``, then ``q:<joint>``, ``dq:<joint>`` (optional: differentiated
  from q when absent) and ``tau:<joint>`` for each controlled joint, in any order; other
  columns (locked joints, extra signals) are ignored and listed in `RobotLog.ignored`.
- NPZ with arrays ``t`` (N,), ``q`` (N, n), ``tau`` (N, n), ``joint_names`` (n,) and optionally
  ``dq`` (N, n); columns in the order of ``joint_names``.

Real logs are uneven (a nominal 1 kHz stream with gaps of 0.7-8.8 ms), repeat samples (the same
time stamp twice), start at rest and carry sensor noise, and have no acceleration channel
(FACTS.md, "Real robot logs"). `preprocess` does, in order:

1. drop repeated time stamps (the first sample of each is kept) and refuse time that goes back;
2. resample to a uniform grid at the log's nominal rate (`nominal_rate`, or the rate given):
   q (and q' when logged) by a cubic spline (C2, so its second derivative is smooth across
   the gaps), tau linearly (a spline would ring on the noise); a gap longer than
   `max_gap` (default: half the filter window) is refused, as nothing can be filled in there;
3. filter with a Savitzky-Golay filter (scipy.signal.savgol_filter: a least-squares polynomial
   of `order` 3 over a sliding window of `window` 41 ms), which is zero-phase (the window is
   centred, so no delay between signals), and take q', q'' from the same local polynomials
   (its `deriv` argument): q' and q'' are derivatives 1 and 2 of q, or, when q' is logged,
   q' is the filtered log and q'' its derivative 1 (one differentiation less of the noise).
   tau gets the same filter, so that both sides of tau = Y(q, q', q'') theta see the same
   smoothing; the raw resampled tau is kept for validation;
4. trim half a window at both ends, where the polynomial fits are one-sided.

The torque noise is estimated per joint from the filter's residual: for white noise of standard
deviation sigma, raw - filtered has variance sigma^2 (1 - h_0), h_0 the filter's centre
coefficient (the filter is a projection), so sigma = RMS(raw - filtered) / sqrt(1 - h_0).

Refusals (`LogError`, one line naming the file and what is wrong): unreadable file, a joint's
column missing, a non-finite value (with its row and time), time that goes back, a gap too long
to fill, a log shorter than `MIN_DURATION` after trimming, a joint that does not move enough to
be identified (`check_excitation`).

Units: SI (s, rad or m, N m or N).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from adaptive_tracking.exceptions import LogError

DEFAULT_WINDOW = 0.041  # s: the Savitzky-Golay window that gave usable q'' on a real Panda log
DEFAULT_ORDER = 3
MIN_DURATION = 1.0  # s of usable (trimmed) log
MIN_RANGE = 0.02  # rad (m): a joint that moves less than this is not excited
MIN_SPEED = 0.05  # rad/s (m/s): nor one whose largest speed stays below this


@dataclass(frozen=True)
class RobotLog:
    """A log as read: time (N,) in s, readable coordinates q (N, n), velocities dq (N, n) or None,
    torques tau (N, n), in the order of `joint_names`; `ignored`: columns not used."""

    source: str
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray | None
    tau: np.ndarray
    joint_names: tuple[str, ...]
    ignored: tuple[str, ...] = ()


@dataclass(frozen=True)
class Preprocessing:
    """How a log is resampled and filtered (module docstring). rate: Hz of the uniform grid
    (None: the log's median positive gap); window: s (the Savitzky-Golay window, made an odd
    number of samples); order: the polynomial order; max_gap: s (None: half the window)."""

    rate: float | None = None
    window: float = DEFAULT_WINDOW
    order: int = DEFAULT_ORDER
    max_gap: float | None = None

    def describe(self) -> dict:
        return {"method": "uniform resampling (cubic spline q, linear tau), Savitzky-Golay "
                          "filter and derivatives (zero-phase), half a window trimmed at each end",
                "rate_hz": self.rate, "window_s": self.window, "order": self.order,
                "max_gap_s": self.max_gap}


@dataclass(frozen=True)
class FilteredLog:
    """A log on a uniform grid, filtered: t (N,), q, dq, ddq, tau (N, n) filtered, tau_measured
    (N, n) resampled but not filtered; `noise` (n,) the estimated torque noise (N m);
    `facts`: what preprocessing did (samples dropped, rate, window), JSON-safe."""

    source: str
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    tau: np.ndarray
    tau_measured: np.ndarray
    joint_names: tuple[str, ...]
    noise: np.ndarray
    facts: dict = field(default_factory=dict)

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])

    def slice(self, rows: slice) -> FilteredLog:
        return FilteredLog(self.source, self.t[rows], self.q[rows], self.dq[rows],
                           self.ddq[rows], self.tau[rows], self.tau_measured[rows],
                           self.joint_names, self.noise, self.facts)


# --------------------------------------------------------------------------- reading


def read_log(path, joint_names) -> RobotLog:
    """Read a CSV or NPZ log (by its suffix; module docstring) for the joints `joint_names`
    (the model's controlled joints, in model order). LogError when it cannot be used."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"log {path}: no such file")
    names = tuple(joint_names)
    if path.suffix.lower() == ".npz":
        log = _read_npz(path, names)
    else:
        log = _read_csv(path, names)
    _check_values(log)
    return log


def _read_csv(path: Path, names: tuple[str, ...]) -> RobotLog:
    import csv

    try:
        with path.open(newline="") as handle:
            header = next(csv.reader(handle), None)
    except (OSError, UnicodeDecodeError) as error:
        raise LogError(f"log {path}: cannot read it ({error})") from error
    if not header:
        raise LogError(f"log {path}: empty file (expected a header row "
                       "t,q:<joint>,...,tau:<joint>)")
    header = [column.strip() for column in header]
    index = {column: k for k, column in enumerate(header)}
    if "t" not in index:
        raise LogError(f"log {path}: no 't' column in the header (expected t, then q:<joint>, "
                       "dq:<joint> (optional) and tau:<joint> per joint)")
    for kind in ("q", "tau"):
        missing = [name for name in names if f"{kind}:{name}" not in index]
        if missing:
            raise LogError(f"log {path}: no column {kind}:{missing[0]} (joint {missing[0]!r} "
                           f"is controlled; the log has {_joints_in(header, kind)})")
    velocity_columns = [f"dq:{name}" for name in names]
    has_dq = [column in index for column in velocity_columns]
    if any(has_dq) and not all(has_dq):
        missing = names[has_dq.index(False)]
        raise LogError(f"log {path}: dq columns for some joints but not dq:{missing}: give them "
                       "for every joint or for none (then q is differentiated)")
    try:
        table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=float)
    except ValueError as error:
        raise LogError(f"log {path}: a value is not a number ({error})") from error
    if table.shape[0] == 0:
        raise LogError(f"log {path}: no rows after the header")
    if table.shape[1] != len(header):
        raise LogError(f"log {path}: rows have {table.shape[1]} values, the header names "
                       f"{len(header)} columns")

    def columns(kind):
        return table[:, [index[f"{kind}:{name}"] for name in names]]

    used = {"t", *(f"{kind}:{name}" for kind in ("q", "dq", "tau") for name in names)}
    return RobotLog(str(path), table[:, index["t"]], columns("q"),
                    columns("dq") if all(has_dq) else None, columns("tau"), names,
                    tuple(column for column in header if column not in used))


def _joints_in(header, kind: str) -> str:
    found = [column.split(":", 1)[1] for column in header if column.startswith(kind + ":")]
    return f"{kind} columns for {', '.join(found)}" if found else f"no {kind}: columns"


def _read_npz(path: Path, names: tuple[str, ...]) -> RobotLog:
    try:
        archive = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as error:
        raise LogError(f"log {path}: not a readable NPZ file ({error})") from error
    with archive:
        for key in ("t", "q", "tau", "joint_names"):
            if key not in archive.files:
                raise LogError(f"log {path}: no array {key!r} (expected t, q, dq (optional), "
                               f"tau, joint_names; it has {', '.join(archive.files)})")
        logged = [str(name) for name in np.asarray(archive["joint_names"]).ravel()]
        t = np.asarray(archive["t"], dtype=float).ravel()
        arrays = {key: np.asarray(archive[key], dtype=float)
                  for key in ("q", "dq", "tau") if key in archive.files}
    for key, array in arrays.items():
        if array.ndim == 1 and len(logged) == 1:
            array = arrays[key] = array[:, None]
        if array.shape != (t.size, len(logged)):
            raise LogError(f"log {path}: array {key!r} has shape {array.shape}, expected "
                           f"({t.size}, {len(logged)}) (samples, joint_names)")
    missing = [name for name in names if name not in logged]
    if missing:
        raise LogError(f"log {path}: joint {missing[0]!r} is controlled but not in joint_names "
                       f"({', '.join(logged)})")
    order = [logged.index(name) for name in names]
    return RobotLog(str(path), t, arrays["q"][:, order],
                    arrays["dq"][:, order] if "dq" in arrays else None, arrays["tau"][:, order],
                    names, tuple(name for name in logged if name not in names))


def _check_values(log: RobotLog) -> None:
    """Non-finite values and time that goes back, refused with the row and the time."""
    for kind, values in (("t", log.t[:, None]), ("q", log.q), ("dq", log.dq), ("tau", log.tau)):
        if values is None:
            continue
        bad = ~np.isfinite(values)
        if bad.any():
            row, column = np.argwhere(bad)[0]
            name = kind if kind == "t" else f"{kind}:{log.joint_names[column]}"
            raise LogError(f"log {log.source}: {name} is not finite ({values[row, column]}) at "
                           f"row {row + 1} (t = {log.t[row]:g} s)")
    steps = np.diff(log.t)
    if (steps < 0).any():
        row = int(np.flatnonzero(steps < 0)[0]) + 1
        raise LogError(f"log {log.source}: time goes back at row {row + 1} "
                       f"({log.t[row - 1]:g} s then {log.t[row]:g} s): t must not decrease")


# --------------------------------------------------------------------------- preprocessing


def nominal_rate(gaps: np.ndarray) -> float:
    """The stream's nominal rate (Hz): the median positive gap's rate, rounded to two
    significant digits when that moves it by less than 1 % (999.6 Hz of a jittered 1 kHz stream
    is 1000 Hz), so the grid is the rate the robot was meant to log at."""
    rate = 1.0 / float(np.median(gaps))
    if not np.isfinite(rate) or rate <= 0:
        return rate
    digits = 1 - int(np.floor(np.log10(rate)))
    rounded = round(rate, digits)
    return float(rounded) if abs(rounded - rate) < 0.01 * rate else rate


def savgol_window(window: float, rate: float, order: int) -> int:
    """The Savitzky-Golay window in samples: odd, nearest to window * rate, at least order + 2."""
    samples = int(round(window * rate))
    samples += 1 - samples % 2
    return max(samples, order + 2 + (order + 1) % 2)


def preprocess(log: RobotLog, settings: Preprocessing | None = None,
               continuous=None) -> FilteredLog:
    """Resample, filter and differentiate `log` (module docstring); LogError when it is too
    short or has a gap too long to fill. continuous: per joint, True for a continuous joint,
    whose logged angle may wrap at +-pi: it is unwrapped before resampling (the filtered
    angle is then continuous; `JointCoordinates.configuration` takes it as it is)."""
    from scipy.interpolate import CubicSpline
    from scipy.signal import savgol_coeffs, savgol_filter

    settings = Preprocessing() if settings is None else settings
    source = log.source
    keep = np.concatenate([[True], np.diff(log.t) > 0])
    t = log.t[keep]
    repeated = int(keep.size - keep.sum())
    if t.size < 4:
        raise LogError(f"log {source}: {t.size} distinct time stamps: too short to identify "
                       f"(needs at least {MIN_DURATION:g} s)")
    gaps = np.diff(t)
    rate = settings.rate if settings.rate is not None else nominal_rate(gaps)
    if not np.isfinite(rate) or rate <= 0:
        raise LogError(f"log {source}: sampling rate {rate} Hz is not positive")
    window = savgol_window(settings.window, rate, settings.order)
    max_gap = settings.max_gap if settings.max_gap is not None else 0.5 * window / rate
    if gaps.max() > max_gap:
        row = int(np.argmax(gaps))
        raise LogError(f"log {source}: a gap of {gaps[row] * 1e3:.1f} ms after t = {t[row]:g} s "
                       f"is longer than {max_gap * 1e3:.1f} ms (half the filter window): "
                       "cut the log there or give a longer window")
    dt = 1.0 / rate
    grid = t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt)) + 1)
    half = window // 2
    usable = (grid.size - 2 * half) * dt
    if usable < MIN_DURATION:
        raise LogError(f"log {source}: {t[-1] - t[0]:.3g} s long, {max(usable, 0):.3g} s usable "
                       f"after filtering: too short to identify (needs at least "
                       f"{MIN_DURATION:g} s)")
    angles = log.q[keep]
    if continuous is not None and np.any(continuous):
        angles = angles.copy()
        columns = np.flatnonzero(np.asarray(continuous, dtype=bool))
        angles[:, columns] = np.unwrap(angles[:, columns], axis=0)
    q = CubicSpline(t, angles, axis=0)(grid)
    tau_raw = np.column_stack([np.interp(grid, t, column) for column in log.tau[keep].T])

    def sg(values, deriv=0):
        return savgol_filter(values, window, settings.order, deriv=deriv, delta=dt, axis=0,
                             mode="interp")

    if log.dq is not None:
        dq_raw = CubicSpline(t, log.dq[keep], axis=0)(grid)
        dq, ddq = sg(dq_raw), sg(dq_raw, 1)
        velocity = "logged q', filtered; q'' its Savitzky-Golay derivative"
    else:
        dq, ddq = sg(q, 1), sg(q, 2)
        velocity = "q' and q'': Savitzky-Golay derivatives 1 and 2 of q"
    q_filtered, tau = sg(q), sg(tau_raw)
    centre = savgol_coeffs(window, settings.order)[half]
    inner = slice(half, grid.size - half)
    residual = tau_raw[inner] - tau[inner]
    noise = np.sqrt(np.mean(residual ** 2, axis=0) / (1.0 - centre))
    facts = {
        "samples_in_log": int(log.t.size),
        "repeated_time_stamps_dropped": repeated,
        "largest_gap_ms": float(gaps.max() * 1e3),
        "smallest_gap_ms": float(gaps.min() * 1e3),
        "rate_hz": float(rate),
        "window_samples": int(window),
        "window_s": float(window * dt),
        "order": int(settings.order),
        "velocity": velocity,
        "trimmed_s": float(half * dt),
        "ignored_columns": list(log.ignored),
    }
    return FilteredLog(source, grid[inner], q_filtered[inner], dq[inner], ddq[inner], tau[inner],
                       tau_raw[inner], log.joint_names, noise, facts)


def check_excitation(log: FilteredLog, min_range: float = MIN_RANGE,
                     min_speed: float = MIN_SPEED) -> None:
    """LogError naming the first joint that moves over less than `min_range` (rad, m) or never
    faster than `min_speed` (rad/s, m/s): its parameters cannot be identified from this log."""
    spans = log.q.max(axis=0) - log.q.min(axis=0)
    speeds = np.abs(log.dq).max(axis=0)
    for name, span, speed in zip(log.joint_names, spans, speeds):
        if span < min_range or speed < min_speed:
            raise LogError(f"log {log.source}: joint {name!r} is not excited (moves over "
                           f"{span:.3g} rad, at most {speed:.3g} rad/s; needs >= {min_range:g} "
                           f"rad and >= {min_speed:g} rad/s)")
