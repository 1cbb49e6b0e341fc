"""The `adaptive-tracking` command: a thin dispatcher over `adaptive_tracking.commands.*`.

Each subcommand module defines `add_arguments(parser)` and `run(args) -> int` and imports its
heavy dependencies (pinocchio, meshcat, matplotlib) inside `run`, so `--help` is fast.
User errors (`AdaptiveTrackingError`) print as one line on stderr with exit code 2.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys

from adaptive_tracking.exceptions import AdaptiveTrackingError

# subcommand -> (module under adaptive_tracking.commands, one-line help)
SUBCOMMANDS = {
    "paper": ("paper", "reproduce the paper's section 4 (space robot, ABTTC vs AJAC)"),
    "run": ("run", "run ABTTC or AJAC on any registered robot or URDF"),
    "bench": ("bench", "robot x controller x scenario comparison table"),
    "study": ("study", "Monte-Carlo study from a TOML spec, serial or on Dask, to results.parquet"),
    "study-report": ("study_report", "rewrite a study's report (study.md, analysis.json, plots) from its results"),
    "identify": ("identify", "identify a robot's dynamic parameters from a torque log (CSV, NPZ)"),
    "export-c": ("export_c", "write one controller step as dependency-free C99 with a C example harness"),
    "check-model": ("check_model", "verify regressors and Jacobians of a robot against Pinocchio"),
    "serve": ("serve", "browse runs (index, replays, figures) over HTTP on loopback"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="adaptive-tracking",
        description="Adaptive task-space trajectory tracking (ABTTC, AJAC) for robot arms.",
    )
    from adaptive_tracking import __version__

    # the package's own string: no numpy, no Pinocchio, no distribution metadata look-up
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        module = importlib.import_module(f"adaptive_tracking.commands.{module_name}")
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(sub_parser)
        sub_parser.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    command = "?"
    # Progress lines ("simulating 40 s ...") reach a log file or a pipe as they are printed.
    with contextlib.suppress(AttributeError, ValueError):
        sys.stdout.reconfigure(line_buffering=True)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        command = args.command
        return int(args._run(args) or 0)
    except AdaptiveTrackingError as error:
        print(f"adaptive-tracking {command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as interrupt:  # Ctrl-C, or SIGTERM where a command turned it into one
        from adaptive_tracking.io.outputs import (
            forget_caught_interrupt,
            interrupt_exit_code,
            interrupt_name,
        )

        forget_caught_interrupt()
        print(f"adaptive-tracking {command}: interrupted ({interrupt_name(interrupt)})",
              file=sys.stderr)
        return interrupt_exit_code(interrupt)
    except BrokenPipeError:
        # The reader went away (`... | head`): not an error of ours. Point stdout at /dev/null
        # so the interpreter's final flush does not raise again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


# exit codes of an interrupt (Ctrl-C, SIGTERM): 128 + the signal number
INTERRUPT_EXIT_CODES = (130, 143)


def entry() -> None:
    """The program (`adaptive-tracking`, `python -m adaptive_tracking`): main(), then exit.

    After an interrupt the process ends at once (os._exit, once stdout and stderr are flushed)
    instead of through the interpreter's finalization: tearing down numpy, Pinocchio, matplotlib
    and the run's objects takes 0.5-3 s on a loaded machine, which made a SIGTERM take seconds
    although every command had already cleaned up (outputs kept, locks released, workers
    stopped) in its own `finally` blocks. Other exits finalize normally."""
    code = main()
    if code in INTERRUPT_EXIT_CODES:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    entry()
