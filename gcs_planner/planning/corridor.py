"""PURE corridor routes: a coarse grid search that finds *a* clear way through a dense city.

A smooth path of D waypoints across a city whose towers reach above the altitude band cannot weave
through the gaps, and a random swarm rarely finds the one corridor that is open. So, before
optimising, the planner looks for a corridor: at one altitude (the top of the band by default,
where the fewest buildings are in the way), cells of a horizontal grid are free when their centre
is at least ``required + pad`` from every building (exact 3D signed distance; the pad is half a
cell diagonal, the planner's capped at a few metres: ``vehicle_path.corridor_pad_m``), from
the grown no-fly zones and from the wind cylinders; the shortest chain of 8-connected free cells
(``grid_search``, a compiled A*) gives a route, which is string-pulled to straight legs that pass
the exact leg test.

Those routes are used in two ways (``PlannerConfig.frame``, ``init``): as seeds of the line-frame
swarm, and as the reference line of the ``route`` frame, in which the pigeons' D waypoints are
lateral and vertical offsets from the route instead of from the straight start -> goal line.
This is not in the paper; it is our answer to its "dense obstacles, narrow space" (docs/algorithm.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning import limits
from gcs_planner.planning.cost import sampling_margin
from gcs_planner.planning.flown import select_legs, tube_margins
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.grid_search import (
    cells_near_segments,
    close_near_segments,
    shortest_cells,
)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class FreeGrid:
    x0: float
    y0: float
    cell_m: float
    altitude_m: float
    free: NDArray[np.bool_]  # (nx, ny)

    def centre(self, ix: NDArray[np.int64], iy: NDArray[np.int64]) -> FloatArray:
        return np.stack(
            [self.x0 + (ix + 0.5) * self.cell_m, self.y0 + (iy + 0.5) * self.cell_m], -1
        )

    def index(self, xy: FloatArray) -> tuple[int, int]:
        nx, ny = self.free.shape
        ix = int(np.clip((xy[0] - self.x0) // self.cell_m, 0, nx - 1))
        iy = int(np.clip((xy[1] - self.y0) // self.cell_m, 0, ny - 1))
        return ix, iy


def free_grid(
    geometry: WorldGeometry, altitude_m: float, cell_m: float, pad_m: float | None = None
) -> FreeGrid:
    """The free cells at one altitude over the world's bounds (see module docstring)."""
    w = geometry.world
    lo = np.asarray(w.bounds_min_m[:2], dtype=float)
    hi = np.asarray(w.bounds_max_m[:2], dtype=float)
    cells = np.maximum(np.ceil((hi - lo) / cell_m), 1)
    limits.check_grid(float(cells[0]), float(cells[1]), "the corridor grid")
    nx, ny = (int(v) for v in cells)

    grid = FreeGrid(
        float(lo[0]), float(lo[1]), float(cell_m), float(altitude_m), np.zeros((0, 0), dtype=bool)
    )

    def at_altitude(ix: NDArray[np.int64], iy: NDArray[np.int64]) -> FloatArray:
        """The centres (N, 3) of cells ``(ix, iy)``, at the grid's altitude."""
        return np.column_stack([grid.centre(ix, iy), np.full(len(ix), altitude_m)])

    def centres() -> FloatArray:
        """Every cell's centre (nx * ny, 3), row-major."""
        ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        return at_altitude(ix.ravel(), iy.ravel())

    pad = cell_m * math.sqrt(2.0) / 2.0 if pad_m is None else float(pad_m)
    need = geometry.building_required_m + pad
    key = ("free_grid", *lo.tolist(), *hi.tolist(), float(cell_m), float(altitude_m))
    # remembered per world (zones vary): the cells are built only when it is not
    ok = geometry.clear_of_buildings(centres, need, key).reshape(nx, ny)
    # the zones are a handful of prisms: only the cells whose centre lies in one's bounding
    # box grown by ``pad`` are queried (the others are farther than ``pad`` from every zone,
    # hence clear: ``PrismSet.may_be_within``'s answer, as index ranges of the grid)
    for zones, hard in ((geometry.no_fly, True), (geometry.wind, geometry.wind_hard)):
        if zones is None or not hard:
            continue
        for x0, x1, y0, y1, z0, z1 in zones.boxes_within(pad):
            if not z0 <= altitude_m <= z1:
                continue
            # a superset of the cells whose centre is in [x0, x1] x [y0, y1]
            i0 = max(int(math.floor((x0 - lo[0]) / cell_m - 0.5)), 0)
            i1 = min(int(math.ceil((x1 - lo[0]) / cell_m - 0.5)) + 1, nx)
            j0 = max(int(math.floor((y0 - lo[1]) / cell_m - 0.5)), 0)
            j1 = min(int(math.ceil((y1 - lo[1]) / cell_m - 0.5)) + 1, ny)
            if i0 >= i1 or j0 >= j1:
                continue
            ii, jj = np.nonzero(ok[i0:i1, j0:j1])
            if ii.size:
                pts = at_altitude(i0 + ii, j0 + jj)
                ok[i0 + ii, j0 + jj] = zones.signed_distance(pts, pad + 1.0) >= pad
    return replace(grid, free=ok)


