"""Independent validation of what a vehicle is told to fly: the exported MAVLink items.

``flight_from_items`` reads the items a vehicle would store (the uploaded list, a QGC ``.plan``
or a ``.waypoints`` file read back) into the whole flight: home on the ground, the takeoff
column, every NAV_WAYPOINT (with its hold), the NAV_LAND column down to the ground or the final
loiter, and the DO_CHANGE_SPEED cruise speed. ``validate`` then checks the team's flights with the
exact tests of ``analysis.exact`` (no sampling, none of the planner's geometry code):

- clearance to every building >= the building safety distance, zones (no-fly grown by their
  margin, wind cylinders) not entered;
- every pair of flights >= ``separation_m`` apart at the assigned speeds in time, and, by the
  mission's ``separation_rule``: in 3D (``3d``), or at every pair of moments up to
  ``separation_buffer_s`` apart (``4d``: a vehicle may run that late);
- speeds within the vehicle's range; every leg within the climb angle (a vertical leg only
  between two stops), the ceiling kept;
- pass-through corners: the corner cut at the vehicle's top speed (the larger of an arc's and
  ArduCopter's measured S-curve blend's) within the corner budget;
- timing: the arrival times (the documented flight-time model, re-derived here from the items)
  of all vehicles within ``arrival_spread_s``.

Positions come from degE7 latitude/longitude, so ``quantum_m`` (1 cm) of slack is allowed on
every distance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gcs_planner.analysis import exact
from gcs_planner.mavlink.items import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_LAND,
    CMD_NAV_LOITER_UNLIM,
    CMD_NAV_RETURN_TO_LAUNCH,
    CMD_NAV_TAKEOFF,
    CMD_NAV_WAYPOINT,
    MissionItem,
    has_home_placeholder,
)
from gcs_planner.mission.model import Mission, Vehicle
from gcs_planner.world.geodesy import Origin, lla_to_enu

FloatArray = NDArray[np.float64]

# the documented flight model's constants (README "Flown as planned"), restated on purpose
ACCEL_MPS2 = 2.5
VERT_ACCEL_MPS2 = 1.0
# a takeoff from the ground: on it for 2.5 s, then up at 1 m/s/s, easing in at 0.5 m/s/s
TAKEOFF_WAIT_S, TAKEOFF_UP_MPS2, TAKEOFF_IN_MPS2 = 2.5, 1.0, 0.5
JERK_MPS3 = 1.0  # WPNAV_JERK: horizontal stretches are jerk-limited S-curves
SETTLE_S = 0.9  # a held stop lasts this much beyond its hold
CORNER_BUDGET_M = 0.5
BLEND_R = 0.3  # S-curve blend start before a pass-through corner, in r = v^2 / a


@dataclass(frozen=True)
class Flight:
    """One vehicle's whole flight as its items say it."""

    sysid: int
    points_m: FloatArray  # (K, 3) ENU, home first
    hold_s: FloatArray  # (K,) hold at each point
    stop: NDArray[np.bool_]  # (K,) the vehicle is at rest there
    speed_mps: float
    arrival: int  # index of the arrival point
    vertical: NDArray[np.bool_]  # (K - 1,) legs flown vertically


