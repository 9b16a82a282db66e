"""Corridor routes, the route frame and its slack field, on a wall of towers with one gap."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs_planner.mission.model import PlannerSettings, Vehicle
from gcs_planner.planning import corridor
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.encoding import Encoding
from gcs_planner.planning.field import SlackField
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.planner import plan_vehicle
from gcs_planner.planning.smoothing import RouteSmoother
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


def box(x0, y0, x1, y1, h) -> Building:
    return Building(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float), h)


@pytest.fixture(scope="module")
def wall() -> WorldGeometry:
    # towers above the ceiling from y = -300 to 400 at x in [180, 220], except a gap y in [100, 140]
    b = [box(180, y, 220, y + 40, 200.0) for y in range(-300, 100, 40)]
    b += [box(180, y, 220, y + 40, 200.0) for y in range(140, 400, 40)]
    world = World(tuple(b), np.array([-50.0, -300, 0]), np.array([450.0, 400, 120]))
    return WorldGeometry.build(world, building_required_m=8.0, no_fly_margin_m=5.0)


def vehicle() -> Vehicle:
    return Vehicle(
        "v", 1, np.array([0.0, 0.0, 0.0]), np.array([400.0, 0.0, 40.0]), 4.0, 12.0, 3000.0, 10.0
    )


def test_corridor_route_goes_through_the_gap_with_clear_legs(wall) -> None:
    v = vehicle()
    r = corridor.route(wall, v.start_m, v.goal_m, 100.0, 4.0, spacing_m=8.0)
    assert r is not None
    assert np.allclose(r[0, :2], v.start_m[:2]) and np.allclose(r[-1, :2], v.goal_m[:2])
    assert (wall.leg_margins(r[:-1], r[1:]) >= 0.0).all()
    crossing = r[np.argmin(np.abs(r[:, 0] - 200.0))]
    assert 100.0 < crossing[1] < 140.0 or any(100 < p[1] < 140 for p in r[1:-1])
    assert len(r) < 10


def test_route_smoother_with_zero_offsets_is_the_route(wall) -> None:
    route = np.array([[0.0, 0, 90], [200.0, 120, 90], [400.0, 0, 90]])
    sm = RouteSmoother.along(route, 7, 101)
    ctrl = np.zeros((1, 7, 3))
    ctrl[..., 2] = 90.0
    pts = sm.spline(ctrl)[0]
    seg = np.linalg.norm(np.diff(route, axis=0), axis=1).sum()
    assert np.linalg.norm(np.diff(pts, axis=0), axis=1).sum() == pytest.approx(seg, rel=1e-3)
    np.testing.assert_allclose(pts[0], route[0]) and np.testing.assert_allclose(pts[-1], route[-1])


def test_slack_field_is_a_lower_bound_and_exact_at_nodes(wall) -> None:
    route = np.array([[0.0, 120, 90], [400.0, 120, 90]])
    sm = RouteSmoother.along(route, 7, 81)
    f = SlackField.build(wall, sm.route_xy, sm.normal_xy, 30.0, 10.0, 100.0, step_m=2.0, cap_m=8.0)
    rng = np.random.default_rng(0)
    lat = rng.uniform(-30, 30, (3, 81))
    z = rng.uniform(10, 100, (3, 81))
    lb = f.lower_bound(lat, z)
    pts = np.concatenate(
        [sm.route_xy[None] + sm.normal_xy[None] * lat[..., None], z[..., None]], -1
    )
    true = np.minimum(wall.buildings.signed_distance(pts, 16.0) - 8.0, 8.0)
    assert (lb <= true + 1e-4).all()
    assert (true - lb).max() < 3.0  # the bound is tight to within about a cell diagonal
    node = f.lower_bound(np.full((1, 81), -30.0 + 2.0 * 7), np.full((1, 81), 10.0 + 2.0 * 20))
    ptn = np.concatenate([sm.route_xy + sm.normal_xy * (-16.0), np.full((81, 1), 50.0)], -1)
    exact = np.minimum(wall.buildings.signed_distance(ptn, 16.0) - 8.0, 8.0)
    np.testing.assert_allclose(node[0], exact, atol=1e-4)


def test_auto_frame_plans_through_the_gap(wall) -> None:
    v = vehicle()
    cfg = PlannerConfig(settings=S)
    res = plan_vehicle(v, v.start_m, wall, cfg, np.random.default_rng(1))
    assert res.feasible and res.leg_margin_m >= -cfg.flown_tolerance_m
    assert res.stats.get("frame_route") == 1.0
    w = res.waypoints_m
    assert (wall.buildings.segment_clearance(w[:-1], w[1:], 50.0) >= 8.0 - 0.3).all()
    # the gap detour is short: well under the 1.3 x straight line it would take to go around
    assert res.length_m < 1.3 * (400.0 + 100.0 + 60.0)


def test_line_encoding_round_trip() -> None:
    enc = Encoding(
        np.array([0.0, 0, 0]),
        np.array([300.0, 400, 50]),
        4,
        "line",
        200.0,
        10.0,
        120.0,
        30.0,
        np.array([-500.0, -500, 0]),
        np.array([800.0, 900, 150]),
        True,
        True,
        50.0,
    )
    x = np.random.default_rng(0).random((6, enc.dim))
    ctrl, clips = enc.decode(x)
    assert clips == 0 and ctrl.shape == (6, 6, 3)
    again = np.array([enc.encode(c[1:-1], takeoff_m=c[0, 2], approach_m=c[-1, 2]) for c in ctrl])
    np.testing.assert_allclose(again, x, atol=1e-9)


@pytest.mark.parametrize(("moves", "worst"), [(8, 0.083), (16, 0.028)])
def test_grid_metric_error_of_8_and_16_connected_search(moves: int, worst: float) -> None:
    """On an empty grid the cell path's length over the straight distance is at most
    1/cos(22.5 deg) with 8 moves and about 1/cos(13.3 deg) with the knight's moves too."""
    grid = corridor.FreeGrid(0.0, 0.0, 1.0, 50.0, np.ones((60, 60), dtype=bool))
    ratios = []
    for gx, gy in [(50.5, 20.5), (40.5, 15.5), (55.5, 30.5), (45.5, 45.5), (50.5, 5.5)]:
        xy = corridor.grid_route(grid, np.array([0.5, 0.5]), np.array([gx, gy]), moves)
        assert xy is not None
        length = np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()
        ratios.append(length / np.hypot(gx - 0.5, gy - 0.5))
    assert max(ratios) <= 1.0 + worst
    if moves == 8:
        assert max(ratios) > 1.028  # the 8-connected metric does reach beyond the 16's bound


