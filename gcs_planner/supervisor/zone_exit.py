"""PURE the way out of a no-fly zone that popped up on a vehicle, and the leg tests a vehicle
at rest may leave by.

A vehicle inside a zone grown by its margin (it popped up on top of it, or a breach) is flown out
by the nearest way whose point and straight leg keep the safety distance (``exit_point``:
``exit_candidates`` around the grown outline, or over its ceiling or under its floor, tested by
``way_out_check``); with none it must hold where it is. A vehicle resting a little inside a
building's safety distance (within the tracking tolerance) may leave on a leg that comes no
closer (``leaves_no_closer``). ``goal_blocked``: no path can end in a zone.

No clock, no I/O: the daemon (``daemon.replanning``) asks these with the vehicles' states.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace as dc_replace

import numpy as np
from shapely.geometry import Point, Polygon

from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.mission.model import PlannerSettings
from gcs_planner.planning import flight
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.world.model import NoFlyZone, World

# a connecting leg may come this much closer to a building than the safety distance (its start
# is on a path planned at exactly that distance; the flown check allows 1 m of tracking)
CONNECT_TOLERANCE_M = 0.25

EXIT_STEP_M = 2.0  # an exit point lies this far beyond the zone's grown outline
EXIT_DIRECTIONS = 72  # exit points tried around the grown outline (and the nearest one)
EXIT_NO_CLOSER_M = 0.1  # a way out from too near a building may come this much nearer (precision)
LegClear = Callable[[np.ndarray, np.ndarray], bool]


def _grown(zone: NoFlyZone, margin_m: float) -> Polygon:
    return Polygon(zone.outline_m(96)).buffer(margin_m)


def inside_margin(zone: NoFlyZone, p: np.ndarray, margin_m: float) -> bool:
    """``p`` is closer than ``margin_m`` to the zone's footprint, within its height band."""
    if not (zone.floor_m - margin_m <= p[2] <= zone.ceiling_m + margin_m):
        return False
    return bool(_grown(zone, margin_m).contains(Point(float(p[0]), float(p[1]))))


def exit_candidates(
    zone: NoFlyZone,
    p: np.ndarray,
    margin_m: float,
    altitude_m: tuple[float, float] | None = None,
    directions: int = EXIT_DIRECTIONS,
) -> list[np.ndarray]:
    """Points ``EXIT_STEP_M`` beyond the zone grown by ``margin_m``, nearest to ``p`` first:
    at ``p``'s altitude across the grown outline (its nearest point, then ``directions`` points
    spread around it), and straight up over the ceiling or down under the floor when that
    stays within ``altitude_m`` (min, max). Empty when ``p`` is clear of the zone."""
    p = np.asarray(p, dtype=float)
    if not inside_margin(zone, p, margin_m):
        return []
    shape = _grown(zone, margin_m)
    ring = shape.exterior
    here = Point(float(p[0]), float(p[1]))
    centre = np.array(shape.centroid.coords[0])
    out: list[np.ndarray] = []
    for s in [ring.project(here), *(ring.length * k / directions for k in range(directions))]:
        e = ring.interpolate(s)
        edge = np.array([e.x, e.y])
        d = edge - p[:2]
        n = float(np.linalg.norm(d))
        if n < 1e-6:  # on the outline: outwards from the middle
            d = edge - centre
            n = max(float(np.linalg.norm(d)), 1e-9)
        q = edge + EXIT_STEP_M * d / n
        if shape.contains(Point(float(q[0]), float(q[1]))):  # a concave outline: back inside
            continue
        out.append(np.array([q[0], q[1], p[2]]))
    if altitude_m is not None:
        lo, hi = altitude_m
        top = zone.ceiling_m + margin_m + EXIT_STEP_M
        if top <= hi:
            out.append(np.array([p[0], p[1], top]))
        bottom = zone.floor_m - margin_m - EXIT_STEP_M
        if zone.floor_m > 0.0 and bottom >= lo:
            out.append(np.array([p[0], p[1], bottom]))
    out.sort(key=lambda q: float(np.linalg.norm(q - p)))  # stable: the nearest point first
    return out


