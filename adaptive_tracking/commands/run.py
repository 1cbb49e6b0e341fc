"""`adaptive-tracking run`: ABTTC or AJAC on any registered robot or URDF, with an unknown payload,
tool and parameter error, end to end.

    adaptive-tracking run ROBOT [--frame F] [--task xy|xyz] [--controller abttc|ajac]
        [--trajectory circle|figure8|ptp|waypoints] [--waypoints FILE.csv] [--size M]
        [--period S] [--center X,Y,Z] [--plane xy] [--rest-posture Q1,Q2,...]
        [--keep-joints NAMES|all] [--gravity GX,GY,GZ]
        [--duration S] [--payload KG] [--tool-offset X,Y,Z] [--param-error FRACTION]
        [--length-error FRACTION] [--length-perturbation FRACTION]
        [--disturbance none|paper|constant|sine] [--rate HZ] [--dt S] [--seed N] [--view]
        [--backend auto|python|compiled] --out DIR

Writes into DIR what `paper` writes: metrics.json ({"<controller>": {...}} with the same keys,
plus the effort-limit check), log_<controller>.npz, PNG figures and replay.html, and
true_robot.urdf: the true robot (nominal URDF + `tool_tip` link + payload sphere + perturbed
lengths, written with lxml by `adaptive_tracking.model.urdf_edit`; its task frame is `tool_tip`),
which the replay draws with its tool and payload (the nominal robot if the export fails). The
scenario
(true plant, knowledge, placement) is `adaptive_tracking.scenario`; the gains are
`adaptive_tracking.controllers.default_gains`. Unreachable or singular trajectories are refused before
simulating; when no rest posture fits the path, the refusal says the largest size that does.
Joints off the task chain are locked (one line says which; `--keep-joints` controls them) and
URDF warnings print as `warning: ...` on stderr. The meta block's q_rest and q0 are readable
joint coordinates (rad, m for prismatic joints), as `--rest-posture` takes them.

This module is long because `run` is the one command that exposes every scenario option: its
flags, their one-line refusals when they cannot apply, and the run's outputs are kept together
so that the command reads top to bottom.
"""

from __future__ import annotations

import argparse
import contextlib
import math
from pathlib import Path
from typing import TYPE_CHECKING

from adaptive_tracking.io.choices import CONTROLLER_NAMES
from adaptive_tracking.commands import physics
from adaptive_tracking.commands.arguments import (
    fraction,
    gain_overrides,
    integer_at_least,
    non_negative,
    positive,
    seed,
    vector,
)

if TYPE_CHECKING:
    from adaptive_tracking.experiments.writer import RunWriter