def test_knight_moves_do_not_jump_over_a_blocked_cell() -> None:
    free = np.ones((5, 3), dtype=bool)
    free[1, :] = free[3, :] = False  # walls with one door each, at (1, 1) and (3, 1)
    free[1, 1] = free[3, 1] = True
    grid = corridor.FreeGrid(0.0, 0.0, 1.0, 50.0, free)
    xy = corridor.grid_route(grid, np.array([0.5, 0.5]), np.array([4.5, 2.5]), 16)
    assert xy is not None
    cells = np.floor(xy[1:-1]).astype(int)
    assert all(free[i, j] for i, j in cells)
    # every step passes only free cells: through the two doors
    assert [1, 1] in cells.tolist() and [3, 1] in cells.tolist()


def _dijkstra_length(free: np.ndarray, s: tuple, g: tuple, cell_m: float, moves: int) -> float:
    """The shortest chain's length by scipy's Dijkstra on a graph built cell by cell here (the
    reference for the compiled A*: written apart from it)."""
    from scipy.sparse import lil_matrix
    from scipy.sparse.csgraph import dijkstra

    free = free.copy()
    free[s] = free[g] = True
    nx, ny = free.shape
    steps = [(1, 0, ()), (0, 1, ()), (1, 1, ()), (1, -1, ())]
    if moves == 16:
        steps += [
            (2, 1, ((1, 0), (1, 1))),
            (1, 2, ((0, 1), (1, 1))),
            (2, -1, ((1, 0), (1, -1))),
            (1, -2, ((0, -1), (1, -1))),
        ]
    graph = lil_matrix((nx * ny, nx * ny))
    for i in range(nx):
        for j in range(ny):
            for di, dj, via in steps:
                a, b = i + di, j + dj
                if not (0 <= a < nx and 0 <= b < ny and free[i, j] and free[a, b]):
                    continue
                if all(free[i + vi, j + vj] for vi, vj in via):
                    graph[i * ny + j, a * ny + b] = cell_m * np.hypot(di, dj)
    d = dijkstra(graph.tocsr(), directed=False, indices=s[0] * ny + s[1])
    return float(d[g[0] * ny + g[1]])


