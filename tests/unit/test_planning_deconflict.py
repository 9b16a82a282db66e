"""Separation (deconflict): the paper's corridor between the other paths, the 3D fallback, a pair
that cannot be separated in 3D (failure, or acceptance by the 4D rule when asked for), emergency
replanning that moves an unaffected vehicle, and the regressions of the review of that change."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.mission.model import Mission, PlannerSettings, Vehicle
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.deconflict import (
    Team,
    coordinate_team,
    plan_view_distance_m,
    resolve_separation,
)
from gcs_planner.planning.emergency import VehicleState, replan
from gcs_planner.planning.planner import plan
from gcs_planner.planning.vehicle_path import geometry_for, plan_vehicle
from gcs_planner.world.geodesy import Origin
from gcs_planner.world.model import Building, NoFlyZone, World

SETTINGS = PlannerSettings(
    pigeons=14,
    iterations_geomagnetic=20,
    iterations_landmark=10,
    waypoints=5,
    building_safety_m=5.0,
    separation_m=20.0,
    altitude_min_m=40.0,
    altitude_max_m=90.0,
    separation_rule="3d",
    seed=1,
)
PAPER = PlannerConfig(settings=SETTINGS, deconfliction="between")  # the paper's no-crossing rule


def vehicle(i: int, start, goal, name: str | None = None) -> Vehicle:
    return Vehicle(
        name or f"uav{i}", i, np.array(start, float), np.array(goal, float), 4.0, 12.0, 3000.0, 10.0
    )


def box(x0: float, y0: float, x1: float, y1: float, h: float) -> Building:
    return Building(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float), h)


def test_pair_on_one_side_of_a_tower_is_replanned_between_the_paths() -> None:
    """Both vehicles' own best way passes south of a tower too tall to overfly, so their paths
    meet there; the paper's rule replans one so that it keeps to its side of the other."""
    tower = box(120.0, -10.0, 180.0, 150.0, 200.0)
    world = World((tower,), np.array([-50.0, -120, 0]), np.array([350.0, 260, 100]))
    vs = [vehicle(1, [0, -30, 45], [300, -30, 45]), vehicle(2, [0, 30, 45], [300, 30, 45])]
    m = Mission("between", Origin(47.0, 8.0, 400.0), world, tuple(vs), SETTINGS)
    p = plan(m, np.random.default_rng(1), config=PAPER)
    assert any("replanned between the other paths" in n for n in p.notes), p.notes
    assert p.min_separation_m >= 20.0 and p.min_approach_4d_m >= 20.0
    # no crossing in plan view: the legs keep 20 m apart even with the altitudes ignored
    assert plan_view_distance_m(*(vp.waypoints_m for vp in p.vehicles)) >= 20.0 - 1e-6


def swap_mission(altitude_max_m: float = 50.0) -> Mission:
    """Paths that must cross in plan view (the box is too tight to go around either end); in the
    default altitude band, thinner than the separation, 3D separation is impossible."""
    s = replace(
        SETTINGS,
        pigeons=10,
        iterations_geomagnetic=10,
        iterations_landmark=5,
        waypoints=4,
        building_safety_m=10.0,
        altitude_max_m=altitude_max_m,
    )
    world = World((), np.array([-5.0, -5, 0]), np.array([305.0, 305, 100]))
    vs = [vehicle(1, [0, 0, 45], [300, 300, 45]), vehicle(2, [300, 100, 45], [100, 300, 45])]
    return Mission("swap", Origin(47.0, 8.0, 400.0), world, tuple(vs), s)


def test_paths_that_must_cross_pass_above_or_below() -> None:
    m = swap_mission(altitude_max_m=90.0)
    p = plan(m, np.random.default_rng(1))
    assert any("replanned around the other paths (in 3D" in n for n in p.notes), p.notes
    assert p.min_separation_m >= 20.0 and p.min_approach_4d_m >= 20.0
    assert plan_view_distance_m(*(vp.waypoints_m for vp in p.vehicles)) < 20.0  # they cross


def test_paths_that_cannot_be_separated_in_3d_fail_with_the_pair_named() -> None:
    m = swap_mission()
    with pytest.raises(InfeasibleMissionError, match="uav1 and uav2") as e:
        plan(m, np.random.default_rng(1))
    assert "separation_rule '4d'" in str(e.value)


