"""PURE team coordination and separation (paper section 3.2): arrival times, then no conflicts.

``coordinate_team`` applies eqs. 13-14 to the team's flown lengths (loitering the short paths when
the window is empty). ``resolve_separation`` enforces the separation rule: while two paths come
closer than ``separation_m`` (in 3D; with ``separation_rule = "4d"`` only the vehicles at their
assigned speeds must), the worse-fitness path of the closest pair is replanned (prioritised
planning) and the team re-coordinated. With ``separation_pick = "shortest"`` (not in the paper)
both of the pair are replanned and the shorter team is kept.

Each replan first follows the paper: the path's corridor search keeps to the space between the
other paths in plan view (no crossing); when that space does not join its start to its goal, or
no clear path is found in it, the path is replanned with the other paths as 3D tubes only, so it
may pass above or below them. If separation cannot be restored,
planning fails naming the pair and their distance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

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
from gcs_planner.planning.vehicle_path import corridor_routes, is_acceptable, plan_vehicle

FloatArray = NDArray[np.float64]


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


def coordinate_team(
    team: Team,
    geometry: WorldGeometry,
    config: PlannerConfig,
    active: Sequence[bool] | None = None,
) -> cooperation.Coordination:
    """Speeds and the arrival time for the active vehicles (the flight-time model of
    ``planning.flight``); loiters the short paths if needed. A vehicle loitered before gets its
    path without that loiter back first, so loiters never stack."""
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

    def coordinate() -> cooperation.Coordination | None:
        return cooperation.coordinate_paths(
            [team.waypoints[i] for i in idx], vmin, vmax, climb, descent
        )

    co = coordinate()
    if co is not None:
        return co

    def clear(a: FloatArray, b: FloatArray) -> bool:
        return bool((geometry.leg_margins(a, b) >= -config.flown_tolerance_m).all())

    base = {i: team.waypoints[i] for i in idx}
    lengths = [polyline_length(base[i]) for i in idx]
    for attempt in range(4):
        t_fast = max(
            flight.arrival_time_s(base[i], b, c, d, stop_speed_mps=b)
            for i, b, c, d in zip(idx, vmax, climb, descent, strict=True)
        )
        goal_s = t_fast * (1.0 + config.loiter_slack * (1 + attempt))
        for k, i in enumerate(idx):
            v = vs[k]
            t_slow = flight.arrival_time_s(
                base[i], vmin[k], climb[k], descent[k], stop_speed_mps=vmax[k]
            )
            extra = (goal_s - t_slow) * vmin[k]
            team.waypoints[i] = base[i]
            team.unloitered.pop(i, None)
            team.loiter[i] = 0.0
            if extra <= 0:
                continue
            # corners passed through at the top speed: the loiter adds length, not stops
            k_vert, r_min = flight.loiter_shape(v.speed_max_mps, v.turn_radius_m)
            got = cooperation.lengthen(
                base[i], float(extra), r_min, clear, config.settings.altitude_min_m, k_vert
            )
            if got is None:
                raise InfeasibleMissionError(
                    f"cannot arrive together: path lengths {min(lengths):.0f}-{max(lengths):.0f} m "
                    f"(ratio {max(lengths) / min(lengths):.2f}) exceed the speed ratio allowed by "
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
    raise InfeasibleMissionError("cannot coordinate arrival times after lengthening")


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


def pick_replanned(team: Team, cands: list[int], i: int, j: int, sep: float) -> int:
    """The vehicle of a conflicting pair to replan: not one whose own start or goal lies within
    the separation of the other's path (moving it cannot help), else the worse fitness."""
    if len(cands) == 1:
        return cands[0]

    def pinned(k: int, other: int) -> bool:
        w = team.waypoints[k]
        ends = np.array([w[0], w[flight.arrival_index(w)], w[-1]])
        o = team.waypoints[other]
        d = separation.segment_distances(ends[:, None], ends[:, None], o[None, :-1], o[None, 1:])
        return bool(d.min() < sep)

    pi, pj = pinned(i, j), pinned(j, i)
    if pi != pj:
        return j if pi else i
    return max(cands, key=team.cost)


def replan_apart(
    team: Team,
    worse: int,
    others: Sequence[int],
    geometry: WorldGeometry,
    config: PlannerConfig,
    rng: np.random.Generator,
    progress: Progress | None,
    start_m: FloatArray,
) -> tuple[SingleResult, str] | None:
    """A new path for ``worse`` kept ``separation_m`` (+1 m) from the ``others``' paths, and how:
    ``"between"`` (the paper's rule: its corridor lies between the other paths in plan view) or
    ``"3d"`` (it may pass above or below them). None when neither gives a clear path."""
    v = team.vehicles[worse]
    tubes = [team.waypoints[k] for k in others]
    radius_m = config.settings.separation_m + 1.0
    for how in ("between", "3d"):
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
        )
        team.evaluations += res.evaluations
        if not (is_acceptable(res, config) and res.feasible):
            continue
        if how == "between" and any(plan_view_distance_m(res.waypoints_m, t) < 1.0 for t in tubes):
            continue  # the optimiser's offsets took it across one after all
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


