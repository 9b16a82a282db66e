"""PURE one vehicle's path through the pipeline: corridor search, frame choice, optimisation.

``plan_vehicle`` is what the team planner (``planner``), the separation replans (``deconflict``)
and emergency replanning (``emergency``) call for one vehicle: a corridor route is searched first
(``corridor``), then the line or the route frame is optimised (``single``) and the best pigeon is
turned into flown straight legs. ``tubes`` are other vehicles' paths the new one keeps away from
(3D); with ``plan_view_tubes`` the corridor search also keeps away from them in plan view (the
paper's "between its neighbours": no crossing, not even above or below).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.mission.model import Mission, Vehicle
from gcs_planner.planning import corridor, flight
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.flown import climb_margins, tube_margins
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.grid_search import ANY_ANGLE
from gcs_planner.planning.progress import Progress
from gcs_planner.planning.single import SingleResult, build_cost, deterministic_seeds, optimise

FloatArray = NDArray[np.float64]
ENDPOINT_TOLERANCE_M = 1e-6  # a start or goal inside the safety distance cannot be reached

# The corridor search: an 8-connected grid whose free cells' centres keep the required clearance
# plus a pad from the buildings: sqrt(1/2) cell (then every point of the cell would keep it), but
# no more than ``PlannerConfig.corridor_pad_max_m``. On a coarse grid half a diagonal closes the
# streets narrower than the clearance on both sides plus ~1.4-2.4 cells: on `paper` (10.4 m
# cells, 10 m clearance, 25 m streets) every street between towers, and its routes went round
# whole blocks (team 1.08 x the vehicles' own bounds; median 1.029 with a 4.2 m pad,
# bench/RESULTS.md, fourteenth round). Measured there: pads of 3.6 and 4.7 m were longer, 4.16 m
# failed a seed, 0 left uav1 with no feasible path; on the 1 km family (4 m cells: 2.8 m, which
# the cap leaves as it was) 2.8-4.2 m gave the same lengths and 1.6 m longer ones. A chain
# through cells that do not keep the clearance everywhere is no harm: the string pulling tests
# every leg exactly (``corridor.pull``) and the route only guides the optimiser. A 16-connected
# grid is within 2.7 % of the Euclidean metric instead of 8.2 %, but the route only seeds the
# optimiser, so the cheaper grid serves.
CORRIDOR_MOVES = 8
CORRIDOR_PAD_CELLS = math.sqrt(0.5)


def corridor_pad_m(cell_m: float, max_m: float | None) -> float:
    """The corridor grid's pad (see ``CORRIDOR_PAD_CELLS``) for cells of ``cell_m``, capped at
    ``max_m`` (``PlannerConfig.corridor_pad_max_m``; None: no cap)."""
    pad = CORRIDOR_PAD_CELLS * float(cell_m)
    return pad if max_m is None else min(pad, float(max_m))


def geometry_for(mission: Mission, config: PlannerConfig) -> WorldGeometry:
    s = config.settings
    return WorldGeometry.build(
        mission.world,
        building_required_m=s.building_safety_m if config.solid_clearance_hard else 0.0,
        no_fly_margin_m=s.no_fly_margin_m,
        wind_hard=config.wind_inside_infeasible,
    )


def check_endpoints(vehicle: Vehicle, start_m: FloatArray, geometry: WorldGeometry) -> None:
    """Fail early, with a reason a user can act on, when no path can exist: a start or goal
    closer than the safety distance to a building (or in a zone), a landing column that is, a
    straight distance beyond the range. ``gcs-planner check`` runs the same tests."""
    for label, p in (("start", start_m), ("goal", vehicle.goal_m)):
        pt = np.asarray(p, dtype=float)[None]
        m = float(geometry.leg_margins(pt, pt)[0])
        if m < -ENDPOINT_TOLERANCE_M:
            d = geometry.building_clearance(pt, 1000.0)
            raise InfeasibleMissionError(
                f"{label} {np.round(p, 1).tolist()} is inside a keep-out volume or closer than the "
                f"required clearance (building distance {d:.1f} m, required "
                f"{geometry.building_required_m:.1f} m)",
                vehicle=vehicle.name,
            )
    goal = np.asarray(vehicle.goal_m, dtype=float)
    if vehicle.final_action == "land" and goal[2] >= flight.ON_GROUND_M:
        foot = goal.copy()
        foot[2] = 0.0
        m = float(geometry.leg_margins(goal[None], foot[None])[0])
        if m < -ENDPOINT_TOLERANCE_M:
            d = geometry.building_clearance(np.stack([goal, foot]), 1000.0)
            raise InfeasibleMissionError(
                f"the landing column below the goal {np.round(goal, 1).tolist()} (final_action "
                f"land descends vertically to the ground) enters a keep-out volume or comes "
                f"closer than the required clearance (building distance {d:.1f} m, required "
                f"{geometry.building_required_m:.1f} m); move the goal or use final_action loiter",
                vehicle=vehicle.name,
            )
    direct = float(np.linalg.norm(vehicle.goal_m - start_m))
    if direct > vehicle.range_m:
        raise InfeasibleMissionError(
            f"the straight distance {direct:.0f} m exceeds the range {vehicle.range_m:.0f} m",
            vehicle=vehicle.name,
        )


def describe_failure(res: SingleResult, tolerance_m: float) -> str:
    parts = {k: float(v[0]) for k, v in res.evaluation.parts.items() if float(v[0]) > 0}
    what = ", ".join(f"{k} {v:.1f}" for k, v in sorted(parts.items(), key=lambda kv: -kv[1]))
    return (
        f"no feasible path found after {res.evaluations} evaluations; best path violates "
        f"{what or 'nothing on the spline'}; smallest flown-leg slack {res.leg_margin_m:.2f} m "
        f"(tolerance {tolerance_m} m); try more pigeons/iterations or waypoints, a higher "
        f"altitude band or smaller safety distances"
    )


def is_acceptable(res: SingleResult, config: PlannerConfig) -> bool:
    return res.leg_margin_m >= -config.flown_tolerance_m and res.length_m <= res.vehicle.range_m


FLOWN_ATTEMPTS = 3  # searches per plan_vehicle call while the spline passes and the legs do not


# what the flown legs are tested on themselves (``WorldGeometry.leg_margins``, and the tubes in
# ``legs_pass``): a spline that misses only these may still give legs that pass them
LEG_TESTED_PARTS = frozenset({"buildings", "field", "no_fly", "wind", "separation"})


def legs_pass(res: SingleResult, tubes: Sequence[FloatArray], radius_m: float) -> bool:
    """True when the flown legs of a result whose spline is infeasible are a flyable path all
    the same: the spline missed only constraints the legs are tested on themselves (the caller
    checks ``is_acceptable``: the legs' clearance and range), the legs keep ``radius_m`` less
    1 m from the ``tubes`` and no leg that is not a vertical column climbs or descends more
    steeply than the vehicle may. The vehicle flies the legs; the spline is the optimiser's.
    (Seen with the small replan budget: legs clear of everything, a spline through a roof.)"""
    parts = res.evaluation.parts
    if any(float(v[0]) > 0.0 for k, v in parts.items() if k not in LEG_TESTED_PARTS):
        return False
    w = np.asarray(res.waypoints_m, dtype=float)
    if len(w) < 2:
        return False
    a, b = w[:-1], w[1:]
    sloped = np.hypot(*(b - a)[:, :2].T) > 1e-6  # vertical columns are flown between stops
    tan_max = float(np.tan(np.radians(res.vehicle.max_climb_angle_deg)))
    if bool((climb_margins(tan_max)(a[sloped], b[sloped]) < -1e-6).any()):
        return False
    apart = tube_margins(tubes, radius_m - 1.0)
    return apart is None or bool((apart(a, b) >= 0.0).all())


def plan_vehicle(
    vehicle: Vehicle,
    start_m: FloatArray,
    geometry: WorldGeometry,
    config: PlannerConfig,
    rng: np.random.Generator,
    *,
    progress: Progress | None = None,
    tubes: Sequence[FloatArray] = (),
    tube_radius_m: float = 0.0,
    stage_label: str | None = None,
    routes: Sequence[FloatArray] | None = None,
    keep: Callable[[SingleResult], bool] | None = None,
) -> SingleResult:
    """``plan_once``, run again on the same random stream (up to ``FLOWN_ATTEMPTS`` searches,
    every evaluation counted) when its best spline passes every hard constraint but the straight
    legs turned from it miss the clearance: that happens for some random streams (the flown-leg
    extraction, ``single.finish``), and another search of the same problem avoids it."""
    spent = 0
    for _ in range(FLOWN_ATTEMPTS):
        res = plan_once(
            vehicle,
            start_m,
            geometry,
            config,
            rng,
            progress=progress,
            tubes=tubes,
            tube_radius_m=tube_radius_m,
            stage_label=stage_label,
            routes=routes,
            keep=keep,
        )
        spent += res.evaluations
        if not res.feasible or is_acceptable(res, config):
            break
    return res if spent == res.evaluations else replace(res, evaluations=spent)


def plan_once(
    vehicle: Vehicle,
    start_m: FloatArray,
    geometry: WorldGeometry,
    config: PlannerConfig,
    rng: np.random.Generator,
    *,
    progress: Progress | None = None,
    tubes: Sequence[FloatArray] = (),
    tube_radius_m: float = 0.0,
    stage_label: str | None = None,
    routes: Sequence[FloatArray] | None = None,
    keep: Callable[[SingleResult], bool] | None = None,
) -> SingleResult:
    """One vehicle's path. ``frame = "auto"``: a corridor route is searched first; if a
    deterministic line-frame seed (straight line at some altitude, or the route's line-frame
    image) already passes every hard constraint the line frame is optimised, else the route
    frame (offsets from the corridor route). The probe's evaluations are counted.

    The corridor search gives the route (``corridor_routes``); the route frame is optimised on
    it, and on the next given route only if that one's flown path is not acceptable (every
    evaluation counted).
    ``routes``: candidate routes the caller searched (e.g. in plan view, ``corridor_routes(...,
    plan_view=True)``) instead of the default search. ``keep``: the caller's own test of a
    route-frame result (e.g. no crossing in plan view); a result failing it is no reason to stop
    at its route."""
    label = stage_label or vehicle.name
    searched = routes is None  # its own search (a caller's routes are used as they are)
    if routes is None:
        routes = (
            corridor_routes(vehicle, start_m, geometry, config, tubes, tube_radius_m)
            if config.frame in ("auto", "route")
            else []
        )
    if config.frame == "line" or not routes:  # no corridor route: the line frame it is
        cost = build_cost(
            vehicle,
            start_m,
            vehicle.goal_m,
            geometry,
            config,
            frame=None,
            tubes=tubes,
            tube_radius_m=tube_radius_m,
        )
        return optimise(cost, config, rng, progress=progress, label=label)
    spent = 0
    if config.frame == "auto":
        line = build_cost(
            vehicle,
            start_m,
            vehicle.goal_m,
            geometry,
            config,
            frame="line",
            seed_routes=list(routes),
            tubes=tubes,
            tube_radius_m=tube_radius_m,
        )
        probe = line.evaluate(deterministic_seeds(line, config))
        if probe.feasible.any():
            res = optimise(line, config, rng, progress=progress, label=label)
            return replace(
                res,
                evaluations=res.evaluations + len(probe.cost),
                stats={**res.stats, "frame_line": 1.0},
            )
        spent = len(probe.cost)
    if searched:  # the route frame follows the first route: any-angle (corridor_any_angle)
        routes = any_angle_first(vehicle, start_m, geometry, config, routes, tubes, tube_radius_m)
    # the route frame, in the routes' order (the probe's evaluations are counted); the next only
    # if the first's flown path is not acceptable (its cost, with its slack field, built only then)
    for k, r in enumerate(routes):
        cost = build_cost(
            vehicle,
            start_m,
            vehicle.goal_m,
            geometry,
            config,
            frame="route",
            route_m=r,
            tubes=tubes,
            tube_radius_m=tube_radius_m,
        )
        res = optimise(cost, config, rng, progress=progress, label=label)
        spent += res.evaluations
        passes = res.feasible or (bool(tubes) and legs_pass(res, tubes, tube_radius_m))
        kept = is_acceptable(res, config) and passes and (keep is None or keep(res))
        if kept or k == len(routes) - 1:
            break
        if res.stats.get("ends_blocked"):
            break  # the next route has the same start and goal in the same tubes
    return replace(
        res,
        evaluations=spent,
        stats={**res.stats, "frame_route": 1.0, "route_rank": float(k)},
    )


def corridor_grid_key(geometry: WorldGeometry, config: PlannerConfig) -> tuple[float, float]:
    """The altitude and cell size of the corridor search's free grids."""
    s = config.settings
    hi = float(min(s.altitude_max_m, geometry.world.bounds_max_m[2]))
    span = float(np.max(geometry.world.bounds_max_m[:2] - geometry.world.bounds_min_m[:2]))
    return hi, config.corridor_cell(span)


