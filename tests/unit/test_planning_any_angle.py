"""The any-angle corridor search (``grid_search.ANY_ANGLE``, lazy Theta*) and its use for a
plan's first corridor route (``PlannerConfig.corridor_any_angle``)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.mission.model import PlannerSettings, Vehicle
from gcs_planner.planning import corridor
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.flown import tube_margins
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.grid_search import ANY_ANGLE, shortest_cells
from gcs_planner.planning.vehicle_path import (
    any_angle_first,
    corridor_route,
    corridor_routes,
    plan_vehicle,
)
from gcs_planner.world.model import Building, World

S = PlannerSettings(
    pigeons=14,
    iterations_geomagnetic=15,
    iterations_landmark=8,
    waypoints=5,
    building_safety_m=8.0,
    altitude_min_m=10.0,
    altitude_max_m=100.0,
    seed=2,
)


def box(x0: float, y0: float, x1: float, y1: float, h: float) -> Building:
    return Building(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float), h)


def chain_m(cells: np.ndarray, cell_m: float = 1.0) -> float:
    return float(np.linalg.norm(np.diff(cells.astype(float), axis=0), axis=1).sum()) * cell_m


def crosses_free_cells_only(free: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Every cell the straight line between the centres of cells ``a`` and ``b`` enters is
    free (sampled finely, off the cell corners)."""
    t = np.linspace(0.0, 1.0, 4001)[1:-1]
    pts = (a + 0.5)[None] + t[:, None] * (b - a)[None]
    cells = np.floor(pts).astype(int)
    return bool(free[cells[:, 0], cells[:, 1]].all())


def test_on_open_ground_the_any_angle_chain_is_the_straight_line() -> None:
    free = np.ones((60, 40), dtype=bool)
    cells = shortest_cells(free, (0, 0), (50, 20), 1.0, ANY_ANGLE)
    assert cells is not None
    assert cells.tolist() == [[0, 0], [50, 20]]
    eight = shortest_cells(free, (0, 0), (50, 20), 1.0, 8)
    assert eight is not None
    assert chain_m(eight) == pytest.approx(30 + 20 * np.sqrt(2.0))  # the octile length
    assert chain_m(cells) == pytest.approx(np.hypot(50, 20))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_any_angle_legs_cross_free_cells_and_are_no_longer_than_the_8_chain(seed: int) -> None:
    rng = np.random.default_rng(seed)
    free = rng.random((70, 70)) > 0.3
    start, goal = (2, 3), (66, 60)
    cells = shortest_cells(free, start, goal, 1.0, ANY_ANGLE)
    eight = shortest_cells(free, start, goal, 1.0, 8)
    assert (cells is None) == (eight is None)
    if cells is None:
        return
    grid = free.copy()
    grid[start] = grid[goal] = True
    assert tuple(cells[0]) == start and tuple(cells[-1]) == goal
    for a, b in zip(cells[:-1], cells[1:], strict=True):
        assert crosses_free_cells_only(grid, a, b)
    assert chain_m(cells) <= chain_m(eight) + 1e-9
    assert chain_m(cells) >= np.hypot(goal[0] - start[0], goal[1] - start[1]) - 1e-9


def test_no_any_angle_chain_where_the_free_cells_do_not_join_the_ends() -> None:
    free = np.ones((30, 30), dtype=bool)
    free[15, :] = False
    assert shortest_cells(free, (2, 2), (28, 28), 1.0, ANY_ANGLE) is None


@pytest.fixture(scope="module")
def low_wall() -> WorldGeometry:
    """A tower wall across the way, below the straight line from (0, 0) to (400, 160): the
    8-connected chain runs along the grid's axis and diagonal below it (a staircase whose
    string-pulled route keeps its corner), the straight line passes just above."""
    world = World(
        (box(120, 20, 240, 40, 200.0),), np.array([-50.0, -150, 0]), np.array([450.0, 310, 120])
    )
    return WorldGeometry.build(world, building_required_m=8.0, no_fly_margin_m=5.0)


def vehicle() -> Vehicle:
    return Vehicle(
        "v", 1, np.array([0.0, 0.0, 0.0]), np.array([400.0, 160.0, 40.0]), 4.0, 12.0, 3000.0, 10.0
    )


def plan_m(route: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(route[:, :2], axis=0), axis=1).sum())


