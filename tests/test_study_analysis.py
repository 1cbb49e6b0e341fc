"""The study's statistics (adaptive_tracking.study.analysis) on a tiny synthetic results table
whose every number is worked out by hand in the comments, plus the bootstrap against what it
must give: exact bounds where the resampling distribution is known, the normal
approximation on a large sample."""

from __future__ import annotations

import json

import numpy as np
import pytest

from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.study import analysis

MM = 1e-3


def synthetic_table() -> dict[str, list]:
    """Robot r1, draws 0-3 under both controllers, plus one r2 draw that only ABTTC ran.

        ABTTC  draw 0  ok        tail 0.2 mm  ratio 0.5
               draw 1  ok        tail 0.8 mm  ratio 0.9
               draw 2  ok        tail 3.0 mm  ratio 1.0  (clipped)
               draw 3  diverged
        AJAC   draw 0  ok        tail 0.5 mm  ratio 0.4
               draw 1  ok        tail 2.0 mm  ratio 0.6
               draw 2  ok        tail 1.0 mm  ratio 0.7  (exactly the tolerance: a success)
               draw 3  error
    """
    rows = [
        ("r1", "abttc", 0, "ok", 0.2 * MM, 0.5), ("r1", "abttc", 1, "ok", 0.8 * MM, 0.9),
        ("r1", "abttc", 2, "ok", 3.0 * MM, 1.0), ("r1", "abttc", 3, "diverged", None, None),
        ("r1", "ajac", 0, "ok", 0.5 * MM, 0.4), ("r1", "ajac", 1, "ok", 2.0 * MM, 0.6),
        ("r1", "ajac", 2, "ok", 1.0 * MM, 0.7), ("r1", "ajac", 3, "error", None, None),
        ("r2", "abttc", 0, "ok", 0.1 * MM, 0.2),
    ]
    table = {name: [] for name in ("robot", "controller", "draw", "status", "max_error_tail",
                                   "max_torque_ratio", "rms_error_tail", "wall_time_s")}
    for robot, controller, draw, status, error, ratio in rows:
        for name, value in zip(("robot", "controller", "draw", "status", "max_error_tail",
                                "max_torque_ratio"),
                               (robot, controller, draw, status, error, ratio)):
            table[name].append(value)
        table["rms_error_tail"].append(None if error is None else error / 2)
        table["wall_time_s"].append(1.0 + draw)
    return table


def test_cells_by_hand():
    cells = {(c["robot"], c["controller"]): c for c in analysis.summarize_cells(synthetic_table())}
    assert list(cells) == [("r1", "abttc"), ("r1", "ajac"), ("r2", "abttc")]
    abttc = cells[("r1", "abttc")]
    assert (abttc["cases"], abttc["ran"], abttc["ok"], abttc["diverged"], abttc["errors"]) == \
        (4, 4, 3, 1, 0)
    # successes: 0.2 and 0.8 mm of the 4 that ran (the diverged one counts as a failure)
    assert abttc["successes"] == 2 and abttc["success_rate"] == pytest.approx(0.5)
    # ok tails 0.2, 0.8, 3.0 mm: median 0.8; p95 at rank 0.95 * 2 = 1.9 -> 0.8 + 0.9 * 2.2
    assert abttc["error_median"] == pytest.approx(0.8 * MM, rel=1e-12)
    assert abttc["error_p95"] == pytest.approx(2.78 * MM, rel=1e-12)
    assert abttc["rms_median"] == pytest.approx(0.4 * MM, rel=1e-12)
    # margins 0.5, 0.1, 0.0: median 0.1, worst 0, one clipped
    assert abttc["torque_margin_median"] == pytest.approx(0.1)
    assert abttc["torque_margin_worst"] == pytest.approx(0.0)
    assert abttc["saturated"] == 1
    assert abttc["wall_time_median"] == pytest.approx(2.5)  # walls 1, 2, 3, 4

    ajac = cells[("r1", "ajac")]
    assert (ajac["cases"], ajac["ran"], ajac["ok"], ajac["diverged"], ajac["errors"]) == \
        (4, 3, 3, 0, 1)
    # 0.5 mm and exactly 1.0 mm succeed, of the 3 that ran (the error is not in the rate)
    assert ajac["successes"] == 2 and ajac["success_rate"] == pytest.approx(2 / 3)
    assert ajac["error_median"] == pytest.approx(1.0 * MM, rel=1e-12)
    assert ajac["error_p95"] == pytest.approx(1.9 * MM, rel=1e-12)  # 1.0 + 0.9 * 1.0
    assert ajac["torque_margin_median"] == pytest.approx(0.4)
    assert ajac["torque_margin_worst"] == pytest.approx(0.3)
    assert ajac["saturated"] == 0


