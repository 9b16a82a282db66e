"""Cooperative planning: coordination (eqs. 13-14), loiters, separation, plan(), emergency replan."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from city_worlds import small_city_world

from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.mission.model import Mission, PlannerSettings, Vehicle
from gcs_planner.planning import cooperation, flight, separation
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.emergency import VehicleState, affected_vehicles, replan
from gcs_planner.planning.planner import geometry_for, plan
from gcs_planner.planning.result import VehiclePlan
from gcs_planner.world.geodesy import Origin
from gcs_planner.world.model import NoFlyZone, World

FAST = PlannerSettings(
    pigeons=14,
    iterations_geomagnetic=20,
    iterations_landmark=10,
    waypoints=5,
    building_safety_m=8.0,
    separation_m=15.0,
    no_fly_margin_m=5.0,
    seed=3,
)


def model_arrival_s(vp: VehiclePlan, v: Vehicle) -> float:
    """The flight-time model's arrival of a planned vehicle at its cruise speed (stops decided at
    its top speed, as the planner does)."""
    return flight.arrival_time_s(
        vp.waypoints_m,
        vp.cruise_speed_mps,
        v.climb_rate_mps,
        v.descent_rate_mps,
        stop_speed_mps=v.speed_max_mps,
        start_hold_s=vp.start_hold_s,
    )


def test_coordination_is_the_window_midpoint_of_eq_13() -> None:
    L, vmin, vmax = [100.0, 150.0, 120.0], [5.0] * 3, [10.0] * 3
    co = cooperation.coordinate(L, vmin, vmax)
    assert co is not None
    # by hand: the window is [150 / 10, 100 / 5] = [15, 20] s, its midpoint 17.5 s, and the
    # speeds 100 / 17.5, 150 / 17.5, 120 / 17.5 m/s
    assert co.window_s == pytest.approx((15.0, 20.0))
    assert co.arrival_time_s == pytest.approx(17.5)
    np.testing.assert_allclose(co.speeds_mps, [40 / 7, 60 / 7, 48 / 7], rtol=1e-12)


def test_coordination_uses_each_vehicles_own_limits() -> None:
    co = cooperation.coordinate([100.0, 100.0], [2.0, 8.0], [10.0, 20.0])
    assert co is not None and co.window_s == pytest.approx((10.0, 12.5))
    assert all(a <= v <= b for v, a, b in zip(co.speeds_mps, [2, 8], [10, 20], strict=True))


def test_empty_window_and_the_loiter_that_fixes_it() -> None:
    L, vmin, vmax = [100.0, 300.0], [5.0, 5.0], [10.0, 10.0]
    assert cooperation.coordinate(L, vmin, vmax) is None
    extra = cooperation.required_extra_m(L, vmin, vmax, slack=0.1)
    assert extra[1] == 0 and extra[0] == pytest.approx(30.0 * 5.0 * 1.1 - 100.0)
    w = np.array([[0.0, 0.0, 50.0], [100.0, 0.0, 50.0]])
    got = cooperation.lengthen(w, float(extra[0]), 10.0, lambda a, b: True, 10.0)
    assert got is not None
    w2 = got[0]
    np.testing.assert_allclose(np.linalg.norm(np.diff(w2, axis=0), axis=1).sum(), 100 + extra[0])
    np.testing.assert_allclose(w2[-1], w[-1])
    co = cooperation.coordinate(
        [np.linalg.norm(np.diff(w2, axis=0), axis=1).sum(), 300.0], vmin, vmax
    )
    assert co is not None
    assert cooperation.lengthen(w, 50.0, 10.0, lambda a, b: False, 10.0) is None


def test_a_loiter_found_with_the_vertex_prefilter_is_the_one_found_without() -> None:
    """``lengthen``'s ``points_fail`` only skips rings whose legs could not pass: with a tower
    beside the last waypoints (its rings on one side, the big ones, cross it) the loiter and
    its waypoint are the same with and without it, and fewer rings reach ``legs_clear``."""
    w = np.array([[0.0, 0.0, 50.0], [300.0, 0.0, 50.0], [600.0, 0.0, 50.0], [900.0, 0.0, 50.0]])
    tower = (np.array([820.0, 90.0]), 60.0)  # a disc the legs must keep out of

    def seg_clear(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        ab = b[:, :2] - a[:, :2]
        t = np.clip(((tower[0] - a[:, :2]) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
        closest = a[:, :2] + t[:, None] * ab
        return np.linalg.norm(closest - tower[0], axis=1) >= tower[1]

    calls: list[int] = []

    def legs_clear(a: np.ndarray, b: np.ndarray) -> bool:
        calls.append(len(a))
        return bool(seg_clear(a, b).all())

    def points_fail(p: np.ndarray) -> np.ndarray:
        return np.linalg.norm(p[:, :2] - tower[0], axis=1) < tower[1]

    plain = cooperation.lengthen(w, 700.0, 20.0, legs_clear, 10.0)
    n_plain = len(calls)
    calls.clear()
    fast = cooperation.lengthen(w, 700.0, 20.0, legs_clear, 10.0, points_fail=points_fail)
    assert plain is not None and fast is not None
    np.testing.assert_array_equal(fast[0], plain[0])
    assert fast[1] == plain[1]
    assert n_plain > 1 and len(calls) < n_plain  # rings were rejected, some without their legs


def test_a_short_path_waits_at_its_takeoff_top_instead_of_flying_a_loiter() -> None:
    """900 m and 120 m paths cannot arrive together within 4-12 m/s: the short one waits at the
    top of its takeoff column (whole seconds, the hold of that NAV_WAYPOINT), adds no length,
    and the exported items, read back by the independent validator, arrive together."""
    from gcs_planner.analysis.validate import validate
    from gcs_planner.mavlink.items import mission_items

    vs = [vehicle(1, [0, 0, 0], [900, 0, 40]), vehicle(2, [0, 150, 0], [120, 150, 40])]
    world = World((), np.array([-100.0, -100, 0]), np.array([1000.0, 300, 100]))
    m = Mission("wait", Origin(47.0, 8.0, 400.0), world, tuple(vs), FAST)
    p = plan(m, np.random.default_rng(1))
    long_, short = p.vehicles
    assert long_.start_hold_s == 0.0 and short.start_hold_s > 10.0
    assert short.start_hold_s == float(int(short.start_hold_s))
    assert short.loiter_m == 0.0 and not any("loiter" in n for n in p.notes)
    assert any("waits" in n for n in p.notes)
    for vp, v in zip(p.vehicles, vs, strict=True):
        assert model_arrival_s(vp, v) == pytest.approx(p.arrival_time_s, abs=0.01)
    items = {vp.sysid: mission_items(vp, m.vehicle(vp.sysid), m.origin) for vp in p.vehicles}
    assert any(it.param1 == short.start_hold_s for it in items[2])
    r = validate(m, items, planned_arrival_s=p.arrival_time_s)
    assert r.ok, r.violations


def test_flight_time_of_a_sloped_leg_is_its_horizontal_length_over_the_speed() -> None:
    # the cruise speed is horizontal (DO_CHANGE_SPEED sets ArduCopter's horizontal WPNAV speed):
    # SITL flew 100 m descending 33 m at 4.16 m/s in 29.5 s, which the 3-D length (106 m) over
    # the speed overstated by 1.3 s
    level = np.array([[0.0, 0, 70], [100.0, 0, 70]])
    sloped = np.array([[0.0, 0, 70], [100.0, 0, 37]])  # 33 m down at 4 m/s: 1.3 m/s < 3
    t_level = flight.arrival_time_s(level, 4.0, 5.0, 3.0)
    t_sloped = flight.arrival_time_s(sloped, 4.0, 5.0, 3.0)
    cruise_level = 100.0 / 4.0
    assert t_level - cruise_level == pytest.approx(2.0 * np.sqrt(4.0 / flight.JERK_MPS3))
    # only the ramps differ (they run along the 3-D leg, at its 3-D speed)
    assert abs(t_sloped - t_level) < 0.15
    along_m = np.hypot(100.0, 33.0)
    timed_3d_s = along_m / 4.0 + 2.0 * np.sqrt(along_m / 100.0 * 4.0 / flight.JERK_MPS3)
    assert t_sloped < timed_3d_s - 1.0


def test_flight_time_counts_steep_legs_at_the_vertical_rate() -> None:
    # 100 m level, then a 30 m descent over 10 m: at 5 m/s the descent takes 30 / 3 = 10 s, not
    # its length over the speed (6.3 s); the 72 deg corner is a stop (1 s hold and the settle),
    # and each of the two stretches between stops pays the S-curve's ramps to accelerate and
    # brake at the speed it is flown at: 2 sqrt(u / j) below a^2 / j = 6.25 m/s (4.47 s at
    # 5 m/s, not the trapezoid's 2 s), the steep leg at u = 31.6 m / 10 s = 3.16 m/s
    w = np.array([[0.0, 0, 70], [100.0, 0, 70], [110.0, 0, 40]])
    assert flight.stops(w, 5.0).tolist() == [True, True, True]
    u = np.hypot(10.0, 30.0) / 10.0
    ramps = 2.0 * np.sqrt(5.0 / flight.JERK_MPS3) + 2.0 * np.sqrt(u / flight.JERK_MPS3)
    assert flight.arrival_time_s(w, 5.0, 5.0, 3.0) == pytest.approx(
        20.0 + 10.0 + ramps + flight.STOP_HOLD_S + flight.STOP_SETTLE_S
    )
    v = flight.speed_for_time_mps(w, 45.0, 1.0, 12.0, 5.0, 3.0)
    assert flight.arrival_time_s(w, v, 5.0, 3.0, stop_speed_mps=12.0) == pytest.approx(
        45.0, rel=1e-6
    )
    # a plain length / time would have asked for 131.6 / 45 = 2.9 m/s and been late
    assert v > np.linalg.norm(np.diff(w, axis=0), axis=1).sum() / 45.0
    # out of reach: the limits
    assert flight.speed_for_time_mps(w, 12.0, 1.0, 12.0, 5.0, 3.0) == 12.0
    assert flight.speed_for_time_mps(w, 1e4, 1.0, 12.0, 5.0, 3.0) == 1.0


def test_shallow_corners_are_passed_sharp_ones_stopped_on() -> None:
    # 2 deg at 12 m/s: ArduCopter's S-curve (r = 57.6 m) cuts 0.3 r sin 1 deg = 0.30 m; 25 deg
    # 3.7 m > the 0.5 m budget (5 deg would cut 0.75 m: a stop too)
    w = np.array([[0.0, 0, 50], [200.0, 0, 50], [400.0, 6.98, 50], [489.1, 52.4, 50]])
    th = np.degrees(flight.turn_angles_rad(w))
    assert th[1] == pytest.approx(2.0, abs=0.1) and th[2] == pytest.approx(25.0, abs=0.5)
    assert flight.stops(np.array([[0.0, 0, 50], [200.0, 0, 50], [400, 17.5, 50]]), 12.0)[1]
    assert flight.stops(w, 12.0).tolist() == [True, False, True, True]
    assert flight.holds(w, 12.0).tolist() == [False, False, True, False]
    # the time is one stretch to the stop, one after it (each pays the S-curve's ramps, v / a +
    # a / j at 10 m/s), plus the hold and its settle
    t = flight.waypoint_times_s(w, 10.0, 5.0, 3.0)
    leg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    ramps = 10.0 / flight.ACCEL_MPS2 + flight.ACCEL_MPS2 / flight.JERK_MPS3
    assert t[-1] == pytest.approx(
        leg.sum() / 10.0 + 2 * ramps + flight.STOP_HOLD_S + flight.STOP_SETTLE_S
    )


def test_landing_column_is_flown_after_arrival() -> None:
    w = np.array([[0.0, 0, 0], [0.0, 0, 30], [300.0, 0, 30], [300.0, 0, 0]])
    assert flight.landing_column(w) and flight.arrival_index(w) == 2
    # takeoff (ArduCopter's, fitted to SITL): 2.5 s on the ground, then 30 m speeding up at
    # 1 m/s/s and slowing at 0.5 m/s/s, which never reaches 5 m/s (the peak v has v^2 / 2 +
    # v^2 = 30 m); then 300 m at 10 m/s on the S-curve (v / a + a / j = 6.5 s of ramps)
    peak = np.sqrt(30.0 / 1.5)
    takeoff_s = 2.5 + peak / 1.0 + peak / 0.5
    assert flight.arrival_time_s(w, 10.0, 5.0, 3.0) == pytest.approx(takeoff_s + 30.0 + 6.5)


def test_loiter_polygon_is_closed_with_exact_length_and_min_radius() -> None:
    at = np.array([10.0, 20.0, 40.0])
    ring = cooperation.loiter_polygon(at, np.array([1.0, 0.0, 0.0]), 500.0, 30.0)
    legs = np.concatenate([at[None], ring])
    assert np.linalg.norm(np.diff(legs, axis=0), axis=1).sum() == pytest.approx(500.0)
    np.testing.assert_allclose(ring[-1], at)
    centre = legs[:, :2].mean(axis=0)
    assert np.linalg.norm(legs[:, :2] - centre, axis=1).min() >= 30.0 * np.cos(np.pi / 12) - 1e-6


def test_segment_distances_match_dense_sampling() -> None:
    rng = np.random.default_rng(0)
    p0, p1, q0, q1 = (rng.uniform(-10, 10, (60, 3)) for _ in range(4))
    d = separation.segment_distances(p0, p1, q0, q1)
    t = np.linspace(0, 1, 101)
    a = p0[:, None] + t[None, :, None] * (p1 - p0)[:, None]
    b = q0[:, None] + t[None, :, None] * (q1 - q0)[:, None]
    brute = np.linalg.norm(a[:, :, None] - b[:, None], axis=-1).min(axis=(1, 2))
    assert (d <= brute + 1e-9).all() and (brute - d).max() < 0.4


def test_closest_approach_sees_time() -> None:
    """Two paths crossing at one point: 0 m apart in space, but one vehicle passes the crossing
    long before the other arrives (and then holds its goal 100 m from the crossing)."""
    a = np.array([[-100.0, 0, 50], [100.0, 0, 50]])
    b = np.array([[0.0, -1000, 50], [0.0, 100, 50]])
    assert separation.path_distance(a, b) == pytest.approx(0.0, abs=1e-9)
    d, t = separation.closest_approach(a, 10.0, b, 10.0)
    assert d == pytest.approx(100.0)
    d_same, t_same = separation.closest_approach(
        a, 10.0, np.array([[0.0, -100, 50], [0, 100, 50]]), 10.0
    )
    assert d_same == pytest.approx(0.0, abs=1e-6) and t_same == pytest.approx(10.0)


# ---- whole-team planning -------------------------------------------------------------------------


def vehicle(i: int, start, goal) -> Vehicle:
    return Vehicle(
        f"uav{i}", i, np.array(start, float), np.array(goal, float), 4.0, 12.0, 3000.0, 10.0
    )


def small_city_mission(vehicles, settings=FAST, zones=()) -> Mission:
    world = small_city_world(zones=zones)
    return Mission("t", Origin(47.0, 8.0, 400.0), world, tuple(vehicles), settings)


@pytest.fixture(scope="module")
def city_plan():
    m = small_city_mission(
        [vehicle(1, [0, 0, 0], [400, 400, 40]), vehicle(2, [400, 0, 0], [0, 400, 40])]
    )
    return m, plan(m, np.random.default_rng(m.planner.seed))


def test_plan_is_feasible_with_clearance_on_the_flown_legs(city_plan) -> None:
    m, p = city_plan
    geo = geometry_for(m, PlannerConfig(settings=m.planner))
    for vp in p.vehicles:
        assert vp.feasible
        assert vp.min_clearance_m >= m.planner.building_safety_m - 0.3
        w = vp.waypoints_m
        assert len(w) < 60
        clear = geo.buildings.segment_clearance(w[:-1], w[1:], 50.0)
        assert clear.min() >= m.planner.building_safety_m - 0.3
        np.testing.assert_allclose(w[0], m.vehicle(vp.sysid).start_m)
        np.testing.assert_allclose(w[flight.arrival_index(w)], m.vehicle(vp.sysid).goal_m)
        assert vp.length_m == pytest.approx(np.linalg.norm(np.diff(w, axis=0), axis=1).sum())
    # one arrival time, speeds within limits
    for vp in p.vehicles:
        v = m.vehicle(vp.sysid)
        assert v.speed_min_mps - 1e-9 <= vp.cruise_speed_mps <= v.speed_max_mps + 1e-9
        assert model_arrival_s(vp, v) == pytest.approx(p.arrival_time_s, abs=0.01)
    # the rule: paths apart in 3D and the vehicles apart in 4D
    assert p.min_separation_m >= m.planner.separation_m
    assert p.min_approach_4d_m >= m.planner.separation_m
    assert p.evaluations > 0 and "landmark_halving" in p.settings


def test_plan_is_deterministic_per_seed(city_plan) -> None:
    m, p = city_plan
    q = plan(m, np.random.default_rng(m.planner.seed))
    for a, b in zip(p.vehicles, q.vehicles, strict=True):
        np.testing.assert_array_equal(a.waypoints_m, b.waypoints_m)


def test_crossing_paths_are_separated() -> None:
    """Two vehicles swapping corners in an empty world, starting and ending at one altitude:
    their paths must cross in plan view; the planner keeps them separation_m apart in 3D."""
    s = PlannerSettings(
        pigeons=14,
        iterations_geomagnetic=20,
        iterations_landmark=10,
        waypoints=5,
        separation_m=20.0,
        altitude_min_m=40.0,
        altitude_max_m=90.0,
        seed=1,
    )
    vs = [vehicle(1, [0, 0, 45], [300, 300, 45]), vehicle(2, [300, 0, 45], [0, 300, 45])]
    world = World((), np.array([-100.0, -100, 0]), np.array([400.0, 400, 100]))
    m = Mission("x", Origin(47.0, 8.0, 400.0), world, tuple(vs), s)
    p = plan(m, np.random.default_rng(1))
    assert p.min_separation_m >= 20.0
    # in the empty world a climb over the other path beats going round its end: the 3D pass
    # (tests/unit/test_planning_deconflict.py has the "between" and the impossible cases)
    assert any("replanned around the other paths (in 3D" in n for n in p.notes), p.notes


def test_start_inside_a_building_is_reported() -> None:
    m = small_city_mission([vehicle(1, [0, 0, 0], [400, 400, 40])])
    b = m.world.buildings[0]
    inside = np.r_[b.footprint_m.mean(axis=0), 0.0]
    m2 = small_city_mission([vehicle(1, inside, [400, 400, 40])])
    with pytest.raises(InfeasibleMissionError, match="start") as e:
        plan(m2, np.random.default_rng(0))
    assert e.value.vehicle == "uav1"


# ---- emergency ----------------------------------------------------------------------------------


def state_at(vp, t_s: float) -> VehicleState:
    w = vp.waypoints_m
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    cum = np.r_[0.0, np.cumsum(seg)]
    s = min(t_s * vp.cruise_speed_mps, cum[-1] - 1.0)
    k = int(np.searchsorted(cum, s, side="right"))
    f = (s - cum[k - 1]) / seg[k - 1]
    d = (w[k] - w[k - 1]) / seg[k - 1]
    return VehicleState(vp.sysid, w[k - 1] + f * (w[k] - w[k - 1]), d * vp.cruise_speed_mps, k)


def test_emergency_replan_with_a_kept_vehicle_at_its_goal_not_yet_arrived(city_plan) -> None:
    # its arrival not heard yet (holding on its goal, or past its last waypoint): nothing left
    # to time, so it is coordinated like an arrived one; it made every team replan fail
    # (a zero-length path: "float division by zero" in the daemon, then stranded)
    m, p = city_plan
    states = [state_at(v, 12.0) for v in p.vehicles]
    last = p.vehicles[1]
    k = flight.arrival_index(last.waypoints_m)
    states[1] = VehicleState(last.sysid, last.waypoints_m[k].copy(), np.zeros(3), k + 1)
    w = p.vehicles[0].waypoints_m
    rem = np.concatenate([states[0].position_m[None], w[states[0].next_waypoint_index :]])
    cum = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(rem, axis=0), axis=1))]
    centre = np.array([np.interp(0.6 * cum[-1], cum, rem[:, j]) for j in range(2)])
    zone = NoFlyZone("fire", center_m=centre, radius_m=25.0, floor_m=0.0, ceiling_m=500.0)
    r = replan(m, p, states, zone, np.random.default_rng(4))
    assert 1 in r.affected and 2 not in r.affected
    assert r.plan.vehicle(1).feasible


def test_emergency_replan_avoids_a_zone_across_the_path(city_plan) -> None:
    m, p = city_plan
    vp = p.vehicles[0]
    states = [state_at(v, 12.0) for v in p.vehicles]
    # a zone across uav1's remaining path, 60% of the way along it
    w = vp.waypoints_m
    rem = np.concatenate([states[0].position_m[None], w[states[0].next_waypoint_index :]])
    cum = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(rem, axis=0), axis=1))]
    centre = np.array([np.interp(0.6 * cum[-1], cum, rem[:, k]) for k in range(2)])
    zone = NoFlyZone("fire", center_m=centre, radius_m=25.0, floor_m=0.0, ceiling_m=500.0)
    assert 1 in affected_vehicles(p, states, zone, m.planner)
    r = replan(m, p, states, zone, np.random.default_rng(4))
    assert 1 in r.affected
    new = r.plan.vehicle(1)
    np.testing.assert_allclose(new.waypoints_m[0], states[0].position_m)
    # the new start: one turning radius ahead along the course
    course = states[0].velocity_mps[:2] / np.linalg.norm(states[0].velocity_mps[:2])
    expect = states[0].position_m.copy()
    expect[:2] += m.vehicle(1).turn_radius_m * course
    np.testing.assert_allclose(r.new_start_m[1], expect, atol=1e-6)
    np.testing.assert_allclose(new.waypoints_m[1], expect, atol=1e-6)
    assert new.min_no_fly_clearance_m >= -0.3 and new.feasible
    np.testing.assert_allclose(
        new.waypoints_m[flight.arrival_index(new.waypoints_m)], m.vehicle(1).goal_m
    )
    # every vehicle: remaining path from where it is, all arriving together
    for vpn, st in zip(r.plan.vehicles, states, strict=True):
        np.testing.assert_allclose(vpn.waypoints_m[0], st.position_m)
        v = m.vehicle(vpn.sysid)
        assert model_arrival_s(vpn, v) == pytest.approx(r.plan.arrival_time_s, abs=0.01)
    assert set(r.affected) <= set(r.replanned)
    unaffected = [v for v in r.plan.vehicles if v.sysid not in r.replanned]
    for v in unaffected:
        st = states[v.sysid - 1]
        np.testing.assert_allclose(
            v.waypoints_m[1:], p.vehicle(v.sysid).waypoints_m[st.next_waypoint_index :]
        )


def test_an_affected_vehicle_is_replanned_clear_of_the_others_without_separation_rounds(
    city_plan,
) -> None:
    """``replan_clear_of_others``: the affected vehicle is planned clear of the kept vehicle's
    remaining path from the start, so the separation round the plain replan needs here (its
    new path meets uav2's) is not run, and uav2 keeps its path."""
    m, p = city_plan
    states = [state_at(v, 12.0) for v in p.vehicles]
    w = p.vehicles[0].waypoints_m
    rem = np.concatenate([states[0].position_m[None], w[states[0].next_waypoint_index :]])
    cum = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(rem, axis=0), axis=1))]
    centre = np.array([np.interp(0.3 * cum[-1], cum, rem[:, k]) for k in range(2)])
    zone = NoFlyZone("fire", center_m=centre, radius_m=25.0, floor_m=0.0, ceiling_m=500.0)

    def rounds(on: bool) -> tuple[int, object]:
        cfg = replace(PlannerConfig(settings=m.planner), replan_clear_of_others=on)
        r = replan(m, p, states, zone, np.random.default_rng(4), config=cfg)
        return sum("separation round" in n for n in r.notes), r

    plain, _ = rounds(False)
    assert plain >= 1, "the scenario should need a separation round without the option"
    n, r = rounds(True)
    assert n == 0 and r.replanned == [1], r.notes
    assert r.plan.min_separation_m >= m.planner.separation_m
    assert r.plan.vehicle(1).feasible and r.plan.vehicle(1).min_no_fly_clearance_m >= -0.3


