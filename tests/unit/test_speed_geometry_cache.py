"""The world geometry's zone-independent parts are reused per world content (planning.geometry):
a replan in a warm process equals one in a fresh process, and a changed building is seen."""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import pytest
from city_worlds import small_city_world

from gcs_planner.mission.model import Mission, PlannerSettings, Vehicle
from gcs_planner.planning import geometry
from gcs_planner.planning.emergency import VehicleState, replan
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.planner import plan
from gcs_planner.world.geodesy import Origin
from gcs_planner.world.model import NoFlyZone

FAST = PlannerSettings(
    pigeons=12,
    iterations_geomagnetic=12,
    iterations_landmark=6,
    waypoints=5,
    building_safety_m=8.0,
    separation_m=15.0,
    no_fly_margin_m=5.0,
    seed=3,
)


def _mission() -> Mission:
    vs = tuple(
        Vehicle(f"uav{i}", i, np.array(s, float), np.array(g, float), 4.0, 12.0, 3000.0, 10.0)
        for i, s, g in ((1, [0, 0, 0], [400, 400, 40]), (2, [400, 0, 0], [0, 400, 40]))
    )
    return Mission("t", Origin(47.0, 8.0, 400.0), small_city_world(), vs, FAST)


def _states(p) -> list[VehicleState]:
    out = []
    for vp in p.vehicles:
        w = vp.waypoints_m
        d = (w[2] - w[1]) / np.linalg.norm(w[2] - w[1])
        out.append(VehicleState(vp.sysid, (w[1] + w[2]) / 2, d * vp.cruise_speed_mps, 2))
    return out


def _zone_on(p, states) -> NoFlyZone:
    w = p.vehicles[0].waypoints_m
    k = states[0].next_waypoint_index
    centre = (w[k, :2] + w[min(k + 1, len(w) - 1), :2]) / 2
    return NoFlyZone("fire", center_m=centre, radius_m=20.0, floor_m=0.0, ceiling_m=500.0)


def _key(r) -> list[object]:
    return [r.affected, r.replanned] + [vp.waypoints_m.tobytes() for vp in r.plan.vehicles]


@pytest.fixture(scope="module")
def planned():
    m = _mission()
    p = plan(m, np.random.default_rng(m.planner.seed))
    states = _states(p)
    return m, p, states, _zone_on(p, states)


def test_a_replan_with_reused_geometry_equals_a_fresh_one(planned) -> None:
    m, p, states, zone = planned
    geometry._STATIC.clear()
    fresh = replan(m, p, states, zone, np.random.default_rng(2))
    assert len(geometry._STATIC) == 1  # the replan's world was remembered
    # the daemon's worker gets a pickled copy of the mission per job: the same key, reused
    warm = replan(pickle.loads(pickle.dumps(m)), p, states, zone, np.random.default_rng(2))
    assert len(geometry._STATIC) == 1
    assert fresh.affected, "the zone must meet uav1's remaining path for this test to mean much"
    assert _key(warm) == _key(fresh)


def test_the_key_follows_the_buildings_and_wind_zones_not_the_no_fly_zones() -> None:
    w = small_city_world()
    k = geometry.static_key(w, 8.0)
    zone = NoFlyZone("z", center_m=np.zeros(2), radius_m=5.0)
    assert geometry.static_key(w.with_no_fly_zone(zone), 8.0) == k
    assert geometry.static_key(pickle.loads(pickle.dumps(w)), 8.0) == k
    assert geometry.static_key(w, 9.0) != k  # the height cap's radius
    b0 = w.buildings[0]
    taller = replace(w, buildings=(replace(b0, height_m=b0.height_m + 1.0), *w.buildings[1:]))
    assert geometry.static_key(taller, 8.0) != k
    moved = replace(w, buildings=(replace(b0, footprint_m=b0.footprint_m + 0.5), *w.buildings[1:]))
    assert geometry.static_key(moved, 8.0) != k


def test_a_changed_building_is_built_anew() -> None:
    w = small_city_world()
    b0 = w.buildings[0]
    top = np.r_[np.asarray(b0.footprint_m, float).mean(axis=0), b0.height_m + 3.0]
    g0 = WorldGeometry.build(w, building_required_m=8.0, no_fly_margin_m=5.0)
    taller = replace(w, buildings=(replace(b0, height_m=b0.height_m + 20.0), *w.buildings[1:]))
    g1 = WorldGeometry.build(taller, building_required_m=8.0, no_fly_margin_m=5.0)
    fresh = WorldGeometry.build(taller, building_required_m=8.0, no_fly_margin_m=5.0, reuse=False)
    assert g0.buildings.signed_distance(top[None], 50.0)[0] > 0.0
    assert g1.buildings is not g0.buildings
    assert g1.buildings.signed_distance(top[None], 50.0)[0] < 0.0  # now inside the building
    assert np.array_equal(g1.cap.top_m, fresh.cap.top_m)
    # the same world again: the parts are shared, the no-fly zones are not
    z = NoFlyZone("z", center_m=np.zeros(2), radius_m=5.0)
    g2 = WorldGeometry.build(
        taller.with_no_fly_zone(z), building_required_m=8.0, no_fly_margin_m=5.0
    )
    assert g2.buildings is g1.buildings and g2.cap is g1.cap
    assert g1.no_fly is None and g2.no_fly is not None


def test_a_corridor_grid_with_a_new_zone_equals_a_fresh_one() -> None:
    from gcs_planner.planning.corridor import free_grid

    w = small_city_world()
    z = NoFlyZone("z", center_m=np.array([200.0, 200.0]), radius_m=30.0, ceiling_m=300.0)
    kw = {"building_required_m": 8.0, "no_fly_margin_m": 5.0}
    g0 = WorldGeometry.build(w, **kw)
    before = free_grid(g0, 40.0, 10.0).free  # remembers the buildings' part
    warm = WorldGeometry.build(w.with_no_fly_zone(z), **kw)
    assert warm.static_memo is g0.static_memo and warm.static_memo
    fresh = WorldGeometry.build(w.with_no_fly_zone(z), **kw, reuse=False)
    got = free_grid(warm, 40.0, 10.0).free
    np.testing.assert_array_equal(got, free_grid(fresh, 40.0, 10.0).free)
    assert (before & ~got).any()  # the zone closed cells the buildings left free
    np.testing.assert_array_equal(free_grid(g0, 40.0, 10.0).free, before)  # not modified
