"""Interrupting `bench`: SIGINT (Ctrl-C to the process group) and SIGTERM at random moments.

Each time the bench must exit 130 / 143 within a few seconds (no hang), leave no process of
its session behind (no orphan worker), and keep exactly the finished cases it reports, each
case file whole (it loads), with reports that cover them. Today's main hung or needed seconds
after a Ctrl-C, and SIGTERM left both workers running."""

from __future__ import annotations

import json
import os
import random
import re
import signal
import time
from pathlib import Path

import pytest
from process_helpers import (
    kill_session,
    start_cli,
    wait_exit,
    wait_session_empty,
)

# Ten short cases of the fast robot over two workers: about 3 s on this machine, so the random
# moments fall on start-up of the pool, running cases, case files being written and the end.
BENCH = ["bench", "--robots", "space_robot_2link", "--duration", "0.3", "--jobs", "2",
         "--scenarios", "nominal", "payload_tool", "param_error", "disturbance", "sampled_1khz"]
HANG = 10.0  # s: a bench still running this long after the signal hangs


def _interrupt_once(workdir: Path, signum: int, delay: float, to_group: bool,
                    extra: list[str] | None = None, after_first_case: bool = False) -> dict:
    """Start the bench, wait for its first line (and, with `after_first_case`, for its first
    case file, so that the moment falls among finishing cases however loaded the machine
    is), wait `delay` more, signal, and check that it stops and leaves no process."""
    out = workdir / "out"
    child = start_cli(BENCH + (extra or []) + ["--out", str(out)], workdir, name="bench")
    try:
        assert child.wait_for_line("bench:", timeout=90), child.stderr()
        deadline = time.monotonic() + 90
        while (after_first_case and not _case_files(out)
               and child.process.poll() is None and time.monotonic() < deadline):
            time.sleep(0.01)
        time.sleep(delay)
        sent = time.monotonic()
        if child.process.poll() is None:
            if to_group:
                os.killpg(child.pid, signum)  # the workers get it too, as from a terminal
            else:
                child.process.send_signal(signum)  # `kill PID`: the parent alone
        assert wait_exit(child, HANG) is not None, f"bench still running {HANG} s after {signum!r}"
        took = time.monotonic() - sent
        left = wait_session_empty(child.pid, timeout=2.0)
        assert not left, f"processes left after the bench exited: {left}"
    finally:
        kill_session(child.pid)
        if child.process.poll() is None:
            child.process.kill()
            child.process.wait()
    return {"code": child.process.returncode, "took": took, "stderr": child.stderr(),
            "stdout": child.stdout(), "out": out}


def _case_files(out: Path) -> list[Path]:
    """The case files of a store (pathlib's glob also matches the hidden temporary names)."""
    if not (out / "cases").is_dir():
        return []
    return sorted(p for p in (out / "cases").glob("*.json") if not p.name.startswith("."))


def _check_kept(result: dict, expected_code: int, total: int = 10) -> int:
    """The exit code, the one line, and the kept case files; returns the number kept."""
    stderr, out = result["stderr"], result["out"]
    assert "Traceback" not in stderr, stderr
    kept_files = _case_files(out)
    if out.exists():
        assert not list(out.rglob(".*.tmp-*")), "a temporary file is left"
    for path in kept_files:
        record = json.loads(path.read_text())  # whole: it loads
        assert record["key"] == path.stem and record["row"]["robot"] == "space_robot_2link"
    finished = "outputs:" in result["stdout"]  # the command had printed its last line
    if result["code"] in (0, -expected_code + 128) and finished:
        # The signal came after `bench` had returned (exit 0), or while the interpreter was
        # exiting, where Python dies of it (-N) with every output already written.
        assert len(kept_files) == total
        return total
    assert result["code"] == expected_code, (result["code"], stderr)
    lines = [line for line in stderr.splitlines() if "interrupted" in line]
    assert len(lines) == 1, stderr
    if "the bench had finished" in lines[0]:
        assert len(kept_files) == total
        return total
    match = re.search(r"kept (\d+) of (\d+) finished case", lines[0])
    if match is None:
        assert "nothing was kept" in lines[0] or "nothing was written" in lines[0], lines[0]
        assert not out.exists(), "a bench that kept nothing left its folder"
        return 0
    assert int(match.group(2)) == total
    assert len(kept_files) == int(match.group(1)), (lines[0], kept_files)
    report = json.loads((out / "bench.json").read_text())
    assert report["finished"] == len(kept_files) and len(report["rows"]) == len(kept_files)
    assert report["complete"] == (len(kept_files) == total)
    if len(kept_files) < total:
        assert "Incomplete:" in (out / "bench.md").read_text()
    return len(kept_files)