def corridor_levels(geometry: WorldGeometry, config: PlannerConfig) -> list[float]:
    """The altitudes the corridor search tries: the top of the band, then ``CORRIDOR_LEVELS``
    - 1 lower ones evenly down the band (each level's grid is built once per world)."""
    s = config.settings
    hi, _ = corridor_grid_key(geometry, config)
    lo = float(max(s.altitude_min_m, geometry.world.bounds_min_m[2]))
    step = (hi - lo) / CORRIDOR_LEVELS
    return [hi - k * step for k in range(CORRIDOR_LEVELS)]


CORRIDOR_LEVELS = 4


def route_estimate_m(
    route_m: FloatArray, start_m: FloatArray, goal_m: FloatArray, vehicle: Vehicle
) -> float:
    """A flown-length estimate of a path along a corridor route at its level: the route's plan
    length plus what climbing to that level and coming down to the goal add when flown at the
    climb angle (a height h climbed over a horizontal run costs ``h tan(angle / 2)`` more than
    the run), the takeoff column to the takeoff altitude being vertical anyway."""
    plan = float(np.linalg.norm(np.diff(route_m[:, :2], axis=0), axis=1).sum())
    return level_estimate_m(plan, float(route_m[0, 2]), start_m, goal_m, vehicle)


def level_estimate_m(
    plan_m: float, level_m: float, start_m: FloatArray, goal_m: FloatArray, vehicle: Vehicle
) -> float:
    """``route_estimate_m`` of a route of plan length ``plan_m`` at altitude ``level_m``."""
    half = math.tan(math.radians(vehicle.max_climb_angle_deg) / 2.0)
    z0 = float(start_m[2])
    if z0 < flight.ON_GROUND_M:
        z0 = max(z0, min(vehicle.takeoff_altitude_m, level_m))
    climb = max(level_m - z0, 0.0) + max(level_m - float(goal_m[2]), 0.0)
    return plan_m + half * climb


