"""`adaptive-tracking identify`: a robot's dynamic parameters from a torque log.

    adaptive-tracking identify ROBOT LOG --out DIR [--frame F] [--keep-joints NAMES|all]
        [--validation F] [--feasible] [--regularization R] [--coulomb-width W]
        [--window S|auto] [--rate HZ] [--overwrite]

ROBOT as for `run` (a registered name, or a URDF path with --frame); LOG a CSV or NPZ log
(`adaptive_tracking.identification.logs`). Fits the project's base regressor with its joint
terms by least squares on the first 1 - F of the log, scores it on the last F, and with
--feasible fits physically consistent links (cvxpy: pip install 'adaptive_tracking[identify]').
Writes DIR/identification.json, DIR/torques.png and, with --feasible, DIR/identified.urdf,
whole or not at all (`outputs.OutputDirectory`). `run --initial-estimates
DIR/identification.json` starts a controller from the result.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from adaptive_tracking.commands.arguments import fraction, non_negative, positive


def window_argument(text: str):
    """argparse type of --window: "auto" or a positive number of seconds."""
    return "auto" if text.strip().lower() == "auto" else positive("--window")(text)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("robot", metavar="ROBOT", help="registered robot name or URDF path")
    parser.add_argument("log", metavar="LOG", type=Path,
                        help="torque log: CSV (t, q:<joint>, dq:<joint> optional, tau:<joint>) "
                             "or NPZ (t, q, dq optional, tau, joint_names)")
    parser.add_argument("--out", type=Path, required=True,
                        help="output directory (identification.json, torques.png, "
                             "identified.urdf with --feasible)")
    parser.add_argument("--frame", default=None,
                        help="task frame (required for a URDF path, as for run; it decides "
                             "which joints are locked off the task chain)")
    parser.add_argument("--keep-joints", default=None, metavar="NAMES|all",
                        help="joints off the task chain to identify too (as for run)")
    parser.add_argument("--validation", type=fraction("--validation"), default=0.3,
                        help="fraction of the log, at its end, held out for validation "
                             "(default 0.3)")
    parser.add_argument("--feasible", action="store_true",
                        help="also fit physically consistent link parameters (LMI/SDP, needs "
                             "cvxpy: pip install 'adaptive_tracking[identify]')")
    parser.add_argument("--regularization", type=non_negative("--regularization"), default=None,
                        help="--feasible: weight of the pull toward the URDF's links, relative "
                             "to the least-squares mean squared residual (default 1e-3)")
    parser.add_argument("--coulomb-width", type=positive("--coulomb-width"), default=0.05,
                        help="rad/s: width of the Coulomb columns' tanh(q'/width) (default 0.05, "
                             "the control model's)")
    parser.add_argument("--window", type=window_argument, default="auto", metavar="S|auto",
                        help="Savitzky-Golay window, s, or auto (default): chosen among "
                             "21-161 ms by cross-validation on the training part "
                             "(identification.window_choice)")
    parser.add_argument("--rate", type=positive("--rate"), default=None,
                        help="resampling rate, Hz (default: the log's median rate)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing, non-empty --out whole")


def run(args: argparse.Namespace) -> int:
    from adaptive_tracking.io.outputs import OutputDirectory, sigterm_as_interrupt

    if args.feasible:  # refused before the output directory is touched
        from adaptive_tracking.identification.feasible import import_cvxpy

        import_cvxpy()
    directory = OutputDirectory(args.out, args.overwrite)
    with sigterm_as_interrupt(), directory:
        execute(args, directory.path, shown=directory.final)
    return 0


def execute(args: argparse.Namespace, out: Path, shown: Path | None = None, echo=print) -> dict:
    """Identify and write into `out`; returns the identification.json record."""
    from adaptive_tracking.model import robots
    from adaptive_tracking.model.dynamics import JointTerms
    from adaptive_tracking.identification import feasible, logs, report
    from adaptive_tracking.identification.least_squares import identify_base_parameters

    shown = out if shown is None else shown
    if args.feasible:  # refused before any work when cvxpy is missing
        feasible.import_cvxpy()
    keep = None
    if args.keep_joints is not None:
        keep = robots.parse_keep_joints(args.keep_joints)
    loaded = robots.load(args.robot, frame=args.frame, keep_joints=keep)
    if loaded.notice:
        echo(loaded.notice)
    names = loaded.coordinates.joint_names
    raw = logs.read_log(args.log, names)
    terms = JointTerms(coulomb_width=args.coulomb_width)
    continuous = loaded.coordinates.continuous
    choice = None
    if args.window == "auto":
        from adaptive_tracking.identification.window_choice import choose_window

        choice = choose_window(loaded, raw, args.validation, terms,
                               logs.Preprocessing(rate=args.rate), continuous)
        echo(f"filter window {choice.window * 1e3:.0f} ms, chosen by cross-validation on the "
             "training part (mean RMS, N m: " + ", ".join(
                 f"{w * 1e3:.0f} ms {v:.4f}" for w, v in sorted(choice.scores.items())) + ")")
    settings = logs.Preprocessing(rate=args.rate,
                                  window=choice.window if choice is not None else args.window)
    filtered = logs.preprocess(raw, settings, continuous=continuous)
    logs.check_excitation(filtered)
    echo(f"{loaded.spec.name}: identifying {len(names)} joints from {args.log} "
         f"({filtered.t[-1] - filtered.t[0]:.1f} s at {filtered.facts['rate_hz']:.0f} Hz, "
         f"{filtered.facts['repeated_time_stamps_dropped']} repeated stamps dropped, largest "
         f"gap {filtered.facts['largest_gap_ms']:.1f} ms)")
    result = identify_base_parameters(loaded, filtered, args.validation, terms)
    consistency = fit = None
    if feasible.cvxpy_available():  # the consistency check of the LS solution needs it too
        consistency = feasible.check_consistency(result)
        if args.feasible:
            fit = feasible.feasible_fit(result, regularization=args.regularization)
    run_settings = {"validation_fraction": args.validation, "preprocessing": settings.describe(),
                    "joint_terms": terms.describe(), "feasible": bool(args.feasible)}
    if choice is not None:
        run_settings["preprocessing"]["window_choice"] = choice.describe()
    record = report.identification_record(loaded, result, run_settings, consistency, fit)
    report.write_identification_json(out, record)
    report.write_torque_plot(result, out / report.PLOT_NAME,
                             None if fit is None else fit.predicted)
    if fit is not None:
        report.write_identified_urdf(loaded, fit.links, fit.joint_terms, out / report.URDF_NAME)
    for line in summary_lines(record):
        echo(line)
    echo(f"outputs in {Path(shown).resolve()}")
    return record


def summary_lines(record: dict) -> list[str]:
    """A few lines for people; identification.json keeps full precision."""
    def joined(values):
        return "n/a" if values is None else " ".join(f"{v:.3f}" for v in values)

    nominal = record["nominal_validation_rms"] or [float("nan")]
    lines = [
        f"training RMS per joint (N m): {joined(record['training_rms'])}",
        f"validation RMS per joint (N m): {joined(record['validation_rms'])}"
        + ("" if record["mean_validation_rms"] is None
           else f" (mean {record['mean_validation_rms']:.3f}; URDF's parameters "
                f"{sum(nominal) / len(nominal):.3f})"),
        f"torque noise estimate (N m): {joined(record['torque_noise_estimate'])}",
    ]
    consistent = record["physically_consistent"]
    if "links" in record:
        lines.append(f"feasible fit: physically consistent links: {'yes' if consistent else 'no'}; "
                     f"validation RMS {joined(record['feasible'].get('validation_rms'))}")
    elif consistent is None:
        lines.append("physical consistency of the least-squares solution not checked (needs "
                     "cvxpy: pip install 'adaptive_tracking[identify]')")
    else:
        lines.append("least-squares solution physically consistent (some physical link set "
                     f"reproduces it): {'yes' if consistent else 'no'}")
    return lines