@dataclass
class Validation:
    violations: list[str] = field(default_factory=list)
    min_clearance_m: float = math.inf
    min_zone_clearance_m: float = math.inf
    min_separation_m: float = math.inf
    min_approach_4d_m: float = math.inf
    min_buffered_m: float = math.inf  # 4d rule: the closest approach with the timing buffer
    arrival_s: dict[int, float] = field(default_factory=dict)
    length_m: dict[int, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.violations


def _en(item: MissionItem, origin: Origin) -> FloatArray:
    return np.asarray(lla_to_enu([item.lat_deg, item.lon_deg, origin.alt_m], origin), float)[:2]


def flight_from_items(items: Sequence[MissionItem], origin: Origin, vehicle: Vehicle) -> Flight:
    """The whole flight the items command (see module docstring). Raises ValueError for item
    lists this validator does not understand (an RTL, a mission without waypoints)."""
    its = list(items)
    if has_home_placeholder(its):
        home_item, its = its[0], its[1:]
        home = np.append(_en(home_item, origin), home_item.z - origin.alt_m)
    else:
        home = np.asarray(vehicle.start_m, dtype=float).copy()
    pts = [home]
    holds = [0.0]
    stops = [True]
    speed = math.nan
    arrival = -1

    def add(p: FloatArray, hold_s: float = 0.0, stop: bool = True) -> None:
        pts.append(p)
        holds.append(hold_s)
        stops.append(stop)

    for it in its:
        if it.command == CMD_DO_CHANGE_SPEED:
            speed = float(it.param2)
        elif it.command == CMD_NAV_TAKEOFF:
            top = pts[-1].copy()
            top[2] = home[2] + float(it.z)
            add(top)
        elif it.command == CMD_NAV_WAYPOINT:
            add(np.append(_en(it, origin), home[2] + float(it.z)), float(it.param1), it.param1 > 0)
        elif it.command == CMD_NAV_LAND:
            top = np.append(_en(it, origin), pts[-1][2])
            if math.hypot(*(top[:2] - pts[-1][:2])) > 0.5:
                add(top)  # flown to at the current height first
            stops[-1] = True
            arrival = len(pts) - 1
            foot = pts[-1].copy()
            foot[2] = home[2]
            add(foot)
        elif it.command == CMD_NAV_LOITER_UNLIM:
            p = np.append(_en(it, origin), home[2] + float(it.z))
            if np.linalg.norm(p - pts[-1]) > 0.5:
                add(p)
            stops[-1] = True
        elif it.command == CMD_NAV_RETURN_TO_LAUNCH:
            raise ValueError("an RTL return is not a planned path: not validated")
    if len(pts) < 2:
        raise ValueError("the items command no flight")
    stops[-1] = True
    if arrival < 0:
        arrival = len(pts) - 1
    # a point repeated (a NAV_WAYPOINT at the takeoff's top) is one point, at rest if either is
    keep = [0]
    for k in range(1, len(pts)):
        if np.linalg.norm(pts[k] - pts[keep[-1]]) < 0.05:
            stops[keep[-1]] = stops[keep[-1]] or stops[k]
            holds[keep[-1]] = max(holds[keep[-1]], holds[k])
            if arrival == k:
                arrival = len(keep) - 1
            continue
        if arrival == k:
            arrival = len(keep)
        keep.append(k)
    arrival = min(arrival, len(keep) - 1)
    pts = [pts[k] for k in keep]
    holds = [holds[k] for k in keep]
    stops = [stops[k] for k in keep]
    # vertical legs: of the points kept
    vertical = [math.hypot(*(b[:2] - a[:2])) < 0.5 for a, b in zip(pts[:-1], pts[1:], strict=True)]
    return Flight(
        vehicle.sysid,
        np.array(pts),
        np.array(holds),
        np.array(stops),
        speed,
        arrival,
        np.array(vertical, dtype=bool),
    )


def _stretch_s(length_m: float, v: float, a: float) -> float:
    """Rest to rest at most ``v`` with acceleration at most ``a`` (a trapezoid)."""
    if length_m <= 0:
        return 0.0
    if length_m >= v * v / a:
        return length_m / v + v / a
    return 2.0 * math.sqrt(length_m / a)


def _scurve_s(length_m: float, v: float, a: float, j: float) -> float:
    """Rest to rest at most ``v``, acceleration at most ``a``, jerk at most ``j``: the peak
    speed is found by bisection on the distance of the two speed ramps (each ramp to ``u``
    takes ``u / a + a / j``, or ``2 sqrt(u / j)`` below ``a^2 / j``, and covers ``u t / 2``)."""
    if length_m <= 0:
        return 0.0

    def ramp(u: float) -> tuple[float, float]:
        t = u / a + a / j if u >= a * a / j else 2.0 * math.sqrt(u / j)
        return t, 0.5 * u * t

    t, d = ramp(v)
    if 2 * d <= length_m:
        return 2 * t + (length_m - 2 * d) / v
    lo, hi = 0.0, v
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if 2 * ramp(mid)[1] <= length_m else (lo, mid)
    return 2 * ramp(lo)[0]


def times_s(f: Flight, vehicle: Vehicle) -> FloatArray:
    """When each point is reached: the documented model, from the items' stops and holds."""
    w = f.points_m
    seg = np.diff(w, axis=0)
    length = np.linalg.norm(seg, axis=1)
    horiz = np.hypot(seg[:, 0], seg[:, 1])  # the cruise speed is a horizontal speed
    dz = seg[:, 2]
    rate = np.where(dz > 0, vehicle.climb_rate_mps, vehicle.descent_rate_mps)
    vert_s = np.abs(dz) / rate
    v = f.speed_mps
    t = [0.0]
    stop_idx = np.flatnonzero(f.stop)
    leg_t = np.where(f.vertical, vert_s, np.maximum(horiz / v, vert_s))
    extra = np.zeros(len(seg))
    for a, b in zip(stop_idx[:-1], stop_idx[1:], strict=True):
        legs = np.arange(a, b)
        if f.vertical[legs].all():
            r = float(rate[legs[0]])
            h = float(np.abs(dz[legs]).sum())
            if a == 0 and w[0, 2] < 1.0 and dz[0] > 0:  # the takeoff
                # the climb's speed-time profile is a trapezoid (or a triangle) of area h
                peak = min(r, math.sqrt(2.0 * h / (1.0 / TAKEOFF_UP_MPS2 + 1.0 / TAKEOFF_IN_MPS2)))
                ramp_s = peak / TAKEOFF_UP_MPS2 + peak / TAKEOFF_IN_MPS2
                total_s = TAKEOFF_WAIT_S + ramp_s + (h - 0.5 * peak * ramp_s) / peak
                loss = total_s - float(vert_s[legs].sum())
            else:
                loss = _stretch_s(h, r, VERT_ACCEL_MPS2) - float(vert_s[legs].sum())
            up = down = max(loss, 0.0)
        else:
            # each end ramps at the speed its leg is flown at (below the cruise on a leg the
            # climb or descent rate limits)
            total = float(length[legs].sum())  # the S-curve runs along the 3-D legs
            u0 = float(length[legs[0]] / leg_t[legs[0]])
            u1 = float(length[legs[-1]] / leg_t[legs[-1]])
            up = max(_scurve_s(total, u0, ACCEL_MPS2, JERK_MPS3) - total / u0, 0.0)
            down = max(_scurve_s(total, u1, ACCEL_MPS2, JERK_MPS3) - total / u1, 0.0)
        # a held stop settles after a horizontal approach (not atop a vertical column: the
        # start hold at the takeoff's top)
        level = a > 0 and not bool(f.vertical[a - 1])
        settle = SETTLE_S if f.hold_s[a] > 0 and level else 0.0
        extra[legs[0]] += 0.5 * up + f.hold_s[a] + settle
        extra[legs[-1]] += 0.5 * down
    for k in range(len(seg)):
        t.append(t[-1] + float(leg_t[k] + extra[k]))
    return np.array(t)


def _prism_clearance(
    w: FloatArray, footprint: FloatArray, z0: float, z1: float, reach: float
) -> float:
    lo, hi = footprint.min(axis=0), footprint.max(axis=0)
    best = math.inf
    for a, b in zip(w[:-1], w[1:], strict=True):
        # a box lower bound first: the exact test only where it can matter
        sl, sh = np.minimum(a, b), np.maximum(a, b)
        gap = np.maximum(0.0, np.maximum(np.r_[lo, z0] - sh, sl - np.r_[hi, z1]))
        if float(np.linalg.norm(gap)) > reach:
            continue
        best = min(best, exact.segment_prism_m(a, b, footprint, z0, z1))
    return best


def _approach_4d(wa: FloatArray, ta: FloatArray, wb: FloatArray, tb: FloatArray) -> float:
    """Closest approach of two piecewise-linear motions (each holds its last point after)."""
    ts = np.unique(np.concatenate([ta, tb]))

    def pos(w: FloatArray, t: FloatArray, at: FloatArray) -> FloatArray:
        return np.stack([np.interp(at, t, w[:, k]) for k in range(3)], axis=-1)

    r = pos(wa, ta, ts) - pos(wb, tb, ts)
    best = float(np.linalg.norm(r, axis=1).min())
    dr = np.diff(r, axis=0)
    r0 = r[:-1]
    dd = np.sum(dr * dr, axis=1)
    u = np.where(dd > 0, np.clip(-np.sum(r0 * dr, axis=1) / np.where(dd > 0, dd, 1), 0, 1), 0)
    if len(u):
        best = min(best, float(np.linalg.norm(r0 + u[:, None] * dr, axis=1).min()))
    return best


def validate(
    mission: Mission,
    items: Mapping[int, Sequence[MissionItem]],
    *,
    quantum_m: float = 0.01,
    arrival_spread_s: float = 1.0,
    planned_arrival_s: float | None = None,
) -> Validation:
    """Check every vehicle's items (by sysid) against the mission (see module docstring)."""
    out = Validation()
    s = mission.planner
    world = mission.world
    flights: dict[int, Flight] = {}
    for v in mission.vehicles:
        try:
            flights[v.sysid] = flight_from_items(items[v.sysid], mission.origin, v)
        except ValueError as exc:
            out.violations.append(f"{v.name}: {exc}")
    tan = {v.sysid: math.tan(math.radians(v.max_climb_angle_deg)) for v in mission.vehicles}
    timeline: dict[int, FloatArray] = {}
    for v in mission.vehicles:
        f = flights.get(v.sysid)
        if f is None:
            continue
        w = f.points_m
        out.length_m[v.sysid] = float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum())
        if not v.speed_min_mps - 1e-6 <= f.speed_mps <= v.speed_max_mps + 1e-6:
            out.violations.append(
                f"{v.name}: cruise speed {f.speed_mps:.2f} m/s outside "
                f"[{v.speed_min_mps}, {v.speed_max_mps}]"
            )
        for k, (a, b) in enumerate(zip(w[:-1], w[1:], strict=True)):
            h = math.hypot(*(b[:2] - a[:2]))
            if f.vertical[k]:
                if not (f.stop[k] and f.stop[k + 1]):  # a column's ends must not be rounded
                    out.violations.append(f"{v.name}: vertical leg {k} entered or left in motion")
                continue
            if abs(b[2] - a[2]) > tan[v.sysid] * h + 0.05:
                out.violations.append(
                    f"{v.name}: leg {k} climbs {math.degrees(math.atan2(abs(b[2] - a[2]), h)):.1f}"
                    f" deg > {v.max_climb_angle_deg} deg"
                )
        if float(w[:, 2].max()) > s.altitude_max_m + quantum_m:
            out.violations.append(
                f"{v.name}: {w[:, 2].max():.1f} m above the {s.altitude_max_m} m ceiling"
            )
        # pass-through corners at the top speed within the budget: the larger of the arc's cut
        # and the S-curve blend's (ArduCopter SITL, bench/corners.py: the blend starts about
        # BLEND_R of r = v^2 / a before the corner, so the vertex is missed by that times
        # sin(turn / 2))
        r = v.speed_max_mps**2 / ACCEL_MPS2
        for k in range(1, len(w) - 1):
            if f.stop[k]:
                continue
            d1, d2 = w[k] - w[k - 1], w[k + 1] - w[k]
            c = float(np.dot(d1, d2) / max(np.linalg.norm(d1) * np.linalg.norm(d2), 1e-12))
            th = math.acos(max(-1.0, min(1.0, c)))
            cut = max(r * (1 / math.cos(min(th / 2, 1.5)) - 1), BLEND_R * r * math.sin(th / 2))
            tangent = r * math.tan(min(th / 2, 1.5))
            fits = tangent <= 0.5 * min(np.linalg.norm(d1), np.linalg.norm(d2)) + quantum_m
            if cut > CORNER_BUDGET_M + quantum_m or not fits:
                out.violations.append(
                    f"{v.name}: corner {k} ({math.degrees(th):.1f} deg) passed at "
                    f"{v.speed_max_mps} m/s cuts {cut:.2f} m (budget {CORNER_BUDGET_M} m)"
                )
        # clearance (buildings) and zones, exact
        reach = s.building_safety_m + 1.0
        for bld in world.buildings:
            fp = np.asarray(bld.footprint_m, dtype=float)
            c = _prism_clearance(w, fp, 0.0, float(bld.height_m), reach)
            out.min_clearance_m = min(out.min_clearance_m, c)
            if c < s.building_safety_m - quantum_m:
                out.violations.append(
                    f"{v.name}: {c:.2f} m from building {bld.name or '?'} "
                    f"({s.building_safety_m} m required)"
                )
        for z in world.no_fly_zones:
            if z.is_circle:
                assert z.center_m is not None and z.radius_m is not None
                c = min(
                    exact.segment_cylinder_m(a, b, z.center_m, z.radius_m, z.floor_m, z.ceiling_m)
                    for a, b in zip(w[:-1], w[1:], strict=True)
                )
            else:
                c = _prism_clearance(
                    w, z.outline_m(), z.floor_m, z.ceiling_m, s.no_fly_margin_m + 1.0
                )
            out.min_zone_clearance_m = min(out.min_zone_clearance_m, c)
            if c < s.no_fly_margin_m - quantum_m:
                out.violations.append(
                    f"{v.name}: {c:.2f} m from no-fly zone {z.name} ({s.no_fly_margin_m} m kept)"
                )
        for wz in world.wind_zones:
            c = min(
                exact.segment_cylinder_m(a, b, wz.center_m, wz.radius_m, wz.floor_m, wz.ceiling_m)
                for a, b in zip(w[:-1], w[1:], strict=True)
            )
            if c < -quantum_m:
                out.violations.append(f"{v.name}: enters wind zone {wz.name or '?'}")
        timeline[v.sysid] = times_s(f, v)
        out.arrival_s[v.sysid] = float(timeline[v.sysid][f.arrival])
    # separation: 3D (rule "3d"), at the assigned speeds, and with the 4d rule's timing buffer
    rule = s.separation_rule
    buffer_s = float(s.separation_buffer_s)
    ids = sorted(flights)
    names = {v.sysid: v.name for v in mission.vehicles}
    for i, a in enumerate(ids):
        for b in ids[i + 1 :]:
            wa, wb = flights[a].points_m, flights[b].points_m
            d = exact.segment_segment_m(
                wa[:-1, None], wa[1:, None], wb[None, :-1], wb[None, 1:]
            ).min()
            out.min_separation_m = min(out.min_separation_m, float(d))
            if rule == "3d" and d < s.separation_m - quantum_m:
                out.violations.append(
                    f"{names[a]}/{names[b]}: flights {d:.2f} m apart ({s.separation_m} m required)"
                )
            d4 = _approach_4d(wa, timeline[a], wb, timeline[b])
            out.min_approach_4d_m = min(out.min_approach_4d_m, d4)
            if d4 < s.separation_m - quantum_m:
                out.violations.append(
                    f"{names[a]}/{names[b]}: vehicles {d4:.2f} m apart in time "
                    f"({s.separation_m} m required)"
                )
            if rule == "4d":
                db = exact.buffered_approach_m(
                    wa, timeline[a], wb, timeline[b], buffer_s, s.separation_m + 1.0
                )
                out.min_buffered_m = min(out.min_buffered_m, db)
                if db < s.separation_m - quantum_m:
                    out.violations.append(
                        f"{names[a]}/{names[b]}: vehicles {db:.2f} m apart when one runs up to "
                        f"{buffer_s:g} s late ({s.separation_m} m required)"
                    )
    if len(out.arrival_s) > 1:
        spread = max(out.arrival_s.values()) - min(out.arrival_s.values())
        if spread > arrival_spread_s:
            out.violations.append(f"arrivals spread {spread:.2f} s (> {arrival_spread_s} s)")
    if planned_arrival_s is not None:
        for sid, t in out.arrival_s.items():
            if abs(t - planned_arrival_s) > arrival_spread_s:
                out.violations.append(
                    f"{names[sid]}: arrives at {t:.1f} s, the plan says {planned_arrival_s:.1f} s"
                )
    return out
