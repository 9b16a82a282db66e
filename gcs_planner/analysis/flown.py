"""PURE flown safety from telemetry: how close each vehicle really came, and whether that is safe.

A track is the telemetry positions ``(t_s, east, north, up)``. Clearance to buildings and
zones is the exact distance (``analysis.exact``: segment-prism, segment-cylinder, no sampling) of
every telemetry point and of every *chord* between consecutive points at most
``CHORD_GAP_S`` apart, so a cut between two samples is seen, not hidden by the sampling: over
such a gap the vehicle flies nearly straight (at 15 m/s and ArduCopter's 2.5 m/s^2 a 1 s arc
leaves its chord by < 0.3 m). A longer gap (telemetry lost) is not taken as a straight flight:
its chord could cut a corner the vehicle flew round and raise a false alarm, or miss a real one.
Neither is a chord longer than the vehicle can fly in its time gap (1.5 x the top speed, + 2 m):
its points were stamped wrong (received together after a stall); it is reported as unobserved.
It is bounded instead: between samples ``dt`` apart a vehicle that flies at most ``v`` stays in
the ellipsoid with the two samples as foci and ``v dt`` as major axis, within
``b = sqrt((v dt)^2 - L^2) / 2`` of the chord; a gap whose chord distance minus ``b`` is below
the limit is reported as *unobserved* (``unobserved`` in the result: where telemetry cannot show
the flight was safe), never silently passed. The longest gap is reported too.

Separation interpolates both tracks linearly on the union of their timestamps (the relative
motion is then linear between breakpoints: closed-form minimum).

No-fly zones count each over the time it was in force (:class:`ZoneWindow`: from the mission
time it took effect, ``since_s``, until it was removed, ``until_s``; the mission's own zones
from before the start). Without a timeline, the mission's own zones count for the whole flight.
Each chord is cut to that window (positions linear in time along it) and its exact distance to
the zone is taken; the parts inside the zone are found exactly (``exact.*_inside_intervals``:
the chord's crossings of the sides, floor and ceiling), so a chord that passes through a zone
between two samples both outside it is an entry. What is checked is the zone itself, not the
zone grown by the planner's ``no_fly_margin_m``: the planner keeps its paths that margin away
and the daemon's own check (``daemon.progress.ZoneCheck``) and fence flag the zone itself; a
pop-up zone may appear anywhere, next to a vehicle too, so coming within the margin is reported
(each pass's ``clearance_m`` beside ``margin_m``, and a note) but is no violation.

The rule for a zone that appears on top of a vehicle: a vehicle inside the zone at the moment it
took effect (its track covers ``since_s`` and the position there is inside) is not in violation
for the part of its track from then until it first leaves the zone (the daemon brakes it and
flies it out by the nearest safe way, ``supervisor.zone_exit.exit_point``; the braking may carry it
deeper first): the pass records ``inside_at_activation``, ``left_at_s`` and how deep it was.
One that never leaves (the daemon found no safe way out and holds it there) is a note, not a
violation. Any other time inside a zone while it is in force is a violation, named with the
vehicle, the zone, the time it entered and how deep it went: entering after it took effect, or
coming back in after leaving. Telemetry gaps between two positions inside the zone are taken as
still inside (and reported as unobserved when the stray bound reaches the zone).

A flight is unsafe when it came closer to a building than ``building_safety_m`` minus the
tracking tolerance (``planning.flight.TRACKING_TOLERANCE_M``, 1 m: the corner budget plus the
autopilot's tracking error), entered a no-fly zone while it was in force (above), or two
airborne vehicles came closer than ``separation_m`` minus that tolerance. Points below
``AIRBORNE_M`` (on the ground before take-off and after landing) are not flight.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs_planner.analysis import exact
from gcs_planner.mission.model import Mission
from gcs_planner.planning.flight import TRACKING_TOLERANCE_M
from gcs_planner.world.model import NoFlyZone

FloatArray = NDArray[np.float64]
AIRBORNE_M = 1.0
CHORD_GAP_S = 1.0  # consecutive samples at most this far apart are joined by their chord
TIMING_SLACK = 1.5  # a chord longer than 1.5 x (top speed x its time) + 2 m was stamped wrong
TIMING_SLACK_M = 2.0
ZONE_REACH_M = 50.0  # zone clearances beyond this (and the margin) are not computed exactly
EPS_S = 1e-9


@dataclass(frozen=True)
class ZoneWindow:
    """A no-fly zone and the mission time it was in force: from ``since_s`` (negative: before
    the flight, a mission's own zone) until ``until_s`` (it was removed; inf: to the end)."""

    zone: NoFlyZone
    since_s: float = -math.inf
    until_s: float = math.inf

    @property
    def runtime(self) -> bool:
        """It appeared during the flight (the mission's own zones count from before it)."""
        return self.since_s >= 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "zone": self.zone.name,
            "since_s": round(self.since_s, 2) if self.runtime else None,
            "until_s": round(self.until_s, 2) if math.isfinite(self.until_s) else None,
        }