def _closest_pair(team: Team, idx: Sequence[int], metric: FloatArray) -> tuple[int, int]:
    a, b = np.unravel_index(int(np.argmin(metric)), metric.shape)
    i, j = sorted((idx[int(a)], idx[int(b)]))
    return i, j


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
) -> tuple[cooperation.Coordination, float, float]:
    """Replan until no pair conflicts (see module docstring); the final 3D and 4D minima.

    ``replannable``: who may get a new path (default all); ``preferred``: who is tried first
    of a conflicting pair (emergency replanning: the vehicles the zone affects); ``starts``:
    where a replanned path begins (default the vehicle's start). Raises
    InfeasibleMissionError when the separation rule cannot be met."""
    sep = config.settings.separation_m
    n = len(team.vehicles)
    act = list(active) if active is not None else [True] * n
    can = list(replannable) if replannable is not None else [True] * n
    pref = list(preferred) if preferred is not None else [True] * n
    idx = [i for i in range(n) if act[i]]
    tried: set[tuple[int, int, int]] = set()
    for rnd in range(config.separation_rounds):
        speeds = dict(zip(idx, co.speeds_mps, strict=True))
        d3, d4 = separation.pairwise(
            [team.waypoints[i] for i in idx], [speeds[i] for i in idx], _rates(team, idx)
        )
        metric = d3 if config.separation_rule == "3d" else d4
        if len(idx) < 2 or metric.min() >= sep:
            break
        i, j = _closest_pair(team, idx, metric)
        cands = [k for k in (i, j) if can[k]]
        if cands:
            first = pick_replanned(team, cands, i, j, sep)
            cands = [first] + [k for k in cands if k != first]
            cands.sort(key=lambda k: not pref[k])  # stable: the pick's order within each group
        cands = [k for k in cands if (i, j, k) not in tried]
        if not cands:
            team.notes.append(
                f"{team.vehicles[i].name}/{team.vehicles[j].name}: {float(metric.min()):.1f} m "
                f"apart; no replan separates them"
            )
            break
        trials: list[tuple[int, SingleResult, str]] = []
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
            start = starts[worse] if starts is not None else v.start_m
            others = [k for k in idx if k != worse]
            got = replan_apart(team, worse, others, geometry, config, rng, progress, start)
            if got is None:
                team.notes.append(f"{v.name}: no path clear of the other paths found")
                continue
            trials.append((worse, *got))
            if config.separation_pick == "fitness":
                break  # the paper: the worse-fitness path is replanned, the other only if it fails
        if not trials:
            break
        # "shortest": both of the pair were replanned; keep the shorter team
        keep = [t for t in trials if pref[t[0]]] or trials  # a preferred one that works first
        worse, res, how = min(keep, key=lambda t: _team_length_m(team, idx, t[0], t[1]))
        v = team.vehicles[worse]
        team.results[worse] = res
        team.waypoints[worse] = _with_prefix(team, worse, res)
        team.loiter[worse] = 0.0
        team.unloitered.pop(worse, None)
        team.replanned.add(worse)
        where = (
            "between the other paths (in plan view)"
            if how == "between"
            else "around the other paths (in 3D: above or below them where it crosses)"
        )
        team.notes.append(f"{v.name}: replanned {where}, separation round {rnd + 1}")
        co = coordinate_team(team, geometry, config, act)
    speeds = dict(zip(idx, co.speeds_mps, strict=True))
    d3, d4 = separation.pairwise(
        [team.waypoints[i] for i in idx], [speeds[i] for i in idx], _rates(team, idx)
    )
    if len(idx) < 2:
        return co, float("inf"), float("inf")
    min3, min4 = float(d3.min()), float(d4.min())
    if min4 < sep or (min3 < sep and config.separation_rule == "3d"):
        a, b = np.unravel_index(int(np.argmin(d4 if min4 < sep else d3)), d3.shape)
        i, j = sorted((idx[int(a)], idx[int(b)]))
        p3, p4 = float(d3[a, b]), float(d4[a, b])
        names = f"{team.vehicles[i].name} and {team.vehicles[j].name}"
        raise InfeasibleMissionError(
            f"separation: the paths of {names} come within {p3:.1f} m of each other and the "
            f"vehicles within {p4:.1f} m at the assigned speeds ({sep} m required); replanning "
            f"could not separate them; a wider altitude band, more separation_rounds or other "
            f"start/goal pairs may"
            + (
                "; separation_rule '4d' would accept paths that only the vehicles' timing keeps "
                "apart"
                if p4 >= sep
                else ""
            )
        )
    if min3 < sep:
        team.notes.append(
            f"paths come within {min3:.1f} m in space but the vehicles never "
            f"closer than {min4:.1f} m in time (accepted by the 4D rule)"
        )
    return co, min3, min4