def test_a_kept_vehicle_off_its_path_behind_a_building_is_replanned_not_sent_through_it(
    city_plan,
) -> None:
    """uav2 holds off its path (its way back was refused) where the straight leg to its next
    waypoint crosses a building; a replan for uav1's zone must not keep that leg as uav2's
    "remaining path" (a re-coordination would upload it): uav2 is replanned from there."""
    m, p = city_plan
    geo = geometry_for(m, PlannerConfig(settings=m.planner))
    w2 = p.vehicle(2).waypoints_m
    k = len(w2) - 2  # flying to the top of its landing column
    grid = np.array([[x, y, w2[k][2]] for x in range(0, 400, 10) for y in range(0, 400, 10)])
    own = geo.leg_margins(grid, grid)  # clear where it holds (capped at 1 m)
    leg = geo.leg_margins(grid, np.repeat(w2[k][None], len(grid), 0))
    ok = np.flatnonzero((own >= 0.99) & (leg < -5.0))
    mid = 0.5 * (w2[k - 1] + w2[k])
    q = grid[ok[np.argmin(np.linalg.norm(grid[ok] - mid, axis=1))]]
    states = [state_at(p.vehicles[0], 12.0), VehicleState(2, q, np.zeros(3), k)]
    w = p.vehicles[0].waypoints_m
    rem = np.concatenate([states[0].position_m[None], w[states[0].next_waypoint_index :]])
    cum = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(rem, axis=0), axis=1))]
    centre = np.array([np.interp(0.6 * cum[-1], cum, rem[:, j]) for j in range(2)])
    zone = NoFlyZone("fire", center_m=centre, radius_m=25.0, floor_m=0.0, ceiling_m=500.0)
    assert affected_vehicles(p, states, zone, m.planner) == [1]
    r = replan(m, p, states, zone, np.random.default_rng(4))
    assert 2 in r.replanned and any("uav2: the leg from where it is" in n for n in r.notes)
    new = r.plan.vehicle(2).waypoints_m
    np.testing.assert_allclose(new[0], q)
    zgeo = geometry_for(
        m.with_world(m.world.with_no_fly_zone(zone)), PlannerConfig(settings=m.planner)
    )
    assert zgeo.leg_margins(new[:-1], new[1:]).min() >= -0.3  # every leg it will fly is clear


