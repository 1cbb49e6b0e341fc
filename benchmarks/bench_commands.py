"""Whole-process time of the commands users run (issue 18, "one fast path"): medians of fresh
`python -m adaptive_tracking ...` processes, wall time and CPU time (user + system of the
process and every process it waited for: the figure worker, the C compiler), with and without
their outputs (figures and replay), compiled against Python.

  run     `run panda --duration 10` with the default backend (auto: compiled) and with
          `--backend python`, each with its default outputs and with --no-figures --no-replay;
          warm caches (a first run fills a private cache directory)
  paper   `paper` (both cases, 40 s each, default outputs): cold (a fresh, empty cache
          directory per run: the compile, the structure, placement, mesh and visual caches
          all built, as after a fresh install) and warm; and warm with --no-replay

    python benchmarks/bench_commands.py [--only run,paper] [--repeats 3] [--source DIR]
                                        [--before DIR] [--no-python]

`--source DIR` measures another checkout (default: this one); `--before DIR` measures a second
checkout in the same passes, alternating with the first, and prints both with their ratio (e.g.
`git archive COMMIT | tar -x -C DIR` of the commit before a change): on a shared machine the
load moves between passes, and alternating exposes both checkouts to the same load. Caches
and outputs live in a temporary directory removed at the end. The load (`os.getloadavg`) is
printed before and after each part; run it with `nice` on a shared machine.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parent.parent
RUN = ["run", "panda", "--duration", "10"]
NO_OUTPUTS = ["--no-figures", "--no-replay"]


def _environment(source: Path, cache: Path) -> dict:
    environment = dict(os.environ)
    environment["PYTHONPATH"] = os.pathsep.join(
        [str(source)] + [p for p in environment.get("PYTHONPATH", "").split(os.pathsep) if p])
    environment["ADAPTIVE_TRACKING_CACHE_DIR"] = str(cache)
    environment.pop("ADAPTIVE_TRACKING_BACKEND", None)
    return environment


def timed_process(source: Path, arguments: list[str], cache: Path, out: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one `python -m adaptive_tracking ARGUMENTS --out OUT` process."""
    shutil.rmtree(out, ignore_errors=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    completed = subprocess.run(
        [sys.executable, "-m", "adaptive_tracking", *arguments, "--out", str(out)],
        cwd=source, env=_environment(source, cache), capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if completed.returncode != 0:
        raise SystemExit(f"{' '.join(arguments)} failed ({completed.returncode}):\n"
                         f"{completed.stderr[-2000:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _load() -> str:
    return "load " + " ".join(f"{value:.2f}" for value in os.getloadavg())


def measure(sources: dict[str, Path], cases: list[tuple[str, list[str], bool]], repeats: int,
            scratch: Path) -> dict[tuple[str, str], tuple[float, float]]:
    """{(case label, source label): (median wall, median CPU)}. Cases are (label, arguments,
    cold); a cold case gets a fresh cache directory per run, a warm one a cache filled by one
    unmeasured run first."""
    samples: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for label, arguments, cold in cases:
        for name, source in sources.items():
            if not cold:
                timed_process(source, arguments, scratch / f"cache-{name}", scratch / "out")
        for repeat in range(repeats):
            for name, source in sources.items():  # alternated: the same load for each
                cache = (scratch / f"cold-{name}-{label}-{repeat}" if cold
                         else scratch / f"cache-{name}")
                samples.setdefault((label, name), []).append(
                    timed_process(source, arguments, cache, scratch / "out"))
                if cold:
                    shutil.rmtree(cache, ignore_errors=True)
    return {key: (statistics.median(w for w, _ in values), statistics.median(c for _, c in values))
            for key, values in samples.items()}


def report(title: str, cases, results, sources: dict[str, Path]) -> None:
    names = list(sources)
    print(title)
    header = f"  {'':44s}" + "".join(f"{name + ' wall':>12s}{'CPU':>8s}" for name in names)
    if len(names) == 2:
        header += f"{'wall ratio':>12s}"
    print(header)
    for label, _, _ in cases:
        row = f"  {label:44s}"
        for name in names:
            wall, cpu = results[(label, name)]
            row += f"{wall:11.2f}s{cpu:7.2f}s"
        if len(names) == 2:
            row += f"{results[(label, names[0])][0] / results[(label, names[1])][0]:12.2f}"
        print(row)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="run,paper", help="comma-separated parts: run, paper")
    parser.add_argument("--repeats", type=int, default=3, help="processes per case (median)")
    parser.add_argument("--source", type=Path, default=REPOSITORY,
                        help="the checkout measured (default: this one)")
    parser.add_argument("--before", type=Path, default=None,
                        help="a second checkout measured in the same passes (before/after)")
    parser.add_argument("--no-python", action="store_true",
                        help="skip the --backend python runs (about 10 s each)")
    args = parser.parse_args()
    sources = {"now": args.source.resolve()}
    if args.before is not None:
        sources["before"] = args.before.resolve()
    parts = set(args.only.split(","))
    with tempfile.TemporaryDirectory(prefix="bench_commands_") as scratch_name:
        scratch = Path(scratch_name)
        if "run" in parts:
            cases = [
                ("run panda 10 s, compiled, default outputs", RUN, False),
                ("run panda 10 s, compiled, no outputs", RUN + NO_OUTPUTS, False),
                ("run panda 10 s, python, default outputs", RUN + ["--backend", "python"], False),
                ("run panda 10 s, python, no outputs",
                 RUN + ["--backend", "python"] + NO_OUTPUTS, False),
            ]
            if args.no_python:
                cases = cases[:2]
            print(_load())
            results = measure(sources, cases, args.repeats, scratch)
            report(f"whole process, median of {args.repeats} (warm caches):", cases, results,
                   sources)
            for name in sources if not args.no_python else ():
                compiled = results[(cases[0][0], name)][0]
                python = results[(cases[2][0], name)][0]
                print(f"  {name}: compiled is {python / compiled:.1f}x faster than python with "
                      f"the default outputs (target >= 15x, and <= 1.5 s)")
            print(_load())
        if "paper" in parts:
            cases = [
                ("paper, cold (fresh caches: compile included)", ["paper"], True),
                ("paper, warm", ["paper"], False),
                ("paper, warm, --no-replay", ["paper", "--no-replay"], False),
            ]
            print(_load())
            results = measure(sources, cases, args.repeats, scratch)
            report(f"whole process, median of {args.repeats} (target: cold <= 6 s):", cases,
                   results, sources)
            print(_load())


if __name__ == "__main__":
    main()