@pytest.mark.parametrize("moves", [8, 16])
def test_compiled_search_finds_the_shortest_chain(moves: int) -> None:
    """The A*'s chain is a chain of free moves (knight's moves not over an occupied cell) and
    as short as scipy's Dijkstra says the shortest is; None exactly where Dijkstra finds no way."""
    from gcs_planner.planning.grid_search import shortest_cells

    rng = np.random.default_rng(11)
    found = 0
    for trial in range(30):
        free = rng.random((28, 22)) < (0.55 if trial % 3 else 0.75)
        s = (int(rng.integers(28)), int(rng.integers(22)))
        g = (int(rng.integers(28)), int(rng.integers(22)))
        want = _dijkstra_length(free, s, g, 4.0, moves)
        cells = shortest_cells(free, s, g, 4.0, moves)
        if not np.isfinite(want):
            assert cells is None
            continue
        found += 1
        assert cells is not None and tuple(cells[0]) == s and tuple(cells[-1]) == g
        steps = np.diff(cells, axis=0)
        ok = free.copy()
        ok[s] = ok[g] = True
        assert all(ok[i, j] for i, j in cells)
        for (i, j), (di, dj) in zip(cells[:-1], steps, strict=True):
            assert max(abs(di), abs(dj)) <= (2 if moves == 16 else 1)
            if max(abs(di), abs(dj)) == 2:  # a knight's move: both cells it passes are free
                assert abs(di) + abs(dj) == 3
                long_i = abs(di) == 2
                a = (i + di // 2, j) if long_i else (i, j + dj // 2)
                b = (i + di // 2, j + dj) if long_i else (i + di, j + dj // 2)
                assert ok[a] and ok[b]
        length = float(np.sum(4.0 * np.hypot(steps[:, 0], steps[:, 1])))
        assert length == pytest.approx(want, abs=1e-9)
    assert found >= 10  # the trials do reach the goal often enough to test the lengths


def test_jump_point_search_is_as_short_as_the_plain_search_on_city_grids() -> None:
    """8 moves run jump point search (``grid_search._jps``): on grids of blocks and streets
    (and scattered occupied cells) its chains are 8-connected through free cells from start to
    goal, exactly as long as the plain A*'s (itself checked against Dijkstra above), and absent
    exactly where the A* finds none."""
    from gcs_planner.planning import grid_search as gs

    rng = np.random.default_rng(0)
    found = 0
    for _ in range(150):
        nx, ny = (int(v) for v in rng.integers(20, 90, 2))
        free = np.ones((nx, ny), dtype=bool)
        for _ in range(int(rng.integers(5, 60))):
            x, y = int(rng.integers(nx)), int(rng.integers(ny))
            w, h = rng.integers(1, 12, 2)
            free[x : x + w, y : y + h] = False
        free &= rng.random((nx, ny)) > rng.choice([0.0, 0.05, 0.3])
        s = (int(rng.integers(nx)), int(rng.integers(ny)))
        g = (int(rng.integers(nx)), int(rng.integers(ny)))
        if s == g:
            continue
        grid = free.copy()
        grid[s] = grid[g] = True
        plain = gs._astar(grid, s[0], s[1], g[0], g[1], gs._TABLES[8], 3.0)
        jumps = gs._jps(grid, s[0], s[1], g[0], g[1], 3.0)
        assert (len(plain) == 0) == (len(jumps) == 0)
        if not len(plain):
            continue
        found += 1
        assert tuple(jumps[0]) == s and tuple(jumps[-1]) == g
        assert all(grid[i, j] for i, j in jumps)
        steps = np.diff(jumps, axis=0)
        assert np.abs(steps).max() <= 1 and (np.abs(steps).sum(axis=1) > 0).all()
        lengths = [float(np.hypot(*np.diff(c, axis=0).T).sum()) for c in (plain, jumps)]
        assert lengths[1] == pytest.approx(lengths[0], abs=1e-9)
    assert found > 60  # most pairs are joined: the lengths are tested often


def test_route_with_tubes_is_remembered_and_equal_to_a_fresh_search(wall) -> None:
    """With a cache, a route around another vehicle's path (searched on the open grid's graph
    with those cells closed) equals the one searched without any cache, and a repeated search
    returns the same route (a copy: the caller may change it)."""
    v = vehicle()
    tube = np.array([[100.0, -60.0, 100.0], [100.0, 60.0, 100.0]])
    kw = dict(spacing_m=8.0, tubes=[tube], tube_radius_m=6.0)
    fresh = corridor.route(wall, v.start_m, v.goal_m, 100.0, 4.0, **kw)
    cache: dict = {}
    first = corridor.route(wall, v.start_m, v.goal_m, 100.0, 4.0, cache=cache, **kw)
    assert fresh is not None and first is not None
    assert np.array_equal(first, fresh)
    first[:] = 0.0
    again = corridor.route(wall, v.start_m, v.goal_m, 100.0, 4.0, cache=cache, **kw)
    assert again is not None and np.array_equal(again, fresh)


def test_a_free_grid_with_zones_equals_the_zone_test_of_every_cell(wall) -> None:
    """The grid queries the zones only near their boxes: the same cells as testing them all."""
    from dataclasses import replace

    from gcs_planner.world.model import NoFlyZone, WindZone

    world = wall.world.with_no_fly_zone(
        NoFlyZone("z", center_m=np.array([100.0, 20.0]), radius_m=30.0, ceiling_m=500.0)
    )
    world = replace(world, wind_zones=(WindZone(np.array([320.0, -100.0]), 25.0, 30.0),))
    geo = WorldGeometry.build(world, building_required_m=8.0, no_fly_margin_m=5.0)
    grid = corridor.free_grid(geo, 90.0, 6.0)
    nx, ny = grid.free.shape
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    xy = grid.centre(ix.ravel(), iy.ravel())
    pts = np.column_stack([xy, np.full(len(xy), 90.0)])
    pad = 6.0 * np.sqrt(0.5)
    want = geo.clear_of_buildings(pts, 8.0 + pad)
    for zones in (geo.no_fly, geo.wind):
        assert zones is not None
        want &= zones.signed_distance(pts, pad + 1.0) >= pad
    np.testing.assert_array_equal(grid.free.ravel(), want)
    assert (~want & geo.clear_of_buildings(pts, 8.0 + pad)).sum() > 20  # the zones close cells


def test_open_length_bound_is_below_every_route_and_none_without_one(wall) -> None:
    """The grid search alone bounds the string-pulled route from below (with and without other
    vehicles' tubes closing cells), and says None where the free cells do not join the ends."""
    v = vehicle()
    bound = corridor.open_length_bound_m(wall, v.start_m, v.goal_m, 100.0, 4.0)
    assert bound is not None
    r = corridor.route(wall, v.start_m, v.goal_m, 100.0, 4.0, spacing_m=8.0)
    assert r is not None
    length = float(np.linalg.norm(np.diff(r[:, :2], axis=0), axis=1).sum())
    tube = np.array([[150.0, 60.0, 100.0], [250.0, 60.0, 100.0]])  # across the approach
    rt = corridor.route(
        wall, v.start_m, v.goal_m, 100.0, 4.0, spacing_m=8.0, tubes=[tube], tube_radius_m=16.0
    )
    assert rt is not None
    tubed = float(np.linalg.norm(np.diff(rt[:, :2], axis=0), axis=1).sum())
    straight = float(np.hypot(*(v.goal_m[:2] - v.start_m[:2])))
    assert straight < bound <= min(length, tubed)
    # the gap closed: no chain, so no route either
    shut = WorldGeometry.build(
        World(
            (*wall.world.buildings, box(180, 100, 220, 140, 200.0)),
            wall.world.bounds_min_m,
            wall.world.bounds_max_m,
        ),
        building_required_m=8.0,
        no_fly_margin_m=5.0,
    )
    assert corridor.open_length_bound_m(shut, v.start_m, v.goal_m, 100.0, 4.0) is None
    assert corridor.route(shut, v.start_m, v.goal_m, 100.0, 4.0, spacing_m=8.0) is None


@pytest.mark.parametrize("with_tubes", [False, True])
def test_corridor_routes_pull_only_what_can_win_and_find_the_best_two(
    with_tubes, monkeypatch
) -> None:
    """``corridor_routes`` string-pulls lazily (the grid chains bound each level's estimate);
    its routes are the two best of pulling every level that has a chain (without tubes the
    second only when its level's straight line beats the best), on the ``small`` city. (The
    8-connected search; ``any_angle_first`` makes the first route without tubes the
    any-angle one at the same level when that is shorter, the second is the same.)"""
    from pathlib import Path

    from gcs_planner.mission.loader import load_mission
    from gcs_planner.planning.vehicle_path import (
        any_angle_first,
        corridor_grid_key,
        corridor_levels,
        corridor_pad_m,
        corridor_routes,
        geometry_for,
        route_estimate_m,
    )

    m = load_mission(Path(__file__).parents[2] / "missions" / "small.yaml")
    cfg = PlannerConfig(settings=m.planner, corridor_any_angle=False)
    geo = geometry_for(m, cfg)
    _, cell = corridor_grid_key(geo, cfg)
    vs = list(m.vehicles)
    pulls: list[float] = []
    real_pull = corridor.pull
    monkeypatch.setattr(
        corridor, "pull", lambda g, xy, alt, *a: pulls.append(alt) or real_pull(g, xy, alt, *a)
    )
    skipped = 0
    for v in vs:
        tubes = [np.stack([o.start_m, o.goal_m]) for o in vs if o is not v] if with_tubes else []
        radius = m.planner.separation_m + 1.0 if with_tubes else 0.0
        pulls.clear()
        got = corridor_routes(v, v.start_m, geo, cfg, tubes, radius)
        lazy = len(pulls)
        every = []
        for level in corridor_levels(geo, cfg):
            r = corridor.route(
                geo,
                v.start_m,
                v.goal_m,
                level,
                cell,
                spacing_m=cfg.spacing_m(),
                tubes=tubes,
                tube_radius_m=radius,
                pad_m=corridor_pad_m(cell, cfg.corridor_pad_max_m),
            )
            if r is not None:
                every.append((route_estimate_m(r, v.start_m, v.goal_m, v), r))
        every.sort(key=lambda e: e[0])
        assert got, v.name
        np.testing.assert_array_equal(got[0], every[0][1])  # the best of all levels
        if with_tubes:
            assert len(got) == min(2, len(every))
            for g, (_, want) in zip(got, every, strict=False):
                np.testing.assert_array_equal(g, want)
        skipped += len(every) - lazy
        on = replace(cfg, corridor_any_angle=True)
        assert all(
            np.array_equal(a, b)
            for a, b in zip(corridor_routes(v, v.start_m, geo, on, tubes, radius), got, strict=True)
        )  # the search is the 8-connected one; the any-angle route is the route frame's
        any_angle = any_angle_first(v, v.start_m, geo, on, got, tubes, radius)
        assert len(any_angle) == len(got)
        for g, a in zip(got[1:], any_angle[1:], strict=True):
            np.testing.assert_array_equal(g, a)
        if with_tubes:
            np.testing.assert_array_equal(any_angle[0], got[0])
        else:
            assert any_angle[0][0, 2] == got[0][0, 2]  # the same level
            est = route_estimate_m(any_angle[0], v.start_m, v.goal_m, v)
            assert est <= route_estimate_m(got[0], v.start_m, v.goal_m, v)
    assert skipped > 0  # some level's route was never pulled (the test has something to say)


def test_blocked_tube_cells_are_those_near_a_tube_and_the_open_chain_is_kept_when_clear(
    wall,
) -> None:
    """``block_tubes`` closes exactly the free cells whose centre is nearer than the radius
    plus half a cell diagonal to a tube (every cell against every leg, with the planner's own
    segment distance); a chain with tubes is as long as a fresh search of the blocked grid,
    and is the open grid's own chain when the tubes keep clear of it."""
    from gcs_planner.planning.separation import segment_distances

    grid = corridor.free_grid(wall, 100.0, 4.0)
    tube = np.array([[100.0, -60.0, 90.0], [130.0, 60.0, 100.0], [300.0, 80.0, 110.0]])
    blocked = corridor.block_tubes(grid, [tube], 6.0)
    nx, ny = grid.free.shape
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    c = np.column_stack([grid.centre(ix.ravel(), iy.ravel()), np.full(nx * ny, 100.0)])
    legs = zip(tube[:-1], tube[1:], strict=True)
    d = np.min([segment_distances(c, c, a[None], b[None]) for a, b in legs], axis=0)
    want = grid.free.ravel() & ~(d < 6.0 + 4.0 * np.sqrt(0.5))
    np.testing.assert_array_equal(blocked.free.ravel(), want)
    assert (grid.free.ravel() & ~want).sum() > 50

    v = vehicle()
    open_xy = corridor.chain(wall, v.start_m, v.goal_m, 100.0, 4.0)
    assert open_xy is not None
    for t, reused in ((tube, False), (tube + [0.0, 250.0, 0.0], True)):
        got = corridor.chain(wall, v.start_m, v.goal_m, 100.0, 4.0, tubes=[t], tube_radius_m=6.0)
        fresh = corridor.grid_route(
            corridor.block_tubes(grid, [t], 6.0), v.start_m[:2], v.goal_m[:2]
        )
        assert got is not None and fresh is not None
        assert corridor.chain_length_m(got) == pytest.approx(corridor.chain_length_m(fresh))
        assert np.array_equal(got, open_xy) is reused


def test_route_loop_goes_on_when_the_caller_rejects_the_first_routes_result(wall) -> None:
    """``keep`` is the caller's own test (the paper's rule: no crossing in plan view): a result
    failing it is no reason to stop at its route, so the next route is optimised as well."""
    from gcs_planner.planning.vehicle_path import corridor_routes

    v = vehicle()
    cfg = PlannerConfig(settings=S, frame="route")
    routes = corridor_routes(v, v.start_m, wall, cfg)
    assert len(routes) == 2
    seen: list[float] = []

    def keep(res) -> bool:
        seen.append(res.length_m)
        return len(seen) > 1  # the first route's result is rejected

    res = plan_vehicle(v, v.start_m, wall, cfg, np.random.default_rng(1), routes=routes, keep=keep)
    assert len(seen) == 2 and res.stats["route_rank"] == 1.0
    plain = plan_vehicle(v, v.start_m, wall, cfg, np.random.default_rng(1), routes=routes)
    assert plain.stats["route_rank"] == 0.0  # without it the first route's result was kept


def test_the_planner_pad_opens_a_street_that_half_a_cell_diagonal_closes() -> None:
    """A 33 m street through a wall of towers, 10 m clearance, 10 m cells centred on the
    street: its centre line keeps 16.5 m, less than 10 + sqrt(1/2) x 10 = 17.1 m (half a
    diagonal: no chain, the vehicle would go round the wall) and more than 10 m plus the
    planner's pad (capped at ``CORRIDOR_PAD_MAX_M``); the route found through it keeps the
    clearance on every leg."""
    from gcs_planner.planning.vehicle_path import corridor_pad_m, corridor_route

    gap0, gap1 = 88.5, 121.5  # centred on the cell row y = 105 (the grid starts at y = -300)
    b = [box(180, y, 220, y + 40, 200.0) for y in range(-300, 60, 40)]
    b += [box(180, 60, 220, gap0, 200.0), box(180, gap1, 220, 160, 200.0)]
    b += [box(180, y, 220, y + 40, 200.0) for y in range(160, 400, 40)]
    world = World(tuple(b), np.array([-50.0, -300, 0]), np.array([450.0, 400, 120]))
    geo = WorldGeometry.build(world, building_required_m=10.0, no_fly_margin_m=5.0)
    v = vehicle()
    assert corridor.chain(geo, v.start_m, v.goal_m, 100.0, 10.0) is None  # sqrt(1/2) cell
    assert corridor.chain(geo, v.start_m, v.goal_m, 100.0, 10.0, pad_m=4.2) is not None
    pad_max = PlannerConfig().corridor_pad_max_m
    assert corridor_pad_m(10.0, pad_max) <= 16.5 - 10.0
    assert corridor_pad_m(4.0, pad_max) == pytest.approx(4.0 * np.sqrt(0.5))  # fine grids
    assert corridor_pad_m(10.0, None) == pytest.approx(10.0 * np.sqrt(0.5))

    settings = PlannerSettings(building_safety_m=10.0, altitude_min_m=10.0, altitude_max_m=100.0)
    cfg = PlannerConfig(settings=settings, corridor_cell_m=10.0)
    r = corridor_route(v, v.start_m, geo, cfg)
    assert r is not None
    assert (geo.leg_margins(r[:-1], r[1:]) >= 0.0).all()
    assert np.all(np.diff(r[:, 0]) > 0)  # no detour back: the wall is crossed once
    crossing = np.interp(200.0, r[:, 0], r[:, 1])
    assert gap0 + 10.0 <= crossing <= gap1 - 10.0


def test_in_flight_replans_search_the_uncapped_grid_and_plans_the_capped_one() -> None:
    """``for_replans(in_flight=True)`` swaps in ``inflight_corridor_pad_max_m`` (default: no
    cap, half a cell diagonal); a plan's separation replans (``for_replans()``) keep the plan's."""
    from gcs_planner.planning.vehicle_path import corridor_pad_m

    cfg = PlannerConfig()
    assert cfg.corridor_pad_max_m == 4.2 and cfg.inflight_corridor_pad_max_m is None
    assert cfg.for_replans().corridor_pad_max_m == 4.2
    flying = cfg.for_replans(in_flight=True)
    assert flying.corridor_pad_max_m is None
    assert corridor_pad_m(10.4, flying.corridor_pad_max_m) == pytest.approx(10.4 * np.sqrt(0.5))
    assert flying.for_replans().corridor_pad_max_m is None  # a round after it: still in flight
