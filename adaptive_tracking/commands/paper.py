"""`adaptive-tracking paper`: reproduce the paper's section 4 (space robot, ABTTC vs AJAC).

    adaptive-tracking paper [--case {1,2}] [--controller abttc|ajac|both] [--model urdf|analytic]
                            [--duration 40] [--dt 0.001] [--rate HZ] [--out DIR] [--view]
                            [--backend auto|python|compiled]

Without --case both cases run, into DIR/case1 and DIR/case2. Each case directory gets
metrics.json, log_<controller>.npz, PNG figures (cf. Figs. 3-9) and replay.html. DIR is written
whole or not at all (`adaptive_tracking.io.outputs.OutputDirectory`): a non-empty DIR is refused
unless --overwrite, a second writer is refused, and an interrupted or failed run keeps what it
computed in DIR.incomplete.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from adaptive_tracking.commands.arguments import (
    gain_overrides,
    integer_at_least,
    positive,
)
from adaptive_tracking.io.choices import BACKEND_NAMES
from adaptive_tracking.exceptions import ParameterError


def add_backend_argument(parser: argparse.ArgumentParser) -> None:
    """--backend python|compiled|auto (paper, run and bench share it)."""
    parser.add_argument(
        "--backend", choices=BACKEND_NAMES, default=None,
        help="auto (default): compiled where CasADi and a C compiler are present and the run "
             "is covered, else python, said in one line; python: the readable reference loop; "
             "compiled: the same closed loop generated as C by CasADi, compiled and cached "
             "(adaptive_tracking.compiled; needs the 'compiled' extra, refuses what it does "
             "not cover, naming it). $ADAPTIVE_TRACKING_BACKEND sets the default")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--case", type=int, choices=(1, 2), default=None,
                        help="1: no disturbance, 2: the disturbance of eq. 57 (default: both)")
    parser.add_argument("--controller", choices=("abttc", "ajac", "both"), default="both",
                        help="which controller(s) to run (default: both)")
    parser.add_argument("--model", choices=("urdf", "analytic"), default="urdf",
                        help="controller's model: generic URDF regressors (default) or the "
                             "paper's analytic parameterization")
    parser.add_argument("--duration", type=positive("--duration"), default=40.0,
                        help="simulated time in s (default 40, as the paper)")
    parser.add_argument("--dt", type=positive("--dt"), default=1e-3,
                        help="RK4 step in s (default 0.001)")
    parser.add_argument("--rate", type=positive("--rate"), default=None,
                        help="run the controllers as digital controllers at this rate in Hz "
                             "(zero-order hold, plant sub-stepped); default: continuous")
    parser.add_argument("--log-stride", type=integer_at_least("--log-stride", 1), default=None,
                        help="log every N-th controller step (default: every 10 ms); a log "
                             "that would not fit in memory is refused before the run")
    parser.add_argument("--out", type=Path, default=Path("paper_runs"),
                        help="output directory (default ./paper_runs); written whole or not at "
                             "all: an interrupted or failed run leaves DIR unchanged and keeps "
                             "what it computed in DIR.incomplete")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing, non-empty --out whole")
    parser.add_argument("--view", action="store_true",
                        help="stream the simulation to a meshcat viewer on 127.0.0.1")
    parser.add_argument("--no-replay", action="store_true", help="skip replay.html")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress line on stderr (drawn only on a terminal anyway)")
    add_backend_argument(parser)
    parser.add_argument("--abttc-gains", type=gain_overrides("--abttc-gains"), default=None,
                        metavar="NAME=VALUE,...",
                        help="override Table 2 gains, e.g. eta=400 (alpha beta eta gamma_k "
                             "gamma_d mu0 nu0; ':' separates the entries of a diagonal gain)")
    parser.add_argument("--ajac-gains", type=gain_overrides("--ajac-gains"), default=None,
                        metavar="NAME=VALUE,...",
                        help="override AJAC's published gains, e.g. k=100 or k_p=100,k_v=20 "
                             "(alpha k_v k_p k l_k l_d)")


def run(args: argparse.Namespace) -> int:
    import contextlib

    from adaptive_tracking.viz.figure_process import FigureProcess

    controllers = ("abttc", "ajac") if args.controller == "both" else (args.controller,)
    # started first: its matplotlib set-up overlaps the compile and the first simulations, and
    # it draws each case's figures while this process simulates the next case and writes the
    # replays
    figure_process = FigureProcess(panels=len(controllers))
    with contextlib.ExitStack() as stack:
        stack.callback(figure_process.stop)  # a refusal or an error ends it at once
        return run_cases(args, controllers, figure_process)


def run_cases(args: argparse.Namespace, controllers: tuple, figure_process) -> int:
    """The cases of `paper` into one output directory, their figures drawn by `figure_process`."""
    from adaptive_tracking.experiments.paper import run_case
    from adaptive_tracking.io.outputs import OutputDirectory, sigterm_as_interrupt

    if args.dt > 0.05:
        raise ParameterError(f"--dt {args.dt} s is too coarse for the paper's dynamics (use <= 0.05)")
    if args.duration < args.dt:
        raise ParameterError(f"--duration {args.duration} s is shorter than one step --dt {args.dt}")
    cases = (args.case,) if args.case is not None else (1, 2)
    # One transaction over DIR (both cases): refused before any work, renamed into place whole.
    directory = OutputDirectory(args.out, args.overwrite)
    step = args.dt if args.rate is None else 1.0 / args.rate
    log_every = 0.01 if args.log_stride is None else args.log_stride * step
    exit_code = 0
    with sigterm_as_interrupt(), directory, figure_process:
        writers = []
        for case in cases:
            case_dir = directory.path if args.case is not None else directory.path / f"case{case}"
            writer = run_case(case, case_dir, controllers=controllers, model_path=args.model,
                              duration=args.duration, dt=args.dt, view=args.view,
                              log_every=log_every,
                              replay=not args.no_replay, rate=args.rate,
                              abttc_gains=args.abttc_gains, ajac_gains=args.ajac_gains,
                              shown_directory=(args.out if args.case is not None
                                               else args.out / f"case{case}"),
                              backend=args.backend, progress=not args.no_progress,
                              figure_process=figure_process)
            writers.append(writer)
            exit_code = max(exit_code, writer.exit_code())
            print()
        for writer in writers:  # every figure written before DIR is put in place
            writer.finish()
    print(f"outputs in {directory.final.resolve()}")
    return exit_code