def test_the_tolerance_is_a_parameter():
    cells = analysis.summarize_cells(synthetic_table(), tolerance=0.6 * MM)
    rates = {(c["robot"], c["controller"]): c["successes"] for c in cells}
    assert rates == {("r1", "abttc"): 1, ("r1", "ajac"): 1, ("r2", "abttc"): 1}


def test_paired_differences_by_hand():
    rows = analysis.paired_differences(synthetic_table(), resamples=500, min_pairs=3)
    # r2 has no AJAC row: no pairs, no entry
    assert {r["robot"] for r in rows} == {"r1"}
    by = {(r["quantity"], r["statistic"]): r for r in rows}
    # both ok on draws 0, 1, 2: ABTTC - AJAC = -0.3, -1.2, +2.0 mm
    median = by[("tail error", "median")]
    assert median["pairs"] == 3 and median["estimate"] == pytest.approx(-0.3 * MM, rel=1e-12)
    assert (median["first_better"], median["second_better"]) == (2, 1)
    mean = by[("tail error", "mean")]
    assert mean["estimate"] == pytest.approx(0.5 / 3 * MM, rel=1e-12)
    # a resampled mean of three values lies between the smallest and the largest
    differences = [0.2 * MM - 0.5 * MM, 0.8 * MM - 2.0 * MM, 3.0 * MM - 1.0 * MM]
    assert min(differences) <= mean["ci_low"] <= mean["estimate"] <= mean["ci_high"] \
        <= max(differences)
    assert not mean["excludes_zero"]
    assert analysis.verdict(mean) == "CI includes 0: no significant difference"
    # success on the draws both ran (0, 1, 2; draw 3 was an AJAC error): ABTTC 1, 1, 0 and
    # AJAC 1, 0, 1 -> differences 0, +1, -1
    success = by[("success", "mean")]
    assert success["pairs"] == 3 and success["estimate"] == pytest.approx(0.0)
    assert (success["first_better"], success["second_better"]) == (1, 1)


def test_a_pyarrow_table_gives_the_same_numbers():
    pa = pytest.importorskip("pyarrow")
    table = pa.table(synthetic_table())
    assert analysis.summarize_cells(table) == analysis.summarize_cells(synthetic_table())
    assert analysis.paired_differences(table) == analysis.paired_differences(synthetic_table())


def test_grid_levels_split_cells_and_pairs():
    table = synthetic_table()
    table["factor.friction"] = [0.0, 0.5, 0.0, 0.5, 0.0, 0.5, 0.0, 0.5, 0.0]
    cells = analysis.summarize_cells(table, levels=("factor.friction",))
    keys = [(c["robot"], c["controller"], c["factor.friction"]) for c in cells]
    assert keys == [("r1", "abttc", 0.0), ("r1", "abttc", 0.5), ("r1", "ajac", 0.0),
                    ("r1", "ajac", 0.5), ("r2", "abttc", 0.0)]
    # ABTTC at friction 0: draws 0 (0.2 mm) and 2 (3.0 mm)
    assert cells[0]["cases"] == 2 and cells[0]["error_median"] == pytest.approx(1.6 * MM)
    pairs = analysis.paired_differences(table, levels=("factor.friction",), min_pairs=1)
    medians = {r["factor.friction"]: r for r in pairs
               if r["quantity"] == "tail error" and r["statistic"] == "median"}
    # friction 0: draws 0 and 2 -> -0.3 and +2.0 mm; friction 0.5: draw 1 only -> -1.2 mm
    assert medians[0.0]["pairs"] == 2 and medians[0.0]["estimate"] == pytest.approx(0.85 * MM)
    assert medians[0.5]["pairs"] == 1 and medians[0.5]["estimate"] == pytest.approx(-1.2 * MM)
    # one pair: every resample is that pair
    assert medians[0.5]["ci_low"] == medians[0.5]["ci_high"] == pytest.approx(-1.2 * MM)


