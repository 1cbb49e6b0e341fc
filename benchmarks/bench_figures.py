"""Time of the paper's PNG figures (adaptive_tracking.viz.figures.write_figures) on case-1 runs: the
first call in a fresh process (what `paper` pays: matplotlib's import, font and mathtext caches)
and the median of later calls, beside the way they were drawn before (tight_layout, then
savefig, which lays the text out a second time, titles auto-placed, zlib level 6), timed in
the same processes, in CPU seconds (on a shared machine wall time measures the load). "Before" is rebuilt here from today's code (a new figure per PNG,
tight_layout, savefig, auto-placed titles, pyplot imported), so both use the same plotting
calls.

    python benchmarks/bench_figures.py [--logs DIR] [--repeats 5] [--cold-repeats 3]

DIR holds log_abttc.npz and log_ajac.npz of `python -m adaptive_tracking paper --case 1 --out
DIR`; without --logs both controllers are simulated here first (40 s each, ~15 s).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHILD = r"""
import json, sys, tempfile, time
start = time.process_time()
from adaptive_tracking.simulation.log import load_npz
import adaptive_tracking.viz.figures as figures
sys.path.insert(0, sys.argv[3])
from bench_figures import figure_inputs, use_reference_drawing
runs, kwargs = figure_inputs(sys.argv[1])
if sys.argv[2] == "reference":
    use_reference_drawing()
import_start = time.process_time()
import matplotlib.backends.backend_agg, matplotlib.figure  # what the first figure imports
if sys.argv[2] == "reference":
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot
import_s = time.process_time() - import_start
with tempfile.TemporaryDirectory() as out:
    start = time.process_time()
    figures.write_figures(out, runs, **kwargs)
    first_s = time.process_time() - start
print(json.dumps({"import_s": import_s, "first_s": first_s}))
"""


def figure_inputs(logs: str):
    """(runs, write_figures keywords) of the case-1 logs in `logs`."""
    from adaptive_tracking.experiments.paper import paper_setup
    from adaptive_tracking.simulation.log import load_npz

    runs = {name: load_npz(Path(logs) / f"log_{name}.npz") for name in ("abttc", "ajac")}
    setup = paper_setup(1, "urdf")
    return runs, {"truth": setup.truth, "case": 1,
                  "parameter_names": setup.meta.get("parameter_names"),
                  "task_axes": setup.loaded.spec.task_axes}


def use_reference_drawing() -> None:
    """Draw as before: a new figure per PNG, titles auto-placed, tight_layout, then savefig (a
    second layout) at the default PNG compression. (Before, pyplot made the figures: the fresh
    process's import row imports it too.)"""
    from adaptive_tracking.viz import figures

    class Reference(figures._Figure):
        def start(self, title, height=3.6):
            self.__init__(len(self.axes))
            return super().start(title, height)

        def save(self, path):
            self.figure.tight_layout()
            self.figure.savefig(path, dpi=figures.DPI)

    figures._Figure = Reference
    figures._set_title = lambda ax, text: ax.set_title(text)


def simulate_logs(directory: Path) -> None:
    from adaptive_tracking.experiments.paper import paper_setup, run_controller

    setup = paper_setup(1, "urdf")
    for name in ("abttc", "ajac"):
        _, result = run_controller(setup, name, 40.0)
        result.save_npz(directory / f"log_{name}.npz")


def cold(logs: str, mode: str) -> dict:
    """Import and first-call CPU seconds of write_figures in a fresh interpreter."""
    output = subprocess.run(
        [sys.executable, "-c", CHILD, logs, mode, str(Path(__file__).parent)],
        check=True, capture_output=True, text=True).stdout
    return json.loads(output.strip().splitlines()[-1])


def warm(logs: str, repeats: int) -> dict[str, float]:
    """Median CPU seconds of later write_figures calls, current and reference drawing
    alternated."""
    from adaptive_tracking.viz import figures

    runs, kwargs = figure_inputs(logs)
    current_figure, current_title = figures._Figure, figures._set_title
    times: dict[str, list[float]] = {"current": [], "reference": []}
    with tempfile.TemporaryDirectory() as out:
        figures.write_figures(out, runs, **kwargs)  # warm-up: imports, fonts, mathtext
        for _ in range(repeats):
            for mode in ("current", "reference"):
                if mode == "reference":
                    use_reference_drawing()
                start = time.process_time()
                figures.write_figures(out, runs, **kwargs)
                times[mode].append(time.process_time() - start)
                figures._Figure, figures._set_title = current_figure, current_title
    return {mode: statistics.median(values) for mode, values in times.items()}


def figure_seconds(logs: str | None = None, repeats: int = 5, cold_repeats: int = 3) -> dict:
    """{'current'|'reference': {'import_s', 'first_s', 'warm_s'}} (module docstring): a fresh
    process's matplotlib import and first write_figures after it (medians of `cold_repeats`
    processes), and the median of `repeats` later calls."""
    with tempfile.TemporaryDirectory() as scratch:
        if logs is None:
            simulate_logs(Path(scratch))
            logs = scratch
        colds: dict[str, list[dict]] = {"current": [], "reference": []}
        for _ in range(cold_repeats):
            for mode, calls in colds.items():
                calls.append(cold(logs, mode))
        result = {mode: {key: statistics.median(c[key] for c in calls) for key in calls[0]}
                  for mode, calls in colds.items()}
        for mode, seconds in warm(logs, repeats).items():
            result[mode]["warm_s"] = seconds
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", help="directory with log_abttc.npz and log_ajac.npz (case 1)")
    parser.add_argument("--repeats", type=int, default=5, help="warm calls per drawing (median)")
    parser.add_argument("--cold-repeats", type=int, default=3,
                        help="fresh processes per drawing (median)")
    args = parser.parse_args()
    result = figure_seconds(args.logs, args.repeats, args.cold_repeats)
    print("case-1 figures (7 PNGs, 2 panels each), CPU seconds of the drawing process (the machine"
          " is shared: its wall time follows the load):")
    print(f"  {'':28s} {'current':>9s} {'before':>9s} {'ratio':>7s}")
    for mode in result.values():
        mode["cold_s"] = mode["import_s"] + mode["first_s"]
    for key, label in (("cold_s", "first call (fresh process)"),
                       ("import_s", "  of which matplotlib import"),
                       ("warm_s", "later calls (median)")):
        now, before = result["current"][key], result["reference"][key]
        ratio = f"{now / before:7.2f}" if key != "import_s" else ""
        print(f"  {label:28s} {now:9.3f} {before:9.3f} {ratio}")


if __name__ == "__main__":
    main()
