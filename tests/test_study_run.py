"""Serial studies end to end: results.parquet holds one row per case with the documented schema
and every metric of the case as `run`'s machinery computes it; a refused case is a row; DIR
refusals, --resume after an interrupt, and a changed spec rerunning only the changed cases."""

from __future__ import annotations

import json
import math

import pytest

pa = pytest.importorskip("pyarrow")

from adaptive_tracking.exceptions import OutputError, StudyError
from adaptive_tracking.study import (
    execution,
    expand,
    parse_spec,
    read_results,
    run_study,
)

SPEC = """
[study]
name = "serial"
seed = 3
duration = 0.4
samples = 2
[[study.robots]]
robot = "space_robot_2link"
[study.controllers]
names = ["abttc", "ajac"]
[study.factors]
payload = { uniform = [0.0, 1.0] }
tool_offset = { uniform = [[0, 0, 0], [0.05, 0.05, 0]] }
size = { choice = [0.1, 5.0] }    # 5 m: out of reach, refused before simulating
"""


def run_quiet(spec, out, **kwargs):
    return run_study(spec, out, workers=0, progress=False, **kwargs)


def meta(out):
    return json.loads((out / "study.json").read_text())


def test_serial_study_writes_the_results_table(tmp_path):
    spec = parse_spec(SPEC)
    cases = expand(spec)
    out = run_quiet(spec, tmp_path / "study")
    table = read_results(out)
    assert table.num_rows == len(cases) == 4
    schema = table.schema
    for name, kind in (("case_id", pa.string()), ("study", pa.string()), ("robot", pa.string()),
                       ("controller", pa.string()), ("draw", pa.int64()), ("seed", pa.int64()),
                       ("status", pa.string()), ("wall_time_s", pa.float64()),
                       ("factor.payload", pa.float64()), ("factor.tool_offset.x", pa.float64()),
                       ("factor.tool_offset.z", pa.float64()), ("factor.size", pa.float64())):
        assert schema.field(name).type == kind, name
    for name in ("frame", "error", "worker"):
        assert name in schema.names
    rows = {row["case_id"]: row for row in table.to_pylist()}
    assert set(rows) == {c.case_id for c in cases}
    for case in cases:
        row = rows[case.case_id]
        assert (row["robot"], row["controller"], row["draw"], row["seed"]) == (
            case.robot, case.controller, case.draw, case.seed)
        assert row["factor.payload"] == dict(case.factors)["payload"]
        assert row["factor.tool_offset.y"] == dict(case.factors)["tool_offset"][1]
        if case.config.size == 5.0:
            assert row["status"] == "error" and row["error"].startswith("TrajectoryError")
            assert row["rms_error_tail"] is None
        else:
            assert row["status"] == "ok" and row["error"] is None
    # every metric key of a case, as build_scenario + simulate + metrics give it (nested
    # blocks such as "learning" as the table stores them: flattened with ".")
    from adaptive_tracking.scenario import build_scenario
    from adaptive_tracking.study.execution import flatten

    reachable = next(c for c in cases if c.config.size == 0.1)
    scenario = build_scenario(reachable.config)
    metrics = flatten(scenario.metrics(scenario.simulate()))
    assert any(key.startswith("learning.") for key in metrics)
    row = rows[reachable.case_id]
    for key, value in metrics.items():
        if key == "wall_time_s":
            continue
        if isinstance(value, list):
            assert json.loads(row[key]) == value, key
        elif isinstance(value, float) and not math.isfinite(value):
            assert row[key] is None
        else:
            assert row[key] == value, key
    assert (out / "spec.toml").read_text() == SPEC
    info = meta(out)
    assert info["spec_sha256"] == spec.digest and info["complete"] is True
    assert info["counts"] == {"ok": 2, "diverged": 0, "error": 2}
    assert len(list((out / "cases").glob("*.json"))) == 4


def test_flatten_nests_with_dots_and_lists_as_json():
    flat = execution.flatten({"a": {"b": 1.0, "c": {"d": [1, 2]}}, "e": float("nan"), "f": "x"})
    assert flat == {"a.b": 1.0, "a.c.d": "[1, 2]", "e": None, "f": "x"}


def test_an_existing_study_needs_resume_or_overwrite(tmp_path):
    spec = parse_spec(SPEC.replace("samples = 2", "samples = 1"))
    out = run_quiet(spec, tmp_path / "study")
    with pytest.raises(OutputError, match=r"already holds a study \(2 finished case\(s\)\): use "
                                          r"--resume"):
        run_quiet(spec, out)
    run_quiet(spec, out, resume=True)
    assert meta(out)["ran_now"] == 0
    run_quiet(spec, out, overwrite=True)
    assert meta(out)["ran_now"] == 2
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="holds files but no study"):
        run_quiet(spec, tmp_path / "other", resume=True)