def test_too_few_pairs_get_an_estimate_but_no_interval():
    rows = analysis.paired_differences(synthetic_table())  # 3 pairs, MIN_PAIRS = 5
    median = next(r for r in rows if r["statistic"] == "median")
    assert median["estimate"] == pytest.approx(-0.3 * MM, rel=1e-12)
    assert median["ci_low"] is None and median["ci_high"] is None
    assert not median["excludes_zero"]
    assert analysis.verdict(median) == "3 pair(s): too few for an interval"


def test_bootstrap_of_two_values_spans_them():
    # Resampling [a, b] gives mean a with probability 1/4 and b with 1/4: the 2.5 % and 97.5 %
    # points are a and b exactly.
    for statistic in (np.mean, np.median):
        assert analysis.bootstrap_interval([1.0, 3.0], statistic) == (1.0, 3.0)


def test_bootstrap_matches_the_normal_approximation_on_a_large_sample():
    sample = np.random.default_rng(7).normal(1.0, 2.0, size=400)
    low, high = analysis.bootstrap_interval(sample, np.mean, resamples=4000, seed=3)
    half_width = 1.959964 * sample.std(ddof=1) / np.sqrt(sample.size)
    assert (high - low) / 2 == pytest.approx(half_width, rel=0.08)
    assert (high + low) / 2 == pytest.approx(sample.mean(), abs=0.1 * half_width)


def test_bootstrap_is_reproducible_and_seeded():
    values = [0.3, -1.0, 2.0, 0.5, 0.1]
    assert analysis.bootstrap_interval(values) == analysis.bootstrap_interval(values)
    assert analysis.bootstrap_interval(values, seed=1) != analysis.bootstrap_interval(values)
    assert analysis.bootstrap_interval([]) is None


def test_an_interval_that_excludes_zero_names_the_better_controller():
    table = {"robot": ["r"] * 10, "draw": [0, 1, 2, 3, 4] * 2,
             "controller": ["abttc"] * 5 + ["ajac"] * 5, "status": ["ok"] * 10,
             "max_error_tail": [0.1 * MM, 0.2 * MM, 0.3 * MM, 0.4 * MM, 0.5 * MM,
                                2 * MM, 3 * MM, 4 * MM, 5 * MM, 6 * MM]}
    rows = {(r["quantity"], r["statistic"]): r for r in analysis.paired_differences(table)}
    for key in (("tail error", "median"), ("tail error", "mean"), ("success", "mean")):
        assert rows[key]["excludes_zero"], key
        assert analysis.verdict(rows[key]) == "CI excludes 0: ABTTC better"
    assert rows[("success", "mean")]["estimate"] == 1.0  # 5/5 succeed against 0/5


def test_bad_tables_are_refused_with_the_column_named():
    table = synthetic_table()
    del table["status"]
    with pytest.raises(ParameterError, match="no column 'status'"):
        analysis.summarize_cells(table)
    table = synthetic_table()
    table["status"][2] = "fine"
    with pytest.raises(ParameterError, match="row 2 .* status 'fine'"):
        analysis.summarize_cells(table)
    table = synthetic_table()
    table["draw"][1] = 0
    with pytest.raises(ParameterError, match="two abttc rows"):
        analysis.paired_differences(table)
    with pytest.raises(ParameterError, match="grid factor column 'factor.nope'"):
        analysis.summarize_cells(synthetic_table(), levels=("factor.nope",))


# --------------------------------------------------------------------------- the report


SPEC = """\
[study]
name = "tiny"
seed = 4
duration = 2.0
samples = 4

[[study.robots]]
robot = "r1"

[study.controllers]
names = ["abttc", "ajac"]

[study.factors]
payload = { uniform = [0.0, 2.0] }
"""


def write_study(folder, table, spec=SPEC):
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    folder.mkdir(parents=True)
    pq.write_table(pa.table(table), folder / "results.parquet")
    (folder / "spec.toml").write_text(spec)
    return folder


