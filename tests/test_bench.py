"""`adaptive-tracking bench`: the table, its store (a file per finished case, --resume,
--overwrite), refusals of a bad --out before any case runs (creating nothing), a second
bench into the same --out refused, and the worker pool's failures.

Issue 11's rows for bench: today `--out file/sub` and a read-only --out run every case and then
crash with a traceback, an existing folder is silently written into, and an interrupted bench
keeps nothing (tests/test_interrupts.py)."""

from __future__ import annotations

import csv
import json
import multiprocessing
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from process_helpers import cli_env, read_only_prefix, start_cli, wait_exit

from adaptive_tracking.commands import bench_grid as bench
from adaptive_tracking.cli import main
from adaptive_tracking.io.outputs import OutputLock

FAST = ["bench", "--robots", "space_robot_2link", "--controllers", "abttc",
        "--duration", "0.2", "--jobs", "1"]


def _run(argv, capsys):
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def tree(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_bench_table_csv_json_and_progress(tmp_path, capsys):
    out = tmp_path / "bench"
    code, stdout, stderr = _run(["bench", "--robots", "space_robot_2link", "--controllers",
                                 "abttc", "ajac", "--scenarios", "nominal", "payload_tool",
                                 "--duration", "1", "--jobs", "2", "--out", str(out)], capsys)
    assert code == 0
    table = (out / "bench.md").read_text()
    assert table.startswith("| robot | controller | scenario | ISE")
    assert table.count("| space_robot_2link |") == 4
    assert "[##############################] 4/4" in stderr
    with (out / "bench.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4 and {r["controller"] for r in rows} == {"abttc", "ajac"}
    assert all(r["diverged"] == "False" and r["error"] == "" for r in rows)
    data = json.loads((out / "bench.json").read_text())
    assert len(data["summary"]) == 4 and data["settings"]["jobs"] == 2
    assert data["complete"] is True and data["finished"] == 4 and data["missing"] == 0
    assert all(float(r["wall_time_s"]) > 0 for r in rows)
    assert "space_robot_2link" in stdout
    # One whole file per case, named by its key, holding the same row.
    files = sorted((out / "cases").glob("*.json"))
    assert len(files) == 4 and "Incomplete" not in table
    assert {json.loads(f.read_text())["row"]["scenario"] for f in files} == {"nominal",
                                                                              "payload_tool"}
    assert {json.loads(f.read_text())["case"]["physics"].get("backend") for f in files} == {None}
    assert tree(tmp_path) == sorted(["bench", "bench/bench.md", "bench/bench.csv",
                                     "bench/bench.json", "bench/cases"]
                                    + [f"bench/cases/{f.name}" for f in files])


def test_an_explicit_backend_reaches_every_case(tmp_path, capsys):
    """--backend python is not the default (auto): each case's configuration holds it."""
    out = tmp_path / "bench"
    code, _, _ = _run(["bench", "--robots", "space_robot_2link", "--controllers", "abttc",
                       "--scenarios", "nominal", "--duration", "0.05", "--jobs", "1",
                       "--backend", "python", "--out", str(out)], capsys)
    assert code == 0
    (case,) = (json.loads(f.read_text())["case"] for f in (out / "cases").glob("*.json"))
    assert case["physics"]["backend"] == "python"


def test_bench_refuses_unknown_names(tmp_path, capsys):
    code, _, stderr = _run(["bench", "--scenarios", "moonwalk", "--out", str(tmp_path)], capsys)
    assert code == 2 and "unknown scenario 'moonwalk'" in stderr
    code, _, stderr = _run(["bench", "--robots", "robbie", "--out", str(tmp_path)], capsys)
    assert code == 2 and "registered robots are" in stderr


# --------------------------------------------------------------------------- refusals


@pytest.mark.parametrize("case", ["under_file", "file", "run_folder", "store_without_resume",
                                  "resume_of_a_run_folder", "unknown_robot"])
def test_a_bad_out_is_refused_before_any_case_runs_and_creates_nothing(tmp_path, capsys,
                                                                       case):
    notes = tmp_path / "notes.txt"
    notes.write_text("a file")
    run_folder = tmp_path / "run"
    run_folder.mkdir()
    (run_folder / "metrics.json").write_text('{"abttc": {}}')
    store = tmp_path / "old_bench"
    (store / "cases").mkdir(parents=True)
    (store / "bench.md").write_text("old table")
    argv, message = {
        "under_file": (["--out", str(notes / "sub")], "is a file, so no directory"),
        "file": (["--out", str(notes)], "is a file, not a directory"),
        "run_folder": (["--out", str(run_folder)], "use --overwrite to replace it"),
        "store_without_resume": (["--out", str(store)], "use --resume to run only the missing"),
        "resume_of_a_run_folder": (["--out", str(run_folder), "--resume"], "no bench"),
        "unknown_robot": (["--out", str(tmp_path / "new" / "bench"), "--robots", "robbie"],
                          "registered robots are"),
    }[case]
    before = tree(tmp_path)
    code, stdout, stderr = _run(FAST + argv, capsys)
    assert code == 2 and message in stderr, stderr
    assert len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr
    assert "[" not in stderr and "bench:" not in stdout  # no progress bar: no case ran
    assert tree(tmp_path) == before


def test_read_only_out_is_refused_before_any_case_runs(tmp_path):
    read_only = tmp_path / "ro"
    read_only.mkdir()
    prefix = read_only_prefix(read_only)
    if prefix is None:
        pytest.skip("no way to make a read-only directory here (root without unshare)")
    completed = subprocess.run(
        prefix + [sys.executable, "-m", "adaptive_tracking", *FAST,
                  "--out", str(read_only / "bench")],
        check=False, capture_output=True, text=True, timeout=120, env=cli_env())
    assert completed.returncode == 2, completed.stderr
    assert completed.stderr.startswith("adaptive-tracking bench: error: --out ")
    assert "not writable (read-only?)" in completed.stderr
    assert len(completed.stderr.strip().splitlines()) == 1 and "bench:" not in completed.stdout
    read_only.chmod(0o755)
    assert tree(tmp_path) == ["ro"]


def test_resume_and_overwrite_together_are_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(FAST + ["--out", str(tmp_path / "b"), "--resume", "--overwrite"])
    assert exit_info.value.code == 2 and "not allowed with argument" in capsys.readouterr().err
    assert tree(tmp_path) == []


# --------------------------------------------------------------------------- the store


def test_resume_runs_only_the_missing_cases(tmp_path, capsys):
    out = tmp_path / "bench"
    code, _, _ = _run(FAST + ["--scenarios", "nominal", "--out", str(out)], capsys)
    assert code == 0
    (first,) = (out / "cases").glob("*.json")
    first_record = first.read_text()
    first_mtime = first.stat().st_mtime_ns
    code, stdout, stderr = _run(FAST + ["--scenarios", "nominal", "payload_tool",
                                        "param_error", "--resume", "--out", str(out)], capsys)
    assert code == 0
    assert "1 already in" in stdout and "2 to run" in stdout
    assert "2/2" in stderr and "3/3" not in stderr  # only the two missing cases ran
    assert first.read_text() == first_record and first.stat().st_mtime_ns == first_mtime
    data = json.loads((out / "bench.json").read_text())
    assert data["complete"] and {r["scenario"] for r in data["rows"]} == {
        "nominal", "payload_tool", "param_error"}
    # A resume of a complete bench runs nothing and rewrites the same reports.
    code, stdout, stderr = _run(FAST + ["--scenarios", "nominal", "payload_tool",
                                        "param_error", "--resume", "--out", str(out)], capsys)
    assert code == 0 and "3 already in" in stdout and "[" not in stderr


def test_resume_reruns_a_damaged_case_file_and_ignores_other_grids(tmp_path, capsys):
    out = tmp_path / "bench"
    assert _run(FAST + ["--scenarios", "nominal", "payload_tool", "--out", str(out)],
                capsys)[0] == 0
    damaged = min((out / "cases").glob("*payload_tool*.json"))
    damaged.write_text('{"key": "')  # e.g. edited by hand
    # Another duration is another case: the 0.2 s files are left alone and left out.
    code, stdout, stderr = _run(FAST + ["--scenarios", "nominal", "payload_tool",
                                        "--resume", "--out", str(out)], capsys)
    assert code == 0 and "1 already in" in stdout and "1/1" in stderr
    assert f"warning: {damaged} is not a whole case file; its case runs again" in stderr
    assert json.loads(damaged.read_text())["row"]["scenario"] == "payload_tool"
    code, stdout, _ = _run([*FAST[:-4], "--duration", "0.3", "--jobs", "1", "--scenarios",
                            "nominal", "--resume", "--out", str(out)], capsys)
    assert code == 0 and "(2 stored case(s) of other settings left out" in stdout
    data = json.loads((out / "bench.json").read_text())
    assert len(data["rows"]) == 1 and data["settings"]["duration"] == 0.3
    assert len(list((out / "cases").glob("*.json"))) == 3


def test_overwrite_replaces_the_folder_whole(tmp_path, capsys):
    out = tmp_path / "bench"
    out.mkdir()
    (out / "metrics.json").write_text('{"abttc": {}}')
    (out / "log_abttc.npz").write_bytes(b"old")
    code, _, _ = _run(FAST + ["--scenarios", "nominal", "--overwrite", "--out", str(out)],
                      capsys)
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == ["bench.csv", "bench.json", "bench.md",
                                                      "cases"]
    assert [p.name for p in tmp_path.iterdir()] == ["bench"]  # nothing aside, no lock left


def test_case_keys_name_everything_that_defines_a_case(monkeypatch):
    case = bench.BenchCase("panda", "abttc", "payload_tool", 0, 10.0)
    key = bench.case_key(case)
    assert key.startswith("panda-abttc-payload_tool-seed0-")
    assert bench.case_key(bench.BenchCase("panda", "abttc", "payload_tool", 0, 10)) == key
    others = [bench.BenchCase("panda", "ajac", "payload_tool", 0, 10.0),
              bench.BenchCase("panda", "abttc", "payload_tool", 1, 10.0),
              bench.BenchCase("panda", "abttc", "payload_tool", 0, 5.0),
              bench.BenchCase("ur5", "abttc", "payload_tool", 0, 10.0)]
    assert len({bench.case_key(c) for c in others} | {key}) == 5
    monkeypatch.setitem(bench.SCENARIOS, "payload_tool", {"payload": 2.0, "tool_length": 0.1})
    assert bench.case_key(case) != key  # the scenario's definition is part of the key


# --------------------------------------------------------------------------- concurrency


def test_a_second_bench_into_the_same_out_is_refused(tmp_path, capsys):
    out = tmp_path / "bench"
    first = start_cli(["bench", "--robots", "space_robot_2link", "--scenarios", "nominal",
                       "payload_tool", "param_error", "--duration", "0.3", "--jobs", "1",
                       "--out", str(out)], tmp_path, name="first")
    try:
        assert first.wait_for_line("bench:", timeout=90), first.stderr()
        for again in ([], ["--resume"], ["--overwrite"]):
            code, stdout, stderr = _run(FAST + ["--scenarios", "nominal", "--out", str(out),
                                                *again], capsys)
            assert code == 2, stderr
            assert (f"is being written by another adaptive-tracking process (pid {first.pid})"
                    in stderr)
            assert "bench:" not in stdout
        assert wait_exit(first, 120) is not None
    finally:
        if first.process.poll() is None:
            first.process.kill()
            first.process.wait()
    assert first.process.returncode == 0, first.stderr()
    data = json.loads((out / "bench.json").read_text())
    assert data["complete"] and len(data["rows"]) == 6  # the first bench, alone and whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bench", "first.stderr",
                                                           "first.stdout"]


def test_a_held_lock_refuses_and_creates_nothing(tmp_path, capsys):
    out = tmp_path / "deeper" / "bench"
    out.parent.mkdir()
    with OutputLock(out):
        code, _, stderr = _run(FAST + ["--out", str(out)], capsys)
    assert code == 2 and "being written by another" in stderr and not out.exists()
    assert tree(tmp_path) == ["deeper"]


# --------------------------------------------------------------------------- worker pool


def _square_or_fail(item):
    if item == "crash":
        raise ValueError("a bug in a case")
    if item == "die":
        os._exit(3)
    if item == "slow":
        time.sleep(60)
    return item * item


def test_worker_pool_results_and_a_crash_in_a_worker():
    with bench.WorkerPool(2, _square_or_fail) as pool:
        assert sorted(pool.map_unordered([1, 2, 3, 4, 5])) == [(0, 1), (1, 4), (2, 9),
                                                                 (3, 16), (4, 25)]
    assert multiprocessing.active_children() == []
    for item, message in (("crash", "raised an unexpected error running crash"),
                          ("die", "died (exit code 3) running die")):
        with pytest.raises(bench.BenchWorkerError, match=re.escape(message)), \
                bench.WorkerPool(2, _square_or_fail) as pool:
            list(pool.map_unordered([1, item, 2]))
        assert multiprocessing.active_children() == []


def test_worker_pool_stops_busy_workers_at_once():
    """Ctrl-C (here a timer raising SIGINT, delivered to the main thread as a terminal's
    would be) while both workers are deep in a case: the pool kills them and is gone fast."""
    import signal
    import threading

    timer = threading.Timer(1.0, signal.raise_signal, args=(signal.SIGINT,))
    start = time.monotonic()
    # Under a non-interactive shell (CI) SIGINT may be inherited ignored: make it Ctrl-C.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt), bench.WorkerPool(2, _square_or_fail) as pool:
            timer.start()
            list(pool.map_unordered(["slow", "slow", 3]))
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    assert time.monotonic() - start < 5  # not the 60 s the cases would take
    assert multiprocessing.active_children() == []


# --------------------------------------------------------------------------- URDF arms


URDF = str(Path(__file__).parent / "fixtures" / "arm5_continuous_prismatic.urdf")


def test_bench_runs_a_urdf_path_with_its_frame(tmp_path, capsys):
    out = tmp_path / "bench"
    code, _, stderr = _run(["bench", "--robots", "space_robot_2link", "--robot", URDF,
                            "--frame", "tool", "--controllers", "abttc", "--scenarios",
                            "nominal", "--duration", "0.2", "--jobs", "1",
                            "--out", str(out)], capsys)
    assert code == 0, stderr
    label = f"{URDF}:tool"
    table = (out / "bench.md").read_text()
    assert f"| {label} | ABTTC | nominal |" in table and "| space_robot_2link | ABTTC |" in table
    data = json.loads((out / "bench.json").read_text())
    assert data["settings"]["robots"] == ["space_robot_2link", label]
    row = next(r for r in data["rows"] if r["robot"] == label)
    assert row["error"] is None and row["diverged"] is False and row["max_error_tail"] > 0
    names = sorted(p.name for p in (out / "cases").glob("*.json"))
    assert any(n.startswith("arm5_continuous_prismatic-tool-abttc-nominal-seed0-") for n in names)


def test_a_urdf_case_key_follows_the_frame_and_the_file(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_bytes(Path(URDF).read_bytes())
    case = bench.BenchCase(str(urdf), "abttc", "nominal", 0, 1.0, frame="tool")
    key = bench.case_key(case)
    assert bench.case_key(bench.BenchCase(str(urdf), "abttc", "nominal", 0, 1.0,
                                          frame="wrist")) != key
    urdf.write_text(urdf.read_text() + "\n<!-- edited -->\n")
    assert bench.case_key(case) != key  # an edited URDF is another robot


@pytest.mark.parametrize("argv, message", [
    (["--robot", URDF], "needs --frame"),
    (["--robot", URDF, "--frame", "tool,tool"], "2 --frame value(s) for 1 URDF path(s)"),
    (["--robot", URDF, "--frame", "nope"], "nope"),
    (["--robots", "space_robot_2link", "--frame", "tool"], "--frame is for URDF paths"),
    (["--robot", "/no/such/arm.urdf", "--frame", "tool"], "URDF file not found"),
])
def test_bad_urdf_robots_are_refused_before_any_case_runs(tmp_path, capsys, argv, message):
    out = tmp_path / "bench"
    code, stdout, stderr = _run(["bench", *argv, "--scenarios", "nominal", "--duration", "0.2",
                                 "--out", str(out)], capsys)
    assert code == 2 and message in stderr and "bench:" not in stdout
    assert not out.exists()


# --------------------------------------------------------------------------- as a study


def test_bench_cases_are_study_cases_and_study_report_writes_a_study(tmp_path, capsys):
    pa = pytest.importorskip("pyarrow")  # noqa: F841 - results.parquet needs it
    from adaptive_tracking.study import read_results
    from adaptive_tracking.study.cases import case_id

    case = bench.grid(["space_robot_2link"], ["abttc"], ["payload_tool"], 1, 0.3)[0]
    study_case = bench.study_case(case)
    assert study_case.case_id == case_id(study_case.config) and study_case.draw == 0
    assert study_case.factor_columns() == {"factor.scenario": "payload_tool"}
    assert study_case.config.payload == 1.0 and study_case.config.param_error == 0.0
    assert sum(v * v for v in study_case.config.tool_offset) == pytest.approx(0.1 ** 2)

    out = tmp_path / "bench"
    code, stdout, stderr = _run(["bench", "--robots", "space_robot_2link", "--controllers",
                                 "abttc", "ajac", "--scenarios", "nominal", "payload_tool",
                                 "--duration", "0.3", "--jobs", "2", "--study-report",
                                 "--out", str(out)], capsys)
    assert code == 0, stderr
    assert f"as a study: {out / 'results.parquet'}, {out / 'study.json'}, " \
           f"{out / 'study.md'}" in stdout
    table = read_results(out).to_pylist()
    data = json.loads((out / "bench.json").read_text())
    assert len(table) == 4 and {r["factor.scenario"] for r in table} == {"nominal",
                                                                          "payload_tool"}
    # the table's rows are the study rows' metrics
    for row in data["rows"]:
        (twin,) = [r for r in table if (r["controller"], r["factor.scenario"]) ==
                   (row["controller"], row["scenario"])]
        assert twin["status"] == "ok" and twin["draw"] == row["seed"] == 0
        for key in ("ise", "max_error_tail", "rms_error_tail", "max_torque_ratio"):
            assert twin[key] == row[key]
    text = (out / "study.md").read_text()
    assert text.startswith("# Study: bench\n")
    assert "| space_robot_2link | ABTTC | payload_tool | 1 |" in text
    assert "| space_robot_2link | payload_tool | tail error | median | 1 |" in text
    # bench.md is the bench's table, as without --study-report
    assert (out / "bench.md").read_text().startswith("| robot | controller | scenario | ISE")


def test_robots_and_frames_pair_in_order_and_accept_comma_lists(tmp_path):
    from adaptive_tracking.commands.bench import robots_and_frames

    other = tmp_path / "copy.urdf"
    other.write_bytes(Path(URDF).read_bytes())
    assert robots_and_frames(["panda,ur5", URDF, str(other)], ["tool,wrist"]) == [
        "panda", "ur5", (URDF, "tool"), (str(other), "wrist")]
    assert robots_and_frames([URDF, str(other)], ["tool"]) == [(URDF, "tool"),
                                                               (str(other), "tool")]
