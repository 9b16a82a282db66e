"""The flown legs keep the climb limit: string pulling's chords and the merge of close waypoints.

A chord of a climbing curve that bends in plan view runs shorter over the ground than the curve,
so it can be steeper than every part of the curve; merging the two legs around a waypoint half a
metre away can tip the merged leg past the limit (family mission 21, seed 21000: a 31.3 deg leg
under a 30 deg limit, found by the exact validator).
"""

from __future__ import annotations

import math

import numpy as np

from gcs_planner.planning.flown import flown_waypoints
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.single import drop_close_waypoints, leg_check
from gcs_planner.world.model import World

TAN_30 = math.tan(math.radians(30.0))


def open_sky() -> WorldGeometry:
    world = World((), np.array([-500.0, -500.0, 0.0]), np.array([500.0, 500.0, 300.0]))
    return WorldGeometry.build(world, building_required_m=5.0, no_fly_margin_m=5.0)


def steepest_deg(w: np.ndarray) -> float:
    d = np.diff(w, axis=0)
    h = np.hypot(d[:, 0], d[:, 1])
    return float(np.degrees(np.arctan2(np.abs(d[:, 2]), h)).max())


def test_chords_of_a_climbing_turn_keep_the_climb_limit() -> None:
    # a half turn of radius 40 m climbing at 29 deg along the arc: no part of it is too steep
    s = np.linspace(0.0, math.pi, 200)
    arc = 40.0 * s
    spiral = np.stack(
        [40.0 * np.cos(s), 40.0 * np.sin(s), 50.0 + arc * math.tan(math.radians(29.0))], -1
    )
    assert steepest_deg(spiral) < 29.01
    geo = open_sky()
    free = flown_waypoints(spiral, spiral[0], spiral[-1], False, False, geo)
    assert steepest_deg(free) > 30.0  # the straight chords across the turn are steeper
    kept = flown_waypoints(spiral, spiral[0], spiral[-1], False, False, geo, max_climb_tan=TAN_30)
    assert steepest_deg(kept) <= 30.0 + 1e-6
    assert len(kept) > len(free)


def test_a_close_waypoint_stays_where_dropping_it_would_steepen_the_leg() -> None:
    # 0.3 m apart at the top of a 29.5 deg descent: the merged leg runs 0.3 m shorter over the
    # ground to the same foot, so it descends faster than 30 deg
    drop_m = math.tan(math.radians(29.5)) * math.hypot(7.0, 3.0)
    w = np.array(
        [[0.0, 0.0, 50.0], [-0.3, 0.0, 50.0], [6.7, 3.0, 50.0 - drop_m], [30.0, 3.0, 40.0]]
    )
    assert steepest_deg(w[1:3]) < 30.0
    dropped = drop_close_waypoints(w)
    assert len(dropped) == 3 and steepest_deg(dropped[:2]) > 30.0  # without the check
    kept = drop_close_waypoints(w, leg_check(open_sky(), TAN_30, 0.25))
    assert len(kept) == 4 and steepest_deg(kept[1:3]) <= 30.0