# --------------------------------------------------------------------------- command


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags shared by `run` (and reusable by other commands): the scenario's definition."""
    from adaptive_tracking.io.choices import DISTURBANCE_KINDS, TRAJECTORY_KINDS

    parser.add_argument("--frame", default=None,
                        help="task frame (required for a URDF path; overrides a robot's default)")
    parser.add_argument("--task", default=None,
                        help="task: position axes (xy, xyz), or 'pose' (position and orientation "
                             "of the task frame), or axes with rxryrz, e.g. xyzrxryrz")
    parser.add_argument("--rotation-rate", type=float, default=0.0, metavar="RAD_PER_S",
                        help="pose tasks: the desired orientation turns at this rate about "
                             "--rotation-axis (default 0: a constant orientation)")
    parser.add_argument("--rotation-axis", type=vector("--rotation-axis"), default=(0.0, 0.0, 1.0),
                        help="pose tasks: world axis of that rotation (default 0,0,1)")
    parser.add_argument("--controller", choices=CONTROLLER_NAMES, default="abttc",
                        help="controller (default abttc)")
    parser.add_argument("--trajectory", choices=TRAJECTORY_KINDS, default="circle",
                        help="desired path (default circle)")
    parser.add_argument("--waypoints", type=Path, default=None, metavar="FILE.csv",
                        help="with --trajectory waypoints: CSV with a header t,x,y,z (s, m, world "
                             "frame); a quintic spline through the points, at rest at both ends")
    parser.add_argument("--size", type=positive("--size"), default=0.1,
                        help="circle radius / figure-eight half-width / ptp half-stroke, m "
                             "(default 0.1)")
    parser.add_argument("--period", type=positive("--period"), default=2 * math.pi,
                        help="s per cycle (default 2 pi: 1 rad/s like the paper's circle)")
    parser.add_argument("--center", type=vector("--center", None), default=None,
                        help="trajectory centre in task coordinates, m (default: the tool point "
                             "of a comfortable rest posture)")
    parser.add_argument("--plane", default=None,
                        help="two task axes spanning the path's plane (default xy; only for "
                             "circle, figure8 and ptp paths on a task with three position axes)")
    parser.add_argument("--rest-posture", type=vector("--rest-posture", None), default=None,
                        metavar="Q1,Q2,...",
                        help="rest posture, one readable coordinate per controlled joint (rad, or "
                             "m for prismatic joints); overrides the ready pose and the search")
    parser.add_argument("--keep-joints", default=None, metavar="NAMES|all",
                        help="joints off the task chain to control anyway, comma-separated, or "
                             "'all' (default: lock them at their neutral position)")
    parser.add_argument("--repair-inertia", action="store_true",
                        help="raise the smallest principal moment of every link inertia that "
                             "breaks the triangle inequality until it holds, in both plants "
                             "(MuJoCo refuses such inertias; default: use them as given)")
    parser.add_argument("--gravity", type=vector("--gravity"), default=None, metavar="GX,GY,GZ",
                        help="gravity in the world frame, m/s^2 (default: the robot's)")
    parser.add_argument("--duration", type=positive("--duration"), default=20.0,
                        help="simulated time, s (default 20)")
    parser.add_argument("--payload", type=non_negative("--payload"), default=0.0,
                        help="unknown payload mass at the tool tip, kg (default 0)")
    parser.add_argument("--tool-offset", type=vector("--tool-offset"), default=(0.0, 0.0, 0.0),
                        help="unknown tool tip X,Y,Z beyond the task frame, m, in that frame")
    parser.add_argument("--param-error", type=fraction("--param-error"), default=0.0,
                        help="relative error of the initial inertial estimates, in [0, 1) "
                             "(lengths get a third of it unless --length-error)")
    parser.add_argument("--length-error", type=fraction("--length-error"), default=None,
                        help="relative error of the initial length estimates, in [0, 1)")
    parser.add_argument("--length-perturbation", type=fraction("--length-perturbation"),
                        default=0.0, help="true link lengths off the URDF by up to this fraction")
    parser.add_argument("--disturbance", choices=DISTURBANCE_KINDS, default="none",
                        help="joint torque disturbance (paper: eq. 57, scaled on arms)")
    parser.add_argument("--rate", type=positive("--rate"), default=None,
                        help="run the controller as a sampled-data loop at this rate, Hz")
    parser.add_argument("--dt", type=positive("--dt"), default=1e-3,
                        help="integration step, s (default 0.001)")
    parser.add_argument("--seed", type=seed, default=0, help="seed of the parameter errors")
    parser.add_argument("--no-effort-limits", action="store_true",
                        help="do not saturate torques at the URDF's effort limits")
    parser.add_argument("--gains", type=gain_overrides("--gains"), default=None,
                        metavar="NAME=VALUE,...",
                        help="override some of the default gains, e.g. eta=50 or "
                             "alpha=5,beta=10 (':' separates the entries of a diagonal gain; "
                             "ABTTC: alpha beta eta gamma_k gamma_d mu0 nu0; AJAC: alpha k_v "
                             "k_p k l_k l_d); recorded in metrics.json")
    parser.add_argument("--initial-estimates", type=Path, default=None,
                        metavar="IDENTIFICATION.json",
                        help="start the dynamic estimates from `adaptive-tracking identify`'s "
                             "identification.json (same robot and joints) instead of the URDF's "
                             "values off by --param-error (which then affects the lengths only)")
    physics.add_physics_arguments(parser)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("robot", metavar="ROBOT", help="registered robot name or URDF path")
    add_scenario_arguments(parser)
    parser.add_argument("--view", action="store_true",
                        help="stream the simulation to a meshcat viewer on 127.0.0.1")
    parser.add_argument("--no-replay", action="store_true", help="skip replay.html")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress line on stderr (drawn only on a terminal anyway)")
    parser.add_argument("--out", type=Path, required=True,
                        help="output directory (metrics.json, log, figures, replay.html, "
                             "true_robot.urdf), written whole or not at all: an interrupted or "
                             "failed run leaves it unchanged and keeps what it computed in "
                             "DIR.incomplete")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing, non-empty --out whole")
    parser.add_argument("--log-stride", type=integer_at_least("--log-stride", 1), default=None,
                        help="log every N-th controller step (default: every 10 ms); a log "
                             "that would not fit in memory is refused before the run")
    from adaptive_tracking.commands.paper import add_backend_argument

    add_backend_argument(parser)


