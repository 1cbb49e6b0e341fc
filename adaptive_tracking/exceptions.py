"""Specific errors of adaptive_tracking. Every user-facing failure raises one of these with a
one-line message naming the offending file, frame, flag or value; the CLI prints it without a
traceback and exits non-zero."""


class AdaptiveTrackingError(Exception):
    """Base class: a problem the user can fix, described in one line."""


class RobotLoadError(AdaptiveTrackingError):
    """The URDF is missing, malformed, or the robot name is unknown."""


class FrameNotFoundError(AdaptiveTrackingError):
    """The requested task frame is not in the model (the message lists the frames it has)."""


class TaskSpecError(AdaptiveTrackingError):
    """Bad task axes or gravity vector."""


class GainError(AdaptiveTrackingError):
    """A controller gain is non-positive, non-finite or of the wrong size."""


class TrajectoryError(AdaptiveTrackingError):
    """A trajectory is ill-formed, leaves the reachable workspace or passes a singularity."""


class ParameterError(AdaptiveTrackingError, ValueError):
    """A parameter (a vector, an estimate, a true value, a payload, a setting) has the wrong size
    or a bad value. Also a ValueError, so code that catches ValueError keeps working."""


class SimulationDiverged(AdaptiveTrackingError):
    """The closed loop produced a non-finite or exploding state (the log up to then is kept)."""


class ServeError(AdaptiveTrackingError):
    """The run browser cannot start (port taken, directory missing)."""


class SingularJacobianError(SimulationDiverged):
    """The estimated Jacobian J_hat became singular, so its right inverse does not exist
    (use the damped inverse, or keep the trajectory away from singularities)."""


class MeasurementError(AdaptiveTrackingError):
    """A measurement handed to a controller has the wrong size or a non-finite entry."""


class ControllerTimingError(AdaptiveTrackingError):
    """An online controller was called out of time: t did not increase, or came too late."""


class ControllerOutputError(SimulationDiverged):
    """A controller produced a non-finite torque or state rate (its state is kept as it was)."""


class CheckpointError(AdaptiveTrackingError, OSError):
    """An OnlineController checkpoint file cannot be written or read (read-only or missing
    directory, full disk); also an OSError, so code catching OSError keeps working."""


class PhysicallyInvalidModelError(RobotLoadError):
    """The URDF describes something no physical robot can be: a negative mass, an inertia that is
    not positive (semi)definite or breaks the triangle inequality, a lower joint limit above the
    upper one, a joint that moves no mass (the message names the link or joint)."""


class OutputError(AdaptiveTrackingError):
    """An output directory cannot be written: a file, under a file, read-only, already full
    (without --overwrite), or being written by another process."""


class StudySpecError(ParameterError):
    """A study spec (TOML) is malformed or names something that does not exist: the message
    names the spec file, the key and the bad value."""


class StudyError(AdaptiveTrackingError):
    """A study cannot run as asked: its scheduler is unreachable, or its workers cannot run
    its cases (the finished cases are kept)."""


class LogError(AdaptiveTrackingError):
    """A robot log (CSV or NPZ of t, q, q', tau) cannot be read or cannot identify the robot: a
    joint missing, time not increasing, a non-finite value, too short, a joint not excited (the
    message names the file, the column or joint, and the value)."""


class CompiledBackendUnsupported(AdaptiveTrackingError):
    """A run asked for the compiled backend (adaptive_tracking.compiled) with a feature it does
    not cover yet; the message names the feature. Nothing is approximated: use the Python
    backend for that run."""

    def __init__(self, feature: str) -> None:
        self.feature = feature
        super().__init__(f"the compiled backend does not cover {feature} yet (use --backend python)")
