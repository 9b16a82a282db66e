"""PURE team coordination and separation (paper section 3.2): arrival times, then no conflicts.

``coordinate_team`` applies eqs. 13-14 to the team's flown lengths (loitering the short paths when
the window is empty; a loiter keeps clear of buildings and of the other vehicles' paths).

``resolve_separation`` enforces the mission's separation rule on the whole flights (takeoff and
landing columns included):

- ``"3d"``: every pair of paths keeps ``separation_m`` apart in space (crossings only above or
  below each other: altitude layers);
- ``"4d"`` (the default of a mission): the vehicles keep ``separation_m`` apart at every moment
  even when either of them runs up to ``separation_buffer_s`` late or early against the plan
  (``separation.buffered_approach``, exact): an ASTM F3548-style operational intent, each path a
  volume over a time window. Paths may cross in plan view at the same height when their times
  there differ by more than the buffer.

Prioritised planning: vehicles in no conflict are never touched. Of the vehicles in conflict one
is replanned at a time, against what it must stay clear of: under ``3d`` all other paths; under
``4d`` only the legs of its partners' paths that it meets within the buffer (their volumes over
their time windows, and the legs its detour will reach that they fly while it flies,
``conflict_legs``, kept over the rounds while those paths stand), so it may still cross the rest
of their paths at other times. Which one: under ``3d`` never one whose own
fixed parts (its start and takeoff column, its goal and landing column) are within the
separation of its partner's path (moving it cannot help; under ``4d`` a replan that cannot keep
out of a reserved leg fails and the partner is tried), first the ``preferred`` ones (emergency: the affected
vehicles), then the one in most conflicts (fewest replans, hence the least added length), then
the worse fitness (the paper). With ``separation_pick = "shortest"`` the best two candidates are
both replanned and the shorter team kept. A vehicle whose replan fails is set aside until
another path changes. A separation replan runs on the replan budget
(``PlannerConfig.for_replans``) unless ``separation_replan_budget`` is off.

How a path is moved (``deconfliction``): ``"layers"`` (default) replans it with the other paths
as 3D tubes (radius ``separation_m`` + 1 m), so it passes above or below them where that is
shorter than going round; ``"between"`` follows the paper first: its corridor search keeps to
the space between the other paths in plan view (no crossing), falling back to 3D tubes when that
space does not join its start to its goal. If separation cannot be restored, planning fails
naming the pair and their distance.

The map hook (``separation_batch``, ``map_fn``): with ``config.separation_batch`` each round
replans one vehicle of every disjoint conflicting pair (closest pairs first; of a pair not one
pinned by the other's path, the preferred one, else the worse fitness), each against all other
paths at the round's start and on its own child stream of ``rng``, through ``map_fn`` (default
the builtin ``map``); the results are applied in pair order, so the plan is the same whatever runs
the replans (one process, a process pool, Ray). The rounds above are then not run.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.mission.model import Vehicle
from gcs_planner.planning import cooperation, flight, separation
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.flown import polyline_length
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.progress import Progress, ProgressEvent
from gcs_planner.planning.result import VehiclePlan
from gcs_planner.planning.single import SingleResult
from gcs_planner.planning.vehicle_path import (
    corridor_routes,
    is_acceptable,
    legs_pass,
    plan_vehicle,
)

FloatArray = NDArray[np.float64]
MapFn = Callable[[Callable[[Any], Any], Iterable[Any]], Iterable[Any]]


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
    replanned: set[int] = field(default_factory=set)  # indices given a new path for separation
    unloitered: dict[int, FloatArray] = field(default_factory=dict)  # paths before their loiter

    def cost(self, i: int) -> float:
        r = self.results[i]
        if r is not None:
            return r.cost
        b = self.base[i] if self.base else None
        return b.cost if b is not None else 0.0


ARRIVES_EARLY = "before the others at its lowest speed"  # in the note of an in-flight fallback


def _drop_arrival_notes(team: Team) -> None:
    """Forget the last coordination's waits, loiters and early arrivals (a new one says its own)."""
    team.notes[:] = [n for n in team.notes if not n.endswith("to arrive together")]