def config_from_args(args: argparse.Namespace):
    """The ScenarioConfig of parsed arguments."""
    from adaptive_tracking.exceptions import ParameterError
    from adaptive_tracking.scenario import ScenarioConfig

    if args.dt > 0.05:
        raise ParameterError(f"--dt {args.dt} s is too coarse (use <= 0.05)")
    if args.duration < args.dt:
        raise ParameterError(f"--duration {args.duration} s is shorter than one step --dt {args.dt}")
    if args.camera_rate is not None and args.rate is None:
        raise ParameterError("--camera-rate needs a sampled-data controller: give --rate HZ")
    if args.rate is not None and args.duration * args.rate < 1:
        raise ParameterError(f"--duration {args.duration} s is shorter than one sample at "
                             f"--rate {args.rate} Hz")
    plane = _plane(args)
    if args.trajectory == "waypoints" and args.waypoints is None:
        raise ParameterError("--trajectory waypoints needs --waypoints FILE.csv")
    if args.waypoints is not None and args.trajectory != "waypoints":
        raise ParameterError(f"--waypoints is read only with --trajectory waypoints, not "
                             f"{args.trajectory!r}")
    if getattr(args, "initial_estimates", None) is not None:  # refused before any work
        from adaptive_tracking.identification.initial import read_identification

        read_identification(args.initial_estimates)
    keep_joints = None
    if args.keep_joints is not None:
        from adaptive_tracking.model.robots import parse_keep_joints

        keep_joints = parse_keep_joints(args.keep_joints)
    return ScenarioConfig(
        robot=args.robot,
        frame=args.frame,
        task=args.task,
        controller=args.controller,
        trajectory=args.trajectory,
        size=args.size,
        period=args.period,
        center=args.center,
        plane=plane,
        duration=args.duration,
        payload=args.payload,
        tool_offset=args.tool_offset,
        param_error=args.param_error,
        length_error=args.length_error,
        length_perturbation=args.length_perturbation,
        disturbance=args.disturbance,
        rate=args.rate,
        dt=args.dt,
        seed=args.seed,
        effort_limits=not args.no_effort_limits,
        gains=tuple(sorted((args.gains or {}).items())),
        keep_joints=keep_joints,
        repair_inertia=getattr(args, "repair_inertia", False),
        gravity=args.gravity,
        rest_posture=args.rest_posture,
        waypoints=None if args.waypoints is None else str(args.waypoints),
        **physics.physics_fields(args),
        orientation_rate=args.rotation_rate,
        orientation_axis=tuple(args.rotation_axis),
        log_every=0.01 if args.log_stride is None else args.log_stride * (
            args.dt if args.rate is None else 1.0 / args.rate),
        backend=getattr(args, "backend", None),
        initial_estimates=None if getattr(args, "initial_estimates", None) is None
        else str(args.initial_estimates),
    )