def exit_point(
    zone: NoFlyZone,
    p: np.ndarray,
    margin_m: float,
    clear: LegClear,
    altitude_m: tuple[float, float] | None = None,
) -> np.ndarray | None:
    """The nearest way out of the zone grown by ``margin_m`` (``exit_candidates``) whose straight
    leg ``p -> q`` (and point ``q``) ``clear(p, q)`` accepts; None when ``p`` is clear of the
    zone. Raises ``InfeasibleMissionError`` when no way out is safe: the vehicle must hold
    where it is rather than fly an unchecked leg."""
    p = np.asarray(p, dtype=float)
    cands = exit_candidates(zone, p, margin_m, altitude_m)
    if not cands:
        return None
    for q in cands:
        if clear(p, q):
            return q
    raise InfeasibleMissionError(
        f"no safe way out of no-fly zone {zone.name!r} from {np.round(p, 1).tolist()}: none of "
        f"the {len(cands)} exits {margin_m:g} m + {EXIT_STEP_M:g} m outside it (nearest "
        f"{float(np.linalg.norm(cands[0] - p)):.1f} m away) keeps the safety distance on its "
        "leg and point"
    )


def way_out_check(world: World, zone: NoFlyZone, settings: PlannerSettings) -> LegClear:
    """``clear(p, q)`` for a way out of ``zone`` from ``p`` inside it, as the planner checks a
    flown leg (``WorldGeometry.legs_clear``): the leg keeps the safety distance from buildings
    (within CONNECT_TOLERANCE_M: ``p`` may lie on a path planned at exactly that distance), the
    other zones' margins and hard wind zones; the point ``q`` keeps them all, ``zone``'s too.
    A vehicle already closer than that to a building (tracking, a breach) may leave on a leg
    that comes no closer to buildings than it is (holding there is no safer), the rest as
    always."""

    def build(w: World) -> WorldGeometry:
        return WorldGeometry.build(
            w,
            building_required_m=settings.building_safety_m,
            no_fly_margin_m=settings.no_fly_margin_m,
        )

    every = build(world.without_no_fly_zone(zone.name).with_no_fly_zone(zone))
    rest = build(world.without_no_fly_zone(zone.name))
    req = rest.building_required_m
    free = build(dc_replace(world.without_no_fly_zone(zone.name), buildings=()))  # the rest

    def clear(p: np.ndarray, q: np.ndarray) -> bool:
        a, b = np.asarray(p, dtype=float)[None], np.asarray(q, dtype=float)[None]
        if not every.legs_clear(b, b, 0.0)[0]:
            return False
        if rest.legs_clear(a, b, CONNECT_TOLERANCE_M)[0]:
            return True
        here_m = float(rest.buildings.segment_clearance(a, a, req + 1.0)[0]) - req
        if here_m >= -CONNECT_TOLERANCE_M:  # it is not too close to a building: refused
            return False
        leg_m = float(rest.buildings.segment_clearance(a, b, req + 1.0)[0]) - req
        return leg_m >= here_m - EXIT_NO_CLOSER_M and bool(
            free.legs_clear(a, b, CONNECT_TOLERANCE_M)[0]
        )

    return clear


def leaves_no_closer(geo: WorldGeometry, a: np.ndarray, b: np.ndarray, tol_m: float) -> bool:
    """For a vehicle at rest at ``a`` a little inside a building's safety distance (by more
    than ``tol_m``, within the tracking tolerance it flew its path by): the leg to ``b`` comes
    no closer to the buildings than ``a`` is (EXIT_NO_CLOSER_M for precision) and keeps clear of
    the zones (and hard wind zones) within ``tol_m``, as ``way_out_check``'s way out does."""
    a2, b2 = a[None], b[None]
    req = geo.building_required_m
    here_m = float(geo.buildings.segment_clearance(a2, a2, req + 1.0)[0]) - req
    if not -flight.TRACKING_TOLERANCE_M <= here_m < -tol_m:
        return False
    leg_m = float(geo.buildings.segment_clearance(a2, b2, req + 1.0)[0]) - req
    if leg_m < here_m - EXIT_NO_CLOSER_M:
        return False
    if geo.no_fly is not None and geo.no_fly.segment_clearance(a2, b2, 1.0)[0] < -tol_m:
        return False
    return not (
        geo.wind is not None and geo.wind_hard and geo.wind_leg_clearance(a2, b2, 1.0)[0] < -tol_m
    )


def goal_blocked(zone: NoFlyZone, goal_m: np.ndarray, margin_m: float) -> bool:
    """True when ``goal_m`` is within ``margin_m`` of the zone (in its height band): no path
    can end there, the planner need not be asked."""
    return inside_margin(zone, np.asarray(goal_m, dtype=float), margin_m)