def test_the_4d_rule_accepts_paths_that_timing_keeps_apart() -> None:
    m = swap_mission()
    cfg = PlannerConfig(settings=m.planner, separation_rule="4d", separation_buffer_s=0.0)
    p = plan(m, np.random.default_rng(1), config=cfg)
    assert p.min_separation_m < 20.0 <= p.min_approach_4d_m
    assert any("accepted by the 4D rule" in n for n in p.notes)


def test_shortest_pick_replans_both_and_keeps_the_shorter_team() -> None:
    tower = box(120.0, -10.0, 180.0, 150.0, 200.0)
    world = World((tower,), np.array([-50.0, -120, 0]), np.array([350.0, 260, 100]))
    vs = [vehicle(1, [0, -30, 45], [300, -30, 45]), vehicle(2, [0, 30, 45], [300, 30, 45])]
    m = Mission("between", Origin(47.0, 8.0, 400.0), world, tuple(vs), SETTINGS)

    def total(p) -> float:
        return sum(vp.length_m for vp in p.vehicles)

    paper = plan(m, np.random.default_rng(1), config=PAPER)
    both = plan(m, np.random.default_rng(1), config=replace(PAPER, separation_pick="shortest"))
    # the paper's pick is one of the two tried (same random stream up to it), so never shorter
    assert total(both) <= total(paper) + 1e-6
    assert total(both) < total(paper) - 50.0  # here: uav1 steps aside (619 m vs 711 m in all)
    assert both.evaluations > paper.evaluations
    assert both.min_separation_m >= 20.0


def test_emergency_moves_an_unaffected_vehicle_when_the_affected_one_cannot_pass() -> None:
    """Two vehicles fly north 40 m apart in a box too tight to pass behind or beyond them, in a
    band thinner than the separation. A zone pops up against uav1's west side: its only way
    round passes within 20 m of uav2's path, so (the paper: restart the cooperative planning)
    uav2 is replanned as well, from one turning radius ahead, and both keep 20 m in 3D."""
    s = replace(SETTINGS, no_fly_margin_m=5.0, altitude_max_m=50.0)
    vs = [vehicle(1, [0, 0, 45], [0, 900, 45]), vehicle(2, [40, 0, 45], [40, 900, 45])]
    world = World((), np.array([-50.0, -15, 0]), np.array([300.0, 915, 60]))
    m = Mission("squeeze", Origin(47.0, 8.0, 400.0), world, tuple(vs), s)
    p = plan(m, np.random.default_rng(1))
    states = []
    for vp in p.vehicles:  # 1 s after launch, on the straight first leg
        w = vp.waypoints_m
        u = (w[1] - w[0]) / np.linalg.norm(w[1] - w[0])
        pos = w[0] + vp.cruise_speed_mps * 1.0 * u
        states.append(VehicleState(vp.sysid, pos, vp.cruise_speed_mps * u, 1))
    zone = NoFlyZone("wall", center_m=np.array([-30.0, 450.0]), radius_m=50.0, ceiling_m=500.0)
    r = replan(m, p, states, zone, np.random.default_rng(1))
    assert r.affected == [1]
    assert r.replanned == [1, 2]
    assert r.plan.min_separation_m >= 20.0 and r.plan.min_approach_4d_m >= 20.0
    for st, vp in zip(states, r.plan.vehicles, strict=True):
        ahead = st.position_m + vehicle(1, [0, 0, 0], [0, 0, 0]).turn_radius_m * np.array(
            [0.0, 1.0, 0.0]
        )
        np.testing.assert_allclose(r.new_start_m[st.sysid], ahead, atol=1e-6)
        np.testing.assert_allclose(vp.waypoints_m[:2], [st.position_m, ahead], atol=1e-6)
        assert vp.feasible and vp.min_no_fly_clearance_m >= 0.0


# ---- regressions found in review (each failed before its fix) ---------------------------------