def grid_route(
    grid: FreeGrid, start_xy: FloatArray, goal_xy: FloatArray, moves: int = 8
) -> FloatArray | None:
    """Cell-centre polyline (K, 2) from start to goal through free cells, or None. The end
    cells are always searchable (their legs are checked exactly by the caller); ``moves``: 8,
    or 16 with the knight's moves (``grid_search``; the 16 bring the grid metric within 2.7 %
    of the Euclidean one, the 8 within 8.2 %), or ``grid_search.ANY_ANGLE`` (the turning cells
    of an any-angle chain: straight lines through free cells between them)."""
    s, g = grid.index(start_xy), grid.index(goal_xy)
    cells = shortest_cells(grid.free, s, g, grid.cell_m, moves)
    if cells is None:
        return None
    xy = grid.centre(cells[:, 0], cells[:, 1])
    xy[0], xy[-1] = start_xy, goal_xy
    return xy


def _tube_segments(tubes: Sequence[FloatArray]) -> tuple[FloatArray, FloatArray]:
    legs = [np.asarray(t, dtype=float) for t in tubes if len(t) > 1]
    if not legs:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.concatenate([t[:-1] for t in legs]), np.concatenate([t[1:] for t in legs])


def _tube_reach_m(grid: FreeGrid, radius_m: float) -> float:
    return radius_m + grid.cell_m * math.sqrt(2.0) / 2.0


def block_tubes(grid: FreeGrid, tubes: Sequence[FloatArray], radius_m: float) -> FreeGrid:
    """A copy of the grid with the cells near other vehicles' paths (3D, at the grid's altitude)
    marked occupied, so a separation replan searches a corridor that keeps clear of them."""
    free = grid.free.copy()
    a, b = _tube_segments(tubes)
    close_near_segments(
        free, grid.x0, grid.y0, grid.cell_m, grid.altitude_m, a, b, _tube_reach_m(grid, radius_m)
    )
    return FreeGrid(grid.x0, grid.y0, grid.cell_m, grid.altitude_m, free)


def _clear_of_tubes(
    grid: FreeGrid, xy: FloatArray, tubes: Sequence[FloatArray], radius_m: float
) -> bool:
    """No inner cell of the chain ``xy`` (its ends are searchable whatever) is one that
    ``block_tubes`` closes. The chain is stepped out at a quarter cell first: an any-angle
    chain's points are not neighbours."""
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    if len(seg) and float(seg.max()) > grid.cell_m * 1.5:
        cum = np.r_[0.0, np.cumsum(seg)]
        s = np.linspace(0.0, cum[-1], int(cum[-1] / (grid.cell_m / 4.0)) + 2)
        xy = np.stack([np.interp(s, cum, xy[:, 0]), np.interp(s, cum, xy[:, 1])], -1)
    inner = xy[1:-1]
    if not len(inner):
        return True
    cells = np.rint((inner - [grid.x0, grid.y0]) / grid.cell_m - 0.5).astype(np.int64)
    a, b = _tube_segments(tubes)
    near = cells_near_segments(
        cells, grid.x0, grid.y0, grid.cell_m, grid.altitude_m, a, b, _tube_reach_m(grid, radius_m)
    )
    return not bool(near.any())