def coordinate_team(
    team: Team,
    geometry: WorldGeometry,
    config: PlannerConfig,
    active: Sequence[bool] | None = None,
) -> cooperation.Coordination:
    """Speeds and the arrival time for the active vehicles (the flight-time model of
    ``planning.flight``); loiters the short paths if needed. A vehicle loitered before gets its
    path without that loiter back first, so loiters never stack. A loiter keeps the building
    clearance and ``separation_m`` from the other active vehicles' paths."""
    act = list(active) if active is not None else [True] * len(team.vehicles)
    idx = [i for i, a in enumerate(act) if a]
    vs = [team.vehicles[i] for i in idx]
    vmin = [v.speed_min_mps for v in vs]
    vmax = [v.speed_max_mps for v in vs]
    climb = [v.climb_rate_mps for v in vs]
    descent = [v.descent_rate_mps for v in vs]
    for i in idx:
        if i in team.unloitered:
            team.waypoints[i] = team.unloitered.pop(i)
            team.loiter[i] = 0.0

    def coordinate(hold_max_s: float = 0.0) -> cooperation.Coordination | None:
        return cooperation.coordinate_paths(
            [team.waypoints[i] for i in idx],
            vmin,
            vmax,
            climb,
            descent,
            hold_max_s=hold_max_s,
            slack=config.loiter_slack,
        )

    # each coordination replaces the last one's waits and loiters (and their notes)
    _drop_arrival_notes(team)
    co = coordinate(config.start_hold_max_s)
    if co is not None:
        for k, i in enumerate(idx):
            if co.hold_s(k) > 0.0:
                team.notes.append(
                    f"{team.vehicles[i].name}: waits {co.hold_s(k):.0f} s at the top of its "
                    "takeoff column to arrive together"
                )
        return co

    sep = config.settings.separation_m

    def clear_of_others(i: int):  # type: ignore[no-untyped-def]
        def clear(a: FloatArray, b: FloatArray) -> bool:
            if not bool((geometry.leg_margins(a, b) >= -config.flown_tolerance_m).all()):
                return False
            for j in idx:
                if j == i:
                    continue
                o = np.asarray(team.waypoints[j], dtype=float)
                if len(o) < 2:
                    continue
                d = separation.segment_distances(a[:, None], b[:, None], o[None, :-1], o[None, 1:])
                if float(d.min()) < sep:
                    return False
            return True

        return clear

    def points_fail(p: FloatArray) -> NDArray[np.bool_]:
        # a leg's margin is no more than its end points' (1 um for the roundings): a ring with a
        # vertex this far inside the clearance has a leg that fails ``clear``
        return geometry.leg_margins(p, p) < -config.flown_tolerance_m - 1e-6

    base = {i: team.waypoints[i] for i in idx}
    lengths = [polyline_length(base[i]) for i in idx]
    early: list[int] = []  # no clear loiter (arrive_early_if_no_loiter): they arrive early
    # ... or the smallest that fits would make them later, even at the top speed, than the
    # others can wait (paper at 10 % loss: a loiter of 2,670 m to lose 56 s moved the team's
    # arrival 800 s later, and uav1 still arrived 576 s before the others)
    too_long: list[int] = []

    def arrive_early(why: str) -> cooperation.Coordination:
        """In flight, without a common arrival: each vehicle as near the slowest one's as its
        speeds allow (``cooperation.earliest_together``), and how early the others are."""
        got = cooperation.earliest_together(
            [team.waypoints[i] for i in idx], vmin, vmax, climb, descent
        )
        for k, i in enumerate(idx):
            t_i = flight.arrival_time_s(
                team.waypoints[i], vmin[k], climb[k], descent[k], stop_speed_mps=vmax[k]
            )
            if got.arrival_time_s - t_i >= 0.5:
                team.notes.append(
                    f"{team.vehicles[i].name}: arrives {got.arrival_time_s - t_i:.0f} s "
                    f"{ARRIVES_EARLY}: {why} to arrive together"
                )
        return got

    # the base paths' model times at the top and the lowest speed: the same in every attempt
    t_fast = max(
        flight.arrival_time_s(base[i], b, c, d, stop_speed_mps=b)
        for i, b, c, d in zip(idx, vmax, climb, descent, strict=True)
    )
    t_slows = [
        flight.arrival_time_s(base[i], vmin[k], climb[k], descent[k], stop_speed_mps=vmax[k])
        for k, i in enumerate(idx)
    ]
    for attempt in range(4):
        # a new attempt's loiters replace the last one's (and their notes)
        _drop_arrival_notes(team)
        goal_s = t_fast * (1.0 + config.loiter_slack * (1 + attempt))
        for k, i in enumerate(idx):
            v = vs[k]
            extra = (goal_s - t_slows[k]) * vmin[k]
            team.waypoints[i] = base[i]
            team.unloitered.pop(i, None)
            team.loiter[i] = 0.0
            if extra <= 0:
                continue
            # corners passed through at the top speed: the loiter adds length, not stops
            k_vert, r_min = flight.loiter_shape(v.speed_max_mps, v.turn_radius_m)

            def loiter(
                m: float, i: int = i, r_min: float = r_min, k_vert: int = k_vert
            ) -> tuple[FloatArray, int] | None:
                return cooperation.lengthen(
                    base[i], float(m), r_min, clear_of_others(i),
                    config.settings.altitude_min_m, k_vert, points_fail=points_fail,
                )  # fmt: skip

            def time_s(w: FloatArray, fast: bool, k: int = k) -> float:
                return flight.arrival_time_s(
                    w, vmax[k] if fast else vmin[k], climb[k], descent[k], stop_speed_mps=vmax[k]
                )

            got = loiter(extra)
            if got is not None:
                # the others at their lowest speeds: a loiter later than that at its top
                # speed leaves no common arrival
                wait_s = min((t for j, t in enumerate(t_slows) if j != k), default=math.inf)
                got = _loiter_by_time(got, extra, goal_s, t_slows[k], time_s, loiter)
                if time_s(got[0], True) > wait_s and config.arrive_early_if_no_loiter:
                    too_long.append(i)
                    early.append(i)
                    continue
            if got is None and config.arrive_early_if_no_loiter:
                early.append(i)
                continue
            if got is None:
                raise InfeasibleMissionError(
                    f"cannot arrive together: path lengths {min(lengths):.0f}-{max(lengths):.0f} m "
                    f"(ratio {max(lengths) / max(min(lengths), 1e-9):.2f}) exceed the speed ratio allowed by "
                    f"the speed ranges, and no clear loiter of {extra:.0f} m fits along the path",
                    vehicle=v.name,
                )
            team.waypoints[i] = got[0]
            team.unloitered[i] = base[i]
            team.loiter[i] = polyline_length(got[0]) - polyline_length(base[i])
            team.notes.append(
                f"{v.name}: loiter of {team.loiter[i]:.0f} m added at waypoint {got[1]} to arrive "
                "together"
            )
        co = coordinate()
        if co is not None:
            return co
        if early:  # a longer loiter fits no better: the next attempts cannot help
            return arrive_early(
                "the smallest loiter that fits along its path would make it too late"
                if set(early) <= set(too_long)
                else "no clear loiter fits along its path"
            )
    if config.arrive_early_if_no_loiter:
        # the loiters that fit overshoot (at least one lap at the turn radius): none, then
        for i in idx:
            team.waypoints[i] = base[i]
            team.unloitered.pop(i, None)
            team.loiter[i] = 0.0
        _drop_arrival_notes(team)
        return arrive_early("no loiter that fits brings the team together")
    raise InfeasibleMissionError("cannot coordinate arrival times after lengthening")


