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
    return _closest_params(p0, p1, q0, q1)[2]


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
    waypoints_m: FloatArray,
    speed_mps: float,
    t0_s: float = 0.0,
    rates: Rates | None = None,
    start_hold_s: float = 0.0,
) -> FloatArray:
    """Times (K,) at which a vehicle flying the legs at ``speed_mps`` reaches each waypoint:
    the flight-time model (``planning.flight``) with ``rates`` (and a start hold), else
    constant speed."""
    w = np.asarray(waypoints_m, dtype=float)
    if rates is not None:
        climb, descent, vmax = rates
        return t0_s + flight.waypoint_times_s(
            w, speed_mps, climb, descent, stop_speed_mps=vmax, start_hold_s=start_hold_s
        )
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
    holds_s: tuple[float, float] = (0.0, 0.0),
) -> tuple[float, float]:
    """(distance, time) of the 4D closest point of approach of two vehicles starting together.

    Between consecutive breakpoints of either timeline both move linearly, so the relative
    position is linear there and its minimum has a closed form."""
    a = np.asarray(wa, dtype=float)
    b = np.asarray(wb, dtype=float)
    ta = timeline(a, va_mps, rates=rates_a, start_hold_s=holds_s[0])
    tb = timeline(b, vb_mps, rates=rates_b, start_hold_s=holds_s[1])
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
    paths: list[FloatArray],
    speeds_mps: list[float],
    rates: list[Rates] | None = None,
    holds_s: list[float] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Matrices (n, n) of 3D path distances and 4D closest approaches (inf on the diagonal);
    with ``rates`` the 4D timelines follow the flight-time model (with the start holds)."""
    hs = holds_s or [0.0] * len(paths)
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
                (hs[i], hs[j]),
            )[0]
    return d3, d4


def _at(
    t: FloatArray, t0: FloatArray, t1: FloatArray, p0: FloatArray, p1: FloatArray
) -> FloatArray:
    """Positions (..., 3) at times ``t`` on pieces moving linearly from p0 at t0 to p1 at t1."""
    u = np.clip((t - t0) / np.maximum(t1 - t0, 1e-12), 0.0, 1.0)
    return p0 + u[..., None] * (p1 - p0)


def _pieces(
    w: FloatArray, times: FloatArray, lead_s: float, tail_s: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.int64]]:
    """Time pieces (t0, t1, p0, p1) of a motion and the leg of each (-1: the hold before), held
    at its first point ``lead_s`` before it starts and at its last ``tail_s`` after it ends (a
    late vehicle waits at home; an arrived one stays where it ended)."""
    t = np.concatenate([[times[0] - lead_s], times, [times[-1] + tail_s]])
    p = np.concatenate([w[:1], w, w[-1:]])
    keep = np.diff(t) > 1e-12
    legs = (np.flatnonzero(keep) - 1).astype(np.int64)
    return t[:-1][keep], t[1:][keep], p[:-1][keep], p[1:][keep], legs


def buffered_approach(
    wa: FloatArray, ta: FloatArray, wb: FloatArray, tb: FloatArray, buffer_s: float
) -> float:
    """Exact smallest distance between vehicle a at any time ``s`` and vehicle b at any time
    ``t`` with ``|s - t| <= buffer_s``: the 4D separation that still holds when either vehicle
    runs up to ``buffer_s`` late (or early) against its timeline. 0 s is the closest point of
    approach; an unbounded buffer the 3D distance of the paths.

    Per pair of time pieces the distance is convex on the parameter polygon {rectangle} x
    {band}; its minimum is the rectangle's minimiser when that lies in the band, else on the
    polygon's edges: the four rectangle sides (a point against a clipped segment) and the two
    band lines (a relative motion that is linear in time)."""
    return float(_buffered_matrix(wa, ta, wb, tb, buffer_s)[0].min())


def buffered_by_leg(
    wa: FloatArray, ta: FloatArray, wb: FloatArray, tb: FloatArray, buffer_s: float
) -> FloatArray:
    """Per leg of a (K_a - 1,): the buffered approach of a on that leg to all of b (inf for a
    leg of zero duration)."""
    best, legs = _buffered_matrix(wa, ta, wb, tb, buffer_s)
    out = np.full(len(np.asarray(wa)) - 1, np.inf)
    per = best.min(axis=1)
    ok = (legs >= 0) & (legs < len(out))
    np.minimum.at(out, legs[ok], per[ok])
    return out


def _buffered_matrix(
    wa: FloatArray, ta: FloatArray, wb: FloatArray, tb: FloatArray, buffer_s: float
) -> tuple[FloatArray, NDArray[np.int64]]:
    """(distance per pair of time pieces (Pa, Pb), leg of a of each of a's pieces (-1 or K_a - 1:
    the holds before and after))."""
    a = np.asarray(wa, dtype=float)
    b = np.asarray(wb, dtype=float)
    d = max(float(buffer_s), 0.0)
    span = max(float(ta[-1]), float(tb[-1])) - min(float(ta[0]), float(tb[0])) + d + 1.0
    *pa, legs = _pieces(a, np.asarray(ta, float), span, span)
    a0, a1, pa0, pa1 = (x[:, None] for x in pa)
    b0, b1, pb0, pb1 = (x[None] for x in _pieces(b, np.asarray(tb, float), span, span)[:4])
    best = np.full(np.broadcast_shapes(a0.shape, b0.shape), np.inf)

    def seg_point(p: FloatArray, q0: FloatArray, q1: FloatArray, ok: NDArray[np.bool_]) -> None:
        dist = segment_distances(p, p, q0, q1)
        np.minimum(best, np.where(ok, dist, np.inf), out=best)

    # rectangle sides: a at a piece end against b over the band's part of b's piece, and back
    for s_end, p_end in ((a0, pa0), (a1, pa1)):
        lo, hi = np.maximum(b0, s_end - d), np.minimum(b1, s_end + d)
        ok = lo <= hi
        seg_point(
            np.broadcast_to(p_end, best.shape + (3,)),
            _at(lo, b0, b1, pb0, pb1),
            _at(hi, b0, b1, pb0, pb1),
            ok,
        )
    for t_end, q_end in ((b0, pb0), (b1, pb1)):
        lo, hi = np.maximum(a0, t_end - d), np.minimum(a1, t_end + d)
        ok = lo <= hi
        seg_point(
            np.broadcast_to(q_end, best.shape + (3,)),
            _at(lo, a0, a1, pa0, pa1),
            _at(hi, a0, a1, pa0, pa1),
            ok,
        )
    # band lines s - t = +-d: the relative position is linear in s
    for shift in (d, -d):
        lo, hi = np.maximum(a0, b0 + shift), np.minimum(a1, b1 + shift)
        ok = lo <= hi
        r0 = _at(lo, a0, a1, pa0, pa1) - _at(lo - shift, b0, b1, pb0, pb1)
        r1 = _at(hi, a0, a1, pa0, pa1) - _at(hi - shift, b0, b1, pb0, pb1)
        zero = np.zeros(best.shape + (3,))
        seg_point(zero, r0, r1, ok)
    # the rectangle's minimiser (closest points of the two legs), when inside the band
    s, t, dist = _closest_params(pa0, pa1, pb0, pb1)
    ts_a = a0 + s * (a1 - a0)
    ts_b = b0 + t * (b1 - b0)
    np.minimum(best, np.where(np.abs(ts_a - ts_b) <= d, dist, np.inf), out=best)
    return np.asarray(best, dtype=float), legs


def _closest_params(
    p0: FloatArray, p1: FloatArray, q0: FloatArray, q1: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Parameters (s, t) in [0, 1] of a closest pair of points of segments p0->p1, q0->q1 and
    their distance (Ericson, Real-Time Collision Detection 5.1.9)."""
    p0, p1, q0, q1 = np.broadcast_arrays(p0, p1, q0, q1)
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
    t = np.where(e > tiny, (b * s + f) / np.where(e > tiny, e, 1.0), 0.0)
    s = np.where(t < 0, np.clip(-c / np.where(a > tiny, a, 1.0), 0, 1), s)
    s = np.where(t > 1, np.clip((b - c) / np.where(a > tiny, a, 1.0), 0, 1), s)
    # q0->q1 a point (a vehicle holding, a repeated waypoint): the closest point of p0->p1 to it
    s = np.where(e > tiny, s, np.clip(-c / np.where(a > tiny, a, 1.0), 0.0, 1.0))
    s = np.where(a > tiny, s, 0.0)
    t = np.clip(t, 0.0, 1.0)
    diff = (p0 + s[..., None] * d1) - (q0 + t[..., None] * d2)
    return s, t, np.sqrt(np.einsum("...k,...k->...", diff, diff))