def test_a_path_reported_between_the_others_does_not_cross_them_in_plan_view() -> None:
    """test_planning_team.test_crossing_paths_are_separated's mission: uav1 flies straight over
    uav2's path (plan-view distance 0) and the note says 'between the other paths (in plan
    view)'."""
    vs = [
        vehicle(1, [0, 0, 45], [300, 300, 45]),
        vehicle(2, [300, 0, 45], [0, 300, 45]),
    ]
    world = World((), np.array([-100.0, -100, 0]), np.array([400.0, 400, 100]))
    m = Mission("x", Origin(47.0, 8.0, 400.0), world, tuple(vs), SETTINGS)
    p = plan(m, np.random.default_rng(1))
    assert p.min_separation_m >= 20.0
    between = [n for n in p.notes if "replanned between the other paths" in n]
    if between:
        a, b = (vp.waypoints_m for vp in p.vehicles)
        assert plan_view_distance_m(a, b) > 1.0, between  # a crossing is ~0


def test_a_4d_failure_names_the_pair_that_is_too_close_in_time() -> None:
    """a crosses b's and c's paths long after/before them (0 m in 3D, ~100 m in 4D: fine under
    the 4D rule); b and c fly side by side 15 m apart (the real 4D conflict)."""
    paths = [
        np.array([[250, -100, 45], [250, 200, 45]], float),
        np.array([[0, 0, 45], [300, 0, 45]], float),
        np.array([[0, 15, 45], [300, 15, 45]], float),
    ]
    vs = [
        vehicle(k + 1, p[0], p[-1], name=n)
        for k, (n, p) in enumerate(zip("abc", paths, strict=True))
    ]
    world = World((), np.array([-100.0, -200, 0]), np.array([400.0, 300, 100]))
    m = Mission("4d", Origin(47.0, 8.0, 400.0), world, tuple(vs), SETTINGS)
    cfg = PlannerConfig(settings=SETTINGS, separation_rule="4d", separation_buffer_s=0.0)
    geo = geometry_for(m, cfg)
    team = Team(list(vs), [None] * 3, [p.copy() for p in paths], [0.0] * 3, [])
    co = coordinate_team(team, geo, cfg)
    with pytest.raises(InfeasibleMissionError) as e:
        resolve_separation(
            team, geo, cfg, np.random.default_rng(0), None, co, replannable=[False] * 3
        )
    assert "b and c" in str(e.value), str(e.value)


def test_shortest_pick_keeps_a_preferred_replan_that_separates_the_pair() -> None:
    tower = box(120.0, -10.0, 180.0, 150.0, 200.0)
    world = World((tower,), np.array([-50.0, -120, 0]), np.array([350.0, 260, 100]))
    vs = [
        vehicle(1, [0, -30, 45], [300, -30, 45]),
        vehicle(2, [0, 30, 45], [300, 30, 45]),
    ]
    m = Mission("between", Origin(47.0, 8.0, 400.0), world, tuple(vs), SETTINGS)
    cfg = PlannerConfig(settings=SETTINGS, separation_pick="shortest")
    geo = geometry_for(m, cfg)
    rng = np.random.default_rng(1)
    res = [plan_vehicle(v, v.start_m, geo, cfg, r) for v, r in zip(vs, rng.spawn(2), strict=True)]
    team = Team(list(vs), list(res), [r.waypoints_m for r in res], [0.0, 0.0], [])
    co = coordinate_team(team, geo, cfg)
    # uav2 is the vehicle the zone affects; uav1 is not
    resolve_separation(team, geo, cfg, rng, None, co, preferred=[False, True])
    assert any(n.startswith("uav2: replanned") for n in team.notes)  # uav2's own replan worked
    assert team.replanned == {1}, team.notes


def test_route_frame_without_a_corridor_route_is_an_infeasible_mission() -> None:
    wall = box(140.0, -130.0, 160.0, 270.0, 200.0)  # across the world, above the band
    world = World((wall,), np.array([-50.0, -120, 0]), np.array([350.0, 260, 100]))
    v = vehicle(1, [0, 0, 45], [300, 0, 45])
    m = Mission("wall", Origin(47.0, 8.0, 400.0), world, (v,), SETTINGS)
    with pytest.raises(InfeasibleMissionError, match="uav1"):
        plan(m, np.random.default_rng(1), config=PlannerConfig(settings=SETTINGS, frame="route"))


