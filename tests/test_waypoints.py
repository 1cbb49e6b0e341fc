"""Waypoint paths: the quintic spline through a user's points (interpolation, rest at both ends,
continuous acceleration across every knot and the holds, derivatives that are the derivatives,
two points = the minimum-jerk stroke) and the CSV reader's one-line refusals naming file and line.
"""

from __future__ import annotations

import numpy as np
import pytest

from adaptive_tracking.exceptions import TrajectoryError
from adaptive_tracking.scenario.waypoints import read_waypoints
from adaptive_tracking.references.trajectories import MinimumJerk, Waypoints

TIMES = np.array([0.5, 1.5, 2.0, 3.5, 5.0])
POINTS = np.array([[0.4, 0.0, 0.45], [0.45, 0.05, 0.47], [0.43, 0.1, 0.5], [0.38, 0.06, 0.48],
                   [0.4, 0.0, 0.45]])


def test_the_spline_passes_through_every_point_and_rests_at_both_ends():
    path = Waypoints(TIMES, POINTS)
    for t, x in zip(TIMES, POINTS):
        np.testing.assert_allclose(path.sample(float(t)).x, x, atol=1e-12)
    for t in (TIMES[0], TIMES[-1]):
        reference = path.sample(float(t))
        np.testing.assert_allclose(reference.dx, 0.0, atol=1e-10)
        np.testing.assert_allclose(reference.ddx, 0.0, atol=1e-9)
    # holds before the first and after the last point
    np.testing.assert_array_equal(path.sample(0.0).x, POINTS[0])
    np.testing.assert_array_equal(path.sample(9.0).x, POINTS[-1])
    np.testing.assert_array_equal(path.sample(9.0).ddx, np.zeros(3))


def test_velocity_and_acceleration_are_the_derivatives_and_acceleration_is_continuous():
    path = Waypoints(TIMES, POINTS)
    h = 1e-5
    for t in np.linspace(0.6, 4.9, 23):
        before, here, after = path.sample(t - h), path.sample(t), path.sample(t + h)
        np.testing.assert_allclose(here.dx, (after.x - before.x) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(here.ddx, (after.dx - before.dx) / (2 * h), atol=1e-6)
    # across every knot (and the two ends, where the path holds) the acceleration has no jump
    for t in TIMES:
        left, right = path.sample(float(t) - 1e-9), path.sample(float(t) + 1e-9)
        np.testing.assert_allclose(left.ddx, right.ddx, atol=1e-6)


def test_two_points_give_the_minimum_jerk_stroke():
    start, goal = np.array([0.1, 0.2, 0.3]), np.array([0.3, 0.1, 0.35])
    path = Waypoints([1.0, 3.0], [start, goal])
    stroke = MinimumJerk(start, goal, 2.0, t0=1.0)
    for t in np.linspace(0.0, 4.0, 41):
        a, b = path.sample(float(t)), stroke.sample(float(t))
        np.testing.assert_allclose(a.x, b.x, atol=1e-12)
        np.testing.assert_allclose(a.dx, b.dx, atol=1e-11)
        np.testing.assert_allclose(a.ddx, b.ddx, atol=1e-10)


def _write(tmp_path, text, name="path.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_good_file_reads_with_notes_for_what_it_ignores(tmp_path):
    rows = "\n".join(",".join(f"{v:g}" for v in (t, *x, 1, 0, 0, 0)) for t, x in zip(TIMES, POINTS))
    path = _write(tmp_path, "# my path\nt,x,y,z,qw,qx,qy,qz\n" + rows + "\n\n")
    read = read_waypoints(path, "xyz")
    np.testing.assert_allclose(read.trajectory.points, POINTS)
    np.testing.assert_allclose(read.trajectory.times, TIMES)
    assert len(read.notes) == 1 and "orientation columns qw,qx,qy,qz ignored" in read.notes[0]
    planar = read_waypoints(path, "xy")
    assert planar.trajectory.m == 2 and any("z ignored" in n for n in planar.notes)


@pytest.mark.parametrize("text, message", [
    (None, r"waypoint file .*missing\.csv not found"),
    ("time,x,y,z\n0,0,0,0\n1,0,0,0\n", r"path\.csv line 1: unknown column 'time'"),
    ("t,x,y\n0,0,0\n1,0,0\n", r"path\.csv line 1: the header lacks column\(s\) z"),
    ("t,x,y,z\n0,0,0,0\n1,0,0\n", r"path\.csv line 3: expected 4 values"),
    ("t,x,y,z\n0,0,0,0\n1,0,zero,0\n", r"path\.csv line 3: 'zero' in column 'y' is not a number"),
    ("t,x,y,z\n0,0,0,0\n1,0,nan,0\n", r"path\.csv line 3: column 'y' is not finite"),
    ("t,x,y,z\n0,0,0,0\n1,0,0,0\n1,0,0,1\n", r"path\.csv line 4: t=1 s does not increase"),
    ("t,x,y,z\n0,0,0,0\n", r"path\.csv has 1 waypoint\(s\); at least 2"),
    ("t,x,y,z\n-1,0,0,0\n1,0,0,0\n", r"path\.csv line 2: t=-1 s; times start at >= 0 s"),
])
def test_bad_files_are_refused_in_one_line_naming_file_and_line(tmp_path, text, message):
    path = tmp_path / "missing.csv" if text is None else _write(tmp_path, text)
    with pytest.raises(TrajectoryError, match=message) as error:
        read_waypoints(path, "xyz")
    assert "\n" not in str(error.value)