def corridor_routes(
    vehicle: Vehicle,
    start_m: FloatArray,
    geometry: WorldGeometry,
    config: PlannerConfig,
    tubes: Sequence[FloatArray] = (),
    tube_radius_m: float = 0.0,
    *,
    plan_view: bool = False,
) -> list[FloatArray]:
    """Corridor routes at the levels of ``corridor_levels``, the one with the shortest
    ``route_estimate_m`` first (the lowest safe cruise wins over climbing to the ceiling when
    the roofs below can be passed round), at most two; empty when no level has one.

    Each level's grid search runs first (``corridor.chain``); its chain bounds the estimate of
    the route string-pulled from it (``corridor.length_bounds_m``), and the string pulling, the
    costly part, is done in the order of the lower bounds and only while a level could still
    enter the two best. With ``tubes`` (a separation replan; its rounds search the same vehicle
    again and again) the search at a level clear of nothing but the world
    (``corridor.open_length_bound_m``) bounds that level's chain with tubes from below: a level
    without an open chain has none with tubes, and one whose bound could not enter the two
    best chains found is not searched with tubes."""
    _, cell = corridor_grid_key(geometry, config)
    start = np.asarray(start_m, float)
    goal = np.asarray(vehicle.goal_m, float)
    straight_m = float(np.hypot(*(goal[:2] - start[:2])))
    grid_kw = dict(
        cache=geometry.route_cache,
        pad_m=corridor_pad_m(cell, config.corridor_pad_max_m),
        moves=CORRIDOR_MOVES,
    )

    def estimate(plan_m: float, level: float) -> float:
        return level_estimate_m(max(plan_m, straight_m), level, start, goal, vehicle)

    # (lower, upper) bounds of each level's route estimate, and its chain
    chains: list[tuple[float, float, float, FloatArray]] = []
    for level in corridor_levels(geometry, config):
        uppers = sorted(c[1] for c in chains)
        if tubes:
            open_m = corridor.open_length_bound_m(
                geometry,
                start,
                goal,
                level,
                cell,
                **grid_kw,  # type: ignore[arg-type]
            )
            if open_m is None:
                continue
            if len(uppers) >= 2 and estimate(open_m, level) >= uppers[1]:
                continue
        elif uppers and estimate(straight_m, level) >= uppers[0]:
            continue  # not even the straight line at this level beats a route found
        xy = corridor.chain(
            geometry,
            start,
            goal,
            level,
            cell,
            tubes=tubes,
            tube_radius_m=tube_radius_m,
            plan_view=plan_view,
            **grid_kw,  # type: ignore[arg-type]
        )
        if xy is not None:
            lo_m, hi_m = corridor.length_bounds_m(xy, CORRIDOR_MOVES)
            chains.append((estimate(lo_m, level), estimate(hi_m, level), level, xy))
    found: list[tuple[float, FloatArray]] = []
    for lower, _, level, _xy in sorted(chains, key=lambda c: c[0]):
        if len(found) >= 2 and lower >= found[1][0]:
            break  # sorted: no later level enters the two best either
        r = corridor.route(
            geometry,
            start,
            goal,
            level,
            cell,
            spacing_m=config.spacing_m(),
            tubes=tubes,
            tube_radius_m=tube_radius_m,
            plan_view=plan_view,
            **grid_kw,  # type: ignore[arg-type]
        )
        if r is not None:
            found.append((route_estimate_m(r, start, goal, vehicle), r))
            found.sort(key=lambda e: e[0])
    return [r for _, r in found[:2]]