# ---- prioritised planning, 3D layers and the 4D rule with its timing buffer --------------------


def _straight_team(paths, cfg):  # type: ignore[no-untyped-def]
    vs = [
        vehicle(k + 1, p[0], p[-1], name=n)
        for k, (n, p) in enumerate(zip("abcdef"[: len(paths)], paths, strict=True))
    ]
    world = World((), np.array([-100.0, -200, 0]), np.array([400.0, 300, 100]))
    m = Mission("t", Origin(47.0, 8.0, 400.0), world, tuple(vs), cfg.settings)
    geo = geometry_for(m, cfg)
    team = Team(list(vs), [None] * len(vs), [p.copy() for p in paths], [0.0] * len(vs), [])
    return team, geo, coordinate_team(team, geo, cfg)


def test_vehicles_in_no_conflict_are_never_touched_and_the_crossing_passes_above_or_below() -> None:
    """a and b cross at one height at the same moment; c flies far from both. One of a, b is
    replanned in 3D (over or under the other: no plan-view detour), c keeps its path exactly."""
    cfg = PlannerConfig(settings=SETTINGS)  # 3d rule, layers
    paths = [
        np.array([[0, 0, 45], [300, 200, 45]], float),
        np.array([[0, 200, 45], [300, 0, 45]], float),
        np.array([[0, -180, 45], [300, -180, 45]], float),
    ]
    team, geo, co = _straight_team(paths, cfg)
    _, min3, _ = resolve_separation(team, geo, cfg, np.random.default_rng(0), None, co)
    assert min3 >= 20.0
    assert len(team.replanned) == 1 and 2 not in team.replanned, team.notes
    np.testing.assert_array_equal(team.waypoints[2], paths[2])
    k = next(iter(team.replanned))
    new = team.waypoints[k]
    assert plan_view_distance_m(new, paths[1 - k]) < 1.0  # still crosses in plan view ...
    assert float(np.abs(new[:, 2] - 45.0).max()) >= 19.0  # ... above or below the other


def test_4d_buffer_accepts_a_crossing_at_different_times_and_not_within_the_buffer() -> None:
    """a crosses b's track ~20 s after b has passed (same height). With a 10 s buffer the
    crossing stands untouched; with 60 s one of them is moved and the buffered approach holds."""
    paths = [
        np.array([[250, -250, 45], [250, 200, 45]], float),
        np.array([[0, 0, 45], [300, 0, 45]], float),
    ]
    for buffer_s, moved in ((10.0, False), (60.0, True)):
        cfg = PlannerConfig(settings=SETTINGS, separation_rule="4d", separation_buffer_s=buffer_s)
        team, geo, co = _straight_team(paths, cfg)
        _, min3, min4 = resolve_separation(team, geo, cfg, np.random.default_rng(0), None, co)
        assert bool(team.replanned) == moved, (buffer_s, team.notes)
        assert min4 >= 20.0
        if not moved:
            assert min3 < 1.0 and any("accepted by the 4D rule" in n for n in team.notes)


def test_buffered_approach_is_exact_and_agrees_with_the_independent_validator() -> None:
    from gcs_planner.analysis import exact
    from gcs_planner.planning import separation

    rng = np.random.default_rng(7)
    for _ in range(40):
        wa, wb = rng.uniform(0, 100, (6, 3)), rng.uniform(0, 100, (5, 3))
        wa[2] = wa[1]  # a hold
        ta = np.cumsum(np.r_[0, rng.uniform(0.5, 10, 5)])
        tb = np.cumsum(np.r_[0, rng.uniform(0.5, 10, 4)]) + rng.uniform(-5, 5)
        for buf in (0.0, 4.0, 1e5):
            got = separation.buffered_approach(wa, ta, wb, tb, buf)
            assert got == pytest.approx(
                exact.buffered_approach_m(wa, ta, wb, tb, buf, 1e9), abs=1e-9
            )
            # dense sampling of the same motions never finds a closer pair
            s = np.linspace(ta[0] - buf - 1, max(ta[-1], tb[-1]) + buf + 1, 600)
            pa = np.stack([np.interp(s, ta, wa[:, k]) for k in range(3)], -1)
            for shift in np.linspace(-min(buf, 60), min(buf, 60), 9):
                pb = np.stack([np.interp(s + shift, tb, wb[:, k]) for k in range(3)], -1)
                assert got <= float(np.linalg.norm(pa - pb, axis=1).min()) + 1e-9
        assert separation.buffered_approach(wa, ta, wb, tb, 1e5) == pytest.approx(
            separation.path_distance(wa, wb), abs=1e-9
        )


