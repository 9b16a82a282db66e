"""PURE separation between flown paths: 3D segment distances and the 4D closest point of approach.

The paper's "no crossing" rule has measure zero in 3D (docs/algorithm.md), so two paths conflict when
their straight legs come closer than ``separation_m`` (3D), and, at the assigned cruise speeds,
when the vehicles themselves do (4D closest approach; a vehicle that has arrived holds its goal).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning import flight

FloatArray = NDArray[np.float64]


def segment_distances(p0: FloatArray, p1: FloatArray, q0: FloatArray, q1: FloatArray) -> FloatArray:
    """Minimum distances (...) between segments p0->p1 and q0->q1 (broadcast (..., 3))."""
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = np.einsum("...k,...k->...", d1, d1)
    e = np.einsum("...k,...k->...", d2, d2)
    f = np.einsum("...k,...k->...", d2, r)
    c = np.einsum("...k,...k->...", d1, r)
    b = np.einsum("...k,...k->...", d1, d2)
    denom = a * e - b * b
    tiny = 1e-12
    s = np.where(
        denom > tiny * np.maximum(a * e, tiny),
        np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0), 0.0, 1.0),
        0.0,
    )
    t = (b * s + f) / np.where(e > tiny, e, 1.0)
    t = np.where(e > tiny, t, 0.0)
    # clamp t and recompute s (Ericson, Real-Time Collision Detection 5.1.9)
    s = np.where(t < 0, np.clip(-c / np.where(a > tiny, a, 1.0), 0, 1), s)
    s = np.where(t > 1, np.clip((b - c) / np.where(a > tiny, a, 1.0), 0, 1), s)
    s = np.where(a > tiny, s, 0.0)
    t = np.clip(t, 0.0, 1.0)
    diff = (p0 + s[..., None] * d1) - (q0 + t[..., None] * d2)
    return np.sqrt(np.einsum("...k,...k->...", diff, diff))


def path_distance(wa: FloatArray, wb: FloatArray) -> float:
    """Smallest 3D distance between the legs of two polylines (Ka, 3), (Kb, 3)."""
    a = np.asarray(wa, dtype=float)
    b = np.asarray(wb, dtype=float)
    if len(a) < 2:
        a = np.concatenate([a, a])
    if len(b) < 2:
        b = np.concatenate([b, b])
    d = segment_distances(a[:-1, None], a[1:, None], b[None, :-1], b[None, 1:])
    return float(d.min())


Rates = tuple[float, float, float]  # climb, descent, max speed (decides the stops)


def timeline(
    waypoints_m: FloatArray, speed_mps: float, t0_s: float = 0.0, rates: Rates | None = None
) -> FloatArray:
    """Times (K,) at which a vehicle flying the legs at ``speed_mps`` reaches each waypoint:
    the flight-time model (``planning.flight``) with ``rates``, else constant speed."""
    w = np.asarray(waypoints_m, dtype=float)
    if rates is not None:
        climb, descent, vmax = rates
        return t0_s + flight.waypoint_times_s(w, speed_mps, climb, descent, stop_speed_mps=vmax)
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    return t0_s + np.concatenate([[0.0], np.cumsum(seg)]) / max(speed_mps, 1e-9)


def _position(w: FloatArray, times: FloatArray, t: FloatArray) -> FloatArray:
    return np.stack([np.interp(t, times, w[:, k]) for k in range(3)], axis=-1)


def closest_approach(
    wa: FloatArray,
    va_mps: float,
    wb: FloatArray,
    vb_mps: float,
    rates_a: Rates | None = None,
    rates_b: Rates | None = None,
) -> tuple[float, float]:
    """(distance, time) of the 4D closest point of approach of two vehicles starting together.

    Between consecutive breakpoints of either timeline both move linearly, so the relative
    position is linear there and its minimum has a closed form."""
    a = np.asarray(wa, dtype=float)
    b = np.asarray(wb, dtype=float)
    ta, tb = timeline(a, va_mps, rates=rates_a), timeline(b, vb_mps, rates=rates_b)
    ts = np.unique(np.concatenate([ta, tb]))
    pa, pb = _position(a, ta, ts), _position(b, tb, ts)
    r0 = (pa - pb)[:-1]
    r1 = (pa - pb)[1:]
    dr = r1 - r0
    dd = np.einsum("ik,ik->i", dr, dr)
    u = np.clip(-np.einsum("ik,ik->i", r0, dr) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    u = np.where(dd > 0, u, 0.0)
    dist = np.linalg.norm(r0 + u[:, None] * dr, axis=1)
    if not dist.size:
        return float(np.linalg.norm(pa[0] - pb[0])), 0.0
    i = int(np.argmin(dist))
    return float(dist[i]), float(ts[i] + u[i] * (ts[i + 1] - ts[i]))


def pairwise(
    paths: list[FloatArray], speeds_mps: list[float], rates: list[Rates] | None = None
) -> tuple[FloatArray, FloatArray]:
    """Matrices (n, n) of 3D path distances and 4D closest approaches (inf on the diagonal);
    with ``rates`` the 4D timelines follow the flight-time model."""
    n = len(paths)
    d3 = np.full((n, n), np.inf)
    d4 = np.full((n, n), np.inf)
    for i in range(n):
        for j in range(i + 1, n):
            d3[i, j] = d3[j, i] = path_distance(paths[i], paths[j])
            d4[i, j] = d4[j, i] = closest_approach(
                paths[i],
                speeds_mps[i],
                paths[j],
                speeds_mps[j],
                rates[i] if rates else None,
                rates[j] if rates else None,
            )[0]
    return d3, d4