LOITER_SIZING_STEPS = 4  # _loiter_by_time: secant steps on the loiter's length
LOITER_TIME_TOLERANCE = 0.02  # ... until it adds at most this much more time than needed


def _loiter_by_time(
    got: tuple[FloatArray, int],
    extra_m: float,
    goal_s: float,
    slow_s: float,
    time_s: Callable[[FloatArray, bool], float],
    lengthen: Callable[[float], tuple[FloatArray, int] | None],
) -> tuple[FloatArray, int]:
    """A loiter that brings the path's time at its lowest speed (``slow_s`` without it) to
    about ``goal_s``: ``extra_m`` is that time at the lowest speed, but a loiter's corners are
    stops (``flight.loiter_shape``), so it is flown at a fraction of that speed and adds 5-10
    times the time. Its length is scaled by the time it adds (secant steps), keeping the last
    loiter that fits. (The smallest ring may still add too much: at a 20 m/s vehicle's radius
    it is a 1,027 m lap, 467 s stop-and-go; the caller refuses one later at the top speed than
    the others can wait.)"""
    need_s = goal_s - slow_s
    for _ in range(LOITER_SIZING_STEPS):
        added_s = time_s(got[0], False) - slow_s
        if added_s <= need_s * (1.0 + LOITER_TIME_TOLERANCE) or added_s <= 0.0:
            break
        extra_m *= need_s / added_s
        shorter = lengthen(extra_m)
        if shorter is None:
            break
        got = shorter
    return got