@pytest.mark.parametrize("frame", ["line", "route"])
def test_a_goal_inside_another_paths_tube_is_refused_without_a_search(frame: str) -> None:
    """A tube through the goal makes every pigeon infeasible (the goal is a sample of every
    path): ``PathCost.ends_blocked`` says so, and the replan spends only its initial swarm."""
    from gcs_planner.planning.geometry import WorldGeometry
    from gcs_planner.planning.single import build_cost, optimise

    s = PlannerSettings(pigeons=8, iterations_geomagnetic=6, iterations_landmark=3, waypoints=4)
    cfg = replace(PlannerConfig(settings=s), frame=frame)
    world = World((), np.array([-100.0, -100, 0]), np.array([700.0, 400, 150]))
    geo = WorldGeometry.build(world, building_required_m=5.0, no_fly_margin_m=5.0)
    v = Vehicle("v", 1, np.zeros(3), np.array([500.0, 0, 40]), 4.0, 12.0, 3000.0, 10.0)
    route = np.array([[0.0, 0, 60], [500.0, 0, 60]]) if frame == "route" else None
    through = [np.array([[500.0, -200, 45], [500.0, 200, 45]])]  # 5 m above the goal
    away = [np.array([[250.0, 300, 45], [260.0, 380, 45]])]
    kind = None if frame == "line" else "route"
    blocked = build_cost(
        v,
        v.start_m,
        v.goal_m,
        geo,
        cfg,
        tubes=through,
        tube_radius_m=11.0,
        frame=kind,
        route_m=route,
    )
    assert blocked.ends_blocked
    x = np.random.default_rng(0).random((40, blocked.encoding.dim))
    ev = blocked.evaluate(x)
    assert not ev.feasible.any() and (ev.parts["separation"] > 0).all()
    res = optimise(blocked, cfg, np.random.default_rng(1))
    assert res.stats["ends_blocked"] == 1.0 and not res.feasible
    assert res.evaluations == s.pigeons
    clear = build_cost(
        v, v.start_m, v.goal_m, geo, cfg, tubes=away, tube_radius_m=11.0, frame=kind, route_m=route
    )
    assert not clear.ends_blocked


def test_a_replan_whose_spline_misses_is_kept_only_when_its_flown_legs_pass() -> None:
    """``legs_pass``: the vehicle flies the legs, so a separation replan whose spline the small
    replan budget left through a roof is kept when the legs keep clear (the caller tests their
    clearance) and apart from the tubes, within the climb limit; never for a violation the legs
    are not tested on (the altitude band), a leg near a tube or a leg too steep."""
    from gcs_planner.planning.vehicle_path import legs_pass

    world = World((), np.array([-100.0, -100, 0]), np.array([700.0, 400, 150]))
    geo = geometry_for(Mission("m", Origin(47.0, 8.0, 400.0), world, (), SETTINGS), PAPER)
    v = Vehicle("v", 1, np.array([0.0, 0, 50]), np.array([500.0, 0, 50]), 4.0, 12.0, 3000.0, 10.0)
    res = plan_vehicle(v, v.start_m, geo, PAPER, np.random.default_rng(1))
    assert res.feasible

    def missing(part: str, **kw: object) -> object:
        parts = {k: np.zeros(1) for k in res.evaluation.parts} | {part: np.ones(1)}
        return replace(res, evaluation=replace(res.evaluation, parts=parts), **kw)

    far = [np.array([[250.0, 300, 50], [260.0, 380, 50]])]
    assert legs_pass(missing("buildings"), far, 21.0)  # type: ignore[arg-type]
    assert legs_pass(missing("separation"), far, 21.0)  # type: ignore[arg-type]
    assert not legs_pass(missing("altitude"), far, 21.0)  # type: ignore[arg-type]
    near = [np.array([[250.0, 25, 50], [260.0, 80, 50]])]  # 25 m off the line, 20 m needed
    assert legs_pass(missing("buildings"), near, 21.0)  # type: ignore[arg-type]
    assert not legs_pass(missing("buildings"), near, 30.0)  # type: ignore[arg-type]
    steep = np.array([[0.0, 0, 50], [10.0, 0, 90], [500.0, 0, 50]])  # 76 deg up
    assert not legs_pass(missing("buildings", waypoints_m=steep), far, 21.0)  # type: ignore[arg-type]


