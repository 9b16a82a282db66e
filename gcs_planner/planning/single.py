"""PURE single-vehicle planning: build the problem (encoding, smoother, cost, seeds), optimise,
polish, and turn the best pigeon into flown straight legs.

Seeding (``init = "mixed"``, a documented setting): a fifth of the swarm starts on the straight
start -> goal line at altitudes spread over the band (climbing vertically to that altitude), a
fifth on "corridor" paths (a detour to either side at the band's top or mid altitude, so
flanks of tall clusters are represented), the rest uniformly at random. ``init = "random"`` is the
paper's uniform initialisation.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_planner.mission.model import Vehicle
from gcs_planner.planning import flight, optimisers
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.cost import Evaluation, PathCost
from gcs_planner.planning.encoding import Encoding
from gcs_planner.planning.field import SlackField
from gcs_planner.planning.flown import (
    flown_waypoints,
    polyline_length,
    taut_profile,
    tauten,
    tube_margins,
)
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.optimisers.base import IterationInfo
from gcs_planner.planning.problem import Problem
from gcs_planner.planning.progress import Progress, ProgressEvent
from gcs_planner.planning.smoothing import RouteSmoother, Smoother, control_points_world

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class SingleResult:
    vehicle: Vehicle
    x_best: FloatArray
    evaluation: Evaluation  # of x_best alone (P = 1)
    control_points_m: FloatArray  # (D + 2, 3)
    smoothed_m: FloatArray  # (N, 3) incl. vertical columns
    waypoints_m: FloatArray  # (K, 3) flown
    length_m: float  # flown
    leg_margin_m: float  # smallest slack of the flown legs over the hard constraints
    convergence: FloatArray
    convergence_evaluations: FloatArray
    evaluations: int
    stats: dict[str, float]

    @property
    def feasible(self) -> bool:
        return bool(self.evaluation.feasible[0])

    @property
    def cost(self) -> float:
        return float(self.evaluation.cost[0])


def build_cost(
    vehicle: Vehicle,
    start_m: FloatArray,
    goal_m: FloatArray,
    geometry: WorldGeometry,
    config: PlannerConfig,
    *,
    tubes: Sequence[FloatArray] = (),
    tube_radius_m: float = 0.0,
    lateral_range_m: tuple[float, float] | None = None,
    frame: str | None = None,
    route_m: FloatArray | None = None,
    seed_routes: Sequence[FloatArray] = (),
) -> PathCost:
    """The cost of one vehicle's problem. ``frame`` is "line" (default) or "route"; the route
    frame needs ``route_m`` (a clear reference route from ``corridor.route``); ``seed_routes``
    are turned into extra line-frame seeds."""
    s = config.settings
    fr = frame or "line"
    if fr == "route" and route_m is None:
        raise ValueError("the route frame needs a reference route")
    world = geometry.world
    start = np.asarray(start_m, dtype=float)
    goal = np.asarray(goal_m, dtype=float)
    hi = float(min(s.altitude_max_m, world.bounds_max_m[2]))
    lo = float(max(s.altitude_min_m, world.bounds_min_m[2]))
    # vertical columns (see encoding): from the ground, and in the air below the top of the band
    # (a multicopter may climb or descend vertically)
    ground_start = bool(start[2] < lo - 1e-6 or start[2] < hi - 1.0)
    ground_goal = bool(goal[2] < lo - 1e-6 or goal[2] < hi - 1.0)
    takeoff_lo = max(vehicle.takeoff_altitude_m, lo) if start[2] < lo - 1e-6 else float(start[2])
    approach_lo = lo if goal[2] < lo - 1e-6 else float(goal[2])
    dist = float(np.hypot(*(goal[:2] - start[:2])))
    lateral = max(config.corridor_fraction * dist, config.lateral_min_m)
    if fr == "route":
        lateral = config.route_lateral_m
    enc = Encoding(
        start,
        goal,
        s.waypoints,
        fr,
        lateral,
        lo,
        hi,
        takeoff_lo,
        np.asarray(world.bounds_min_m, dtype=float),
        np.asarray(world.bounds_max_m, dtype=float),
        ground_start,
        ground_goal,
        approach_lo,
        lateral_range_m[0] if lateral_range_m else None,
        lateral_range_m[1] if lateral_range_m else None,
    )
    h = config.spacing_m()
    est = 1.3 * math.hypot(dist, goal[2] - start[2]) + 2 * (hi - lo)
    n_spline = int(np.clip(math.ceil(est / h) + 1, 16, 4000))
    nvs = int(math.ceil((hi - start[2]) / h)) + 1 if ground_start else 0
    nvg = int(math.ceil((hi - goal[2]) / h)) + 1 if ground_goal else 0
    sm: Smoother
    if fr == "route":
        assert route_m is not None
        rl = polyline_length(route_m[:, :2])
        est = 1.05 * rl + (hi - lo)
        n_spline = int(np.clip(math.ceil(est / h) + 1, 16, 6000))
        sm = RouteSmoother.along(route_m, s.waypoints + 2, n_spline, nvs, nvg)
    else:
        sm = Smoother.build(s.waypoints + 2, n_spline, nvs, nvg)
    field = None
    if isinstance(sm, RouteSmoother) and config.solid_clearance_hard:
        field = SlackField.build(
            geometry,
            sm.route_xy,
            sm.normal_xy,
            lateral + config.field_step_m,
            lo,
            hi,
            step_m=config.field_step_m,
            tubes=tubes,
            tube_radius_m=tube_radius_m,
        )
    cost = PathCost(
        vehicle, config, enc, sm, geometry, tubes=tubes, tube_radius_m=tube_radius_m, field=field
    )
    cost.seed_routes = tuple(np.asarray(r, dtype=float) for r in seed_routes)
    if fr == "route":
        assert route_m is not None
        cost.route_altitude_m = float(np.clip(route_m[0, 2], lo, hi))
    return cost


def seeds(cost: PathCost, config: PlannerConfig):  # type: ignore[no-untyped-def]
    """The initial-swarm sampler for ``Problem.initial`` (see module docstring)."""
    enc = cost.encoding

    def initial(rng: np.random.Generator, m: int, dim: int) -> FloatArray:
        x = rng.random((m, dim))
        if config.init == "random":
            return x
        n_line = int(round(config.init_line_fraction * m))
        n_corr = int(round(config.init_corridor_fraction * m))
        lo, hi = enc.altitude_lo_m, enc.altitude_hi_m
        rows = []
        if enc.frame == "route":
            # the route itself at its own altitude (clear there: the corridor search found it
            # at that level), then copies a little higher or lower, and lateral jitter
            top = cost.route_altitude_m if cost.route_altitude_m is not None else hi
            for k in range(n_line + n_corr):
                a = top - (hi - lo) * (0.0 if k < max(n_line // 2, 1) else 0.3 * rng.random())
                if k % 2 and k >= max(n_line // 2, 1) and top < hi:
                    a = top + (hi - top) * rng.random()  # higher: clearer, a little longer
                a = float(np.clip(a, lo, hi))
                r = enc.route_seed(a)
                if k >= n_line:
                    r = r + 0.05 * rng.standard_normal(r.shape)
                rows.append(np.clip(r, 0.0, 1.0))
            seeded = np.array(rows)
            x[: len(seeded)] = seeded[:m]
            return x
        for route in cost.seed_routes:
            a = float(route[0, 2])
            mid = enc.along_polyline(route)
            rows.append(enc.encode(mid, takeoff_m=a, approach_m=a))
            rows.append(enc.encode(mid, takeoff_m=a, approach_m=a))
        for a in np.linspace(hi, lo, max(n_line, 1))[:n_line]:
            rows.append(enc.encode(enc.straight_mid(a), takeoff_m=a, approach_m=a))
        u, v, n = enc._axes
        for k in range(n_corr):
            side = 1.0 if k % 2 == 0 else -1.0
            amp = enc.lateral_m * (0.15 + 0.7 * rng.random())
            a = hi - (hi - lo) * 0.5 * rng.random()
            mid = enc.straight_mid(a)
            f = enc.fractions()
            mid[:, :2] += (side * amp * np.sin(np.pi * f))[:, None] * v
            rows.append(enc.encode(mid, takeoff_m=a, approach_m=a))
        if rows:
            seeded = np.array(rows)
            seeded = np.clip(seeded + 0.005 * rng.standard_normal(seeded.shape), 0.0, 1.0)
            x[: len(seeded)] = seeded[:m]
        return x

    return initial


def deterministic_seeds(cost: PathCost, config: PlannerConfig) -> FloatArray:
    """The seeds that do not depend on the random stream (probe of the frame choice)."""
    enc = cost.encoding
    lo, hi = enc.altitude_lo_m, enc.altitude_hi_m
    rows = [
        enc.encode(enc.straight_mid(a), takeoff_m=a, approach_m=a) for a in np.linspace(hi, lo, 5)
    ]
    for route in cost.seed_routes:
        a = float(route[0, 2])
        rows.append(enc.encode(enc.along_polyline(route), takeoff_m=a, approach_m=a))
    return np.array(rows)


def optimise(
    cost: PathCost,
    config: PlannerConfig,
    rng: np.random.Generator,
    *,
    algorithm: str | None = None,
    progress: Progress | None = None,
    label: str | None = None,
    max_evaluations: int | None = None,
) -> SingleResult:
    s = config.settings
    name = algorithm or s.algorithm
    common = dict(
        pigeons=s.pigeons,
        iterations_geomagnetic=s.iterations_geomagnetic,
        iterations_landmark=s.iterations_landmark,
        velocity_limit=s.velocity_limit,
        map_compass_factor=s.map_compass_factor,
        min_pigeons=config.pio_min_pigeons,
    )
    halving = config.landmark_halving if s.landmark_halving is not None else (name == "pio")
    if name == "ecm-pio":
        opt = optimisers.make(
            name,
            landmark_halving=halving,
            cauchy_clip=config.cauchy_clip,
            mutation=config.ecm_pio_mutation,
            **common,
        )
    else:
        opt = optimisers.make(name, landmark_halving=halving, **common)
    problem = Problem(cost.encoding.dim, cost, seeds(cost, config), name=label or "")
    if cost.ends_blocked:
        # no pigeon can be feasible (its start or goal is inside another path's tube): the
        # initial swarm is evaluated for a best (infeasible) answer, and the search is skipped
        x0 = np.clip(problem.initial(rng, s.pigeons, problem.dim), 0.0, 1.0)
        f0 = problem.evaluate(x0)
        k = int(np.argmin(f0))
        return finish(
            cost,
            config,
            x0[k],
            np.array([f0[k]]),
            np.array([float(problem.evaluations)]),
            problem.evaluations,
            {"ends_blocked": 1.0, "encoding_clips": float(cost.clip_count)},
        )

    def cb(info: IterationInfo) -> None:
        if progress:
            progress(
                ProgressEvent(
                    info.stage,
                    label,
                    info.iteration,
                    info.iterations,
                    info.best_cost,
                    info.evaluations,
                )
            )

    res = opt.minimize(problem, rng, max_evaluations=max_evaluations, callback=cb)
    x, f = res.x_best, res.f_best
    hist, hist_e = list(res.history), list(res.history_evaluations)
    if config.polish_evaluations > 0:
        x, f, spent = optimisers.polish(problem, x, f, rng, config.polish_evaluations)
        hist.append(f)
        hist_e.append(hist_e[-1] + spent)
        cb(IterationInfo("polish", 1, 1, f, problem.evaluations))
    return finish(
        cost,
        config,
        x,
        np.array(hist),
        np.array(hist_e),
        problem.evaluations,
        {**res.stats, "encoding_clips": float(cost.clip_count)},
    )


def finish(
    cost: PathCost,
    config: PlannerConfig,
    x: FloatArray,
    hist: FloatArray,
    hist_e: FloatArray,
    evaluations: int,
    stats: dict[str, float],
) -> SingleResult:
    ev = cost.evaluate(x[None])
    ctrl, pts, _ = cost.paths(x[None])
    enc, sm = cost.encoding, cost.smoother
    spline = pts[0, sm.n_vertical_start : sm.n_vertical_start + sm.n_spline]
    geo = cost.geometry
    wps = flown_waypoints(
        spline,
        enc.start_m,
        enc.goal_m,
        enc.ground_start,
        enc.ground_goal,
        geo,
        tolerance_m=config.flown_tolerance_m,
        extra=tube_margins(cost.tubes, cost.tube_radius_m),
        max_climb_tan=cost.tan_climb,
    )
    if len(wps) > 2:
        fixed = np.zeros(len(wps), dtype=bool)
        fixed[[0, -1]] = True
        if enc.ground_start:
            fixed[1] = True  # the takeoff column's top
        if enc.ground_goal:
            fixed[-2] = True  # the approach point above the goal
        wps = tauten(
            wps,
            geo,
            fixed=fixed,
            max_climb_tan=cost.tan_climb,
            altitude_lo_m=enc.altitude_lo_m,
            altitude_hi_m=enc.altitude_hi_m,
            tolerance_m=config.flown_tolerance_m,
            extra=tube_margins(cost.tubes, cost.tube_radius_m),
            start_column_lo_m=min(enc.takeoff_lo_m, enc.altitude_hi_m)
            if enc.ground_start
            else None,
            goal_column_lo_m=min(enc.approach_lo_m, enc.altitude_hi_m) if enc.ground_goal else None,
        )
        keep = np.r_[True, np.linalg.norm(np.diff(wps, axis=0), axis=1) > 1e-6]
        wps = wps[keep]
        if config.taut_profile:
            wps = taut_profile(
                wps,
                geo,
                ground_start=enc.ground_start,
                ground_goal=enc.ground_goal,
                start_column_lo_m=min(enc.takeoff_lo_m, enc.altitude_hi_m),
                goal_column_lo_m=min(enc.approach_lo_m, enc.altitude_hi_m),
                altitude_lo_m=enc.altitude_lo_m,
                max_climb_tan=cost.tan_climb,
                legs_ok=legs_check(
                    geo,
                    cost.tan_climb,
                    config.flown_tolerance_m,
                    tube_margins(cost.tubes, cost.tube_radius_m),
                ),
            )
    wps = drop_close_waypoints(
        wps,
        leg_check(
            geo,
            cost.tan_climb,
            config.flown_tolerance_m,
            tube_margins(cost.tubes, cost.tube_radius_m),
        ),
    )
    wps = with_landing_column(wps, cost.vehicle)
    margin = float(geo.leg_margins(wps[:-1], wps[1:]).min()) if len(wps) > 1 else 0.0
    return SingleResult(
        cost.vehicle,
        x,
        ev,
        control_points_world(sm, ctrl)[0],
        pts[0],
        wps,
        polyline_length(wps),
        margin,
        hist,
        hist_e,
        evaluations,
        stats,
    )


MIN_WAYPOINT_SPACING_M = 0.5  # closer waypoints are one (an upload of 0.06 m legs helps no one)


def drop_close_waypoints(
    waypoints_m: FloatArray, merge_ok: Callable[[FloatArray, FloatArray], bool] | None = None
) -> FloatArray:
    """The path without interior waypoints closer than ``MIN_WAYPOINT_SPACING_M`` to the one
    kept before them (the last waypoint is the goal and always kept: the one before it goes).
    ``merge_ok(a, b)``: whether the leg that replaces the two around a dropped waypoint may be
    flown (clear, within the climb limit); where it may not, the close waypoint stays (half a
    metre of a leg can tip the merged one past the climb limit or into the clearance)."""
    w = np.asarray(waypoints_m, dtype=float)
    if len(w) < 3:
        return w

    def may(a: FloatArray, b: FloatArray) -> bool:
        return merge_ok is None or merge_ok(a, b)

    keep = [0]
    for i in range(1, len(w) - 1):
        if np.linalg.norm(w[i] - w[keep[-1]]) >= MIN_WAYPOINT_SPACING_M or not may(
            w[keep[-1]], w[i + 1]
        ):
            keep.append(i)
    if (
        len(keep) > 1
        and np.linalg.norm(w[-1] - w[keep[-1]]) < MIN_WAYPOINT_SPACING_M
        and may(w[keep[-2]], w[-1])
    ):
        keep.pop()
    keep.append(len(w) - 1)
    return w[keep]


def leg_check(
    geometry: WorldGeometry,
    max_climb_tan: float,
    tolerance_m: float,
    extra: Callable[[FloatArray, FloatArray], FloatArray] | None = None,
) -> Callable[[FloatArray, FloatArray], bool]:
    """Whether one leg a -> b may be flown: vertical (a column) or within the climb limit, and
    clear by the flown tolerance (of ``extra``'s margins too: other vehicles' tubes)."""

    def ok(a: FloatArray, b: FloatArray) -> bool:
        d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
        h = math.hypot(float(d[0]), float(d[1]))
        if h > 1e-6 and abs(float(d[2])) > max_climb_tan * h + 1e-6:
            return False
        aa, bb = np.asarray(a, dtype=float)[None], np.asarray(b, dtype=float)[None]
        if not bool(geometry.legs_clear(aa, bb, tolerance_m)[0]):
            return False
        return extra is None or bool(extra(aa, bb)[0] >= -tolerance_m)

    return ok


def legs_check(
    geometry: WorldGeometry,
    max_climb_tan: float,
    tolerance_m: float,
    extra: Callable[[FloatArray, FloatArray], FloatArray] | None = None,
) -> Callable[[FloatArray, FloatArray], NDArray[np.bool_]]:
    """``leg_check`` of many legs at once (M,): the same test, leg by leg."""

    def ok(a: FloatArray, b: FloatArray) -> NDArray[np.bool_]:
        a = np.asarray(a, dtype=float).reshape(-1, 3)
        b = np.asarray(b, dtype=float).reshape(-1, 3)
        d = b - a
        h = np.hypot(d[:, 0], d[:, 1])
        out = (h <= 1e-6) | (np.abs(d[:, 2]) <= max_climb_tan * h + 1e-6)
        idx = np.flatnonzero(out)
        if idx.size:
            out[idx] = geometry.legs_clear(a[idx], b[idx], tolerance_m)
        idx = np.flatnonzero(out)
        if extra is not None and idx.size:
            out[idx] = extra(a[idx], b[idx]) >= -tolerance_m
        return out

    return ok


def with_landing_column(waypoints_m: FloatArray, vehicle: Vehicle) -> FloatArray:
    """``final_action: land`` descends vertically from the goal to the ground: that column is a
    leg of the flight like any other (checked, counted in separation, reported)."""
    w = np.asarray(waypoints_m, dtype=float)
    if vehicle.final_action != "land" or w[-1, 2] < flight.ON_GROUND_M:
        return w
    foot = w[-1].copy()
    foot[2] = 0.0
    return np.concatenate([w, foot[None]])