def _rates(team: Team, idx: Sequence[int]) -> list[tuple[float, float, float]]:
    """(climb, descent, max speed) per active vehicle: what the 4D timeline is flown with."""
    return [
        (
            team.vehicles[i].climb_rate_mps,
            team.vehicles[i].descent_rate_mps,
            team.vehicles[i].speed_max_mps,
        )
        for i in idx
    ]


def fixed_parts(team: Team, k: int) -> tuple[FloatArray, FloatArray]:
    """Segments (a, b) (each (n, 3)) of vehicle k's flight that no replan can move: its start
    with the takeoff column to the takeoff altitude, its goal with the landing column."""
    w = np.asarray(team.waypoints[k], dtype=float)
    v = team.vehicles[k]
    s = w[0].copy()
    top = s.copy()
    if s[2] < flight.ON_GROUND_M:
        top[2] = max(top[2], v.takeoff_altitude_m)
    g = w[flight.arrival_index(w)]
    return np.array([s, g, g]), np.array([top, w[-1], g])


def pinned_by(team: Team, k: int, other: int, sep: float) -> bool:
    """True when k's fixed parts come within ``sep`` of ``other``'s path."""
    a, b = fixed_parts(team, k)
    o = np.asarray(team.waypoints[other], dtype=float)
    if len(o) < 2:
        o = np.concatenate([o, o])
    d = separation.segment_distances(a[:, None], b[:, None], o[None, :-1], o[None, 1:])
    return bool(d.min() < sep)


REPLAN_ATTEMPTS = 2  # a replan whose flown legs miss a clearance runs again (next random draws)


def conflict_legs(
    wj: FloatArray, tj: FloatArray, wk: FloatArray, tk: FloatArray, buffer_s: float, sep: float
) -> list[FloatArray]:
    """The legs of j's path (as 2-point tubes) that k's replan must keep out of (4d rule; the
    rest of j's path k may cross): those k's motion comes within ``sep`` of with a timing
    margin of ``buffer_s``, and those within ``RESERVE_REACH_SEPARATIONS`` x ``sep`` of k's
    path that j flies while k flies (its time window grown by ``buffer_s``). The first are the
    conflict itself; the second are where the replan's detour goes: reserved only once met,
    they cost one more round each (a replanned path moves beside the old conflict and meets
    the next leg of the same path there; two of the daemon's pop-up replans in bench/RESULTS.md
    took 7 and 12 single-vehicle plans that way, 4 each with the reach)."""
    near = separation.buffered_by_leg(wj, tj, wk, tk, buffer_s) < sep
    w = np.asarray(wj, dtype=float)
    t = np.asarray(tj, dtype=float)
    k = np.asarray(wk, dtype=float)
    if len(w) >= 2 and len(k) >= 2:
        flown_then = (t[1:] >= float(tk[0]) - buffer_s) & (t[:-1] <= float(tk[-1]) + buffer_s)
        gap = separation.segment_distances(
            w[:-1, None], w[1:, None], k[None, :-1], k[None, 1:]
        ).min(axis=1)
        near |= flown_then & (gap < RESERVE_REACH_SEPARATIONS * sep)
    return [w[i : i + 2] for i in np.flatnonzero(near)]


RESERVE_REACH_SEPARATIONS = 3.0  # conflict_legs: how far from k's path j's legs are reserved
TUBE_TIME_MARGIN_S = 15.0  # reserved legs: the buffer plus this (a replan shifts k's timing)