def test_report_writes_the_tables_the_definitions_and_the_plots(tmp_path):
    from adaptive_tracking.study import report

    folder = write_study(tmp_path / "tiny", synthetic_table())
    path = report.report(folder)
    text = path.read_text()
    assert path == folder / "study.md" and text.startswith("# Study: tiny\n")
    assert "seed 4, 2 s runs, 4 draws per robot x controller" in text
    assert "Cases: 9 in results.parquet (7 ok, 1 diverged, 1 error)" in text
    assert "stayed within 1 mm" in text
    # the hand-computed cells, in mm and percent
    assert "| r1 | ABTTC | 4 | 50 % (2/4) | 0.8 | 2.78 | 0.4 | 10 % | 0 % | 1/3 | 1 | 0 |" in text
    assert "| r1 | AJAC | 4 | 66.7 % (2/3) | 1 | 1.9 | 0.5 | 40 % | 30 % | 0/3 | 0 | 1 |" in text
    assert "| r1 | tail error | median | 3 | -0.3 mm |" in text
    assert "| r1 | success | mean | 3 | +0 pts |" in text
    document = json.loads((folder / "analysis.json").read_text())
    assert document["cells"] == json.loads(json.dumps(analysis.summarize_cells(synthetic_table())))
    assert document["plots"] == ["tail_error_box.png", "tail_error_cdf.png"]
    for name in document["plots"]:
        assert (folder / name).read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
        assert f"![{name}]({name})" in text


def test_report_splits_cells_by_a_grid_factor(tmp_path):
    from adaptive_tracking.study import report

    table = synthetic_table()
    table["factor.friction"] = [0.0, 0.5, 0.0, 0.5, 0.0, 0.5, 0.0, 0.5, 0.0]
    spec = SPEC + "friction = { grid = [0.0, 0.5] }\n"
    folder = write_study(tmp_path / "grid", table, spec)
    text = report.report(folder, plots=False).read_text()
    assert "| robot | controller | friction | cases |" in text
    assert "| r1 | ABTTC | 0.5 | 2 |" in text and "| r1 | ABTTC | 0 | 2 |" in text
    assert not (folder / "tail_error_box.png").exists()


def test_report_of_a_folder_without_results_says_so(tmp_path):
    from adaptive_tracking.exceptions import OutputError
    from adaptive_tracking.study import report

    with pytest.raises(OutputError, match="holds no study results"):
        report.report(tmp_path)
    (tmp_path / "results.parquet").write_text("not parquet")
    with pytest.raises(OutputError, match="not a readable parquet file"):
        report.report(tmp_path)


def test_the_study_report_command_rewrites_the_report_with_another_tolerance(tmp_path, capsys):
    import argparse

    from adaptive_tracking.commands import study_report

    folder = write_study(tmp_path / "tiny", synthetic_table())
    parser = argparse.ArgumentParser()
    study_report.add_arguments(parser)
    assert study_report.run(parser.parse_args([str(folder), "--tolerance", "0.6",
                                               "--no-plots"])) == 0
    text = (folder / "study.md").read_text()
    assert "stayed within 0.6 mm" in text and "| r1 | ABTTC | 4 | 25 % (1/4) |" in text
    assert text in capsys.readouterr().out
    assert not (folder / "tail_error_box.png").exists()
    with pytest.raises(SystemExit):
        parser.parse_args([str(folder), "--tolerance", "-1"])


def test_a_study_whose_every_case_was_refused_has_no_metric_columns(tmp_path):
    from adaptive_tracking.study import report

    table = {"robot": ["r1", "r1"], "controller": ["abttc", "ajac"], "draw": [0, 0],
             "status": ["error", "error"], "error": ["TrajectoryError: unreachable"] * 2}
    [first, _] = analysis.summarize_cells(table)
    assert (first["cases"], first["ran"], first["errors"], first["success_rate"]) == (1, 0, 1,
                                                                                       None)
    success = [r for r in analysis.paired_differences(table) if r["quantity"] == "success"]
    assert success[0]["pairs"] == 0 and analysis.verdict(success[0]) == "no pairs"
    text = report.report(write_study(tmp_path / "refused", table)).read_text()
    assert "| r1 | ABTTC | 1 | - |" in text and "(0 ok, 0 diverged, 2 error)" in text
    table["status"][0] = "ok"  # a case ran, so a missing metric column is a wrong name
    with pytest.raises(ParameterError, match="no column 'max_error_tail'"):
        analysis.summarize_cells(table)
