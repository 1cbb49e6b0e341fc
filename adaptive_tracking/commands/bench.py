"""`adaptive-tracking bench`: robot x controller x scenario comparison table.

    adaptive-tracking bench [--robots R ...] [--controllers abttc ajac] [--scenarios S ...]
                            [--seeds N] [--duration S] [--jobs N] --out DIR

Writes DIR/bench.md (Markdown table), DIR/bench.csv and DIR/bench.json; a progress bar goes to
stderr and the table to stdout. Scenarios and metrics: `adaptive_tracking.bench`.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from adaptive_tracking.commands.arguments import integer_at_least, positive


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robots", nargs="+", default=None, metavar="ROBOT",
                        help="registered robots (default: all registered)")
    parser.add_argument("--controllers", nargs="+", default=["abttc", "ajac"],
                        metavar="CONTROLLER", help="abttc and/or ajac (default both)")
    parser.add_argument("--scenarios", nargs="+", default=None, metavar="SCENARIO",
                        help="nominal payload_tool param_error disturbance sampled_1khz "
                             "(default all)")
    parser.add_argument("--seeds", type=integer_at_least("--seeds", 1), default=1,
                        help="seeds per case (parameter errors, lengths; default 1)")
    parser.add_argument("--duration", type=positive("--duration"), default=10.0,
                        help="simulated time per run, s (default 10)")
    parser.add_argument("--jobs", type=integer_at_least("--jobs", 1), default=None,
                        help=f"parallel processes (default: the {os.cpu_count()} cores)")
    parser.add_argument("--out", type=Path, required=True, help="output directory")


def run(args: argparse.Namespace) -> int:
    from adaptive_tracking import bench
    from adaptive_tracking.exceptions import AdaptiveTrackingError
    from adaptive_tracking.robots import resolve_robot

    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise AdaptiveTrackingError(f"--out {out} exists and is not a directory")
    robots = args.robots or bench.default_robots()
    for robot in robots:
        resolve_robot(robot)  # unknown names fail here, listing the registered ones
    scenarios = args.scenarios or list(bench.SCENARIOS)
    cases = bench.grid(robots, args.controllers, scenarios, args.seeds, args.duration)
    jobs = min(args.jobs or os.cpu_count() or 1, len(cases))
    print(f"bench: {len(cases)} runs of {args.duration:g} s on {jobs} process(es) ...")
    rows = bench.run_bench(cases, jobs=jobs)
    settings = {"robots": robots, "controllers": args.controllers, "scenarios": scenarios,
                "seeds": args.seeds, "duration": args.duration, "jobs": jobs}
    paths = bench.write_outputs(out, rows, args.duration, settings)
    print(paths["md"].read_text())
    print(f"outputs: {', '.join(str(p) for p in paths.values())}")
    return 0
