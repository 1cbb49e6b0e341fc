"""`adaptive-tracking study-report DIR [--tolerance MM] [--no-plots]`: (re)write a study's
report from its results: DIR/study.md, DIR/analysis.json and the tail-error plots.

The study engine writes the report itself when a study ends; this command rewrites it alone,
e.g. for an interrupted study (it covers the cases finished so far) or another success
tolerance. Definitions: `adaptive_tracking.study.analysis`; files: `adaptive_tracking.study.report`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from adaptive_tracking.commands.arguments import positive


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", type=Path, metavar="DIR",
                        help="a study's output folder (holding results.parquet)")
    parser.add_argument("--tolerance", type=positive("--tolerance"), default=1.0,
                        metavar="MM", help="success: tail error within this many mm (default 1)")
    parser.add_argument("--no-plots", action="store_true",
                        help="write study.md and analysis.json only")


def run(args: argparse.Namespace) -> int:
    from adaptive_tracking.study.report import report

    path = report(args.directory, tolerance=args.tolerance * 1e-3, plots=not args.no_plots)
    print(path.read_text())
    print(f"report: {path}", flush=True)
    return 0
