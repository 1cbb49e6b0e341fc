"""`adaptive-tracking export-c`: one controller step as dependency-free C99 for the user's own
C/C++ loop (ros2_control, libfranka, a microcontroller).

    adaptive-tracking export-c ROBOT [--controller abttc|ajac] [--name PREFIX] [--rate HZ]
        [the scenario flags of `run`: --frame, --task, --payload, --param-error, --gains, ...]
        --out DIR [--overwrite]

ROBOT and the scenario flags as for `run`: the exported controller is the one `run` would
simulate (its structure, default gains and initial estimates). Writes into DIR, whole or not
at all (`io.outputs.OutputDirectory`): PREFIX.c and PREFIX.h (the step and the initial state,
CasADi's generated code of the controller's own laws, needing only libm), PREFIX_data.h (gains,
initial estimates, period, work sizes, an example measurement), example.c (a harness),
layout.json (inputs and outputs: order, sizes, names, units) and README.md (compile lines);
`adaptive_tracking.compiled.export` says more. Refused with one line what the export does not
cover (pose tasks, continuous joints: its layout holds N joint coordinates and no rotation).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from adaptive_tracking.commands.run import add_scenario_arguments

    parser.add_argument("robot", metavar="ROBOT", help="registered robot name or URDF path")
    add_scenario_arguments(parser)
    parser.add_argument("--name", default=None, metavar="PREFIX",
                        help="prefix of the C names and files (default: the controller's name, "
                             "e.g. abttc_step in abttc.c)")
    parser.add_argument("--out", type=Path, required=True,
                        help="output directory (C source, headers, example.c, layout.json, "
                             "README.md), written whole or not at all")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing, non-empty --out whole")
    parser.set_defaults(log_stride=None, backend="python")  # run's flags config_from_args reads


def run(args: argparse.Namespace) -> int:
    from adaptive_tracking.io.outputs import OutputDirectory, sigterm_as_interrupt

    directory = OutputDirectory(args.out, args.overwrite)
    with sigterm_as_interrupt(), directory:
        execute(args, directory.path, shown=directory.final)
    return 0


def execute(args: argparse.Namespace, out: Path, shown: Path | None = None, echo=print) -> dict:
    """Build the scenario's controller and export its step into `out`; returns {kind: path}."""
    import numpy as np

    from adaptive_tracking.commands.run import announce_model, config_from_args
    from adaptive_tracking.compiled import available
    from adaptive_tracking.exceptions import CompiledBackendUnsupported
    from adaptive_tracking.scenario import build_scenario

    if not available():
        raise CompiledBackendUnsupported(
            "this installation: CasADi is missing (pip install 'adaptive_tracking[compiled]')")
    from adaptive_tracking.compiled.export import check_prefix, export_c
    from adaptive_tracking.compiled.step import check_step_supported

    shown = out if shown is None else shown
    if args.name is not None:
        check_prefix(args.name)
    if args.task is not None:  # refused before the scenario is built (placements take seconds)
        from adaptive_tracking.model.robots import parse_task

        if parse_task(args.task)[1]:
            raise CompiledBackendUnsupported("pose tasks")
    config = config_from_args(args)
    scenario = build_scenario(config)
    controller = scenario.controller
    check_step_supported(controller)
    announce_model(scenario, echo)
    placement = scenario.placement
    q0, dq0 = placement.q0, placement.dq0
    x0, dx0 = scenario.plant.measure(q0, dq0)
    reference = placement.reference.sample(0.0)
    example = (q0, dq0, x0, dx0, np.concatenate((reference.x, reference.dx, reference.ddx)))
    period = 1.0 / config.rate if config.rate else config.dt
    paths = export_c(controller, out, prefix=args.name, period=period,
                     joint_names=scenario.meta["joint_names"], example=example)
    sizes = (f"{controller.n} joints, {controller.m} task axes, "
             f"{controller.initial_state().size} state entries")
    echo(f"{scenario.loaded.spec.name}: {controller.name.upper()} step exported as C99 ({sizes}; "
         f"period {period:g} s in the example)")
    prefix = paths["source"].stem
    echo(f"build the example: cd {Path(shown).resolve()} && cc -std=c99 -O2 -o example example.c "
         f"{prefix}.c -lm && ./example --time 5000")
    return paths