@pytest.mark.slow
def test_twenty_sigints_at_random_moments(tmp_path):
    rng = random.Random(11)
    took, kept = [], []
    for trial in range(20):
        workdir = tmp_path / f"trial{trial}"
        workdir.mkdir()
        # Even trials: any moment of the run; odd ones: among the first finished cases.
        late = trial % 2 == 1
        delay = rng.uniform(0.0, 0.6) if late else rng.uniform(0.0, 2.0)
        result = _interrupt_once(workdir, signal.SIGINT, delay, to_group=True,
                                 after_first_case=late)
        kept.append(_check_kept(result, 130))
        took.append(result["took"])
    # A stop within a second on an idle machine; allow for two loaded shared cores.
    assert max(took) < 5.0, took
    assert sorted(took)[len(took) // 2] < 1.0, took
    # The moments were spread: some trials kept part of the grid.
    assert any(0 < k < 10 for k in kept), kept
    print(f"\nSIGINT x20: stop times max {max(took):.2f} s, median "
          f"{sorted(took)[10]:.2f} s; kept {kept}")


@pytest.mark.slow
@pytest.mark.parametrize("to_group", [False, True], ids=["parent", "group"])
def test_sigterm_stops_the_workers_too(tmp_path, to_group):
    rng = random.Random(3 if to_group else 4)
    for trial in range(2):
        workdir = tmp_path / f"trial{trial}"
        workdir.mkdir()
        result = _interrupt_once(workdir, signal.SIGTERM, rng.uniform(0.3, 2.0), to_group)
        _check_kept(result, 143)
        assert result["took"] < 5.0


@pytest.mark.slow
def test_sigint_with_one_job_runs_in_process_and_keeps_its_cases(tmp_path):
    rng = random.Random(5)
    for trial in range(2):
        workdir = tmp_path / f"trial{trial}"
        workdir.mkdir()
        result = _interrupt_once(workdir, signal.SIGINT, rng.uniform(0.5, 2.0), to_group=True,
                                 extra=["--jobs", "1"])
        _check_kept(result, 130)


@pytest.mark.slow
def test_killed_parent_takes_its_workers_along_and_resume_finishes(tmp_path):
    """SIGKILL can't be handled: the workers must still go (the kernel's parent-death signal),
    every case file written is whole, the stale lock does not block, and --resume completes."""
    out = tmp_path / "out"
    child = start_cli(BENCH + ["--out", str(out)], tmp_path, name="killed")
    try:
        assert child.wait_for_line("bench:", timeout=90), child.stderr()
        deadline = time.monotonic() + 60
        while not _case_files(out) and time.monotonic() < deadline:
            time.sleep(0.05)  # let at least one case finish first
        child.process.kill()  # the parent alone, as the OOM killer would
        assert wait_exit(child, HANG) is not None
        left = wait_session_empty(child.pid, timeout=5.0)
        assert not left, f"workers outlived their killed parent: {left}"
    finally:
        kill_session(child.pid)
    kept = _case_files(out)  # (a temporary file cut short by the kill may be beside them)
    assert kept and all(json.loads(p.read_text())["row"] for p in kept)
    resumed = start_cli(BENCH + ["--out", str(out), "--resume"], tmp_path, name="resumed")
    assert wait_exit(resumed, 120) is not None
    assert resumed.process.returncode == 0, resumed.stderr()
    assert f"{len(kept)} already in" in resumed.stdout()
    report = json.loads((out / "bench.json").read_text())
    assert report["complete"] and len(report["rows"]) == 10
    assert not list(tmp_path.glob(".out.*")), "a stale lock or staging file is left"
    assert not list(out.rglob(".*.tmp-*")), "a temporary file of the killed bench is left"