def _plane(args: argparse.Namespace) -> str:
    """The path's plane; a --plane that would not be used is refused (ParameterError)."""
    from adaptive_tracking.exceptions import ParameterError
    from adaptive_tracking.model.robots import parse_task

    if args.plane is None:
        return "xy"
    plane = args.plane.strip().lower()
    if args.trajectory == "waypoints":
        raise ParameterError(f"--plane {plane} is not used by --trajectory waypoints (the file "
                             "gives the path); drop --plane")
    if args.task is not None:
        axes, _ = parse_task(args.task)
        if len(axes) < 3:
            raise ParameterError(f"--plane {plane} is not used: the task's position axes are "
                                 f"{axes!r}, so the path lies in them; drop --plane")
    return plane


def write_true_robot(writer, scenario):
    """DIR/true_robot.urdf of the scenario's true plant; returns its RobotSpec (task frame
    `tool_tip`), or None after a one-line warning when the export fails (the replay then
    draws the nominal robot)."""
    from adaptive_tracking.model.urdf_edit import TRUE_ROBOT_FILENAME, write_true_plant_urdf

    return writer.secondary(
        "true_robot.urdf",
        lambda: write_true_plant_urdf(scenario.loaded, scenario.true_plant,
                                      writer.directory / TRUE_ROBOT_FILENAME),
        consequence="the replay draws the nominal robot")


def write_run_replay(writer, scenario, result, robot=None) -> Path | None:
    """DIR/replay.html of one run, drawing `robot` (a RobotSpec: the true robot from
    `write_true_robot`, whose joints are the plant's, so q is the same), else the nominal robot;
    if drawing the true robot fails the nominal one is tried."""
    from adaptive_tracking.viz.replay import ReplayRun, write_replay

    def run_drawn_as(spec):
        return ReplayRun(label=scenario.config.controller.upper(), robot=spec, t=result.t,
                         q=result.q, x=result.x, x_d=result.x_d,
                         rotation=result.extras.get("rotation"))

    nominal = scenario.loaded.spec
    if robot is not None and robot != nominal:
        path = writer.secondary(
            "replay of the true robot",
            lambda: write_replay(writer.directory / "replay.html", [run_drawn_as(robot)]),
            consequence="drawing the nominal robot")
        if path is not None:
            return path
    return writer.replay([run_drawn_as(nominal)])


def announce_model(scenario, echo=print) -> None:
    """One line saying which joints were locked off the task chain (if any), each URDF warning
    as 'warning: ...' on stderr, the scenario's notes (ignored waypoint columns), and where the
    rest posture came from when the placement had to search for it."""
    import sys

    loaded = scenario.loaded
    if loaded.notice:
        echo(loaded.notice)
    for warning in loaded.warnings:
        print(warning if warning.startswith("warning:") else f"warning: {warning}",
              file=sys.stderr)
    for note in scenario.meta.get("notes", []):
        echo(note)
    search = scenario.placement.search
    if search.get("tried", 1) > 1:
        echo(f"placement: rest posture from the {search['rest_posture']} ({search['tried']} "
             f"tried, {search['seconds']:.1f} s)")