def _short_beside_long(buildings):  # type: ignore[no-untyped-def]
    """A 300 m path beside one of 1300 m (4-12 m/s: speeds alone cannot bring them together),
    airborne, no start holds: (short, long, vehicles, config, geometry, a new team each call)."""
    short = np.array([[0.0, 0, 30], [300.0, 0, 30]])
    long_ = np.array([[0.0, 150, 30], [1300.0, 150, 30]])
    vs = [vehicle(1, short[0], short[-1]), vehicle(2, long_[0], long_[-1])]
    cfg = replace(PlannerConfig(settings=SETTINGS), start_hold_max_s=0.0)
    world = World(tuple(buildings), np.array([-100.0, -100, 0]), np.array([1500.0, 300, 150]))
    geo = geometry_for(Mission("pair", Origin(47.0, 8.0, 400.0), world, tuple(vs), SETTINGS), cfg)

    def team() -> Team:
        return Team(list(vs), [None, None], [short.copy(), long_.copy()], [0.0, 0.0], [])

    return short, long_, vs, cfg, geo, team


def test_in_flight_a_vehicle_no_loiter_fits_arrives_early_instead_of_failing_the_replan() -> None:
    """A short path in a street canyon (no loiter of at least the turn radius is clear) beside a
    path four times longer: speeds alone cannot bring them together (4-12 m/s). A plan fails,
    naming the loiter; an in-flight replan (``arrive_early_if_no_loiter``, as ``emergency.replan``
    sets it) keeps both paths, flies the short one at its lowest speed and says how early."""
    from gcs_planner.planning import flight

    walls = (box(-50.0, 16.0, 400.0, 40.0, 100.0), box(-50.0, -40.0, 400.0, -16.0, 100.0))
    short, long_, vs, cfg, geo, team = _short_beside_long(walls)

    with pytest.raises(InfeasibleMissionError, match="no clear loiter"):
        coordinate_team(team(), geo, cfg)
    t = team()
    co = coordinate_team(t, geo, replace(cfg, arrive_early_if_no_loiter=True))
    assert np.array_equal(t.waypoints[0], short) and t.loiter == [0.0, 0.0]
    assert co.speeds_mps == pytest.approx((4.0, 12.0))
    t_long = flight.arrival_time_s(long_, 12.0, vs[1].climb_rate_mps, vs[1].descent_rate_mps)
    assert co.arrival_time_s == pytest.approx(t_long)
    t_short = flight.arrival_time_s(
        short, 4.0, vs[0].climb_rate_mps, vs[0].descent_rate_mps, stop_speed_mps=12.0
    )
    (note,) = [n for n in t.notes if "before the others" in n]
    assert note.startswith("uav1: arrives ") and f"{co.arrival_time_s - t_short:.0f} s" in note