def flatten(path_m: FloatArray, altitude_m: float) -> FloatArray:
    """The path (K, 3) moved to one altitude: its 3D distance to points at that altitude is the
    plan-view distance."""
    p = np.array(path_m, dtype=float)
    p[:, 2] = altitude_m
    return p


def _grid_key(altitude_m: float, cell_m: float, pad_m: float | None) -> tuple[float, ...]:
    return (round(altitude_m, 3), round(cell_m, 3), -1.0 if pad_m is None else round(pad_m, 3))


def cached_grid(
    geometry: WorldGeometry,
    altitude_m: float,
    cell_m: float,
    cache: dict[Any, Any] | None,
    pad_m: float | None = None,
) -> FreeGrid:
    """``free_grid``, remembered in ``cache`` (it depends on the world only)."""
    key = _grid_key(altitude_m, cell_m, pad_m)
    grid = cache.get(key) if cache is not None else None
    if grid is None:
        grid = free_grid(geometry, altitude_m, cell_m, pad_m)
        if cache is not None:
            cache[key] = grid
    return grid


def chain(
    geometry: WorldGeometry,
    start_m: FloatArray,
    goal_m: FloatArray,
    altitude_m: float,
    cell_m: float,
    *,
    cache: dict[Any, Any] | None = None,
    tubes: Sequence[FloatArray] = (),
    tube_radius_m: float = 0.0,
    plan_view: bool = False,
    pad_m: float | None = None,
    moves: int = 8,
) -> FloatArray | None:
    """The grid search alone: the shortest chain (K, 2) of free cells' centres at
    ``altitude_m`` from above the start to above the goal (its ends the exact start and goal),
    the cells near the ``tubes`` closed (in plan view with ``plan_view``), or None when the free
    cells do not join the ends. Remembered in ``cache`` (separation rounds ask again and again);
    the caller gets a copy. ``route`` string-pulls it."""
    memo = None
    if cache is not None:
        memo = (
            "chain",
            np.asarray(start_m[:2], float).tobytes(),
            np.asarray(goal_m[:2], float).tobytes(),
            *_grid_key(altitude_m, cell_m, pad_m),
            moves,
            plan_view,
            float(tube_radius_m),
            tuple(np.asarray(t, float).tobytes() for t in tubes),
        )
        if memo in cache:
            hit: FloatArray | None = cache[memo]
            return None if hit is None else hit.copy()
    grid = cached_grid(geometry, altitude_m, cell_m, cache, pad_m)
    ends = np.asarray(start_m[:2], float), np.asarray(goal_m[:2], float)
    if tubes:
        # the open grid's chain, when no cell of it is near a tube, is a shortest chain with
        # the tubes too (their grid has no more free cells): no second search
        walls = [flatten(t, altitude_m) for t in tubes] if plan_view else list(tubes)
        xy = chain(
            geometry, start_m, goal_m, altitude_m, cell_m, cache=cache, pad_m=pad_m, moves=moves
        )
        if xy is not None and not _clear_of_tubes(grid, xy, walls, tube_radius_m):
            xy = grid_route(block_tubes(grid, walls, tube_radius_m), *ends, moves)
    else:
        xy = grid_route(grid, *ends, moves)
    if memo is not None and cache is not None:
        cache[memo] = None if xy is None else xy.copy()
    return xy


def chain_length_m(xy: FloatArray) -> float:
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())


# the most an 8-connected grid chain is longer than the straight line it follows (octile over
# Euclidean distance, at a slope of tan(22.5 deg)): sqrt(4 - 2 sqrt(2))
GRID_STRETCH_8 = math.sqrt(4.0 - 2.0 * math.sqrt(2.0))


def length_bounds_m(xy: FloatArray, moves: int = 8) -> tuple[float, float]:
    """Bounds of the plan length of the route string-pulled from the chain ``xy``: the pulled
    legs join chain points, so no longer than the chain; and no route through the same free
    cells is shorter than the chain over the grid's stretch (the lower bound is the grid
    metric's, not exact: a route only seeds the optimiser)."""
    length = chain_length_m(xy)
    return length / (GRID_STRETCH_8 if moves == 8 else 1.0), length