def replan_apart(
    team: Team,
    worse: int,
    others: Sequence[int],
    geometry: WorldGeometry,
    config: PlannerConfig,
    rng: np.random.Generator,
    progress: Progress | None,
    start_m: FloatArray,
    tubes: Sequence[FloatArray] | None = None,
) -> tuple[SingleResult, str] | None:
    """A new path for ``worse`` kept ``separation_m`` (+1 m) from the ``others``' paths (or the
    given ``tubes``), and how: ``"between"`` (the paper's rule: its corridor lies between the
    other paths in plan view) or ``"3d"`` (it may pass above or below them). A result whose
    spline the search left infeasible is kept when its flown legs pass (``legs_pass``). None
    when no clear path is found."""
    v = team.vehicles[worse]
    tubes = list(tubes) if tubes is not None else [team.waypoints[k] for k in others]
    radius_m = config.settings.separation_m + 1.0
    if config.separation_replan_budget:
        config = config.for_replans()  # the replan budget (PlannerConfig.replan_pigeons, ...)
    hows = ("between", "3d") if config.deconfliction == "between" else ("3d",)

    def apart_in_plan_view(res: SingleResult) -> bool:
        return all(plan_view_distance_m(res.waypoints_m, t) >= 1.0 for t in tubes)

    for how in (h for h in hows for _ in range(REPLAN_ATTEMPTS)):
        routes = None
        cfg = config
        if how == "between":
            routes = corridor_routes(v, start_m, geometry, config, tubes, radius_m, plan_view=True)
            if not routes:
                continue  # the others' paths cut its start off from its goal: it must cross one
            cfg = replace(config, frame="route")  # offsets from the walled route, not a line
        res = plan_vehicle(
            v,
            start_m,
            geometry,
            cfg,
            rng,
            progress=progress,
            tubes=tubes,
            tube_radius_m=radius_m,
            stage_label=v.name,
            routes=routes,
            keep=apart_in_plan_view if how == "between" else None,
        )
        team.evaluations += res.evaluations
        if res.stats.get("ends_blocked"):
            return None  # its start or goal lies in a tube: no attempt can clear it
        if not is_acceptable(res, config):
            continue
        if how == "between" and not apart_in_plan_view(res):
            continue  # the optimiser's offsets took it across one after all
        if res.feasible or legs_pass(res, tubes, radius_m):
            return res, how
    return None


def plan_view_distance_m(wa: FloatArray, wb: FloatArray) -> float:
    """Smallest distance between two paths' legs with the altitudes ignored (0: they cross)."""
    a = np.array(wa, dtype=float)
    b = np.array(wb, dtype=float)
    a[:, 2] = b[:, 2] = 0.0
    return separation.path_distance(a, b)


def _with_prefix(team: Team, k: int, res: SingleResult) -> FloatArray:
    pre = team.prefix[k] if team.prefix else None
    return res.waypoints_m if pre is None else np.concatenate([pre, res.waypoints_m])


def _team_length_m(team: Team, idx: Sequence[int], k: int, res: SingleResult) -> float:
    """The active vehicles' total flown length with ``k`` on its new path."""
    paths = [_with_prefix(team, k, res) if i == k else team.waypoints[i] for i in idx]
    return float(sum(polyline_length(w) for w in paths))


