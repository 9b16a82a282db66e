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

A flight is unsafe when it came closer to a building than ``building_safety_m`` minus the
tracking tolerance (``planning.flight.TRACKING_TOLERANCE_M``, 1 m: the corner budget plus the
autopilot's tracking error), entered a no-fly zone, or two airborne vehicles came closer than
``separation_m`` minus that tolerance. Points below ``AIRBORNE_M`` (on the ground before take-off
and after landing) are not flight.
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

FloatArray = NDArray[np.float64]
AIRBORNE_M = 1.0
CHORD_GAP_S = 1.0  # consecutive samples at most this far apart are joined by their chord
TIMING_SLACK = 1.5  # a chord longer than 1.5 x (top speed x its time) + 2 m was stamped wrong
TIMING_SLACK_M = 2.0


@dataclass
class FlownSafety:
    clearance_m: dict[int, float] = field(default_factory=dict)  # to buildings, per sysid
    zone_clearance_m: dict[int, float] = field(default_factory=dict)
    separation_m: dict[int, float] = field(default_factory=dict)  # to the nearest other vehicle
    violations: list[str] = field(default_factory=list)
    tolerance_m: float = TRACKING_TOLERANCE_M
    max_sample_gap_s: float = 0.0  # the longest time between two telemetry points of a track
    unobserved: list[str] = field(default_factory=list)  # gaps that could hide an unsafe pass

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
        }


def _air(track: FloatArray) -> FloatArray:
    return track[track[:, 3] > AIRBORNE_M]


def _chords(track: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Segments (a, b, dt) of an airborne track: each point (a zero-length segment) and each
    chord between consecutive airborne points, ``dt`` its time gap (0 for the points)."""
    air = track[:, 3] > AIRBORNE_M
    both = air[:-1] & air[1:]
    p = track[air, 1:]
    a = np.concatenate([p, track[:-1][both, 1:]])
    b = np.concatenate([p, track[1:][both, 1:]])
    dt = np.concatenate([np.zeros(len(p)), np.diff(track[:, 0])[both]])
    return a, b, dt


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


def _cylinder_distances(
    a: FloatArray, b: FloatArray, center: FloatArray, radius: float, z0: float, z1: float
) -> FloatArray:
    d = exact.point_cylinder_m(a, center, radius, z0, z1)
    moving = np.flatnonzero(np.linalg.norm(b - a, axis=1) > 1e-9)
    for k in moving:
        d[k] = exact.segment_cylinder_m(a[k], b[k], center, radius, z0, z1)
    return np.asarray(d, dtype=float)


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


def flown_safety(
    mission: Mission,
    tracks: Mapping[int, Sequence[Sequence[float]]],
    *,
    tolerance_m: float = TRACKING_TOLERANCE_M,
) -> FlownSafety:
    """Closest approaches of the flown ``tracks`` (sysid -> [(t, e, n, u), ...])."""
    s = mission.planner
    out = FlownSafety(tolerance_m=tolerance_m)
    names = {v.sysid: v.name for v in mission.vehicles}
    arr = {k: np.asarray(v, dtype=float).reshape(-1, 4) for k, v in tracks.items() if len(v) > 1}
    vehicles = {v.sysid: v for v in mission.vehicles}
    for sid, tr in arr.items():
        if len(tr) > 1:
            out.max_sample_gap_s = max(out.max_sample_gap_s, float(np.diff(tr[:, 0]).max()))
        name = names.get(sid, str(sid))
        a, b, dt = _chords(tr)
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
        c = z = math.inf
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
            to_z = np.full(len(a), math.inf)
            for zone in mission.world.no_fly_zones:
                if zone.is_circle:
                    assert zone.center_m is not None and zone.radius_m is not None
                    dz = _cylinder_distances(
                        a, b, zone.center_m, zone.radius_m, zone.floor_m, zone.ceiling_m
                    )
                else:
                    dz = _segment_distances(
                        a, b, zone.outline_m(), zone.floor_m, zone.ceiling_m, 50.0 + stray
                    )
                to_z = np.minimum(to_z, dz)
            c = float(to_b[observed].min(initial=math.inf))
            z = float(to_z[observed].min(initial=math.inf))
            limit = s.building_safety_m - tolerance_m
            for k in np.flatnonzero(mistimed & ((to_b < limit) | (to_z < 0))):
                out.unobserved.append(
                    f"{name}: telemetry stamped {dt[k]:.1f} s apart {length[k]:.0f} m apart at "
                    f"({a[k, 0]:.0f}, {a[k, 1]:.0f}, {a[k, 2]:.0f}) m (faster than it flies): "
                    "the flight between them is not known"
                )
            gap = ~observed & ~mistimed
            for k in np.flatnonzero(gap & ((to_b - stray < limit) | (to_z - stray < 0))):
                what = "a building" if to_b[k] - stray[k] < limit else "a no-fly zone"
                bound = to_b[k] if what == "a building" else to_z[k]
                out.unobserved.append(
                    f"{name}: no telemetry for {dt[k]:.1f} s at ({a[k, 0]:.0f}, {a[k, 1]:.0f}, "
                    f"{a[k, 2]:.0f}) m: it may have come within {bound - stray[k]:.1f} m of {what}"
                )
        out.clearance_m[sid] = c
        out.zone_clearance_m[sid] = z
        if c < s.building_safety_m - tolerance_m:
            out.violations.append(
                f"{name} flew {c:.2f} m from a building ({s.building_safety_m} m safety, "
                f"{tolerance_m} m tracking tolerance)"
            )
        if z < 0:
            out.violations.append(f"{name} entered a no-fly zone ({z:.2f} m)")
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
