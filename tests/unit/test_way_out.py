"""The way out of a zone that popped up on a vehicle (``supervisor.zone_exit.exit_point``): the
nearest exit whose point and straight leg keep the safety distance from buildings (as the
planner's flown-leg check reads it), climbing over the zone when that is the shortest safe way,
and none at all (an error: the vehicle holds) when every way out passes too close to a building.
Checked against shapely's own distances to the footprints, not against the code under test."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from shapely.geometry import LineString, Point, Polygon

from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.mission.model import PlannerSettings
from gcs_planner.supervisor.zone_exit import exit_candidates, exit_point, way_out_check
from gcs_planner.world.model import Building, NoFlyZone, World

SETTINGS = PlannerSettings()  # 10 m from buildings, 5 m from zones, altitudes 10-120 m
MARGIN_M = SETTINGS.no_fly_margin_m + 3.0  # as the daemon asks
BAND = (SETTINGS.altitude_min_m, SETTINGS.altitude_max_m)
HERE = np.array([10.0, 0.0, 30.0])  # 10 m east of the zone's centre, inside it


def box(x0: float, y0: float, x1: float, y1: float, h: float = 80.0) -> Building:
    return Building(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float), h)


def world(*buildings: Building) -> World:
    return World(buildings, np.array([-300.0, -300, 0]), np.array([300.0, 300, 150]))


def zone(ceiling_m: float = float("inf")) -> NoFlyZone:
    return NoFlyZone("popup", center_m=np.array([0.0, 0]), radius_m=20.0, ceiling_m=ceiling_m)


def clearance_m(w: World, p: np.ndarray, q: np.ndarray) -> float:
    """Horizontal distance of the leg p -> q to the nearest footprint (every building here is
    taller than the legs fly)."""
    leg = LineString([p[:2], q[:2]]) if np.linalg.norm(q[:2] - p[:2]) > 1e-9 else Point(p[:2])
    return min(leg.distance(Polygon(b.footprint_m)) for b in w.buildings)


def ring(radius_m: float, count: int, half_m: float) -> tuple[Building, ...]:
    """``count`` square towers around the zone, their centres ``radius_m`` from its centre."""
    out = []
    for k in range(count):
        a = 2 * np.pi * k / count
        cx, cy = radius_m * np.cos(a), radius_m * np.sin(a)
        out.append(box(cx - half_m, cy - half_m, cx + half_m, cy + half_m))
    return tuple(out)


def test_the_nearest_exit_blocked_by_a_building_takes_the_nearest_safe_one() -> None:
    z = zone()
    w = world(box(32.0, -15.0, 60.0, 15.0))  # east of the zone, where the nearest exit lies
    cands = exit_candidates(z, HERE, MARGIN_M, BAND)
    nearest = cands[0]
    assert nearest[0] > 25.0 and abs(nearest[1]) < 1.0  # east, straight out
    assert clearance_m(w, HERE, nearest) < SETTINGS.building_safety_m  # the old answer: unsafe
    q = exit_point(z, HERE, MARGIN_M, way_out_check(w, z, SETTINGS), BAND)
    assert q is not None and q[2] == HERE[2]
    assert not Point(q[:2]).within(Polygon(z.outline_m(96)).buffer(MARGIN_M))
    assert clearance_m(w, HERE, q) >= SETTINGS.building_safety_m - 0.3
    assert Point(q[:2]).distance(Polygon(w.buildings[0].footprint_m)) >= 10.0 - 0.05
    # the nearest safe one: every exit nearer than it comes too close to the building
    d = float(np.linalg.norm(q - HERE))
    nearer = [c for c in cands if np.linalg.norm(c - HERE) < d - 1e-9]
    assert nearer and all(clearance_m(w, HERE, c) < 10.0 + 0.3 for c in nearer)
    # with no building there the nearest exit is taken, and it is just outside
    free = world(box(200.0, 200.0, 210.0, 210.0))
    p = exit_point(z, HERE, MARGIN_M, way_out_check(free, z, SETTINGS), BAND)
    assert p is not None and np.allclose(p, nearest)


def test_a_zone_with_a_low_ceiling_is_left_upwards_when_towers_surround_it() -> None:
    z = zone(ceiling_m=40.0)
    w = world(*ring(38.0, 16, 5.0))
    assert all(clearance_m(w, HERE, c) < 10.0 for c in exit_candidates(z, HERE, MARGIN_M))
    q = exit_point(z, HERE, MARGIN_M, way_out_check(w, z, SETTINGS), BAND)
    assert q is not None
    assert np.allclose(q[:2], HERE[:2]) and q[2] == pytest.approx(40.0 + MARGIN_M + 2.0)
    # ... and upwards first when that is the shortest way out, buildings or not
    low = np.array([10.0, 0.0, 38.0])
    q = exit_point(z, low, MARGIN_M, way_out_check(world(), z, SETTINGS), BAND)
    assert q is not None and np.allclose(q[:2], low[:2]) and q[2] > 40.0 + MARGIN_M


def test_no_safe_way_out_is_an_error_not_an_unchecked_leg() -> None:
    w = world(*ring(38.0, 16, 5.0))
    z = zone()  # no ceiling to climb over
    with pytest.raises(InfeasibleMissionError, match="no safe way out of no-fly zone 'popup'"):
        exit_point(z, HERE, MARGIN_M, way_out_check(w, z, SETTINGS), BAND)
    # a ceiling over the altitude limit cannot be climbed over either
    high = zone(ceiling_m=115.0)
    with pytest.raises(InfeasibleMissionError):
        exit_point(high, HERE, MARGIN_M, way_out_check(w, high, SETTINGS), BAND)


def test_the_leg_may_not_cross_another_zone_and_clear_points_need_no_exit() -> None:
    z = zone()
    other = NoFlyZone("east", polygon_m=np.array([[26.0, -10], [60, -10], [60, 10], [26, 10]]))
    w = replace(world(), no_fly_zones=(other,))
    q = exit_point(z, HERE, MARGIN_M, way_out_check(w, z, SETTINGS), BAND)
    assert q is not None
    # its end keeps the other zone's margin
    assert Point(q[:2]).distance(Polygon(other.polygon_m)) >= SETTINGS.no_fly_margin_m - 0.05
    assert exit_point(z, np.array([40.0, 0, 30]), MARGIN_M, lambda a, b: False) is None


def test_a_leg_through_a_building_is_refused_even_when_both_ends_are_clear() -> None:
    z = zone()
    here = np.array([6.0, 0.0, 30.0])
    wall = box(16.5, -3.0, 19.5, 3.0)  # inside the zone, between the vehicle and the nearest exit
    w = world(wall)
    nearest = exit_candidates(z, here, MARGIN_M, BAND)[0]
    assert Point(here[:2]).distance(Polygon(wall.footprint_m)) > SETTINGS.building_safety_m
    assert Point(nearest[:2]).distance(Polygon(wall.footprint_m)) > SETTINGS.building_safety_m
    assert clearance_m(w, here, nearest) == 0.0  # straight through it
    q = exit_point(z, here, MARGIN_M, way_out_check(w, z, SETTINGS), BAND)
    assert q is not None and clearance_m(w, here, q) >= SETTINGS.building_safety_m - 0.3


def test_a_vehicle_already_too_near_a_building_leaves_by_a_leg_that_comes_no_nearer() -> None:
    z = zone()
    wall = box(-40.0, -30.0, 0.5, 30.0)  # 9.5 m west of the vehicle: inside its 10 m
    w = world(wall)
    clear = way_out_check(w, z, SETTINGS)
    q = exit_point(z, HERE, MARGIN_M, clear, BAND)
    assert q is not None and q[0] > 25.0  # east, straight away from it
    here_m = Point(HERE[:2]).distance(Polygon(wall.footprint_m))
    assert here_m == pytest.approx(9.5)
    # but not past it: a leg that comes nearer than it is, to a point clear of it, is refused
    past = np.array([-5.0, 45.0, 30.0])
    assert Point(past[:2]).distance(Polygon(wall.footprint_m)) > SETTINGS.building_safety_m
    assert not clear(HERE, past)
    assert clear(HERE, np.array([40.0, 45.0, 30.0]))  # away from it: clear
    assert clearance_m(w, HERE, q) >= here_m - 0.1


def test_a_vehicle_at_rest_just_inside_a_buildings_distance_leaves_by_no_closer_leg() -> None:
    """``leaves_no_closer`` (the resume gate's leg check for a vehicle at rest a little inside
    a building's safety distance): a leg that comes no closer to the building (shapely's
    distance) and keeps clear of the zones passes; one that comes closer, one into a zone's
    margin, and any leg from deeper inside than the tracking tolerance do not."""
    from gcs_planner.planning.geometry import WorldGeometry
    from gcs_planner.supervisor.zone_exit import leaves_no_closer

    w = world(box(20.0, -50.0, 60.0, 50.0)).with_no_fly_zone(
        NoFlyZone("z", center_m=np.array([-60.0, 0.0]), radius_m=15.0, ceiling_m=400.0)
    )
    geo = WorldGeometry.build(w, building_required_m=10.0, no_fly_margin_m=5.0)
    here = np.array([10.5, 0.0, 30.0])  # 9.5 m from the wall: 0.5 m inside, 1 m tolerance
    fp = Polygon([(20, -50), (60, -50), (60, 50), (20, 50)])
    assert fp.distance(Point(10.5, 0.0)) == pytest.approx(9.5)
    away = np.array([-5.0, 10.0, 30.0])
    along = np.array([10.5, 40.0, 30.0])  # along the wall, as close all the way
    closer = np.array([11.0, 30.0, 30.0])
    assert fp.distance(LineString([(10.5, 0), (11.0, 30)])) < 9.5
    assert leaves_no_closer(geo, here, away, 0.25)
    assert leaves_no_closer(geo, here, along, 0.25)
    assert not leaves_no_closer(geo, here, closer, 0.25)
    near_zone = np.array([-39.0, 0.0, 30.0])  # 6 m from the zone's edge: outside its margin
    assert leaves_no_closer(geo, here, near_zone, 0.25)
    inside_margin = np.array([-43.0, 0.0, 30.0])  # 2 m from the edge: inside the 5 m margin
    assert not leaves_no_closer(geo, here, inside_margin, 0.25)
    deep = np.array([12.0, 0.0, 30.0])  # 8 m from the wall: 2 m inside, more than the tolerance
    assert fp.distance(Point(12.0, 0.0)) == pytest.approx(8.0)
    assert not leaves_no_closer(geo, deep, away, 0.25)
    clear = np.array([0.0, 0.0, 30.0])  # 20 m from the wall: not inside, nothing to relax
    assert not leaves_no_closer(geo, clear, away, 0.25)