def summary_lines(name: str, metrics: dict) -> list[str]:
    """A short summary of one run's metrics, rounded for people (`formatting`); metrics.json
    keeps full precision."""
    from adaptive_tracking.io import formatting as f

    ratio = metrics.get("max_torque_ratio")
    lines = [
        f"{name.upper()}: RMS error (2nd half) {f.millimetres(metrics.get('rms_error_tail'))}, "
        f"max (2nd half) {f.millimetres(metrics.get('max_error_tail'))}, "
        f"final {f.millimetres(metrics.get('final_error'))}",
    ]
    if metrics.get("min_joint_limit_margin") is not None:
        margin = metrics["min_joint_limit_margin"]
        lines.append(f"  closest to a joint limit: {metrics['closest_joint_limit_joint']}, "
                     + (f"{f.significant(margin)} rad (or m) inside it" if margin >= 0
                        else f"past it by {f.significant(-margin)} rad (or m)"))
    if metrics.get("rms_orientation_error_tail") is not None:
        lines.append(f"  orientation error (2nd half): RMS "
                     f"{f.quantity(metrics['rms_orientation_error_tail'], 'rad')}, max "
                     f"{f.quantity(metrics.get('max_orientation_error_tail'), 'rad')}")
    lines += [
        f"  within 1 cm {f.settle_time(metrics.get('settle_time_1cm'))}, within 1 mm "
        f"{f.settle_time(metrics.get('settle_time_1mm'))}; max |tau| "
        f"{f.newton_metres(metrics.get('max_torque'))}"
        + ("" if ratio is None else f" ({f.percent(ratio)} of the effort limit at its worst "
                                    "joint)"),
        f"  diverged: {f.yes_no(metrics.get('diverged'))}"
        + (f" at {f.seconds(metrics.get('diverged_at'))}" if metrics.get("diverged") else "")
        + f"; Lyapunov max increase {f.significant(metrics.get('lyapunov_max_increase'))}; "
        f"wall time {f.seconds(metrics.get('wall_time_s'))}",
    ]
    return lines


