"""PURE top level of cooperative planning (the paper's Fig. 2): plan every vehicle, coordinate.

1. Each vehicle's path is optimised alone (ECM-PIO or PIO on the eq. 12 cost) and turned into
   flown straight legs; a vehicle without a feasible path raises InfeasibleMissionError.
2. Time coordination (eqs. 13-14): one arrival time, a cruise speed per vehicle; if the window is
   empty the short paths get a loiter (``cooperation.lengthen``) or planning fails.
3. Separation: pairs closer than ``separation_m`` replan the worse-fitness (higher cost) vehicle
   with the other vehicles' paths as tube obstacles (prioritised planning), then re-coordinate.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.mission.model import Mission, Vehicle
from gcs_planner.planning import cooperation, corridor, separation
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.progress import Progress, ProgressEvent
from gcs_planner.planning.result import Plan, VehiclePlan
from gcs_planner.planning.single import SingleResult, build_cost, deterministic_seeds, optimise

FloatArray = NDArray[np.float64]


def geometry_for(mission: Mission, config: PlannerConfig) -> WorldGeometry:
    s = config.settings
    return WorldGeometry.build(
        mission.world,
        building_required_m=s.building_safety_m if config.solid_clearance_hard else 0.0,
        no_fly_margin_m=s.no_fly_margin_m,
        wind_hard=config.wind_inside_infeasible,
    )


def check_endpoints(vehicle: Vehicle, start_m: FloatArray, geometry: WorldGeometry) -> None:
    """Fail early, with a reason a user can act on, when no path can exist."""
    for label, p in (("start", start_m), ("goal", vehicle.goal_m)):
        pt = np.asarray(p, dtype=float)[None]
        m = float(geometry.leg_margins(pt, pt)[0])
        if m < -0.5:
            d = geometry.building_clearance(pt, 1000.0)
            raise InfeasibleMissionError(
                f"{label} {np.round(p, 1).tolist()} is inside a keep-out volume or closer than the "
                f"required clearance (building distance {d:.1f} m, required "
                f"{geometry.building_required_m:.1f} m)",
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
) -> SingleResult:
    """One vehicle's path. ``frame = "auto"``: a corridor route is searched first; if a
    deterministic line-frame seed (straight line at some altitude, or the route's line-frame
    image) already passes every hard constraint the line frame is optimised, else the route
    frame (offsets from the corridor route). The probe's evaluations are counted."""
    label = stage_label or vehicle.name
    route_m = None
    if config.frame in ("auto", "route"):
        route_m = corridor_route(vehicle, start_m, geometry, config, tubes, tube_radius_m)
    if config.frame == "line" or (config.frame == "auto" and route_m is None):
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
    assert route_m is not None
    if config.frame == "auto":
        line = build_cost(
            vehicle,
            start_m,
            vehicle.goal_m,
            geometry,
            config,
            frame="line",
            seed_routes=[route_m],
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
    else:
        spent = 0
    cost = build_cost(
        vehicle,
        start_m,
        vehicle.goal_m,
        geometry,
        config,
        frame="route",
        route_m=route_m,
        tubes=tubes,
        tube_radius_m=tube_radius_m,
    )
    res = optimise(cost, config, rng, progress=progress, label=label)
    return replace(
        res, evaluations=res.evaluations + spent, stats={**res.stats, "frame_route": 1.0}
    )


def corridor_grid_key(geometry: WorldGeometry, config: PlannerConfig) -> tuple[float, float]:
    """The altitude and cell size of the corridor search's free grid."""
    s = config.settings
    hi = float(min(s.altitude_max_m, geometry.world.bounds_max_m[2]))
    span = float(np.max(geometry.world.bounds_max_m[:2] - geometry.world.bounds_min_m[:2]))
    return hi, config.corridor_cell(span)


def corridor_route(
    vehicle: Vehicle,
    start_m: FloatArray,
    geometry: WorldGeometry,
    config: PlannerConfig,
    tubes: Sequence[FloatArray] = (),
    tube_radius_m: float = 0.0,
) -> FloatArray | None:
    hi, cell = corridor_grid_key(geometry, config)
    return corridor.route(
        geometry,
        np.asarray(start_m, float),
        vehicle.goal_m,
        hi,
        cell,
        tolerance_m=config.flown_tolerance_m,
        cache=geometry.route_cache,
        spacing_m=config.spacing_m(),
        tubes=tubes,
        tube_radius_m=tube_radius_m,
    )


@dataclass
class Team:
    """Mutable working state of a team while it is coordinated (internal to planning)."""

    vehicles: list[Vehicle]
    results: list[SingleResult | None]  # None: the vehicle keeps ``base[i]``'s remaining path
    waypoints: list[FloatArray]
    loiter: list[float]
    notes: list[str]
    evaluations: int = 0
    base: list[VehiclePlan | None] | None = None  # plans kept from before (emergency replanning)
    prefix: list[FloatArray | None] | None = None  # waypoints flown before a replanned path

    def cost(self, i: int) -> float:
        r = self.results[i]
        if r is not None:
            return r.cost
        b = self.base[i] if self.base else None
        return b.cost if b is not None else 0.0


def coordinate_team(
    team: Team,
    geometry: WorldGeometry,
    config: PlannerConfig,
    active: Sequence[bool] | None = None,
) -> cooperation.Coordination:
    """Speeds and the arrival time for the active vehicles; loiters the short paths if needed."""
    act = list(active) if active is not None else [True] * len(team.vehicles)
    idx = [i for i, a in enumerate(act) if a]
    vmin = [team.vehicles[i].speed_min_mps for i in idx]
    vmax = [team.vehicles[i].speed_max_mps for i in idx]

    def lengths() -> list[float]:
        return [
            float(np.linalg.norm(np.diff(team.waypoints[i], axis=0), axis=1).sum()) for i in idx
        ]

    co = cooperation.coordinate(lengths(), vmin, vmax)
    if co is None:
        L = lengths()
        extra = cooperation.required_extra_m(L, vmin, vmax, config.loiter_slack)

        def clear(a: FloatArray, b: FloatArray) -> bool:
            return bool((geometry.leg_margins(a, b) >= -config.flown_tolerance_m).all())

        for k, i in enumerate(idx):
            if extra[k] <= 0:
                continue
            v = team.vehicles[i]
            got = cooperation.lengthen(
                team.waypoints[i],
                float(extra[k]),
                v.turn_radius_m,
                clear,
                config.settings.altitude_min_m,
            )
            if got is None:
                raise InfeasibleMissionError(
                    f"cannot arrive together: path lengths {min(L):.0f}-{max(L):.0f} m (ratio "
                    f"{max(L) / min(L):.2f}) exceed the speed ratio allowed by the speed ranges, "
                    f"and no clear loiter of {extra[k]:.0f} m fits along the path",
                    vehicle=v.name,
                )
            team.waypoints[i] = got[0]
            team.loiter[i] += float(extra[k])
            team.notes.append(
                f"{v.name}: loiter of {extra[k]:.0f} m added at waypoint {got[1]} to arrive together"
            )
        co = cooperation.coordinate(lengths(), vmin, vmax)
        if co is None:  # pragma: no cover - lengthening is exact up to rounding
            raise InfeasibleMissionError("cannot coordinate arrival times after lengthening")
    return co


def pick_replanned(team: Team, cands: list[int], i: int, j: int, sep: float) -> int:
    """The vehicle of a conflicting pair to replan: not one whose own start or goal lies within
    the separation of the other's path (moving it cannot help), else the worse fitness."""
    if len(cands) == 1:
        return cands[0]

    def pinned(k: int, other: int) -> bool:
        w = team.waypoints[k]
        ends = np.array([w[0], w[-1]])
        o = team.waypoints[other]
        d = separation.segment_distances(ends[:, None], ends[:, None], o[None, :-1], o[None, 1:])
        return bool(d.min() < sep)

    pi, pj = pinned(i, j), pinned(j, i)
    if pi != pj:
        return j if pi else i
    return max(cands, key=team.cost)


def resolve_separation(
    team: Team,
    geometry: WorldGeometry,
    config: PlannerConfig,
    rng: np.random.Generator,
    progress: Progress | None,
    co: cooperation.Coordination,
    active: Sequence[bool] | None = None,
    replannable: Sequence[bool] | None = None,
    starts: Sequence[FloatArray] | None = None,
) -> tuple[cooperation.Coordination, float, float]:
    sep = config.settings.separation_m
    n = len(team.vehicles)
    act = list(active) if active is not None else [True] * n
    can = list(replannable) if replannable is not None else [True] * n
    idx = [i for i in range(n) if act[i]]
    tried: set[tuple[int, int, int]] = set()
    for rnd in range(config.separation_rounds):
        speeds = dict(zip(idx, co.speeds_mps, strict=True))
        d3, d4 = separation.pairwise([team.waypoints[i] for i in idx], [speeds[i] for i in idx])
        metric = d3 if config.separation_rule == "3d" else d4
        if len(idx) < 2 or metric.min() >= sep:
            break
        a, b = np.unravel_index(int(np.argmin(metric)), metric.shape)
        i, j = sorted((idx[int(a)], idx[int(b)]))
        cands = [k for k in (i, j) if can[k]]
        if cands:
            first = pick_replanned(team, cands, i, j, sep)
            cands = [first] + [k for k in cands if k != first]
        cands = [k for k in cands if (i, j, k) not in tried]
        if not cands:
            team.notes.append(
                f"{team.vehicles[i].name}/{team.vehicles[j].name}: {float(metric.min()):.1f} m "
                f"apart; no replan separates them"
            )
            break
        accepted = False
        for worse in cands:
            tried.add((i, j, worse))
            v = team.vehicles[worse]
            if progress:
                progress(
                    ProgressEvent(
                        "separation",
                        v.name,
                        rnd + 1,
                        config.separation_rounds,
                        float(metric.min()),
                        0,
                        f"{team.vehicles[i].name}/{team.vehicles[j].name} "
                        f"{float(metric.min()):.1f} m < {sep} m: replanning {v.name}",
                    )
                )
            tubes = [team.waypoints[k] for k in idx if k != worse]
            start = starts[worse] if starts is not None else v.start_m
            res = plan_vehicle(
                v,
                start,
                geometry,
                config,
                rng,
                progress=progress,
                tubes=tubes,
                tube_radius_m=sep + 1.0,
                stage_label=v.name,
            )
            team.evaluations += res.evaluations
            if not is_acceptable(res, config) or not res.feasible:
                team.notes.append(f"{v.name}: no path clear of the other paths found")
                continue
            team.results[worse] = res
            pre = team.prefix[worse] if team.prefix else None
            team.waypoints[worse] = (
                res.waypoints_m if pre is None else np.concatenate([pre, res.waypoints_m])
            )
            team.loiter[worse] = 0.0
            team.notes.append(
                f"{v.name}: replanned around the other paths (separation round {rnd + 1})"
            )
            co = coordinate_team(team, geometry, config, act)
            accepted = True
            break
        if not accepted:
            break
    speeds = dict(zip(idx, co.speeds_mps, strict=True))
    d3, d4 = separation.pairwise([team.waypoints[i] for i in idx], [speeds[i] for i in idx])
    min3, min4 = (
        float(d3.min()) if len(idx) > 1 else float("inf"),
        float(d4.min()) if len(idx) > 1 else float("inf"),
    )
    if min3 < sep:
        if min4 >= sep:
            team.notes.append(
                f"paths come within {min3:.1f} m in space but the vehicles never "
                f"closer than {min4:.1f} m in time (accepted by the 4D rule)"
            )
        else:
            raise InfeasibleMissionError(
                f"separation: vehicles come within {min4:.1f} m (< {sep} m) at the assigned speeds "
                f"and replanning could not separate their paths"
            )
    return co, min3, min4


MapFn = Callable[[Callable[[Any], Any], Iterable[Any]], Iterable[Any]]


@dataclass(frozen=True)
class _InitialTask:
    vehicle: Vehicle
    geometry: WorldGeometry
    config: PlannerConfig
    rng: np.random.Generator
    progress: Progress | None


def _initial_plan(task: _InitialTask) -> SingleResult:
    """One vehicle's initial plan (module level so a process pool can pickle it)."""
    v = task.vehicle
    return plan_vehicle(v, v.start_m, task.geometry, task.config, task.rng, progress=task.progress)


def plan(
    mission: Mission,
    rng: np.random.Generator,
    *,
    progress: Progress | None = None,
    config: PlannerConfig | None = None,
    map_fn: MapFn | None = None,
) -> Plan:
    """Plan the whole team (see module docstring). Deterministic for a given ``rng`` state.

    ``map_fn`` (default: the builtin ``map``) runs the independent initial per-vehicle plans;
    the edge may pass e.g. ``ProcessPoolExecutor.map`` (tasks and results pickle). With a
    ``map_fn`` the initial plans report no optimiser progress (a callback need not pickle);
    the plan is the same either way."""
    cfg = config or PlannerConfig(settings=mission.planner)
    geo = geometry_for(mission, cfg)
    vehicles = list(mission.vehicles)
    for v in vehicles:
        check_endpoints(v, v.start_m, geo)
    # one child stream per vehicle: the initial plans are independent of each other and of
    # the order ``map_fn`` runs them in (a process pool gives the same plan as ``map``)
    streams = rng.spawn(len(vehicles))
    serial = map_fn is None
    if not serial and cfg.frame in ("auto", "route"):
        # the corridor grid depends on the world only: build it once here, so every worker
        # receives it with the geometry instead of building its own
        corridor.cached_grid(geo, *corridor_grid_key(geo, cfg), geo.route_cache)
    tasks = [
        _InitialTask(v, geo, cfg, r, progress if serial else None)
        for v, r in zip(vehicles, streams, strict=True)
    ]
    results = []
    for v, res in zip(vehicles, (map_fn or map)(_initial_plan, tasks), strict=True):
        if not is_acceptable(res, cfg):
            raise InfeasibleMissionError(
                describe_failure(res, cfg.flown_tolerance_m), vehicle=v.name
            )
        results.append(res)
        if progress:
            progress(
                ProgressEvent(
                    "flown",
                    v.name,
                    1,
                    1,
                    res.cost,
                    res.evaluations,
                    f"{len(res.waypoints_m)} waypoints, {res.length_m:.0f} m",
                )
            )
    team = Team(
        vehicles,
        list[SingleResult | None](results),
        [r.waypoints_m for r in results],
        [0.0] * len(vehicles),
        [],
        sum(r.evaluations for r in results),
    )
    co = coordinate_team(team, geo, cfg)
    co, min3, min4 = resolve_separation(team, geo, cfg, rng, progress, co)
    return assemble(team, co, geo, cfg, min3, min4)


def _vehicle_stats(team: Team) -> dict[str, dict[str, object]]:
    """Per vehicle: the frame the optimiser used and its counters (clips, Cauchy clips)."""
    out: dict[str, dict[str, object]] = {}
    for v, r in zip(team.vehicles, team.results, strict=True):
        if r is None:
            out[v.name] = {"replanned": False}
            continue
        st = dict(r.stats)
        frame = "route" if st.pop("frame_route", 0.0) else "line"
        st.pop("frame_line", None)
        out[v.name] = {"frame": frame, "evaluations": r.evaluations, **st}
    return out


def assemble(
    team: Team,
    co: cooperation.Coordination,
    geo: WorldGeometry,
    cfg: PlannerConfig,
    min3: float,
    min4: float,
    active: Sequence[bool] | None = None,
) -> Plan:
    """The Plan of a coordinated team; vehicles without a new result keep their base plan's
    data with the new waypoints, length and speed."""
    act = list(active) if active is not None else [True] * len(team.vehicles)
    speeds = iter(co.speeds_mps)
    vps = []
    for i, v in enumerate(team.vehicles):
        w = team.waypoints[i]
        base = team.base[i] if team.base else None
        speed = float(next(speeds)) if act[i] else (base.cruise_speed_mps if base else 0.0)
        length = float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum()) if len(w) > 1 else 0.0
        margin = float(geo.leg_margins(w[:-1], w[1:]).min()) if len(w) > 1 else 0.0
        common = dict(
            waypoints_m=w,
            length_m=length,
            cruise_speed_mps=speed,
            feasible=bool(margin >= -cfg.flown_tolerance_m),
            min_clearance_m=geo.building_clearance(w),
            loiter_m=team.loiter[i],
            min_no_fly_clearance_m=geo.no_fly_clearance(w),
        )
        r = team.results[i]
        if r is None:
            assert base is not None
            vps.append(replace(base, **common))  # type: ignore[arg-type]
            continue
        vps.append(
            VehiclePlan(
                name=v.name,
                sysid=v.sysid,
                cost=r.cost,
                smoothed_m=r.smoothed_m,
                control_points_m=r.control_points_m,
                convergence=r.convergence,
                evaluations=r.evaluations,
                convergence_evaluations=r.convergence_evaluations,
                **common,  # type: ignore[arg-type]
            )
        )
    return Plan(
        vehicles=tuple(vps),
        arrival_time_s=co.arrival_time_s,
        min_separation_m=min3,
        min_approach_4d_m=min4,
        algorithm=cfg.settings.algorithm,
        seed=cfg.settings.seed,
        evaluations=int(team.evaluations),
        settings={**cfg.as_dict(), "vehicles": _vehicle_stats(team)},
        notes=tuple(team.notes),
    )
