"""PURE top level of cooperative planning (the paper's Fig. 2): plan every vehicle, coordinate.

1. Each vehicle's path is optimised alone (ECM-PIO or PIO on the eq. 12 cost) and turned into
   flown straight legs; a vehicle without a feasible path raises InfeasibleMissionError.
2. Time coordination (eqs. 13-14): one arrival time, a cruise speed per vehicle; if the window is
   empty the early vehicles wait at the top of their takeoff column (a start delay), else the
   short paths get a loiter (``cooperation.lengthen``), or planning fails.
3. Separation (``deconflict``, the mission's ``3d`` or ``4d`` rule): prioritised planning; the
   vehicles in no conflict keep their paths, a conflicting one is replanned in 3D (altitude
   layers; the paper's between-the-paths corridor with ``deconfliction = "between"``), then the
   team is re-coordinated.

One vehicle's pipeline is ``vehicle_path.plan_vehicle``; the names other modules used to import
from here are re-exported.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.mission.model import Mission, Vehicle
from gcs_planner.planning import cooperation, corridor
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.deconflict import Team, coordinate_team, resolve_separation
from gcs_planner.planning.flown import polyline_length
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.progress import Progress, ProgressEvent
from gcs_planner.planning.result import Plan, VehiclePlan
from gcs_planner.planning.single import SingleResult
from gcs_planner.planning.vehicle_path import (
    check_endpoints,
    corridor_grid_key,
    corridor_pad_m,
    corridor_route,
    describe_failure,
    geometry_for,
    is_acceptable,
    plan_vehicle,
)

__all__ = [
    "Team",
    "assemble",
    "check_endpoints",
    "coordinate_team",
    "corridor_route",
    "describe_failure",
    "geometry_for",
    "is_acceptable",
    "plan",
    "plan_vehicle",
    "resolve_separation",
]

FloatArray = NDArray[np.float64]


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
        hi, cell = corridor_grid_key(geo, cfg)
        pad = corridor_pad_m(cell, cfg.corridor_pad_max_m)
        corridor.cached_grid(geo, hi, cell, geo.route_cache, pad)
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
    co, min3, min4 = resolve_separation(team, geo, cfg, rng, progress, co, map_fn=map_fn)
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
    holds = iter(co.holds_s or [0.0] * len(co.speeds_mps))
    vps = []
    for i, v in enumerate(team.vehicles):
        w = team.waypoints[i]
        base = team.base[i] if team.base else None
        speed = float(next(speeds)) if act[i] else (base.cruise_speed_mps if base else 0.0)
        hold = float(next(holds)) if act[i] else (base.start_hold_s if base else 0.0)
        length = polyline_length(w)
        margin = float(geo.leg_margins(w[:-1], w[1:]).min()) if len(w) > 1 else 0.0
        common = dict(
            waypoints_m=w,
            length_m=length,
            cruise_speed_mps=speed,
            feasible=bool(margin >= -cfg.flown_tolerance_m),
            min_clearance_m=geo.building_clearance(w),
            loiter_m=team.loiter[i],
            min_no_fly_clearance_m=geo.no_fly_clearance(w),
            start_hold_s=hold,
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
