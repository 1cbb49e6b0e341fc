"""Command-line flags of a run's physics, shared by `run` and `bench`: the plant's engine, the
truth's friction and armature, the model's joint terms, drift protection and the camera
(`adaptive_tracking.scenario.physics`). Defaults for arms: the URDF's <dynamics> in the truth,
joint terms and projection on, ideal measurements.
"""

from __future__ import annotations

import argparse

from adaptive_tracking.commands.arguments import gain_overrides, non_negative, positive
from adaptive_tracking.io.choices import CONTROL_COULOMB_WIDTH


def add_physics_arguments(parser: argparse.ArgumentParser) -> None:
    """The physics of a run (scenario.physics): the plant's engine, the truth's friction and
    armature, the model's joint terms, drift protection and the camera. Defaults for arms: the
    URDF's <dynamics> in the truth, joint terms and projection on, ideal measurements."""
    parser.add_argument("--plant", choices=("pinocchio", "mujoco"), default="pinocchio",
                        help="physics engine of the true robot (mujoco: pip install "
                             "'adaptive_tracking[mujoco]')")
    parser.add_argument("--friction", default=None, metavar="C[,V]",
                        help="the truth's Coulomb friction N m and viscous damping N m s/rad, on "
                             "every joint or per joint as a:b:c (default: the URDF's)")
    parser.add_argument("--armature", default=None, metavar="A",
                        help="the truth's armature, kg m^2 (default: the URDF's, usually 0)")
    parser.add_argument("--model-friction", action=argparse.BooleanOptionalAction, default=True,
                        help="adapt per-joint armature, viscous and Coulomb friction in Y_d "
                             "(default on)")
    parser.add_argument("--coulomb-width", type=positive("--coulomb-width"),
                        default=CONTROL_COULOMB_WIDTH,
                        help="rad/s: width of the model's smooth sign tanh(q_r'/width) "
                             f"(default {CONTROL_COULOMB_WIDTH:g})")
    parser.add_argument("--projection", action=argparse.BooleanOptionalAction, default=True,
                        help="keep every estimate inside its bounds (default on)")
    parser.add_argument("--adaptation", choices=("physical", "box", "plain"), default=None,
                        help="dynamic update law: physical (every link's estimate physically "
                             "consistent, joint terms >= 0), box (projection onto bounds), plain "
                             "(the paper's); default: box with --projection, plain without")
    parser.add_argument("--composite", type=positive("--composite"), nargs="?", const=5.0,
                        default=None, metavar="LAMBDA",
                        help="composite adaptation: also adapt on the filtered torque prediction "
                             "error (filter bandwidth LAMBDA 1/s, default 5)")
    parser.add_argument("--composite-weight", type=positive("--composite-weight"), default=1.0,
                        metavar="W", help="weight of the prediction error, W / eta per joint "
                                          "(default 1)")
    parser.add_argument("--kinematic-prediction", type=non_negative("--kinematic-prediction"),
                        default=None, metavar="RHO",
                        help="weight of the kinematic prediction error x' - Y_k theta_k_hat in "
                             "the theta_k law, the kinematic gain divided by 1 + RHO (0: the "
                             "paper's law, the default; 9 keeps the panda's tool estimate "
                             "within 5 mm over 600 s, at 5-16 %% more RMS error)")
    parser.add_argument("--kinematic-leakage", default=None, metavar="SIGMA[,EPS[,T]]",
                        help="leak theta_k_hat toward its initial estimate along the directions "
                             "the motion does not excite (rate 1/s, threshold 1/s, window s; "
                             "'off': none, the default)")
    parser.add_argument("--bounds", type=gain_overrides("--bounds"), default=None,
                        metavar="NAME=VALUE,...",
                        help="override the default bounds, e.g. length_fraction=0.2,tool_reach=0.5")
    parser.add_argument("--camera-rate", type=positive("--camera-rate"), default=None,
                        metavar="HZ", help="measure x with a camera at this rate (needs --rate); "
                                           "x' by a Kalman filter (default: ideal x, x')")
    parser.add_argument("--camera-latency", type=non_negative("--camera-latency"), default=0.0,
                        metavar="S", help="camera latency, s (default 0)")
    parser.add_argument("--camera-noise", type=non_negative("--camera-noise"), default=0.0,
                        metavar="M", help="camera noise, m per axis (default 0)")


def physics_fields(args: argparse.Namespace) -> dict:
    """ScenarioConfig fields of the physics flags; a flag that the others make unused is
    refused in one line (ParameterError)."""
    from adaptive_tracking.exceptions import ParameterError
    from adaptive_tracking.io.choices import ARM_DEFAULTS

    if args.bounds and not args.projection:
        raise ParameterError("--bounds sets the projection's bounds, which --no-projection "
                             "turns off: drop one of them")
    if not args.model_friction and args.coulomb_width != CONTROL_COULOMB_WIDTH:
        raise ParameterError(f"--coulomb-width {args.coulomb_width:g} shapes the model's Coulomb "
                             "column, which --no-model-friction leaves out: drop one of them")

    return dict(
        plant=args.plant, friction=args.friction, armature=args.armature,
        truth_friction=ARM_DEFAULTS["truth_friction"],
        model_friction=args.model_friction, coulomb_width=args.coulomb_width,
        projection=args.projection, bounds=tuple(sorted((args.bounds or {}).items())),
        camera_rate=args.camera_rate, camera_latency=args.camera_latency,
        camera_noise=args.camera_noise, adaptation=args.adaptation, composite=args.composite,
        composite_weight=args.composite_weight,
        kinematic_prediction=args.kinematic_prediction,
        kinematic_leakage=args.kinematic_leakage,
    )
