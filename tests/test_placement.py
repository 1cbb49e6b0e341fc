"""Placement on any URDF: inverse kinematics on the configuration manifold (continuous joints
as (cos, sin), steps by integrate, never q + step), the rest-posture search (valid, within
limits, above the mounting plane, fast), the largest size that fits when none does (and that
size really fits), readable refusals, and registered robots keeping their ready poses.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from adaptive_tracking.simulation.plant import PinocchioPlant
from adaptive_tracking import scenario
from adaptive_tracking.model import robots
from adaptive_tracking.exceptions import ParameterError, TrajectoryError
from adaptive_tracking.scenario import placement as placement_module
from adaptive_tracking.scenario.build import rest_configuration

FIXTURE = Path(__file__).parent / "fixtures" / "arm5_continuous_prismatic.urdf"


@pytest.fixture(scope="module")
def arm5():
    """The 5-DOF fixture (continuous elbow, prismatic forearm) with a 1 kg payload, 0.1 m tool."""
    loaded = robots.load(str(FIXTURE), frame="tool")
    true = scenario.build_true_plant(loaded, 1.0, (0.0, 0.0, 0.1))
    return loaded, scenario.TaskKinematics(PinocchioPlant.from_truth(true))


def _assert_valid(kinematics, q):
    """q is a configuration: nq entries, each continuous joint's (cos, sin) on the unit circle,
    every bounded joint within its limits."""
    coordinates = kinematics.coordinates
    assert q.shape[-1] == coordinates.nq
    np.testing.assert_allclose(coordinates.configuration(coordinates.angles(q)), q, atol=1e-12)
    assert coordinates.within_limits(q, tolerance=1e-12)


def test_ik_crosses_the_seam_of_a_continuous_joint_on_the_manifold(arm5):
    """A target whose solution puts the continuous elbow past +pi (at -3.0 rad) is met from an
    elbow at +3.0 rad: the steps go the short way round on the circle and the answer is a valid
    configuration (a flat q + step would leave the unit circle)."""
    _, kinematics = arm5
    coordinates = kinematics.coordinates
    elbow = coordinates.joint_names.index("elbow")
    assert coordinates.kinds[elbow] == "continuous" and kinematics.model.nq == 6
    goal_angles = np.array([0.3, 0.4, -3.0, 0.07, 0.2])
    start_angles = goal_angles.copy()
    start_angles[elbow] = 3.0  # 0.28 rad away across the seam, 6.0 rad the long way
    target = kinematics.position(coordinates.configuration(goal_angles))
    q, residual = kinematics.solve_ik(target, coordinates.configuration(start_angles))
    assert residual < placement_module.IK_TOLERANCE
    _assert_valid(kinematics, q)
    # it went the short way: the elbow ends within the seam's neighbourhood, not back at 0
    assert abs(abs(coordinates.angles(q)[elbow]) - np.pi) < 0.5


def test_default_placement_on_the_fixture_is_valid_fast_and_above_the_floor(arm5):
    _, kinematics = arm5
    started = time.perf_counter()
    placed = scenario.place_trajectory(kinematics, "arm5", duration=20.0)
    seconds = time.perf_counter() - started
    assert seconds < 10.0  # measured 0.35 s alone; generous for a loaded machine
    assert placed.search["rest_posture"].startswith("search candidate")
    for q in (placed.q_rest, placed.q0, *placed.path.q[::25]):
        _assert_valid(kinematics, q)
    for t, q in zip(placed.path.t[::100], placed.path.q[::100]):
        np.testing.assert_allclose(kinematics.position(q), placed.reference.sample(t).x, atol=1e-5)
    assert placed.path.min_singular_value > placed.path.singular_threshold
    # the path (a horizontal circle) lies above the mounting plane z = 0 with the search margin
    floor = placement_module.SEARCH_FLOOR_FRACTION * kinematics.reach()
    assert placed.center[2] >= floor


def test_no_placement_says_the_largest_size_that_fits_and_that_size_fits(arm5):
    _, kinematics = arm5
    with pytest.raises(TrajectoryError) as refused:
        scenario.place_trajectory(kinematics, "arm5", size=2.0, duration=8.0)
    message = str(refused.value)
    assert "no placement of arm5 fits a circle of size 2 m" in message
    assert "\n" not in message and "0.0 mm" not in message
    largest = float(message.rsplit("--size ", 1)[1].rstrip(")"))
    assert 0.05 < largest < 2.0
    placed = scenario.place_trajectory(kinematics, "arm5", size=largest, duration=8.0)
    radius = np.linalg.norm(placed.base_trajectory.sample(1.0).x - placed.center)
    assert radius == pytest.approx(largest, abs=1e-9)


def test_small_distances_never_read_zero():
    assert placement_module._format_distance(4.2e-5) == "0.042 mm"
    assert placement_module._format_distance(0.0123) == "12.3 mm"


def test_registered_robots_keep_their_ready_pose():
    for name in ("panda", "ur5"):
        loaded = robots.load(name)
        true = scenario.build_true_plant(loaded, 1.0, (0.0, 0.0, 0.1))
        kinematics = scenario.TaskKinematics(PinocchioPlant.from_truth(true))
        placed = scenario.place_trajectory(kinematics, name, duration=4.0,
                                           ready_pose=loaded.spec.ready_pose)
        assert placed.search == {"rest_posture": "ready pose", "tried": 1,
                                 "seconds": placed.search["seconds"]}
        np.testing.assert_array_equal(placed.q_rest, loaded.spec.ready_pose)


def test_rest_posture_given_as_readable_angles(arm5):
    _, kinematics = arm5
    angles = [0.2, 0.5, -2.5, 0.05, 0.1]
    q = rest_configuration(kinematics, angles)
    assert q.size == 6
    np.testing.assert_allclose(kinematics.angles(q), angles, atol=1e-12)
    with pytest.raises(ParameterError, match=r"rest posture has 4 values, the robot has 5 joints "
                                             r"\(shoulder_yaw, shoulder_pitch, elbow"):
        rest_configuration(kinematics, angles[:4])
    with pytest.raises(ParameterError, match=r"joint 'forearm_extension' is 0.3 m, outside its "
                                             r"limits \[0, 0.15\] m"):
        rest_configuration(kinematics, [0.2, 0.5, -2.5, 0.3, 0.1])
    # a continuous joint takes any angle (it has no limit)
    np.testing.assert_allclose(
        kinematics.angles(rest_configuration(kinematics, [0.2, 0.5, 5.0, 0.05, 0.1]))[2],
        5.0 - 2 * np.pi, atol=1e-12)
    # a given rest posture is the only one tried
    given = rest_configuration(kinematics, [0.2, 0.5, -1.0, 0.05, 0.1])
    placed = scenario.place_trajectory(kinematics, "arm5", duration=4.0, size=0.05, q_rest=given)
    assert placed.search["rest_posture"] == "given rest posture"
    np.testing.assert_allclose(placed.q_rest, given)


def test_waypoints_are_placed_as_given(arm5, tmp_path):
    """A waypoint path is tracked where the file says (world coordinates), after the blend."""
    _, kinematics = arm5
    q = rest_configuration(kinematics, [0.2, 0.5, -1.0, 0.05, 0.1])
    x = kinematics.position(q)
    points = x + np.array([[0, 0, 0], [0.05, 0.0, 0.0], [0.05, 0.05, 0.02], [0.0, 0.03, 0.0]])
    path = tmp_path / "wp.csv"
    path.write_text("t,x,y,z\n" + "\n".join(
        f"{t},{p[0]},{p[1]},{p[2]}" for t, p in zip([1.0, 2.0, 3.0, 4.0], points)))
    from adaptive_tracking.scenario.waypoints import read_waypoints

    waypoints = read_waypoints(path, "xyz").trajectory
    placed = scenario.place_trajectory(kinematics, "arm5", kind="waypoints", duration=5.0,
                                       trajectory=waypoints)
    for t, p in zip([1.0, 2.0, 3.0, 4.0], points):
        np.testing.assert_allclose(placed.reference.sample(t).x, p, atol=1e-12)
    np.testing.assert_allclose(placed.reference.sample(4.5).dx, 0.0, atol=1e-12)


def test_the_search_keeps_paths_above_the_mounting_plane(arm5):
    """A path below the plane through the base normal to gravity is refused by the search's
    check (and a posture whose tool point sits below it is never chosen)."""
    _, kinematics = arm5
    low = kinematics.configuration([0.0, 1.5, 1.2, 0.1, 0.0])  # tool point below z = 0
    assert kinematics.position_3d(low)[2] < 0
    path = scenario.make_trajectory("circle", kinematics.position(low), 0.05, "xyz",
                                    2 * np.pi, 4.0)
    with pytest.raises(TrajectoryError, match=r"m below the mounting plane of arm5 at t=0\.00 s"):
        scenario.check_path(kinematics, path, 1.0, low, low, robot_name="arm5", floor=0.06)
    scenario.check_path(kinematics, path, 1.0, low, low, robot_name="arm5")  # no floor: fits