@dataclass
class ZonePass:
    """One vehicle against one zone over the zone's window (see the module docstring)."""

    sysid: int
    vehicle: str
    window: ZoneWindow
    clearance_m: float = math.inf  # exact, over the checked part; negative: it was inside
    inside_at_activation: bool = False
    left_at_s: float | None = None  # when it first left, had it been inside at activation
    depth_at_activation_m: float = 0.0
    excused_depth_m: float = 0.0  # deepest while leaving (braking may carry it deeper)
    entries: list[tuple[float, float]] = field(default_factory=list)  # (entered at s, depth m)

    def as_dict(self, margin_m: float) -> dict[str, Any]:
        def r(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else round(float(x), 2)

        return {
            "sysid": self.sysid,
            "vehicle": self.vehicle,
            **self.window.as_dict(),
            "runtime": self.window.runtime,
            "clearance_m": r(self.clearance_m),
            "margin_m": margin_m,
            "inside_at_activation": self.inside_at_activation,
            "left_at_s": r(self.left_at_s),
            "depth_at_activation_m": r(self.depth_at_activation_m),
            "excused_depth_m": r(self.excused_depth_m),
            "entries": [{"at_s": r(t), "depth_m": r(d)} for t, d in self.entries],
        }


@dataclass
class FlownSafety:
    clearance_m: dict[int, float] = field(default_factory=dict)  # to buildings, per sysid
    zone_clearance_m: dict[int, float] = field(default_factory=dict)
    separation_m: dict[int, float] = field(default_factory=dict)  # to the nearest other vehicle
    violations: list[str] = field(default_factory=list)
    tolerance_m: float = TRACKING_TOLERANCE_M
    max_sample_gap_s: float = 0.0  # the longest time between two telemetry points of a track
    unobserved: list[str] = field(default_factory=list)  # gaps that could hide an unsafe pass
    # the zones that appeared in flight (ZoneWindow.runtime): nearest approach and its zone
    runtime_zone_clearance_m: dict[int, float] = field(default_factory=dict)
    runtime_zone_nearest: dict[int, str] = field(default_factory=dict)
    zone_windows: list[ZoneWindow] = field(default_factory=list)
    zone_passes: list[ZonePass] = field(default_factory=list)
    margin_m: float = 0.0  # the planner's no_fly_margin_m (reported beside, not enforced)
    notes: list[str] = field(default_factory=list)  # worth knowing, not unsafe

    @property
    def ok(self) -> bool:
        return not self.violations

    def as_dict(self) -> dict[str, Any]:
        def clean(d: dict[int, float]) -> dict[str, float | None]:
            return {str(k): (round(v, 2) if math.isfinite(v) else None) for k, v in d.items()}

        return {
            "ok": self.ok,
            "tracking_tolerance_m": self.tolerance_m,
            "max_sample_gap_s": round(self.max_sample_gap_s, 2),
            "min_clearance_m": clean(self.clearance_m),
            "min_no_fly_clearance_m": clean(self.zone_clearance_m),
            "min_separation_m": clean(self.separation_m),
            "violations": list(self.violations),
            "unobserved": list(self.unobserved),
            "no_fly_margin_m": self.margin_m,
            "zones_in_force": [w.as_dict() for w in self.zone_windows],
            "runtime_zone_clearance_m": clean(self.runtime_zone_clearance_m),
            "runtime_zone_nearest": {str(k): v for k, v in self.runtime_zone_nearest.items()},
            "inside_at_activation": {
                str(p.sysid): [
                    q.window.zone.name
                    for q in self.zone_passes
                    if q.sysid == p.sysid and q.inside_at_activation
                ]
                for p in self.zone_passes
                if p.inside_at_activation
            },
            "zone_passes": [p.as_dict(self.margin_m) for p in self.zone_passes],
            "notes": list(self.notes),
        }


def _air(track: FloatArray) -> FloatArray:
    return track[track[:, 3] > AIRBORNE_M]


def _chords(track: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Segments (a, b, dt, t0) of an airborne track: each point (a zero-length segment) and each
    chord between consecutive airborne points, ``dt`` its time gap (0 for the points), ``t0``
    the time of its start."""
    air = track[:, 3] > AIRBORNE_M
    both = air[:-1] & air[1:]
    p = track[air, 1:]
    a = np.concatenate([p, track[:-1][both, 1:]])
    b = np.concatenate([p, track[1:][both, 1:]])
    dt = np.concatenate([np.zeros(len(p)), np.diff(track[:, 0])[both]])
    t0 = np.concatenate([track[air, 0], track[:-1][both, 0]])
    return a, b, dt, t0


def _segment_distances(
    a: FloatArray,
    b: FloatArray,
    footprint: FloatArray,
    z0: float,
    z1: float,
    reach: FloatArray | float,
) -> FloatArray:
    """Exact distances (S,) of segments a->b to the prism; inf beyond ``reach`` (each
    segment's own, (S,) or one for all; a box test: the box gap bounds the distance below)."""
    lo, hi = footprint.min(axis=0), footprint.max(axis=0)
    sl, sh = np.minimum(a, b), np.maximum(a, b)
    gap = np.maximum(0.0, np.maximum(np.r_[lo, z0][None] - sh, sl - np.r_[hi, z1][None]))
    out = np.full(len(a), math.inf)
    for k in np.flatnonzero(np.linalg.norm(gap, axis=1) <= reach):
        out[k] = exact.segment_prism_m(a[k], b[k], footprint, z0, z1)
    return out


def _pair_m(ta: FloatArray, tb: FloatArray) -> float:
    t0, t1 = max(ta[0, 0], tb[0, 0]), min(ta[-1, 0], tb[-1, 0])
    if t1 <= t0:
        return math.inf
    ts = np.unique(np.concatenate([ta[:, 0], tb[:, 0]]))
    ts = ts[(ts >= t0) & (ts <= t1)]
    pa = np.stack([np.interp(ts, ta[:, 0], ta[:, k]) for k in (1, 2, 3)], axis=-1)
    pb = np.stack([np.interp(ts, tb[:, 0], tb[:, k]) for k in (1, 2, 3)], axis=-1)
    air = (pa[:, 2] > AIRBORNE_M) & (pb[:, 2] > AIRBORNE_M)
    r = pa - pb
    best = float(np.where(air, np.linalg.norm(r, axis=1), np.inf).min(initial=np.inf))
    r0, dr = r[:-1], np.diff(r, axis=0)
    both = air[:-1] & air[1:]
    dd = np.sum(dr * dr, axis=1)
    u = np.where(dd > 0, np.clip(-np.sum(r0 * dr, axis=1) / np.where(dd > 0, dd, 1.0), 0, 1), 0)
    mid = np.linalg.norm(r0 + u[:, None] * dr, axis=1)
    return min(best, float(np.where(both, mid, np.inf).min(initial=np.inf)))


@dataclass
class _Pieces:
    """The airborne points and chords of one track (or their parts in a zone's window)."""

    a: FloatArray
    b: FloatArray
    t0: FloatArray
    t1: FloatArray
    observed: NDArray[np.bool_]  # a point, or a chord short enough to be taken as flown
    mistimed: NDArray[np.bool_]  # a chord longer than the vehicle flies in its time
    stray: FloatArray  # how far the vehicle may have strayed from a chord (its ellipsoid)

    def clipped(self, t_lo: float, t_hi: float) -> _Pieces:
        """The parts inside [t_lo, t_hi] (positions linear in time along each chord)."""
        dt = self.t1 - self.t0
        moving = dt > 0
        keep = np.where(
            moving,
            (self.t0 < t_hi) & (self.t1 > t_lo),
            (self.t0 >= t_lo) & (self.t0 <= t_hi),
        )
        k = np.flatnonzero(keep)
        safe = np.where(dt[k] > 0, dt[k], 1.0)
        u0 = np.where(moving[k], np.clip((t_lo - self.t0[k]) / safe, 0.0, 1.0), 0.0)
        u1 = np.where(moving[k], np.clip((t_hi - self.t0[k]) / safe, 0.0, 1.0), 1.0)
        d = self.b[k] - self.a[k]
        return _Pieces(
            self.a[k] + u0[:, None] * d,
            self.a[k] + u1[:, None] * d,
            self.t0[k] + u0 * dt[k],
            self.t0[k] + u1 * dt[k],
            self.observed[k],
            self.mistimed[k],
            self.stray[k],
        )


def _zone_distances(zone: NoFlyZone, a: FloatArray, b: FloatArray, reach: FloatArray) -> FloatArray:
    """Exact signed distances (S,) of segments a->b to the zone itself (inf beyond ``reach``
    for a polygon; a cylinder's are all exact: one vectorised search)."""
    if not len(a):
        return np.zeros(0)
    if zone.is_circle:
        assert zone.center_m is not None and zone.radius_m is not None
        return exact.segments_cylinder_m(
            a, b, np.asarray(zone.center_m, float), zone.radius_m, zone.floor_m, zone.ceiling_m
        )
    return _segment_distances(a, b, zone.outline_m(), zone.floor_m, zone.ceiling_m, reach)


def _inside(zone: NoFlyZone, a: FloatArray, b: FloatArray) -> list[tuple[float, float]]:
    if zone.is_circle:
        assert zone.center_m is not None and zone.radius_m is not None
        return exact.cylinder_inside_intervals(
            a, b, np.asarray(zone.center_m, float), zone.radius_m, zone.floor_m, zone.ceiling_m
        )
    return exact.prism_inside_intervals(a, b, zone.outline_m(), zone.floor_m, zone.ceiling_m)


DEPTH_EPS_M = 1e-6  # an "entry" shallower than this is rounding at the zone's surface


def _zone_pass(
    sysid: int, name: str, pieces: _Pieces, w: ZoneWindow, reach_m: float, out: FlownSafety
) -> ZonePass | None:
    """One vehicle against one zone over its window (the rule: the module docstring); None
    when the vehicle was not airborne while the zone was in force."""
    z = w.zone
    win = pieces.clipped(w.since_s, w.until_s)
    if not len(win.a):
        return None
    d = _zone_distances(z, win.a, win.b, reach_m + win.stray)

    def at(p: FloatArray) -> FloatArray:  # exact signed distances of points (N, 3)
        return _zone_distances(z, p, p, np.full(len(p), reach_m))

    moving = win.t1 > win.t0
    runs: list[list[float]] = []  # [t_lo, t_hi, depth] inside the zone
    for k in np.flatnonzero(d <= 0.0):
        if not win.observed[k]:
            ends = at(np.stack([win.a[k], win.b[k]]))
            if moving[k] and ends.max() < 0:  # inside on both sides of a gap
                runs.append([win.t0[k], win.t1[k], -float(ends.min())])
            continue
        if not moving[k]:
            if d[k] < -DEPTH_EPS_M:
                runs.append([win.t0[k], win.t0[k], -d[k]])
            continue
        ab = win.b[k] - win.a[k]
        span = win.t1[k] - win.t0[k]
        for lo, hi in _inside(z, win.a[k], win.b[k]):
            p, q = win.a[k] + lo * ab, win.a[k] + hi * ab
            depth = -float(_zone_distances(z, p[None], q[None], np.full(1, reach_m))[0])
            if depth > DEPTH_EPS_M:
                runs.append([win.t0[k] + lo * span, win.t0[k] + hi * span, depth])
    runs.sort()
    merged: list[list[float]] = []
    for r in runs:
        if merged and r[0] <= merged[-1][1] + EPS_S:
            merged[-1][1] = max(merged[-1][1], r[1])
            merged[-1][2] = max(merged[-1][2], r[2])
        else:
            merged.append(list(r))
    zp = ZonePass(sysid, name, w)
    checked = win
    if merged and math.isfinite(w.since_s) and merged[0][0] <= w.since_s + EPS_S:
        first = merged.pop(0)
        zp.inside_at_activation = True
        then = win.a[win.t0 <= w.since_s + EPS_S]  # where it was when the zone took effect
        zp.depth_at_activation_m = max(0.0, -float(at(then).min(initial=0.0)))
        zp.excused_depth_m = first[2]
        end_s = float(win.t1.max())
        if first[1] < end_s - EPS_S:
            zp.left_at_s = float(first[1])
            checked = win.clipped(first[1], w.until_s)
        else:
            checked = win.clipped(math.inf, math.inf)
            why = "it was removed" if first[1] >= w.until_s - EPS_S else "its track ends"
            out.notes.append(
                f"{name} was inside no-fly zone '{z.name}' when it took effect at "
                f"{w.since_s:.1f} s and had not left it when {why} ({first[2]:.1f} m deep at most)"
            )
    zp.entries = [(float(r[0]), float(r[2])) for r in merged]
    if checked is win:
        dc = d
    else:
        dc = _zone_distances(z, checked.a, checked.b, reach_m + checked.stray)
    clear = float(dc[checked.observed].min(initial=math.inf))
    zp.clearance_m = clear if zp.entries else max(clear, 0.0)
    # what telemetry cannot show: a gap the vehicle may have strayed into the zone in
    since = f"in force since {w.since_s:.1f} s" if w.runtime else "a mission zone"
    gap = ~win.observed & ~win.mistimed & moving
    for k in np.flatnonzero(gap & (d - win.stray < 0)):
        out.unobserved.append(
            f"{name}: no telemetry for {win.t1[k] - win.t0[k]:.1f} s at ({win.a[k, 0]:.0f}, "
            f"{win.a[k, 1]:.0f}, {win.a[k, 2]:.0f}) m: it may have come within "
            f"{d[k] - win.stray[k]:.1f} m of no-fly zone '{z.name}' ({since})"
        )
    for k in np.flatnonzero(win.mistimed & (d < 0)):
        out.unobserved.append(
            f"{name}: telemetry stamped {win.t1[k] - win.t0[k]:.1f} s apart "
            f"{float(np.linalg.norm(win.b[k] - win.a[k])):.0f} m apart at ({win.a[k, 0]:.0f}, "
            f"{win.a[k, 1]:.0f}, {win.a[k, 2]:.0f}) m (faster than it flies) across no-fly zone "
            f"'{z.name}': the flight between them is not known"
        )
    if zp.entries:
        t_in, depth = zp.entries[0]
        more = ""
        if len(zp.entries) > 1:
            more = (
                f"; {len(zp.entries)} entries, {max(x for _, x in zp.entries):.2f} m deep at most"
            )
        again = " again after leaving it" if zp.inside_at_activation else ""
        out.violations.append(
            f"{name} entered no-fly zone '{z.name}'{again} at {t_in:.1f} s, {depth:.2f} m deep "
            f"({since}){more}"
        )
    elif not zp.inside_at_activation and clear < out.margin_m:
        out.notes.append(
            f"{name} came {clear:.2f} m from no-fly zone '{z.name}' ({since}), inside its "
            f"{out.margin_m:g} m planning margin"
        )
    return zp


def flown_safety(
    mission: Mission,
    tracks: Mapping[int, Sequence[Sequence[float]]],
    *,
    zones: Sequence[ZoneWindow] | None = None,
    tolerance_m: float = TRACKING_TOLERANCE_M,
) -> FlownSafety:
    """Closest approaches of the flown ``tracks`` (sysid -> [(t, e, n, u), ...]), with the
    no-fly ``zones`` each in force over its window (default: the mission's own, throughout)."""
    s = mission.planner
    out = FlownSafety(tolerance_m=tolerance_m, margin_m=s.no_fly_margin_m)
    windows = [ZoneWindow(z) for z in mission.world.no_fly_zones] if zones is None else list(zones)
    out.zone_windows = windows
    reach_m = max(ZONE_REACH_M, 2.0 * s.no_fly_margin_m)
    names = {v.sysid: v.name for v in mission.vehicles}
    arr = {k: np.asarray(v, dtype=float).reshape(-1, 4) for k, v in tracks.items() if len(v) > 1}
    vehicles = {v.sysid: v for v in mission.vehicles}
    for sid, tr in arr.items():
        if len(tr) > 1:
            out.max_sample_gap_s = max(out.max_sample_gap_s, float(np.diff(tr[:, 0]).max()))
        name = names.get(sid, str(sid))
        a, b, dt, t0 = _chords(tr)
        # how far a vehicle may stray from a long gap's chord (the ellipsoid's half minor axis)
        v = vehicles.get(sid)
        v_max = max(v.speed_max_mps, v.climb_rate_mps, v.descent_rate_mps) if v else 30.0
        length = np.linalg.norm(b - a, axis=1)
        # a chord longer than the vehicle can fly in its time gap was stamped wrong (positions
        # queued through a stall of the receiver arrive together: 100 m in 0.6 s was seen, and
        # its chord cut a building the vehicle had flown round): not a straight flight either
        mistimed = length > v_max * dt * TIMING_SLACK + TIMING_SLACK_M
        observed = (dt <= CHORD_GAP_S) & ~mistimed
        stray = 0.5 * np.sqrt(np.maximum(0.0, (v_max * dt) ** 2 - length**2))
        c = math.inf
        if len(a):
            to_b = np.full(len(a), math.inf)
            for bd in mission.world.buildings:
                fp = np.asarray(bd.footprint_m, dtype=float)
                # each chord's own reach: a long gap's stray must not make every other chord
                # an exact test against every building (159,417 of them for one 97 s gap)
                reach = s.building_safety_m + 2.0 + stray
                to_b = np.minimum(
                    to_b, _segment_distances(a, b, fp, 0.0, float(bd.height_m), reach)
                )
            c = float(to_b[observed].min(initial=math.inf))
            limit = s.building_safety_m - tolerance_m
            for k in np.flatnonzero(mistimed & (to_b < limit)):
                out.unobserved.append(
                    f"{name}: telemetry stamped {dt[k]:.1f} s apart {length[k]:.0f} m apart at "
                    f"({a[k, 0]:.0f}, {a[k, 1]:.0f}, {a[k, 2]:.0f}) m (faster than it flies): "
                    "the flight between them is not known"
                )
            gap = ~observed & ~mistimed
            for k in np.flatnonzero(gap & (to_b - stray < limit)):
                out.unobserved.append(
                    f"{name}: no telemetry for {dt[k]:.1f} s at ({a[k, 0]:.0f}, {a[k, 1]:.0f}, "
                    f"{a[k, 2]:.0f}) m: it may have come within {to_b[k] - stray[k]:.1f} m of "
                    "a building"
                )
        out.clearance_m[sid] = c
        if c < s.building_safety_m - tolerance_m:
            out.violations.append(
                f"{name} flew {c:.2f} m from a building ({s.building_safety_m} m safety, "
                f"{tolerance_m} m tracking tolerance)"
            )
        pieces = _Pieces(a, b, t0, t0 + dt, observed, mistimed, stray)
        out.zone_clearance_m[sid] = math.inf
        for w in windows:
            zp = _zone_pass(sid, name, pieces, w, reach_m, out)
            if zp is None:
                continue
            out.zone_passes.append(zp)
            out.zone_clearance_m[sid] = min(out.zone_clearance_m[sid], zp.clearance_m)
            if w.runtime and zp.clearance_m <= out.runtime_zone_clearance_m.get(sid, math.inf):
                out.runtime_zone_clearance_m[sid] = zp.clearance_m
                out.runtime_zone_nearest[sid] = w.zone.name
    ids = sorted(arr)
    for sid in ids:
        out.separation_m[sid] = math.inf
    for i, ia in enumerate(ids):
        for ib in ids[i + 1 :]:
            d = _pair_m(arr[ia], arr[ib])
            out.separation_m[ia] = min(out.separation_m[ia], d)
            out.separation_m[ib] = min(out.separation_m[ib], d)
            if d < s.separation_m - tolerance_m:
                out.violations.append(
                    f"{names.get(ia, str(ia))} and {names.get(ib, str(ib))} flew {d:.2f} m apart "
                    f"({s.separation_m} m separation)"
                )
    return out