def test_the_first_corridor_route_is_the_any_angle_one_and_keeps_the_clearance(low_wall) -> None:
    v = vehicle()
    off = PlannerConfig(settings=S, corridor_cell_m=4.0, corridor_any_angle=False)
    on = PlannerConfig(settings=S, corridor_cell_m=4.0, corridor_any_angle=True)
    assert on.corridor_any_angle
    low_wall.route_cache.clear()
    r8 = corridor_route(v, v.start_m, low_wall, off)
    assert r8 is not None
    assert any_angle_first(v, v.start_m, low_wall, off, [r8])[0] is r8  # off: as it was
    low_wall.route_cache.clear()
    routes = corridor_routes(v, v.start_m, low_wall, on)
    assert np.array_equal(routes[0], r8)  # the search itself is the 8-connected one
    ra = any_angle_first(v, v.start_m, low_wall, on, routes)[0]
    straight = float(np.hypot(400.0, 160.0))
    assert plan_m(r8) > 1.05 * straight  # the staircase's corner
    assert plan_m(ra) < 1.01 * straight
    assert plan_m(ra) < plan_m(r8) - 20.0
    # safety: every leg is clear by the exact test (the string pulling's own margin too)
    assert (low_wall.leg_margins(ra[:-1], ra[1:]) >= 0.0).all()
    assert np.allclose(ra[0, :2], v.start_m[:2]) and np.allclose(ra[-1, :2], v.goal_m[:2])


def test_a_line_frame_plan_searches_no_any_angle_route(low_wall, monkeypatch) -> None:
    """The any-angle search is for the route frame only: a line-frame plan (its corridor
    routes only seed it) costs no Theta* search."""
    import gcs_planner.planning.vehicle_path as vp

    calls: list[int] = []
    real = vp.any_angle_first
    monkeypatch.setattr(vp, "any_angle_first", lambda *a, **k: calls.append(1) or real(*a, **k))
    v = vehicle()
    for frame, want in (("line", 0), ("route", 1)):
        calls.clear()
        cfg = PlannerConfig(settings=S, corridor_cell_m=4.0, frame=frame)
        vp.plan_vehicle(v, v.start_m, low_wall, cfg, np.random.default_rng(3))
        assert len(calls) == want


def test_a_planned_path_along_the_any_angle_route_is_flyable_and_shorter(low_wall) -> None:
    v = vehicle()
    got = {}
    for on in (False, True):
        cfg = PlannerConfig(settings=S, corridor_cell_m=4.0, frame="route", corridor_any_angle=on)
        low_wall.route_cache.clear()
        res = plan_vehicle(v, v.start_m, low_wall, cfg, np.random.default_rng(3))
        assert res.feasible
        w = res.waypoints_m
        assert (low_wall.leg_margins(w[:-1], w[1:]) >= -cfg.flown_tolerance_m).all()
        assert np.allclose(w[1, :2], v.start_m[:2])  # the takeoff column stays vertical
        got[on] = res.length_m
    assert got[True] < got[False] - 10.0


def test_separation_replans_and_in_flight_replans_keep_the_8_connected_search(low_wall) -> None:
    v = vehicle()
    cfg = PlannerConfig(settings=S, corridor_cell_m=4.0, corridor_any_angle=True)
    assert cfg.for_replans().corridor_any_angle
    assert not cfg.for_replans(in_flight=True).corridor_any_angle
    tube = np.array([[0.0, 200.0, 60.0], [400.0, 300.0, 60.0]])
    low_wall.route_cache.clear()
    plain = corridor_routes(v, v.start_m, low_wall, cfg, [tube], 20.0)
    kept = any_angle_first(v, v.start_m, low_wall, cfg, plain, [tube], 20.0)
    assert len(kept) == len(plain)
    for a, b in zip(kept, plain, strict=True):
        assert a is b
    # the option: the separation replan's first route any-angle too, clear of the tube
    sep = PlannerConfig(
        settings=S, corridor_cell_m=4.0, corridor_any_angle=True, separation_any_angle=True
    )
    got = any_angle_first(v, v.start_m, low_wall, sep, plain, [tube], 20.0)
    assert plan_m(got[0]) < plan_m(plain[0]) - 20.0
    apart = tube_margins([tube], 20.0)
    assert apart is not None and (apart(got[0][:-1], got[0][1:]) >= 0.0).all()


def test_the_tube_test_of_an_any_angle_chain_looks_between_its_turning_cells() -> None:
    world = World((), np.array([0.0, 0.0, 0.0]), np.array([200.0, 200.0, 120.0]))
    geo = WorldGeometry.build(world, building_required_m=8.0, no_fly_margin_m=5.0)
    grid = corridor.free_grid(geo, 50.0, 4.0)
    xy = np.array([[2.0, 2.0], [198.0, 198.0]])  # two turning cells, nothing between them
    crossing = [np.array([[0.0, 200.0, 50.0], [200.0, 0.0, 50.0]])]
    assert not corridor._clear_of_tubes(grid, xy, crossing, 10.0)
    apart = [np.array([[0.0, 200.0, 50.0], [40.0, 160.0, 50.0]])]
    assert corridor._clear_of_tubes(grid, xy, apart, 10.0)
