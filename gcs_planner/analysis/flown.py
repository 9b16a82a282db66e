"""PURE flown safety from telemetry: how close each vehicle really came, and whether that is safe.

A track is the telemetry positions ``(t_s, east, north, up)``. Clearance to buildings and
zones is the exact distance of every telemetry *point* (a real position; a chord between two
samples seconds apart would cut corners the vehicle flew round, so it is not used; the largest
gap between samples is reported with the result). Separation interpolates both tracks linearly on
the union of their timestamps (the relative motion is then linear between breakpoints: closed-form
minimum).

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


@dataclass
class FlownSafety:
    clearance_m: dict[int, float] = field(default_factory=dict)  # to buildings, per sysid
    zone_clearance_m: dict[int, float] = field(default_factory=dict)
    separation_m: dict[int, float] = field(default_factory=dict)  # to the nearest other vehicle
    violations: list[str] = field(default_factory=list)
    tolerance_m: float = TRACKING_TOLERANCE_M
    max_sample_gap_s: float = 0.0  # the longest time between two telemetry points of a track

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
        }


def _air(track: FloatArray) -> FloatArray:
    return track[track[:, 3] > AIRBORNE_M]


def _clearance(
    points: FloatArray, footprint: FloatArray, z0: float, z1: float, reach: float
) -> float:
    lo, hi = footprint.min(axis=0), footprint.max(axis=0)
    a = b = points
    sl, sh = a, b
    gap = np.maximum(0.0, np.maximum(np.r_[lo, z0][None] - sh, sl - np.r_[hi, z1][None]))
    near = np.flatnonzero(np.linalg.norm(gap, axis=1) <= reach)
    best = math.inf
    for k in near:
        best = min(best, exact.segment_prism_m(a[k], b[k], footprint, z0, z1))
    return best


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
    for sid, tr in arr.items():
        air = _air(tr)
        if len(tr) > 1:
            out.max_sample_gap_s = max(out.max_sample_gap_s, float(np.diff(tr[:, 0]).max()))
        name = names.get(sid, str(sid))
        c = math.inf
        z = math.inf
        if len(air):
            pts = air[:, 1:]
            for b in mission.world.buildings:
                fp = np.asarray(b.footprint_m, dtype=float)
                c = min(c, _clearance(pts, fp, 0.0, float(b.height_m), s.building_safety_m + 2.0))
            for zone in mission.world.no_fly_zones:
                if zone.is_circle:
                    assert zone.center_m is not None and zone.radius_m is not None
                    d = float(
                        exact.point_cylinder_m(
                            pts, zone.center_m, zone.radius_m, zone.floor_m, zone.ceiling_m
                        ).min()
                    )
                else:
                    d = _clearance(pts, zone.outline_m(), zone.floor_m, zone.ceiling_m, 50.0)
                z = min(z, d)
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