def test_in_flight_loiters_that_do_not_bring_the_team_together_give_way_to_early_arrival(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Every loiter that fits falls short of the window (seen on paper at 30 % loss: "cannot
    coordinate arrival times after lengthening", the replan failing seed after seed): in flight
    the paths are kept without loiters and the short one arrives early, said so; a plan before
    flight still fails."""
    from gcs_planner.planning import cooperation

    short, _, vs, cfg, geo, team = _short_beside_long(())

    def too_short(w, extra_m, *a, **k):  # type: ignore[no-untyped-def]
        # a 2 m dog-leg: clear, and far shorter than asked for
        mid = 0.5 * (w[0] + w[-1]) + np.array([0.0, 1.0, 0.0])
        return np.array([w[0], mid, w[-1]]), 0

    monkeypatch.setattr(cooperation, "lengthen", too_short)

    with pytest.raises(InfeasibleMissionError, match="cannot coordinate arrival times"):
        coordinate_team(team(), geo, cfg)
    t = team()
    co = coordinate_team(t, geo, replace(cfg, arrive_early_if_no_loiter=True))
    assert np.array_equal(t.waypoints[0], short) and t.loiter == [0.0, 0.0] and not t.unloitered
    assert co.speeds_mps == pytest.approx((4.0, 12.0))
    assert [n for n in t.notes if "loiter of" in n] == []  # no stale notes of the attempts
    (note,) = [n for n in t.notes if "before the others" in n]
    assert note.startswith("uav1: arrives ") and "no loiter that fits" in note


def _open_pair(length_m: float, vmax_short_mps: float = 12.0):  # type: ignore[no-untyped-def]
    """A 300 m path 600 m beside a long one in an open city (every loiter is clear)."""
    short = np.array([[0.0, 0, 60], [300.0, 0, 60]])
    long_ = np.array([[0.0, 600, 60], [length_m, 600, 60]])
    vs = [
        replace(vehicle(1, short[0], short[-1]), speed_max_mps=vmax_short_mps),
        vehicle(2, long_[0], long_[-1]),
    ]
    cfg = replace(
        PlannerConfig(settings=SETTINGS), start_hold_max_s=0.0, arrive_early_if_no_loiter=True
    )
    world = World((), np.array([-600.0, -600, 0]), np.array([length_m + 200.0, 1200, 150]))
    geo = geometry_for(Mission("pair", Origin(47.0, 8.0, 400.0), world, tuple(vs), SETTINGS), cfg)
    team = Team(list(vs), [None, None], [short.copy(), long_.copy()], [0.0, 0.0], [])
    return vs, cfg, geo, team


def test_a_loiter_is_sized_by_the_time_it_adds_not_by_its_length_at_the_lowest_speed() -> None:
    """A loiter's corners are stops: flown at a fraction of the lowest speed, one sized as the
    time to lose times that speed (816 m here) made the team arrive 389 s in, the long path
    slowed from its 257 s. Sized by the model's time it adds (371 m): 305 s, all together."""
    from gcs_planner.planning import flight

    vs, cfg, geo, t = _open_pair(3000.0)
    co = coordinate_team(t, geo, cfg)
    assert t.loiter[0] > 0.0 and t.loiter[1] == 0.0
    t_fast = flight.arrival_time_s(t.waypoints[1], 12.0, 5.0, 3.0, stop_speed_mps=12.0)
    assert co.arrival_time_s < 1.25 * t_fast, (co.arrival_time_s, t_fast)  # 305 / 257
    for w, v, s in zip(t.waypoints, vs, co.speeds_mps, strict=True):
        arrival = flight.arrival_time_s(
            w, s, v.climb_rate_mps, v.descent_rate_mps, stop_speed_mps=v.speed_max_mps
        )
        assert arrival == pytest.approx(co.arrival_time_s, abs=0.5)


def test_in_flight_a_loiter_later_than_the_others_can_wait_is_refused() -> None:
    """At 20 m/s the smallest loiter ring is a 1,027 m lap flown stop-and-go (paper at 10 %
    loss: a 2,670 m loiter to lose 56 s moved the team's arrival 800 s later, and a third
    vehicle still arrived 576 s early). One that makes its vehicle later even at its top speed
    than the others can wait at their lowest is refused: it arrives early, and says why."""
    from gcs_planner.planning import flight

    vs, cfg, geo, t = _open_pair(1300.0, vmax_short_mps=20.0)
    co = coordinate_team(t, geo, cfg)
    assert t.loiter == [0.0, 0.0]
    t_fast = flight.arrival_time_s(t.waypoints[1], 12.0, 5.0, 3.0, stop_speed_mps=12.0)
    assert co.arrival_time_s == pytest.approx(t_fast)
    (note,) = [n for n in t.notes if "before the others" in n]
    assert note.startswith("uav1: arrives ") and "would make it too late" in note