def route(
    geometry: WorldGeometry,
    start_m: FloatArray,
    goal_m: FloatArray,
    altitude_m: float,
    cell_m: float,
    *,
    cache: dict[Any, Any] | None = None,
    tubes: Sequence[FloatArray] = (),
    tube_radius_m: float = 0.0,
    spacing_m: float = 10.0,
    plan_view: bool = False,
    pad_m: float | None = None,
    moves: int = 8,
) -> FloatArray | None:
    """A string-pulled clear route (K, 3) at ``altitude_m`` from above the start to above the
    goal, or None when the grid has none. With ``tubes``, also clear of those paths: in 3D, or
    with ``plan_view`` in plan view (the tubes are walls at every altitude, so the route keeps
    to the space between them and crosses none; None when that space does not join the ends)."""
    memo = None
    if cache is not None:  # the same search again (a separation round repeats some): same route
        memo = (
            "route",
            np.asarray(start_m, float).tobytes(),
            np.asarray(goal_m, float).tobytes(),
            *_grid_key(altitude_m, cell_m, pad_m),
            moves,
            float(spacing_m),
            plan_view,
            float(tube_radius_m),
            tuple(np.asarray(t, float).tobytes() for t in tubes),
        )
        if memo in cache:
            hit: FloatArray | None = cache[memo]
            return None if hit is None else hit.copy()
    xy = chain(
        geometry,
        start_m,
        goal_m,
        altitude_m,
        cell_m,
        cache=cache,
        tubes=tubes,
        tube_radius_m=tube_radius_m,
        plan_view=plan_view,
        pad_m=pad_m,
        moves=moves,
    )
    found = None
    if xy is not None:
        walls = [flatten(t, altitude_m) for t in tubes] if plan_view else list(tubes)
        found = pull(geometry, xy, altitude_m, cell_m, walls, tube_radius_m, spacing_m)
    if memo is not None and cache is not None:
        cache[memo] = None if found is None else found.copy()
    return found


def open_length_bound_m(
    geometry: WorldGeometry,
    start_m: FloatArray,
    goal_m: FloatArray,
    altitude_m: float,
    cell_m: float,
    *,
    cache: dict[Any, Any] | None = None,
    pad_m: float | None = None,
    moves: int = 8,
) -> float | None:
    """A lower bound of the plan length of any route at ``altitude_m`` through the grid's free
    cells from above the start to above the goal (``length_bounds_m`` of the open grid's
    chain: every chain through fewer free cells, the others' tubes closed, is no shorter), or
    None when the free cells do not join the ends (nor do they with tubes)."""
    xy = chain(geometry, start_m, goal_m, altitude_m, cell_m, cache=cache, pad_m=pad_m, moves=moves)
    return None if xy is None else length_bounds_m(xy, moves)[0]


def pull(
    geometry: WorldGeometry,
    xy: FloatArray,
    altitude_m: float,
    cell_m: float,
    tubes: Sequence[FloatArray],
    tube_radius_m: float,
    spacing_m: float,
) -> FloatArray:
    """The chain ``xy`` string-pulled to straight legs at ``altitude_m`` that pass the exact
    leg test (clear of the ``tubes`` too, given as the walls the chain was searched among)."""
    # densify to half a cell so the string pulling can choose good corners
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    cum = np.r_[0.0, np.cumsum(seg)]
    s = np.linspace(0.0, cum[-1], max(int(cum[-1] / (cell_m / 2.0)) + 2, 2))
    dense = np.stack(
        [np.interp(s, cum, xy[:, 0]), np.interp(s, cum, xy[:, 1]), np.full(len(s), altitude_m)], -1
    )
    # the legs keep a little more than the hard clearance: the optimiser's sampled check asks
    # for the sampling margin on top (cost.sampling_margin), so the route itself must pass it
    req = max(geometry.building_required_m, 1.0)
    extra_m = float(sampling_margin(req, 1.5 * spacing_m)) + 0.3
    idx = select_legs(
        dense,
        geometry,
        tolerance_m=-extra_m,
        extra=tube_margins(tubes, tube_radius_m) if tubes else None,
    )
    return dense[idx]