def separations(
    team: Team, idx: Sequence[int], co: cooperation.Coordination, config: PlannerConfig
) -> tuple[FloatArray, FloatArray, FloatArray, list[FloatArray]]:
    """Matrices (n, n) over the active vehicles: 3D path distances, 4D closest approaches at the
    assigned speeds, and the 4D closest approaches with the rule's timing buffer (inf on the
    diagonal); and each active vehicle's timeline."""
    paths = [np.asarray(team.waypoints[i], dtype=float) for i in idx]
    rates = _rates(team, idx)
    holds = [co.hold_s(k) for k in range(len(idx))]
    times = [
        separation.timeline(w, s, rates=r, start_hold_s=h)
        for w, s, r, h in zip(paths, co.speeds_mps, rates, holds, strict=True)
    ]
    d3, d4 = separation.pairwise(paths, list(co.speeds_mps), rates, holds)
    db = np.full_like(d3, np.inf)
    buf = config.buffer_s
    for a in range(len(idx)):
        for b in range(a + 1, len(idx)):
            # the buffered approach lies between the 3D distance and the CPA: compute it only
            # where the separation could be at stake
            if d3[a, b] >= config.settings.separation_m:
                db[a, b] = db[b, a] = d3[a, b]
                continue
            db[a, b] = db[b, a] = separation.buffered_approach(
                paths[a], times[a], paths[b], times[b], buf
            )
    return d3, d4, db, times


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
    preferred: Sequence[bool] | None = None,
    map_fn: MapFn | None = None,
) -> tuple[cooperation.Coordination, float, float]:
    """Replan until no pair conflicts (see module docstring); the final 3D and 4D minima (4D:
    the buffered approach under the ``4d`` rule, the plain closest approach under ``3d``).

    ``replannable``: who may get a new path (default all); ``preferred``: who is tried first
    of a conflicting pair (emergency replanning: the vehicles the zone affects); ``starts``:
    where a replanned path begins (default the vehicle's start); ``map_fn``: runs a batch
    round's replans (only with ``config.separation_batch``). Raises InfeasibleMissionError when
    the separation rule cannot be met."""
    sep = config.settings.separation_m
    rule = config.rule
    n = len(team.vehicles)
    act = list(active) if active is not None else [True] * n
    can = list(replannable) if replannable is not None else [True] * n
    pref = list(preferred) if preferred is not None else [True] * n
    idx = [i for i in range(n) if act[i]]
    pos = {i: k for k, i in enumerate(idx)}
    reserved: dict[tuple[int, int], list[FloatArray]] = {}  # 4d: (k, j) -> j's legs k avoids
    failed: set[int] = set()  # replans that failed since the last change of any path
    budget = max(config.separation_rounds, 1) * max(len(idx), 1)
    if config.separation_batch:  # the map hook (module docstring): rounds of parallel replans
        co = _separate_in_batches(
            team, geometry, config, rng, progress, co, act, can, pref, starts, map_fn or map
        )
        budget = 0
    rnd = 0
    while rnd < budget and len(idx) >= 2:
        d3, _, db, times = separations(team, idx, co, config)
        metric = d3 if rule == "3d" else db
        pairs = [
            (idx[a], idx[b])
            for a in range(len(idx))
            for b in range(a + 1, len(idx))
            if metric[a, b] < sep
        ]
        if not pairs:
            break
        partners: dict[int, set[int]] = {}
        for i, j in pairs:
            partners.setdefault(i, set()).add(j)
            partners.setdefault(j, set()).add(i)

        # under 3d a vehicle whose own fixed parts are near a partner's path cannot clear it by
        # moving (under 4d their timing may, so it is tried with that part of the tube cut out)
        movable = [
            k
            for k in partners
            if can[k]
            and k not in failed
            and (rule == "4d" or not any(pinned_by(team, k, j, sep) for j in partners[k]))
        ]
        cands = sorted(movable, key=lambda k: (not pref[k], -len(partners[k]), -team.cost(k)))
        if not cands:
            i, j = min(pairs, key=lambda p: metric[pos[p[0]], pos[p[1]]])
            team.notes.append(
                f"{team.vehicles[i].name}/{team.vehicles[j].name}: "
                f"{float(metric[pos[i], pos[j]]):.1f} m apart; no replan separates them"
            )
            break
        tries = cands[:2] if config.separation_pick == "shortest" else cands[:1]
        trials: list[tuple[int, SingleResult, str]] = []
        for k in tries:
            rnd += 1
            v = team.vehicles[k]
            worst = min(float(metric[pos[k], pos[j]]) for j in partners[k])
            names = ", ".join(team.vehicles[j].name for j in sorted(partners[k]))
            if progress:
                progress(
                    ProgressEvent(
                        "separation",
                        v.name,
                        rnd,
                        budget,
                        worst,
                        0,
                        f"{v.name} {worst:.1f} m < {sep} m from {names}: replanning {v.name}",
                    )
                )
            tubes: list[FloatArray] = []
            if rule == "3d":
                # a path that pins k (k's own ends are near it) cannot be avoided by k: that one
                # moves instead, later
                others = [j for j in idx if j != k and not pinned_by(team, k, j, sep)]
                tubes = [team.waypoints[j] for j in others]
            else:
                # 4d: the legs of each partner's path that k meets within the buffer (plus a
                # margin: the replan shifts k's timing), kept from earlier rounds while that
                # partner's path stands
                for j in partners[k]:
                    got_legs = conflict_legs(
                        team.waypoints[j],
                        times[pos[j]],
                        team.waypoints[k],
                        times[pos[k]],
                        config.buffer_s + TUBE_TIME_MARGIN_S,
                        sep + 1.0,
                    )
                    reserved.setdefault((k, j), []).extend(got_legs)
                others = sorted(j for (kk, j) in reserved if kk == k)
                tubes = [leg for j in others for leg in reserved[(k, j)]]
            start = starts[k] if starts is not None else v.start_m
            got = replan_apart(team, k, others, geometry, config, rng, progress, start, tubes)
            if got is None:
                failed.add(k)
                team.notes.append(f"{v.name}: no path clear of the other paths found")
                continue
            trials.append((k, *got))
        if not trials:
            continue
        keep = [t for t in trials if pref[t[0]]] or trials  # a preferred one that works first
        k, res, how = min(keep, key=lambda t: _team_length_m(team, idx, t[0], t[1]))
        v = team.vehicles[k]
        team.results[k] = res
        team.waypoints[k] = _with_prefix(team, k, res)
        team.loiter[k] = 0.0
        team.unloitered.pop(k, None)
        team.replanned.add(k)
        failed.clear()
        for key in [key for key in reserved if key[1] == k]:  # k's old legs are gone
            del reserved[key]
        where = (
            "between the other paths (in plan view)"
            if how == "between"
            else "around the other paths (in 3D: above or below them where it crosses)"
        )
        team.notes.append(f"{v.name}: replanned {where}, separation round {rnd}")
        co = coordinate_team(team, geometry, config, act)
    if len(idx) < 2:
        return co, float("inf"), float("inf")
    d3, d4, db, _ = separations(team, idx, co, config)
    min3 = float(d3.min())
    min4 = float((db if rule == "4d" else d4).min())
    metric = d3 if rule == "3d" else db
    if float(metric.min()) < sep or min4 < sep:
        bad = metric if float(metric.min()) < sep else (db if rule == "4d" else d4)
        a, b = np.unravel_index(int(np.argmin(bad)), d3.shape)
        i, j = sorted((idx[int(a)], idx[int(b)]))
        p3, p4, pb = float(d3[a, b]), float(d4[a, b]), float(db[a, b])
        names = f"{team.vehicles[i].name} and {team.vehicles[j].name}"
        timing = (
            f"within {pb:.1f} m with {config.buffer_s:g} s of timing margin (the 4d rule)"
            if rule == "4d"
            else f"within {p4:.1f} m at the assigned speeds"
        )
        raise InfeasibleMissionError(
            f"separation: the paths of {names} come within {p3:.1f} m of each other and the "
            f"vehicles {timing} ({sep} m required); replanning could not separate them; a wider "
            f"altitude band, more separation_rounds or other start/goal pairs may"
            + (
                "; separation_rule '4d' would accept paths that only the vehicles' timing keeps "
                "apart"
                if rule == "3d" and p4 >= sep
                else ""
            )
        )
    if min3 < sep:
        team.notes.append(
            f"paths come within {min3:.1f} m in space but the vehicles never closer than "
            f"{min4:.1f} m in time, even {config.buffer_s:g} s late (accepted by the 4D rule)"
        )
    return co, min3, min4