def test_point_ahead_inside_the_zone_falls_back_closer(city_plan) -> None:
    m, p = city_plan
    states = [state_at(v, 12.0) for v in p.vehicles]
    st = states[0]
    u = st.velocity_mps[:2] / np.linalg.norm(st.velocity_mps[:2])
    r = m.vehicle(1).turn_radius_m
    zone = NoFlyZone(
        "flare",
        center_m=st.position_m[:2] + 1.6 * r * u,
        radius_m=0.5 * r,
        floor_m=0.0,
        ceiling_m=500.0,
    )
    res = replan(m, p, states, zone, np.random.default_rng(0))
    assert 1 in res.affected
    expect = st.position_m.copy()
    expect[:2] += 0.5 * r * u
    np.testing.assert_allclose(res.new_start_m[1], expect, atol=1e-6)
    assert any("not clear" in n for n in res.notes)
    assert res.plan.vehicle(1).min_no_fly_clearance_m >= -0.3


def test_a_vehicle_inside_the_zone_leaves_by_its_exit_and_that_leg_is_in_the_plan(
    city_plan,
) -> None:
    """The way out is the first leg of the replanned path (position, exit, then the path), so
    the team's separation tests count it: the daemon no longer prepends it after planning."""
    from gcs_planner.supervisor.zone_exit import exit_point, way_out_check

    m, p = city_plan
    states = [state_at(v, 12.0) for v in p.vehicles]
    st = states[0]
    u = st.velocity_mps[:2] / np.linalg.norm(st.velocity_mps[:2])
    # a zone that pops up on uav1: its centre 5 m ahead of it
    zone = NoFlyZone(
        "onto", center_m=st.position_m[:2] + 5.0 * u, radius_m=20.0, floor_m=0.0, ceiling_m=500.0
    )
    margin_m = m.planner.no_fly_margin_m + 3.0
    clear = way_out_check(m.world, zone, m.planner)
    out = exit_point(zone, st.position_m, margin_m, clear)
    assert out is not None
    r = replan(m, p, states, zone, np.random.default_rng(3), exits={1: out})
    w = r.plan.vehicle(1).waypoints_m
    np.testing.assert_allclose(w[0], st.position_m)
    np.testing.assert_allclose(w[1], out)
    np.testing.assert_allclose(r.new_start_m[1], out)
    assert any("leaves 'onto'" in n for n in r.notes)
    # the whole flights, the way out included, keep the separation rule (4d by default)
    assert r.plan.min_approach_4d_m >= m.planner.separation_m


def test_arrival_slides_to_a_late_vehicle_within_the_allowed_slide() -> None:
    """In flight the others slow down to arrive with a vehicle that cannot make the planned
    time any more (held through a replan), never more than the allowed slide later."""
    slid_arrival_s = cooperation.slid_arrival_s
    assert slid_arrival_s(100.0, [80.0, 95.0], 15.0) == 100.0  # all can make it: as planned
    assert slid_arrival_s(100.0, [80.0, 108.5], 15.0) == 108.5  # one 8.5 s late: all with it
    assert slid_arrival_s(100.0, [80.0, 140.0], 15.0) == 115.0  # at most the slide
    assert slid_arrival_s(100.0, [], 15.0) == 100.0
    assert slid_arrival_s(100.0, [130.0], float("inf")) == 130.0  # 3d rule: any