def any_angle_first(
    vehicle: Vehicle,
    start_m: FloatArray,
    geometry: WorldGeometry,
    config: PlannerConfig,
    routes: Sequence[FloatArray],
    tubes: Sequence[FloatArray] = (),
    tube_radius_m: float = 0.0,
) -> list[FloatArray]:
    """``routes`` (``corridor_routes``') with the first one searched again at its level
    any-angle (``grid_search.ANY_ANGLE``, lazy Theta*) and replaced by that route when it is
    shorter (``route_estimate_m``), with ``PlannerConfig.corridor_any_angle`` and, among the
    ``tubes`` of a separation replan, ``separation_any_angle``; else ``routes`` as they are.
    ``plan_once`` asks for it only when the route frame is optimised (a line-frame plan uses
    the routes as seeds only)."""
    out = list(routes)
    if not out or not config.corridor_any_angle or (tubes and not config.separation_any_angle):
        return out
    _, cell = corridor_grid_key(geometry, config)
    start = np.asarray(start_m, float)
    goal = np.asarray(vehicle.goal_m, float)
    r = corridor.route(
        geometry,
        start,
        goal,
        float(out[0][0, 2]),
        cell,
        cache=geometry.route_cache,
        spacing_m=config.spacing_m(),
        tubes=tubes,
        tube_radius_m=tube_radius_m,
        pad_m=corridor_pad_m(cell, config.corridor_pad_max_m),
        moves=ANY_ANGLE,
    )
    if r is not None and route_estimate_m(r, start, goal, vehicle) < route_estimate_m(
        out[0], start, goal, vehicle
    ):
        out[0] = r
    return out


def corridor_route(
    vehicle: Vehicle,
    start_m: FloatArray,
    geometry: WorldGeometry,
    config: PlannerConfig,
    tubes: Sequence[FloatArray] = (),
    tube_radius_m: float = 0.0,
    *,
    plan_view: bool = False,
) -> FloatArray | None:
    """The first of ``corridor_routes``, or None."""
    got = corridor_routes(
        vehicle, start_m, geometry, config, tubes, tube_radius_m, plan_view=plan_view
    )
    return got[0] if got else None
