"""Mission clock, zone containment and the replanning lead prediction."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.daemon.progress import MissionClock, ZoneCheck, predict_state, walk_along
from gcs_planner.world.model import NoFlyZone


def test_clock_counts_vehicle_time_since_launch_and_survives_reboot() -> None:
    c = MissionClock(time_scale=5.0)
    assert c.now({1: 100.0}) == 0.0
    c.launch({1: 100.0, 2: 50.0})
    assert c.now({1: 130.0, 2: 79.0}) == pytest.approx(30.0)
    c.rebase(2, 1.0, 30.0)  # vehicle 2 rebooted at mission time 30 s
    assert c.now({1: 131.0, 2: 2.0}) == pytest.approx(31.0)
    again = MissionClock.from_json(c.to_json(), 5.0)
    assert again.now({1: 140.0, 2: 11.0}) == pytest.approx(40.0)


def test_zone_check_respects_shape_height_and_activation_time() -> None:
    zc = ZoneCheck()
    circle = NoFlyZone("c", center_m=np.array([0.0, 0]), radius_m=10.0, floor_m=0, ceiling_m=50)
    box = NoFlyZone("b", polygon_m=np.array([[100.0, 0], [120, 0], [120, 20], [100, 20]]))
    zc.set([(circle, 5.0), (box, -1.0)])
    assert zc.inside(np.array([3.0, 3, 20]), 6.0) == ["c"]
    assert zc.inside(np.array([3.0, 3, 20]), 4.0) == []  # not raised yet
    assert zc.inside(np.array([3.0, 3, 60]), 6.0) == []  # above the ceiling
    assert zc.inside(np.array([110.0, 10, 500]), 0.0) == ["b"]
    assert zc.inside(np.array([130.0, 10, 5]), 0.0) == []


def test_prediction_walks_along_the_remaining_waypoints() -> None:
    wps = np.array([[0.0, 0, 0], [100, 0, 30], [100, 100, 30], [200, 100, 30]])
    pos, vel, idx = predict_state(
        np.array([90.0, 0, 30]), np.array([10.0, 0, 0]), wps, 1, 3.0, 10.0
    )
    assert pos == pytest.approx([100.0, 20.0, 30.0])  # 10 m to the corner, 20 m up the next leg
    assert idx == 2 and vel == pytest.approx([0.0, 10.0, 0.0])
    pos, vel, idx = predict_state(np.array([90.0, 0, 30]), np.zeros(3), wps, 1, 3.0, 10.0)
    assert pos == pytest.approx([90.0, 0, 30]) and idx == 1  # hovering stays put
    end, i, _ = walk_along(wps, 1e6)
    assert end == pytest.approx(wps[-1]) and i == 3


def test_prediction_ends_on_a_corner_the_vehicle_stops_on() -> None:
    # a 90 degree corner at 10 m/s is a stop (a held waypoint): the vehicle rests on it for its
    # hold, so a lead that would carry it 20 m past it leaves it there, at rest
    from gcs_planner.planning import flight

    wps = np.array([[0.0, 0, 0], [100, 0, 30], [100, 100, 30], [200, 100, 30]])
    stops = flight.stops(wps, 12.0)
    assert stops[1] and stops[2]
    pos, vel, idx = predict_state(
        np.array([90.0, 0, 30]), np.array([10.0, 0, 0]), wps, 1, 3.0, 10.0, stops
    )
    assert pos == pytest.approx([100.0, 0.0, 30.0]) and idx == 1
    assert vel == pytest.approx([0.0, 0.0, 0.0])
    # short of the corner it is still on its way there
    pos, vel, idx = predict_state(
        np.array([80.0, 0, 30]), np.array([10.0, 0, 0]), wps, 1, 1.0, 10.0, stops
    )
    assert pos == pytest.approx([90.0, 0.0, 30.0]) and idx == 1
    assert vel == pytest.approx([10.0, 0.0, 0.0])
    # a corner passed through at speed does not stop the walk
    shallow = np.array([[0.0, 0, 30], [100, 0, 30], [200, 1, 30], [300, 1, 30]])
    passing = flight.stops(shallow, 4.0)
    assert not passing[1]
    pos, _, idx = predict_state(
        np.array([90.0, 0, 30]), np.array([4.0, 0, 0]), shallow, 1, 5.0, 4.0, passing
    )
    assert pos[0] == pytest.approx(110.0, abs=0.1) and idx == 2


def test_steep_legs_are_split_but_takeoff_and_vertical_legs_are_not() -> None:
    from gcs_planner.daemon.sync import densify_slopes

    w = np.array([[0.0, 0, 0], [50, 0, 30], [150, 0, 20], [150, 0, 5], [250, 0, 6]])
    d = densify_slopes(w, 3.0, takeoff=True)
    assert d[1].tolist() == [50.0, 0, 30]  # the take-off leg is NAV_TAKEOFF's business
    assert len(d) == len(w) + 3  # 10 m of descent over 100 m: four pieces of 2.5 m
    assert np.all(np.abs(np.diff(d[1:5, 2])) <= 3.0 + 1e-9)
    assert [p.tolist() for p in d[-3:]] == [[150.0, 0, 20], [150.0, 0, 5], [250.0, 0, 6]]
    assert densify_slopes(w, None, takeoff=True) is w
