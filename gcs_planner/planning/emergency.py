"""PURE emergency replanning (paper section 3.3): a no-fly zone pops up while the team flies.

1. ``affected_vehicles``: whose remaining path (current position, then the waypoints from the one
   it is flying towards) enters the zone grown by the no-fly margin.
2. ``replan``: the zone joins the world; each affected vehicle's new start is one minimum turning
   radius ahead of its position along its current course (the state's ``course``: a held
   vehicle's braking line; else its velocity direction; the direction to its next waypoint when
   hovering), because its course cannot change at once. If that point is
   not clear (inside the grown zone, too close to a building), the nearest clear point along the
   course (1/2, 1/4 of the radius) is taken, and failing that the current position (the vehicle
   brakes and turns on the spot, which a multicopter can do); this is recorded in ``notes``.
   Affected vehicles are planned from there to their goals, clear in 3D of the others'
   remaining paths (and of the affected planned before them) where that finds a path
   (``PlannerConfig.replan_clear_of_others``), else alone; the others keep their remaining
   waypoints, unless the leg from where one is to its next waypoint is not clear
   (``unchecked_joins``: held off its path): it is replanned from there like an affected one.
   The remaining lengths of every airborne vehicle are re-coordinated (one arrival time
   counted from now, eqs. 13-14, loiters if needed) and separation is enforced as in planning
   (``deconflict``): of a conflicting pair an affected vehicle is replanned first; when that
   cannot separate the pair (or neither is affected), the paper's "restart the collaborative
   planning" applies and any airborne vehicle of the pair may get a new path, from one turning
   radius ahead of where it is (``ReplanResult.replanned`` lists every new path).

Every optimisation of a replan (the affected vehicles and the separation rounds after them)
runs on the in-flight replan budget, ``PlannerConfig.for_replans(in_flight=True)`` (at most 20
pigeons, 20 + 10 iterations by default, the plan's own polish; a documented setting, recorded in
``Plan.settings``): the vehicles are in the air, and the corridor seeds already clear the zone.

Every VehiclePlan in the new Plan has ``waypoints_m[0]`` = the vehicle's current position. A
vehicle the zone popped up on (``exits``) flies out by the given way first: that leg is the first
of its path, in the separation tests like every other. So does a vehicle whose start is a little
inside a building's safety distance (it flew its path within ``flight.TRACKING_TOLERANCE_M`` and
holds there): ``way_out`` steps it clear along a leg that comes no closer than it already is.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.mission.model import Mission, PlannerSettings, Vehicle
from gcs_planner.planning import flight, limits
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.flown import climb_margins
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.planner import (
    Team,
    assemble,
    coordinate_team,
    describe_failure,
    geometry_for,
    is_acceptable,
    plan_vehicle,
    resolve_separation,
)
from gcs_planner.planning.progress import Progress
from gcs_planner.planning.result import Plan, VehiclePlan
from gcs_planner.planning.single import SingleResult
from gcs_planner.planning.vehicle_path import legs_pass
from gcs_planner.world.model import NoFlyZone, World
from gcs_planner.world.query import PrismSet

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class VehicleState:
    sysid: int
    position_m: FloatArray  # (3,) ENU
    velocity_mps: FloatArray  # (3,) ENU
    next_waypoint_index: int  # into that vehicle's VehiclePlan.waypoints_m: the one it flies to
    arrived: bool = False
    # (2,) the horizontal direction it moves on from ``position_m`` when that is not its
    # velocity's: a vehicle told to hold, planned from its bounded stopping point (at rest
    # there), comes to it along its braking line and resumes straight on along that line
    course: FloatArray | None = None


@dataclass(frozen=True, eq=False)
class ReplanResult:
    plan: Plan
    affected: list[int]
    new_start_m: dict[int, FloatArray]  # of every replanned vehicle
    notes: tuple[str, ...] = field(default_factory=tuple)
    replanned: list[int] = field(default_factory=list)  # sysids with a new path to upload:
    # the affected ones, and any other that separation had to move


def remaining_path(vp: VehiclePlan, state: VehicleState) -> FloatArray:
    """(K, 3): the current position, then the waypoints still to be flown."""
    pos = np.asarray(state.position_m, dtype=float)[None]
    if state.arrived:
        return pos
    k = int(np.clip(state.next_waypoint_index, 0, len(vp.waypoints_m)))
    return np.concatenate([pos, np.asarray(vp.waypoints_m[k:], dtype=float)])


AT_GOAL_M = 1.0  # a kept vehicle with less than this to fly to its arrival point is there


def _to_arrival_m(path_m: FloatArray) -> float:
    """The length of ``path_m`` up to its arrival waypoint (the top of a landing column)."""
    w = np.asarray(path_m, dtype=float).reshape(-1, 3)
    k = flight.arrival_index(w)
    return float(np.linalg.norm(np.diff(w[: k + 1], axis=0), axis=1).sum()) if k > 0 else 0.0


def _zone_set(zone: NoFlyZone, margin_m: float) -> PrismSet:
    return PrismSet.from_no_fly_zones([zone], inflate_m=margin_m)


def check_work(world: World, states: Sequence[VehicleState], zone: NoFlyZone) -> None:
    """Refuse (WorkTooLargeError) a zone or a state so far out that sampling would not fit."""
    limits.check_zones(world, [zone])
    for st in states:
        limits.check_points(world, np.asarray(st.position_m), f"the state of system {st.sysid}")


def affected_vehicles(
    plan: Plan, states: Sequence[VehicleState], zone: NoFlyZone, settings: PlannerSettings
) -> list[int]:
    """Sysids whose remaining path comes into the zone grown by ``settings.no_fly_margin_m``."""
    zs = _zone_set(zone, settings.no_fly_margin_m)
    out = []
    for st in states:
        if st.arrived:
            continue
        w = remaining_path(plan.vehicle(st.sysid), st)
        limits.check_path(w, f"the remaining path of system {st.sysid}")
        if len(w) < 2:
            d = float(zs.signed_distance(w, 1.0).min())
        else:
            d = float(zs.segment_clearance(w[:-1], w[1:], 1.0).min())
        if d < 0.0:
            out.append(st.sysid)
    return out


JOIN_TOLERANCE_M = 0.25  # on its path, the leg from where it is may undercut its checked leg


def unchecked_joins(
    plan: Plan,
    states: Sequence[VehicleState],
    geometry: WorldGeometry,
    vehicles: Sequence[Vehicle],
) -> list[int]:
    """Sysids whose remaining path begins with a leg no one checked: from where the vehicle is
    to its next waypoint, not clear of buildings and zones (``JOIN_TOLERANCE_M``) or steeper
    than it may climb. On its path that leg is part of a checked one; off it (held where its
    way back was refused, pushed off by wind) it is not, and kept as it is a re-coordination
    would send the vehicle along it (seen: a held vehicle's refused way back, 1.7 km through
    buildings, uploaded with a loiter added and flown 13 m into a building)."""
    out = []
    by_id = {v.sysid: v for v in vehicles}
    for st in states:
        if st.arrived or st.sysid not in by_id:
            continue
        w = remaining_path(plan.vehicle(st.sysid), st)
        if len(w) < 2 or float(np.linalg.norm(w[1] - w[0])) < 1e-6:
            continue
        a, b = w[:1], w[1:2]
        bad = bool(geometry.leg_margins(a, b)[0] < -JOIN_TOLERANCE_M)
        if np.hypot(*(b - a)[0, :2]) >= flight.VERTICAL_H_M:  # columns are flown vertically
            tan_max = float(np.tan(np.radians(by_id[st.sysid].max_climb_angle_deg)))
            bad |= bool(climb_margins(tan_max)(a, b)[0] < -JOIN_TOLERANCE_M)
        if bad:
            out.append(st.sysid)
    return out


def course_of(state: VehicleState, vp: VehiclePlan) -> FloatArray | None:
    """Unit horizontal course: the state's ``course`` when given, else the velocity's, or
    towards the next waypoint when hovering."""
    if state.course is not None:
        c = np.asarray(state.course, dtype=float)[:2]
        if np.hypot(*c) > 1e-9:
            return c / np.hypot(*c)
    v = np.asarray(state.velocity_mps, dtype=float)[:2]
    if np.hypot(*v) > 0.5:
        return v / np.hypot(*v)
    k = int(np.clip(state.next_waypoint_index, 0, len(vp.waypoints_m) - 1))
    d = np.asarray(vp.waypoints_m[k], dtype=float)[:2] - np.asarray(state.position_m)[:2]
    n = float(np.hypot(*d))
    return d / n if n > 1e-6 else None


def start_ahead(
    state: VehicleState,
    vp: VehiclePlan,
    vehicle: Vehicle,
    geometry: WorldGeometry,
    tolerance_m: float,
) -> tuple[FloatArray, str | None]:
    """The new start one turning radius ahead along the course, or the nearest clear fallback."""
    pos = np.asarray(state.position_m, dtype=float)
    u = course_of(state, vp)
    if u is None:
        return (
            pos.copy(),
            f"{vehicle.name}: no course (hovering at its waypoint): starts where it is",
        )
    for frac in (1.0, 0.5, 0.25):
        p = pos.copy()
        p[:2] += frac * vehicle.turn_radius_m * u
        if geometry.leg_margins(pos[None], p[None])[0] >= -tolerance_m:
            note = (
                None
                if frac == 1.0
                else (
                    f"{vehicle.name}: the point one turning radius ahead is not clear; "
                    f"new start {frac:g} R ahead"
                )
            )
            return p, note
    return pos.copy(), (
        f"{vehicle.name}: nothing ahead along the course is clear: brakes and "
        f"replans from its current position"
    )


WAY_OUT_STEPS_M = (0.5, 1.0, 1.5, 2.0, 3.0)  # how far ``way_out`` looks, nearest first
_WAY_OUT_DIRS = np.vstack(
    [
        np.column_stack(
            [np.cos(np.arange(16) * np.pi / 8), np.sin(np.arange(16) * np.pi / 8), np.zeros(16)]
        ),
        [[0.0, 0.0, 1.0]],
    ]
)


def way_out(
    start_m: FloatArray, geometry: WorldGeometry, tolerance_m: float, ceiling_m: float
) -> FloatArray | None:
    """For a start inside the safety distance by no more than ``flight.TRACKING_TOLERANCE_M``:
    the nearest point (16 directions level, and up, ``WAY_OUT_STEPS_M`` away) that is clear
    with ``tolerance_m`` to spare, reached by a straight leg that comes no closer to anything
    than the start is (the vehicle is there already: the leg makes nothing worse). None when
    the start is deeper inside, or no such point is found. Nothing above ``ceiling_m`` (the
    altitude band's top) is taken."""
    p = np.asarray(start_m, dtype=float)
    m0 = float(geometry.leg_margins(p[None], p[None])[0])
    if m0 < -flight.TRACKING_TOLERANCE_M:
        return None
    for step_m in WAY_OUT_STEPS_M:
        cand = p[None] + step_m * _WAY_OUT_DIRS
        at = geometry.leg_margins(cand, cand)
        leg = geometry.leg_margins(np.repeat(p[None], len(cand), axis=0), cand)
        ok = (at >= tolerance_m) & (leg >= m0 - 1e-6) & (cand[:, 2] <= ceiling_m)
        if ok.any():
            return cand[int(np.argmax(np.where(ok, at, -np.inf)))]
    return None


def _start_inside(
    geometry: WorldGeometry, p_m: FloatArray, zone: NoFlyZone, settings: PlannerSettings
) -> str:
    """Why no path can start at ``p_m``: which keep-out it is inside, and by how much."""
    at = np.round(p_m, 1).tolist()
    zone_m = geometry.no_fly_clearance(p_m[None])
    if zone_m < 0.0:
        return (
            f"it is inside a no-fly zone ({zone.name!r} is the new one) or its "
            f"{settings.no_fly_margin_m} m margin at {at}: it must leave the zone before a path "
            f"can be planned"
        )
    d = geometry.building_clearance(p_m[None])
    return (
        f"it is {d:.2f} m from a building at {at}, inside the {geometry.building_required_m:g} m "
        f"safety distance by more than the {flight.TRACKING_TOLERANCE_M:g} m tracking tolerance "
        f"(or in a keep-out volume): no path can start there"
    )


def replan(
    mission: Mission,
    plan: Plan,
    states: Sequence[VehicleState],
    zone: NoFlyZone,
    rng: np.random.Generator,
    *,
    progress: Progress | None = None,
    config: PlannerConfig | None = None,
    also: Sequence[int] = (),
    exits: Mapping[int, FloatArray] | None = None,
) -> ReplanResult:
    """Replan the team around a new no-fly zone (see module docstring). ``also``: sysids
    replanned from their states whether or not the zone meets their paths (a held vehicle whose
    way back onto its path was refused). ``exits``: sysid -> the point outside the zone an
    affected vehicle inside it (or its margin) leaves by first (the caller checked that leg
    against the world): its path is planned from there, and the way out is its first leg
    (``waypoints_m`` = its position, the exit, then the path), so separation counts it too."""
    exits = dict(exits or {})
    check_work(mission.world, states, zone)
    # airborne: a vehicle that cannot be made to arrive with the others arrives early instead
    cfg = replace(config or PlannerConfig(settings=mission.planner), arrive_early_if_no_loiter=True)
    s = cfg.settings
    rcfg = cfg.for_replans(in_flight=True)  # the in-flight budget (PlannerConfig.replan_*)
    new_mission = mission.with_world(mission.world.with_no_fly_zone(zone))
    geo = geometry_for(new_mission, cfg)
    by_id = {st.sysid: st for st in states}

    def state_of(v: Vehicle) -> VehicleState:  # no telemetry: it has not moved along its plan
        st = by_id.get(v.sysid)
        return st if st is not None else VehicleState(v.sysid, start_of[v.sysid], np.zeros(3), 1)

    start_of = {vp.sysid: vp.waypoints_m[0] for vp in plan.vehicles}
    affected = list(dict.fromkeys([*affected_vehicles(plan, states, zone, s), *also]))
    vehicles = list(mission.vehicles)
    # a kept vehicle off its path (the leg to its next waypoint unchecked) is replanned too
    joins = [x for x in unchecked_joins(plan, states, geo, vehicles) if x not in affected]
    affected += joins
    n = len(vehicles)
    results: list[SingleResult | None] = [None] * n
    waypoints: list[FloatArray] = []
    base: list[VehiclePlan | None] = []
    prefix: list[FloatArray | None] = [None] * n
    starts: list[FloatArray] = []
    active: list[bool] = []
    notes: list[str] = [
        f"{v.name}: the leg from where it is to its next waypoint is not clear: replanned "
        "from there"
        for v in vehicles
        if v.sysid in joins
    ]
    new_start: dict[int, FloatArray] = {}
    evaluations = 0
    # the kept vehicles' remaining paths (and the affected ones' new paths, in turn): the
    # tubes an affected vehicle is planned clear of (``PlannerConfig.replan_clear_of_others``)
    radius_m = s.separation_m + 1.0
    kept_paths: list[FloatArray] = []
    new_paths: list[FloatArray] = []
    for v in vehicles:
        st = state_of(v)
        if v.sysid in affected or st.arrived:
            continue
        rem = remaining_path(plan.vehicle(v.sysid), st)
        if _to_arrival_m(rem) >= AT_GOAL_M:
            kept_paths.append(rem)
    for i, v in enumerate(vehicles):
        vp = plan.vehicle(v.sysid)
        st = state_of(v)
        base.append(vp)
        rem = remaining_path(vp, st)
        # a kept vehicle at its goal (its arrival not heard yet: it holds there, or descends its
        # landing column) has no path left to time: coordinated like an arrived one
        at_goal = v.sysid not in affected and _to_arrival_m(rem) < AT_GOAL_M
        active.append(not (st.arrived or at_goal))
        pos = np.asarray(st.position_m, dtype=float)
        starts.append(pos)
        p0, note = start_ahead(st, vp, v, geo, cfg.flown_tolerance_m)
        if v.sysid not in affected:
            # kept; should separation need to move it, it starts ahead like the affected ones
            waypoints.append(rem)
            if active[i]:
                starts[i] = p0
                prefix[i] = pos[None] if np.linalg.norm(p0 - pos) > 1e-6 else None
            continue
        if v.sysid in exits:  # out of the zone first: its path starts at the exit
            p0 = np.asarray(exits[v.sysid], dtype=float)
            note = f"{v.name}: leaves {zone.name!r} by {np.round(p0, 1).tolist()} first"
        if note:
            notes.append(note)
        if geo.leg_margins(p0[None], p0[None])[0] < -cfg.flown_tolerance_m:
            top_m = min(s.altitude_max_m, float(mission.world.bounds_max_m[2]))
            out = way_out(p0, geo, cfg.flown_tolerance_m, top_m)
            if out is None:
                raise InfeasibleMissionError(_start_inside(geo, p0, zone, s), vehicle=v.name)
            notes.append(
                f"{v.name}: its start {np.round(p0, 1).tolist()} is inside the safety distance "
                f"(within the tracking tolerance); it steps clear to {np.round(out, 1).tolist()}"
            )
            p0 = out
        res = None
        tubes = [*kept_paths, *new_paths]
        if cfg.replan_clear_of_others and tubes:
            # clear of the others' paths from the start: no separation round to part them
            tubed = plan_vehicle(
                v,
                p0,
                geo,
                rcfg,
                rng,
                progress=progress,
                tubes=tubes,
                tube_radius_m=radius_m,
                stage_label=v.name,
            )
            evaluations += tubed.evaluations
            if (
                not tubed.stats.get("ends_blocked")
                and is_acceptable(tubed, cfg)
                and (tubed.feasible or legs_pass(tubed, tubes, radius_m))
            ):
                res = tubed
        if res is None:
            res = plan_vehicle(v, p0, geo, rcfg, rng, progress=progress)
            evaluations += res.evaluations
        new_paths.append(res.waypoints_m)
        if not is_acceptable(res, cfg):
            raise InfeasibleMissionError(
                describe_failure(res, cfg.flown_tolerance_m), vehicle=v.name
            )
        results[i] = res
        starts[i] = p0
        new_start[v.sysid] = p0
        moved = bool(np.linalg.norm(p0 - pos) > 1e-6)
        prefix[i] = pos[None] if moved else None
        waypoints.append(np.concatenate([pos[None], res.waypoints_m]) if moved else res.waypoints_m)
        notes.append(f"{v.name}: replanned around {zone.name!r} from {np.round(p0, 1).tolist()}")
    team = Team(vehicles, results, waypoints, [0.0] * n, notes, evaluations, base, prefix)
    co = coordinate_team(team, geo, cfg, active)
    hit = [v.sysid in affected for v in vehicles]
    co, min3, min4 = resolve_separation(
        team, geo, rcfg, rng, progress, co, active, active, starts, preferred=hit
    )
    for i in sorted(team.replanned):
        if not hit[i]:
            new_start[vehicles[i].sysid] = starts[i]
    replanned = sorted(set(affected) | {vehicles[i].sysid for i in team.replanned})
    new_plan = assemble(team, co, geo, cfg, min3, min4, active)
    return ReplanResult(new_plan, affected, new_start, tuple(team.notes), replanned)