# ---- the map hook: a round's replans of disjoint conflicting pairs as independent tasks ------


@dataclass(frozen=True)
class _ApartTask:
    """One replan of a batch round (module level and a dataclass with a ``geometry`` field, so
    a process pool pickles it and ``cluster.RayMap`` shares the geometry through its store)."""

    team: Team
    worse: int
    others: tuple[int, ...]
    geometry: WorldGeometry
    config: PlannerConfig
    rng: np.random.Generator
    start_m: FloatArray
    tubes: tuple[FloatArray, ...] | None = None  # 4d: the partner's legs it meets in time


def _replan_apart_task(task: _ApartTask) -> tuple[tuple[SingleResult, str] | None, int]:
    """``replan_apart`` of one task, and the evaluations it spent (counted on a shallow copy:
    the caller's team is left unchanged, also when threads share it)."""
    team = copy.copy(task.team)
    before = team.evaluations
    got = replan_apart(
        team,
        task.worse,
        list(task.others),
        task.geometry,
        task.config,
        task.rng,
        None,
        task.start_m,
        task.tubes,
    )
    return got, team.evaluations - before


def _separate_in_batches(
    team: Team,
    geometry: WorldGeometry,
    config: PlannerConfig,
    rng: np.random.Generator,
    progress: Progress | None,
    co: cooperation.Coordination,
    act: list[bool],
    can: list[bool],
    pref: list[bool],
    starts: Sequence[FloatArray] | None,
    map_fn: MapFn,
) -> cooperation.Coordination:
    sep = config.settings.separation_m
    idx = [i for i, a in enumerate(act) if a]
    tried: set[tuple[int, int, int]] = set()
    for rnd in range(config.separation_rounds):
        if len(idx) < 2:
            break
        d3, _, db, times = separations(team, idx, co, config)
        pos = {i: k for k, i in enumerate(idx)}
        metric = d3 if config.rule == "3d" else db
        if metric.min() >= sep:
            break
        a, b = np.nonzero(np.triu(metric < sep, 1))
        busy: set[int] = set()
        jobs: list[tuple[int, int, int, float]] = []
        for o in np.argsort(metric[a, b], kind="stable"):
            i, j = sorted((idx[int(a[o])], idx[int(b[o])]))
            if i in busy or j in busy:
                continue
            # under 3d one whose own fixed parts are near its partner's path cannot clear it
            # by moving (as in the sequential rounds); under 4d its timing may
            cands = [
                k
                for k in (i, j)
                if can[k]
                and (i, j, k) not in tried
                and (config.rule == "4d" or not pinned_by(team, k, j if k == i else i, sep))
            ]
            # not one pinned by its partner's path, then the preferred, then the worse fitness
            cands.sort(
                key=lambda k: (
                    pinned_by(team, k, j if k == i else i, sep),
                    not pref[k],
                    -team.cost(k),
                )
            )
            if not cands:
                continue
            busy.update((i, j))  # a replan that found no clear path is not tried again
            jobs.append((i, j, cands[0], float(metric[a[o], b[o]])))
        if not jobs:
            team.notes.append(f"separation round {rnd + 1}: no replan separates the pairs left")
            break
        tasks = []
        for (i, j, worse, d), r in zip(jobs, rng.spawn(len(jobs)), strict=True):
            v = team.vehicles[worse]
            if progress:
                progress(
                    ProgressEvent(
                        "separation",
                        v.name,
                        rnd + 1,
                        config.separation_rounds,
                        d,
                        0,
                        f"{team.vehicles[i].name}/{team.vehicles[j].name} {d:.1f} m < {sep} m: "
                        f"replanning {v.name} ({len(jobs)} at once)",
                    )
                )
            start = starts[worse] if starts is not None else v.start_m
            tubes: tuple[FloatArray, ...] | None = None
            if config.rule == "3d":
                others = tuple(  # as above: a path that pins it is not avoided by it
                    k for k in idx if k != worse and not pinned_by(team, worse, k, sep)
                )
            else:  # as above: the partner's legs that it meets within the buffer (plus margin)
                partner = j if worse == i else i
                others = (partner,)
                tubes = tuple(
                    conflict_legs(
                        team.waypoints[partner],
                        times[pos[partner]],
                        team.waypoints[worse],
                        times[pos[worse]],
                        config.buffer_s + TUBE_TIME_MARGIN_S,
                        sep + 1.0,
                    )
                )
            tasks.append(_ApartTask(team, worse, others, geometry, config, r, start, tubes))
        applied = 0
        for (i, j, worse, _d), (got, spent) in zip(
            jobs, map_fn(_replan_apart_task, tasks), strict=True
        ):
            team.evaluations += spent
            v = team.vehicles[worse]
            if got is None:
                tried.add((i, j, worse))
                team.notes.append(f"{v.name}: no path clear of the other paths found")
                continue
            res, how = got
            team.results[worse] = res
            team.waypoints[worse] = _with_prefix(team, worse, res)
            team.loiter[worse] = 0.0
            team.unloitered.pop(worse, None)
            team.replanned.add(worse)
            where = "between the other paths (in plan view)" if how == "between" else "in 3D"
            team.notes.append(f"{v.name}: replanned {where}, separation round {rnd + 1} (batch)")
            applied += 1
        if applied:
            co = coordinate_team(team, geometry, config, act)
    return co