def test_resume_after_an_interrupt_runs_only_the_missing_cases(tmp_path, monkeypatch):
    spec = parse_spec(SPEC)
    real = execution.run_case
    calls = []

    def interrupted_after_two(case):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(case.case_id)
        return real(case)

    monkeypatch.setattr(execution, "run_case", interrupted_after_two)
    out = tmp_path / "study"
    with pytest.raises(KeyboardInterrupt):
        run_quiet(spec, out)
    assert read_results(out).num_rows == 2 and meta(out)["complete"] is False
    monkeypatch.setattr(execution, "run_case", real)
    ran = []
    monkeypatch.setattr(execution, "run_case", lambda case: ran.append(case.case_id) or real(case))
    run_quiet(spec, out, resume=True)
    all_ids = [c.case_id for c in expand(spec)]
    assert sorted(ran) == sorted(set(all_ids) - set(calls))
    assert read_results(out).column("case_id").to_pylist() == all_ids
    assert meta(out)["complete"] is True


def test_a_changed_spec_reruns_only_the_changed_cases(tmp_path, monkeypatch):
    out = run_quiet(parse_spec(SPEC), tmp_path / "study")
    ran = []
    real = execution.run_case
    monkeypatch.setattr(execution, "run_case", lambda case: ran.append(case) or real(case))
    more = parse_spec(SPEC.replace("samples = 2", "samples = 3"))  # one more draw
    run_quiet(more, out, resume=True)
    assert sorted((c.draw, c.controller) for c in ran) == [(2, "abttc"), (2, "ajac")]
    assert read_results(out).num_rows == 6
    ran.clear()
    fewer = parse_spec(SPEC.replace('names = ["abttc", "ajac"]', 'names = ["ajac"]'))
    run_quiet(fewer, out, resume=True)
    assert ran == []  # every ajac case is stored already; results hold only this spec's
    assert read_results(out).column("controller").to_pylist() == ["ajac"] * 2
    ran.clear()
    longer = parse_spec(SPEC.replace("duration = 0.4", "duration = 0.5"))
    run_quiet(longer, out, resume=True)
    assert len(ran) == 4  # every run changed


def test_the_command_runs_refuses_and_dry_runs(tmp_path, capsys):
    from adaptive_tracking.cli import main

    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(SPEC.replace("samples = 2", "samples = 1"))
    out = tmp_path / "study"
    assert main(["study", str(spec_path), "--out", str(out), "--dry-run"]) == 0
    printed = capsys.readouterr().out
    assert printed.count("todo ") == 2 and "2 cases, 0 already" in printed and not out.exists()
    assert main(["study", str(spec_path), "--out", str(out), "--workers", "0",
                 "--no-progress"]) == 0
    assert read_results(out).num_rows == 2
    assert main(["study", str(spec_path), "--out", str(out), "--dry-run"]) == 0
    assert capsys.readouterr().out.count("done ") == 2
    assert main(["study", str(spec_path), "--out", str(out), "--workers", "0"]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("adaptive-tracking study: error: --out") and "--resume" in error
    spec_path.write_text(SPEC.replace("payload = { uniform = [0.0, 1.0] }",
                                      "payload = { uniform = [1.0, 0.0] }"))
    assert main(["study", str(spec_path), "--out", str(tmp_path / "x"), "--workers", "0"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert error == [(f"adaptive-tracking study: error: {spec_path}: study.factors.payload.uniform:"
                     f" low must be <= high, got [1.0, 0.0]")]


def test_a_case_that_crashes_is_reported_not_stored(tmp_path, monkeypatch):
    spec = parse_spec(SPEC.replace("samples = 2", "samples = 1"))
    real = execution.run_case
    first = expand(spec)[0].case_id

    def crash_first(case):
        if case.case_id == first:
            raise ZeroDivisionError("a bug")
        return real(case)

    monkeypatch.setattr(execution, "run_case", crash_first)
    out = tmp_path / "study"
    with pytest.raises(StudyError, match=r"1 case\(s\) failed .*ZeroDivisionError: a bug.*"
                                         r"the 1 finished are kept"):
        run_quiet(spec, out)
    info = meta(out)
    assert info["failed"] == 1 and info["complete"] is False
    assert "ZeroDivisionError" in info["failures"][0]["traceback"]
    assert read_results(out).column("case_id").to_pylist() == [expand(spec)[1].case_id]
    monkeypatch.setattr(execution, "run_case", real)
    run_quiet(spec, out, resume=True)
    assert meta(out)["ran_now"] == 1 and meta(out)["complete"] is True
