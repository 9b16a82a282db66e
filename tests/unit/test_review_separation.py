"""Review of the separation change (issue 3): regressions for the defects the review found (each
failed before its fix)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.mission.model import Mission, PlannerSettings, Vehicle
from gcs_planner.planning import separation
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.deconflict import Team, coordinate_team, resolve_separation
from gcs_planner.planning.planner import plan
from gcs_planner.planning.vehicle_path import geometry_for, plan_vehicle
from gcs_planner.world.geodesy import Origin
from gcs_planner.world.model import Building, World

SETTINGS = PlannerSettings(
    pigeons=14,
    iterations_geomagnetic=20,
    iterations_landmark=10,
    waypoints=5,
    building_safety_m=5.0,
    separation_m=20.0,
    altitude_min_m=40.0,
    altitude_max_m=90.0,
    seed=1,
)


def vehicle(name: str, sysid: int, start, goal) -> Vehicle:
    return Vehicle(
        name, sysid, np.array(start, float), np.array(goal, float), 4.0, 12.0, 3000.0, 10.0
    )


def box(x0: float, y0: float, x1: float, y1: float, h: float) -> Building:
    return Building(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float), h)


def plan_view_distance(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.array(a, float), np.array(b, float)
    a[:, 2] = b[:, 2] = 0.0
    return separation.path_distance(a, b)


def test_a_path_reported_between_the_others_does_not_cross_them_in_plan_view() -> None:
    """test_planning_team.test_crossing_paths_are_separated's mission: uav1 flies straight over
    uav2's path (plan-view distance 0) and the note says 'between the other paths (in plan
    view)'."""
    vs = [
        vehicle("uav1", 1, [0, 0, 45], [300, 300, 45]),
        vehicle("uav2", 2, [300, 0, 45], [0, 300, 45]),
    ]
    world = World((), np.array([-100.0, -100, 0]), np.array([400.0, 400, 100]))
    m = Mission("x", Origin(47.0, 8.0, 400.0), world, tuple(vs), SETTINGS)
    p = plan(m, np.random.default_rng(1))
    assert p.min_separation_m >= 20.0
    between = [n for n in p.notes if "replanned between the other paths" in n]
    if between:
        a, b = (vp.waypoints_m for vp in p.vehicles)
        assert plan_view_distance(a, b) > 1.0, between  # a crossing is ~0


def test_a_4d_failure_names_the_pair_that_is_too_close_in_time() -> None:
    """a crosses b's and c's paths long after/before them (0 m in 3D, ~100 m in 4D: fine under
    the 4D rule); b and c fly side by side 15 m apart (the real 4D conflict)."""
    paths = [
        np.array([[250, -100, 45], [250, 200, 45]], float),
        np.array([[0, 0, 45], [300, 0, 45]], float),
        np.array([[0, 15, 45], [300, 15, 45]], float),
    ]
    vs = [vehicle(n, k + 1, p[0], p[-1]) for k, (n, p) in enumerate(zip("abc", paths, strict=True))]
    world = World((), np.array([-100.0, -200, 0]), np.array([400.0, 300, 100]))
    m = Mission("4d", Origin(47.0, 8.0, 400.0), world, tuple(vs), SETTINGS)
    cfg = PlannerConfig(settings=SETTINGS, separation_rule="4d")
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
        vehicle("uav1", 1, [0, -30, 45], [300, -30, 45]),
        vehicle("uav2", 2, [0, 30, 45], [300, 30, 45]),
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
    v = vehicle("uav1", 1, [0, 0, 45], [300, 0, 45])
    m = Mission("wall", Origin(47.0, 8.0, 400.0), world, (v,), SETTINGS)
    with pytest.raises(InfeasibleMissionError, match="uav1"):
        plan(m, np.random.default_rng(1), config=PlannerConfig(settings=SETTINGS, frame="route"))
