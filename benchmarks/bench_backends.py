"""Python versus compiled backend, side by side in one run: wall times and ratios of the paper's
case 1 (40 s) per controller, the whole `paper --case 1 --backend compiled` command (warm
cache), panda continuous RK4 and sampled at 1 kHz as multiples of real time, the compile time
of a cold cache and the load time of a cache hit. Prints medians of `--repeats` runs.

    python benchmarks/bench_backends.py [--paper-duration 40] [--panda-duration 5]
                                        [--repeats 3] [--skip-command] [--cold]

--cold builds into an empty temporary cache (minutes on a loaded 2-core machine: the panda
loops are ~1 MB of C each) and reports each build; without it the user's cache is used and the
compile time reported is what the first run of this script measured (cache_hit shows which).
The panda runs use the library's default scenario (rigid truth, no joint terms, no projection:
the compiled backend does not cover the projection yet) with ABTTC's default gains and its
null-space posture.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def paper_rows(duration: float, repeats: int) -> list[tuple]:
    from adaptive_tracking.experiments.paper import paper_setup, run_controller

    setup = paper_setup(1)
    rows = []
    for name in ("abttc", "ajac"):
        built = run_controller(setup, name, 0.01, backend="compiled")[1].meta["backend"]
        walls = {"python": [], "compiled": []}
        for _ in range(repeats):
            for backend, times in walls.items():
                times.append(run_controller(setup, name, duration, backend=backend)[1].wall_time_s)
        rows.append((f"paper case 1, {duration:g} s, {name.upper()}",
                     statistics.median(walls["python"]), statistics.median(walls["compiled"]),
                     duration, built))
    return rows


def panda_rows(duration: float, repeats: int) -> list[tuple]:
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario
    from adaptive_tracking.simulation import simulate

    rows = []
    for rate in (None, 1000.0):
        scenario = build_scenario(ScenarioConfig(robot="panda", duration=duration, rate=rate))
        c = scenario.config

        def run(backend, seconds, scenario=scenario, c=c, rate=rate):
            return simulate(scenario.plant, scenario.controller, scenario.placement.reference,
                            seconds, dt=c.dt, mode="sampled" if rate else "continuous",
                            rate=rate, truth=scenario.truth, q0=scenario.placement.q0,
                            dq0=scenario.placement.dq0, backend=backend)

        built = run("compiled", 0.01).meta["backend"]
        walls = {"python": [], "compiled": []}
        for _ in range(repeats):
            for backend, times in walls.items():
                times.append(run(backend, duration).wall_time_s)
        label = "continuous RK4 1 ms" if rate is None else "sampled 1 kHz"
        rows.append((f"panda ABTTC {label}, {duration:g} s", statistics.median(walls["python"]),
                     statistics.median(walls["compiled"]), duration, built))
    return rows


def command_seconds(repeats: int) -> float:
    """Median wall time of the whole `paper --case 1 --backend compiled` command (warm cache:
    the runs above filled it), figures and replay included."""
    times = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as directory:
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "adaptive_tracking", "paper", "--case", "1",
                            "--backend", "compiled", "--out", str(Path(directory) / "out")],
                           check=True, capture_output=True)
            times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paper-duration", type=float, default=40.0)
    parser.add_argument("--panda-duration", type=float, default=5.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--skip-command", action="store_true")
    parser.add_argument("--cold", action="store_true", help="build into an empty cache")
    args = parser.parse_args()
    if args.cold:
        os.environ["ADAPTIVE_TRACKING_CACHE_DIR"] = tempfile.mkdtemp(prefix="at-cold-cache-")
    rows = paper_rows(args.paper_duration, args.repeats) + panda_rows(args.panda_duration,
                                                                       args.repeats)
    print(f"\nwall time, median of {args.repeats} (s); real-time factor = simulated / wall")
    print(f"  {'run':44s} {'python':>8s} {'compiled':>9s} {'ratio':>7s} {'x real time (py / comp)':>24s}")
    for label, python, compiled, simulated, _ in rows:
        print(f"  {label:44s} {python:8.3f} {compiled:9.3f} {python / compiled:7.1f} "
              f"{simulated / python:11.1f} / {simulated / compiled:8.1f}")
    print("\ncompiled loops (first use in this run): cache hit, build + compile s, load s")
    for label, *_, built in rows:
        print(f"  {label:44s} hit={built['cache_hit']!s:5s} build {built['build_s']:.2f} "
              f"compile {built['compile_s']:.1f} load {built['load_s'] * 1e3:.1f} ms "
              f"({built['mechanism']})")
    if not args.skip_command:
        print(f"\nwhole `paper --case 1 --backend compiled` (figures, replay; warm cache): "
              f"{command_seconds(args.repeats):.2f} s median")


if __name__ == "__main__":
    main()
