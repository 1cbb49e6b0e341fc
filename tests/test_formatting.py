"""Numbers printed for people (`adaptive_tracking.io.formatting`): significant figures, units,
the settle-time convention (0.0 = never exceeded, None = still exceeds at the end), metrics
lines, and that the module loads without numpy."""

from __future__ import annotations

import subprocess
import sys

import pytest

from adaptive_tracking.io import formatting as fmt


@pytest.mark.parametrize("value, text", [
    (0.9400000000000001, "0.94"),   # the printed settle time
    (12.34, "12.3"),
    (41.0, "41"),
    (2.5, "2.5"),
    (1234.5, "1230"),               # integer digits are kept, not '1.23e+03'
    (999.6, "1000"),                # rounding up adds a digit
    (0.99951, "1"),
    (123456.7, "123000"),
    (999999.6, "1e6"),              # rounds past the fixed-notation range
    (1.5e9, "1.5e9"),               # a diverged torque
    (0.001, "0.001"),
    (0.00099949, "9.99e-4"),
    (0.00012, "1.2e-4"),
    (-0.94, "-0.94"),
    (0, "0"),
    (-0.0, "0"),
    (5e-324, "4.94e-324"),          # subnormal: no division underflow
    (float("inf"), "inf"),
    (float("-inf"), "-inf"),
    (float("nan"), "nan"),
])
def test_significant_three_figures(value, text):
    assert fmt.significant(value) == text


def test_significant_digits_and_missing():
    assert fmt.significant(3.14159, 1) == "3"
    assert fmt.significant(3.14159, 5) == "3.1416"
    assert fmt.significant(None) == "n/a"
    assert fmt.significant(None, missing="-") == "-"
    with pytest.raises(ValueError):
        fmt.significant(1.0, 0)
    with pytest.raises(TypeError):
        fmt.significant(True)  # a flag is no measurement


def test_numpy_scalars_are_numbers():
    np = pytest.importorskip("numpy")
    assert fmt.seconds(np.float64(0.9400000000000001)) == "0.94 s"
    assert fmt.millimetres(np.float32(0.00031)) == "0.31 mm"


def test_units():
    assert fmt.seconds(0.94) == "0.94 s"
    assert fmt.seconds(None) == "not reached"
    assert fmt.seconds(None, missing="n/a") == "n/a"
    assert fmt.seconds(0.0) == "0 s"                       # a plain duration of zero
    assert fmt.millimetres(0.00031) == "0.31 mm"           # metres in, millimetres out
    assert fmt.millimetres(0.777) == "777 mm"
    assert fmt.millimetres(None) == "n/a"
    assert fmt.percent(0.253) == "25.3 %"                  # a fraction in
    assert fmt.percent(1.0) == "100 %"
    assert fmt.newtons(41.0) == "41 N"
    assert fmt.newton_metres(88.0) == "88 N m"
    assert fmt.newton_metres(1.5e9) == "1.5e9 N m"
    assert fmt.quantity(3.14159, "rad", 2) == "3.1 rad"
    assert fmt.quantity(3.0, "") == "3"


def test_settle_time_convention():
    assert fmt.settle_time(None) == "not reached"          # still above the threshold at the end
    assert fmt.settle_time(0.0) == "from the start"        # never above it
    assert fmt.settle_time(0.9400000000000001) == "0.94 s"
    assert fmt.settle_time(28.7) == "28.7 s"


def test_metrics_lines():
    metrics = {"rms_error_tail": 0.00031, "max_error_tail": 0.00052, "settle_time_1cm": 0.0,
               "settle_time_1mm": None, "max_torque": 41.0, "diverged": False,
               "diverged_at": None, "wall_time_s": 3.2, "ise": 1.234567e-6}
    lines = fmt.metrics_lines(metrics)
    assert lines == [
        "RMS error (2nd half): 0.31 mm",
        "max error (2nd half): 0.52 mm",
        "settled to 1 cm: from the start",
        "settled to 1 mm: not reached",
        "max |torque|: 41 N m",
        "diverged: no",                                    # diverged_at left out: no divergence
        "wall time: 3.2 s",
    ]
    assert fmt.metrics_lines({"diverged": True, "diverged_at": 0.30000000000000004},
                             indent="  ") == ["  diverged: yes", "  diverged at: 0.3 s"]
    assert fmt.metrics_lines(metrics, keys=["ise", "max_torque"]) == ["ise: 1.23e-6",
                                                                     "max |torque|: 41 N m"]
    assert fmt.metrics_line({"max_torque": 41.0, "wall_time_s": 3.2}) == \
        "max |torque|: 41 N m; wall time: 3.2 s"
    assert fmt.format_metric("unknown", "text") == "text"
    assert fmt.format_metric("unknown", 2.0 / 3.0) == "0.667"


def test_imports_without_numpy():
    code = ("import sys, adaptive_tracking.io.formatting as f; "
            "assert 'numpy' not in sys.modules, 'numpy imported'; print(f.seconds(0.94))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "0.94 s"