def execute(config, out: Path, view: bool = False, figures: bool = True, replay: bool = True,
            echo=print, shown: Path | None = None, progress: bool = False,
            figure_process=None) -> RunWriter:
    """Build the scenario, check it can run (memory of the log, controller rate), simulate,
    and write metrics.json, the log, figures and replay into `out` (through the shared
    RunWriter); returns the writer (its `metrics` {controller: {...}} and `exit_code()`).
    `shown`: the directory's final name when `out` is a staging directory; `progress`: a
    progress line on stderr while simulating, when stderr is a terminal (`io.progress`);
    `figure_process`: a `viz.figure_process.FigureProcess` that draws the figures while this
    process writes the replay (waited for before returning)."""
    import numpy as np

    from adaptive_tracking.experiments.preflight import backend_preflight, probe_sampling_rate
    from adaptive_tracking.experiments.writer import RunWriter
    from adaptive_tracking.scenario import build_scenario
    from adaptive_tracking.simulation.recording import check_run_fits

    shown = out if shown is None else shown
    scenario = build_scenario(config)
    check_run_fits(scenario.plant, scenario.controller, config.duration, config.dt, config.rate,
                   config.log_every)
    from adaptive_tracking.simulation.integrator import stiff_notice

    # refuses (one line) a damping too stiff for RK4 at any affordable sub-step, before writing
    stiff = stiff_notice(scenario.plant, scenario.placement.q0, config.dt)
    backend_line = backend_preflight(config.backend, scenario.plant, scenario.controller,
                                     config.dt, config.rate,
                                     getattr(scenario, "measurement_model", None),
                                     q0=scenario.placement.q0)
    probe_sampling_rate(lambda seconds: scenario.simulate(duration=seconds), config.rate,
                        config.duration, what=config.controller.upper())
    writer = RunWriter(out, echo, figure_process=figure_process)
    name = config.controller
    spec = scenario.loaded.spec
    announce_model(scenario, echo)
    if backend_line:
        echo(backend_line)
    if stiff:
        echo(stiff)
    echo(f"{spec.name}: {name.upper()} on a {config.trajectory} of size {config.size:g} m around "
         + "(" + ", ".join(f"{v:.3f}" for v in scenario.placement.center) + ") m, "
         f"payload {config.payload:g} kg, tool ({', '.join(f'{v:g}' for v in config.tool_offset)})"
         f" m, parameter error {config.param_error:.0%}; simulating {config.duration:g} s"
         + (f" sampled at {config.rate:g} Hz" if config.rate else "") + " ...")

    true_robot = write_true_robot(writer, scenario)
    # The space robot is drawn as its physical free-floating robot (the nominal spec's display
    # URDF), not as the equivalent arm its true_robot.urdf describes.
    drawn = true_robot if true_robot is not None and spec.display_urdf_path is None else spec
    # the URDF's final place (the run is written into a staging directory first)
    scenario.meta["true_robot_urdf"] = None if true_robot is None else str(
        (shown / Path(true_robot.urdf_path).name).resolve())

    with contextlib.ExitStack() as stack:
        live = None
        if view:
            from adaptive_tracking.viz.live import live_view_or_none

            times = np.arange(0.0, config.duration, 0.02)
            desired = np.array([scenario.placement.reference.sample(float(t)).x for t in times])
            live = live_view_or_none(stack, drawn, desired)
        from adaptive_tracking.io.progress import simulation_progress

        bar = simulation_progress(config.duration, name.upper(), progress)
        if bar is not None:
            stack.callback(bar.close)  # the line ends before any summary, error or interrupt
        observer = live.observer if live is not None else None
        result = scenario.simulate(observer=observer if bar is None else bar.chain(observer))

    entry = scenario.metrics(result)
    entry["meta"] = {
        "robot": spec.name,
        "urdf_path": str(spec.urdf_path),
        "task_frame": spec.task_frame,
        "divergence_reason": result.divergence_reason,
        "scenario": scenario.meta["scenario"],
        "q_rest": scenario.meta["q_rest"],  # readable angles (rad, m for prismatic joints)
        "q0": scenario.meta["q0"],
        "joint_names": scenario.meta["joint_names"],
        "locked_joints": scenario.meta["locked_joints"],
        "placement_search": scenario.meta["placement_search"],
        "trajectory_center": scenario.meta["trajectory_center"],
        "path_min_singular_value": scenario.meta["path_min_singular_value"],
        "gains": scenario.controller.gains.as_dict(),
        "gain_rule": scenario.gain_details,
        "plant": scenario.plant.describe(),
        "true_robot_urdf": scenario.meta["true_robot_urdf"],
        # the compiled backend's block (as `paper` writes it): cache hit, build and load times
        **({"backend": result.meta["backend"]} if "backend" in result.meta else {}),
    }
    writer.add(name, result, entry)
    if figures:
        writer.figures(truth=scenario.truth, parameter_names={
            "theta_k": scenario.control_model.kinematic_parameter_names,
            "theta_d": scenario.control_model.dynamic_parameter_names})
    if replay:
        write_run_replay(writer, scenario, result, robot=drawn)
    writer.finish()
    for line in summary_lines(name, entry):
        echo(line)
    echo(f"outputs in {shown.resolve()}")
    return writer


def run(args: argparse.Namespace) -> int:
    from adaptive_tracking.io.outputs import OutputDirectory, sigterm_as_interrupt

    figure_process = None
    if not args.no_figures:
        from adaptive_tracking.viz.figure_process import FigureProcess

        # started first: its matplotlib set-up overlaps building and simulating the run
        figure_process = FigureProcess(panels=1)
    with contextlib.ExitStack() as stack:
        if figure_process is not None:
            stack.callback(figure_process.stop)  # a refusal or an error ends it at once
        config = config_from_args(args)
        directory = OutputDirectory(args.out, args.overwrite)  # refused here, before any work
        with sigterm_as_interrupt(), directory, figure_process or contextlib.nullcontext():
            writer = execute(config, directory.path, view=args.view,
                             figures=not args.no_figures, replay=not args.no_replay,
                             shown=directory.final, progress=not args.no_progress,
                             figure_process=figure_process)
    return writer.exit_code()
