"""PURE exact distances for validation, written apart from the planner's own geometry code.

No sampling: a distance along a segment is minimised in closed form (piecewise quadratics) or,
for the convex cylinder, by a bracketing search on a convex function to machine precision.

- ``segment_segment_m``: distance between 3D segments (interior critical point and the four
  edge clamps).
- ``segment_prism_m``: signed distance from a segment to an extruded polygon ``F x [z0, z1]``.
  For a product set the squared distance is ``d_xy(p, F)^2 + d_z(p, [z0, z1])^2``; along the
  segment each edge's ``d_xy^2`` and the ``d_z^2`` are quadratic between breakpoints (the edge's
  projection parameter reaching 0 or 1, the height crossing z0 or z1), so three evaluations fit
  each piece exactly and its minimum is closed form. Where the segment's plan view is inside
  ``F`` (found from its exact edge crossings) only ``d_z`` counts; a segment inside the prism
  gets a negative value (its sign is exact, its depth measured at the crossing intervals'
  interior breakpoints).
- ``segment_cylinder_m``: the same for a disc footprint (convex: a golden-section search);
  ``segments_cylinder_m`` runs that search on many segments at once.
- ``prism_inside_intervals`` / ``cylinder_inside_intervals``: the parts of a segment inside the
  (open) prism or cylinder, exactly: membership can change only where the segment crosses a
  side (its exact edge or circle crossings) or the floor or ceiling, so it is constant between
  those parameters and one test of each piece's middle decides it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def point_segment_m(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distances (...) from points p to segments a->b (broadcast (..., D))."""
    ab = b - a
    den = np.sum(ab * ab, axis=-1)
    u = np.where(den > 0, np.sum((p - a) * ab, axis=-1) / np.where(den > 0, den, 1.0), 0.0)
    u = np.clip(u, 0.0, 1.0)
    q = a + u[..., None] * ab
    return np.sqrt(np.sum((p - q) ** 2, axis=-1))


def segment_segment_m(p0: FloatArray, p1: FloatArray, q0: FloatArray, q1: FloatArray) -> FloatArray:
    """Exact distances (...) between segments p0->p1 and q0->q1 (broadcast (..., 3))."""
    p0, p1, q0, q1 = (np.asarray(x, dtype=float) for x in (p0, p1, q0, q1))
    # the four edges of the parameter square: an end point against the other segment
    best = np.minimum(
        np.minimum(point_segment_m(p0, q0, q1), point_segment_m(p1, q0, q1)),
        np.minimum(point_segment_m(q0, p0, p1), point_segment_m(q1, p0, p1)),
    )
    # the interior critical point, where both parameters are inside (0, 1)
    u, v, w = p1 - p0, q1 - q0, p0 - q0
    a, b, c = np.sum(u * u, -1), np.sum(u * v, -1), np.sum(v * v, -1)
    d, e = np.sum(u * w, -1), np.sum(v * w, -1)
    den = a * c - b * b
    ok = den > 1e-12 * np.maximum(a * c, 1e-300)
    safe = np.where(ok, den, 1.0)
    s = (b * e - c * d) / safe
    t = (a * e - b * d) / safe
    inside = ok & (s > 0) & (s < 1) & (t > 0) & (t < 1)
    diff = w + s[..., None] * u - t[..., None] * v
    interior = np.sqrt(np.sum(diff * diff, -1))
    return np.where(inside, np.minimum(best, interior), best)


def _point_in_polygon(pts: FloatArray, poly: FloatArray) -> NDArray[np.bool_]:
    """Even-odd rule for points (N, 2) in a simple polygon (V, 2)."""
    x, y = pts[:, 0][:, None], pts[:, 1][:, None]
    a, b = poly, np.roll(poly, -1, axis=0)
    cond = (a[:, 1] > y) != (b[:, 1] > y)
    xint = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / np.where(
        b[:, 1] != a[:, 1], b[:, 1] - a[:, 1], 1.0
    )
    return np.asarray((cond & (x < xint)).sum(axis=1) % 2 == 1)


def _quad_min(t: FloatArray, f: FloatArray) -> FloatArray:
    """Minimum over [t0, t2] of the quadratic through (t0, f0), (t1, f1), (t2, f2) (..., 3)."""
    t0, t2 = t[..., 0], t[..., 2]
    f0, f1, f2 = f[..., 0], f[..., 1], f[..., 2]
    h = t2 - t0
    best = np.minimum(np.minimum(f0, f2), f1)
    ok = h > 1e-15
    # f(s) = A s^2 + B s + f0 with s = (t - t0) / h, t1 the midpoint
    A = 2.0 * (f2 - 2.0 * f1 + f0)
    B = f2 - f0 - A
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(A > 0, -B / (2.0 * np.where(A > 0, A, 1.0)), -1.0)
    inner = ok & (A > 0) & (s > 0) & (s < 1)
    val = A * s * s + B * s + f0
    return np.where(inner, np.minimum(best, val), best)


def segment_prism_m(
    a: FloatArray, b: FloatArray, footprint: FloatArray, z0: float, z1: float
) -> float:
    """Signed distance from segment a->b (3,) to the prism ``footprint`` (V, 2) x [z0, z1]."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    poly = np.asarray(footprint, dtype=float)
    ea, eb = poly, np.roll(poly, -1, axis=0)
    d = b - a
    dxy = d[:2]
    # breakpoints: each edge's projection parameter at 0 and 1, the height at z0 and z1
    ev = eb - ea
    el2 = np.maximum(np.sum(ev * ev, axis=1), 1e-300)
    # u(t) = ((a_xy + t d_xy - ea) . ev) / |ev|^2 = u0 + t du
    u0 = np.sum((a[:2] - ea) * ev, axis=1) / el2
    du = np.sum(dxy[None] * ev, axis=1) / el2
    with np.errstate(divide="ignore", invalid="ignore"):
        tu = np.stack([(0.0 - u0) / du, (1.0 - u0) / du], axis=1)
    tz = []
    if abs(d[2]) > 1e-15:
        tz = [(z0 - a[2]) / d[2], (z1 - a[2]) / d[2]]
    brk = np.concatenate(
        [np.zeros((len(poly), 1)), np.ones((len(poly), 1)), tu, np.tile(tz, (len(poly), 1))],
        axis=1,
    )
    brk = np.where(np.isfinite(brk), np.clip(brk, 0.0, 1.0), 0.0)
    brk.sort(axis=1)
    lo, hi = brk[:, :-1], brk[:, 1:]
    ts = np.stack([lo, 0.5 * (lo + hi), hi], axis=-1)  # (E, P, 3)
    pts = a[None, None, None] + ts[..., None] * d[None, None, None]
    dist_xy = point_segment_m(pts[..., :2], ea[:, None, None], eb[:, None, None])
    dz = np.maximum(0.0, np.maximum(z0 - pts[..., 2], pts[..., 2] - z1))
    outside_sq = float(_quad_min(ts, dist_xy**2 + dz**2).min())
    # plan view inside the footprint: the intervals between exact edge crossings
    cross = _edge_crossings(a[:2], b[:2], ea, eb)
    cuts = np.unique(np.concatenate([[0.0, 1.0], cross]))
    mids = 0.5 * (cuts[:-1] + cuts[1:])
    inside = _point_in_polygon(a[None, :2] + mids[:, None] * dxy[None], poly)
    best = math.sqrt(max(outside_sq, 0.0))
    for k in np.flatnonzero(inside):
        t_lo, t_hi = float(cuts[k]), float(cuts[k + 1])
        za, zb = a[2] + t_lo * d[2], a[2] + t_hi * d[2]
        zmin, zmax = min(za, zb), max(za, zb)
        if zmax < z0 or zmin > z1:  # above or below the prism there: the vertical gap
            best = min(best, z0 - zmax if zmax < z0 else zmin - z1)
            continue
        # inside the prism: how deep (at the interval's ends and middle, clipped to the band)
        tt = np.array([t_lo, 0.5 * (t_lo + t_hi), t_hi])
        p = a[None] + tt[:, None] * d[None]
        in_band = (p[:, 2] >= z0) & (p[:, 2] <= z1)
        depth_xy = point_segment_m(p[:, None, :2], ea[None], eb[None]).min(axis=1)
        depth = np.minimum(depth_xy, np.minimum(p[:, 2] - z0, z1 - p[:, 2]))
        best = min(best, -float(np.max(np.where(in_band, depth, 0.0))))
    return best


def _edge_crossings(a: FloatArray, b: FloatArray, ea: FloatArray, eb: FloatArray) -> FloatArray:
    """Parameters t in [0, 1] where segment a->b (2,) crosses the edges ea->eb (E, 2)."""
    r = b - a
    s = eb - ea
    den = r[0] * s[:, 1] - r[1] * s[:, 0]
    ok = np.abs(den) > 1e-15
    q = ea - a
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (q[:, 0] * s[:, 1] - q[:, 1] * s[:, 0]) / den
        u = (q[:, 0] * r[1] - q[:, 1] * r[0]) / den
    hit = ok & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    return np.asarray(t[hit], dtype=float)


def point_cylinder_m(
    p: FloatArray, center: FloatArray, radius: float, z0: float, z1: float
) -> FloatArray:
    """Signed distance of points (..., 3) to a vertical cylinder (negative inside)."""
    r = np.hypot(p[..., 0] - center[0], p[..., 1] - center[1]) - radius
    dz_out = np.maximum(0.0, np.maximum(z0 - p[..., 2], p[..., 2] - z1))
    outside = np.sqrt(np.maximum(r, 0.0) ** 2 + dz_out**2)
    depth = np.minimum(-r, np.minimum(p[..., 2] - z0, z1 - p[..., 2]))
    return np.where((r < 0) & (dz_out == 0), -depth, outside)


def segment_cylinder_m(
    a: FloatArray, b: FloatArray, center: FloatArray, radius: float, z0: float, z1: float
) -> float:
    """Distance from segment a->b to the cylinder (convex, so the distance along the segment
    is convex in t: golden-section search to 1e-12 of the parameter)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c = np.asarray(center, dtype=float)

    def f(t: float) -> float:
        return float(point_cylinder_m(a + t * (b - a), c, radius, z0, z1))

    g = (math.sqrt(5.0) - 1.0) / 2.0
    lo, hi = 0.0, 1.0
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(80):
        if f1 <= f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - g * (hi - lo)
            f1 = f(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + g * (hi - lo)
            f2 = f(x2)
    return min(f(0.0), f(1.0), f1, f2)


def segments_cylinder_m(
    a: FloatArray, b: FloatArray, center: FloatArray, radius: float, z0: float, z1: float
) -> FloatArray:
    """:func:`segment_cylinder_m` of many segments a->b (S, 3) at once (the same search)."""
    a = np.asarray(a, dtype=float).reshape(-1, 3)
    b = np.asarray(b, dtype=float).reshape(-1, 3)
    c = np.asarray(center, dtype=float)
    d = b - a

    def f(t: FloatArray) -> FloatArray:
        return np.asarray(point_cylinder_m(a + t[:, None] * d, c, radius, z0, z1), dtype=float)

    g = (math.sqrt(5.0) - 1.0) / 2.0
    lo, hi = np.zeros(len(a)), np.ones(len(a))
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(80):
        left = f1 <= f2  # the minimum is in [lo, x2]
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        nx1 = np.where(left, hi - g * (hi - lo), x2)
        nx2 = np.where(left, x1, lo + g * (hi - lo))
        nf = f(np.where(left, nx1, nx2))
        f1, f2 = np.where(left, nf, f2), np.where(left, f1, nf)
        x1, x2 = nx1, nx2
    return np.minimum(np.minimum(f(np.zeros(len(a))), f(np.ones(len(a)))), np.minimum(f1, f2))


def _inside_runs(
    cuts: list[float] | FloatArray, inside_at: Callable[[FloatArray], NDArray[np.bool_]]
) -> list[tuple[float, float]]:
    """Merge the pieces between sorted ``cuts`` (in [0, 1]) whose middle ``inside_at(mids)``
    says is inside into maximal runs (t_lo, t_hi)."""
    c = np.unique(np.clip(np.asarray([0.0, 1.0, *cuts], dtype=float), 0.0, 1.0))
    if len(c) < 2:
        return []
    mids = 0.5 * (c[:-1] + c[1:])
    inside = inside_at(mids)
    runs: list[tuple[float, float]] = []
    for k in np.flatnonzero(inside):
        lo, hi = float(c[k]), float(c[k + 1])
        if runs and runs[-1][1] == lo:
            runs[-1] = (runs[-1][0], hi)
        else:
            runs.append((lo, hi))
    return runs


def _band_cuts(a: FloatArray, d: FloatArray, z0: float, z1: float) -> list[float]:
    return [] if abs(d[2]) <= 1e-15 else [(z0 - a[2]) / d[2], (z1 - a[2]) / d[2]]


def prism_inside_intervals(
    a: FloatArray, b: FloatArray, footprint: FloatArray, z0: float, z1: float
) -> list[tuple[float, float]]:
    """The parameter intervals of segment a->b (3,) inside the open prism ``footprint`` x
    (z0, z1): plan view inside the polygon (even-odd) and strictly between floor and ceiling."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    poly = np.asarray(footprint, dtype=float)
    d = b - a
    cuts = [
        *_edge_crossings(a[:2], b[:2], poly, np.roll(poly, -1, axis=0)),
        *_band_cuts(a, d, z0, z1),
    ]

    def inside(t: FloatArray) -> NDArray[np.bool_]:
        p = a[None] + t[:, None] * d[None]
        return _point_in_polygon(p[:, :2], poly) & (p[:, 2] > z0) & (p[:, 2] < z1)

    return _inside_runs(cuts, inside)


def cylinder_inside_intervals(
    a: FloatArray, b: FloatArray, center: FloatArray, radius: float, z0: float, z1: float
) -> list[tuple[float, float]]:
    """The parameter intervals of segment a->b (3,) inside the open cylinder (the circle's
    crossings solved in closed form)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    c = np.asarray(center, dtype=float)
    d = b - a
    w = a[:2] - c[:2]
    qa, qb, qc = float(d[:2] @ d[:2]), 2.0 * float(w @ d[:2]), float(w @ w) - radius * radius
    cuts = _band_cuts(a, d, z0, z1)
    disc = qb * qb - 4.0 * qa * qc
    if qa > 1e-18 and disc >= 0.0:
        r = math.sqrt(disc)
        cuts += [(-qb - r) / (2.0 * qa), (-qb + r) / (2.0 * qa)]

    def inside(t: FloatArray) -> NDArray[np.bool_]:
        p = a[None] + t[:, None] * d[None]
        rr = np.hypot(p[:, 0] - c[0], p[:, 1] - c[1])
        return (rr < radius) & (p[:, 2] > z0) & (p[:, 2] < z1)

    return _inside_runs(cuts, inside)


def point_triangle_m(p: FloatArray, a: FloatArray, b: FloatArray, c: FloatArray) -> float:
    """Distance from point p to the triangle abc (3D; Ericson 5.1.5's Voronoi regions)."""
    ab, ac, ap = b - a, c - a, p - a
    area = float(np.linalg.norm(np.cross(ab, ac)))
    if area <= 1e-12 * max(float(ab @ ab + ac @ ac), 1e-300):  # degenerate: its sides
        return float(point_segment_m(p[None], np.array([a, b, a]), np.array([b, c, c])).min())
    d1, d2 = float(ab @ ap), float(ac @ ap)
    if d1 <= 0 and d2 <= 0:
        return float(np.linalg.norm(p - a))
    bp = p - b
    d3, d4 = float(ab @ bp), float(ac @ bp)
    if d3 >= 0 and d4 <= d3:
        return float(np.linalg.norm(p - b))
    vc = d1 * d4 - d3 * d2
    if vc <= 0 and d1 >= 0 and d3 <= 0:
        return float(np.linalg.norm(p - (a + d1 / (d1 - d3) * ab)))
    cp = p - c
    d5, d6 = float(ab @ cp), float(ac @ cp)
    if d6 >= 0 and d5 <= d6:
        return float(np.linalg.norm(p - c))
    vb = d5 * d2 - d1 * d6
    if vb <= 0 and d2 >= 0 and d6 <= 0:
        return float(np.linalg.norm(p - (a + d2 / (d2 - d6) * ac)))
    va = d3 * d6 - d5 * d4
    if va <= 0 and (d4 - d3) >= 0 and (d5 - d6) >= 0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return float(np.linalg.norm(p - (b + w * (c - b))))
    den = va + vb + vc
    v, w = vb / den, vc / den
    return float(np.linalg.norm(p - (a + v * ab + w * ac)))


def _clip(poly: list[tuple[float, float]], a: float, b: float, c: float) -> list:
    """The part of a convex polygon (s, t) where a s + b t <= c (Sutherland-Hodgman)."""
    out = []
    eps = 1e-9 * (1.0 + max(abs(x) for pt in poly for x in pt))  # a band of width 0 is a line
    for k, p in enumerate(poly):
        q = poly[(k + 1) % len(poly)]
        fp, fq = a * p[0] + b * p[1] - c, a * q[0] + b * q[1] - c
        if fp <= eps:
            out.append(p)
        if (fp < -eps and fq > eps) or (fq < -eps and fp > eps):
            u = fp / (fp - fq)
            out.append((p[0] + u * (q[0] - p[0]), p[1] + u * (q[1] - p[1])))
    return out


def buffered_approach_m(
    wa: FloatArray, ta: FloatArray, wb: FloatArray, tb: FloatArray, buffer_s: float, reach: float
) -> float:
    """Smallest distance between motion a at time s and motion b at time t, |s - t| <= buffer_s
    (each motion piecewise linear through its points at its times, held at its first point
    before and its last after): the separation that holds when either vehicle runs up to the
    buffer late. Exact: on a pair of time pieces the relative position is an affine image of the
    parameter polygon (rectangle cut by the band), a planar convex polygon whose distance to the
    origin is that of its fan of triangles. Pairs whose boxes are ``reach`` apart are skipped
    (the result is then min(reach, ...), enough to compare with a separation below it)."""
    d = max(float(buffer_s), 0.0)
    span = max(ta[-1], tb[-1]) - min(ta[0], tb[0]) + d + 1.0

    def pieces(w: FloatArray, t: FloatArray) -> list[tuple[float, float, FloatArray, FloatArray]]:
        tt = np.concatenate([[t[0] - span], t, [t[-1] + span]])
        ww = np.concatenate([w[:1], w, w[-1:]])
        return [
            (float(tt[k]), float(tt[k + 1]), ww[k], ww[k + 1])
            for k in range(len(tt) - 1)
            if tt[k + 1] > tt[k]
        ]

    best = float(reach)
    pb = pieces(np.asarray(wb, float), np.asarray(tb, float))
    for a0, a1, p0, p1 in pieces(np.asarray(wa, float), np.asarray(ta, float)):
        alo, ahi = np.minimum(p0, p1), np.maximum(p0, p1)
        for b0, b1, q0, q1 in pb:
            if a0 - b1 > d or b0 - a1 > d:
                continue
            gap = np.maximum(0.0, np.maximum(alo - np.maximum(q0, q1), np.minimum(q0, q1) - ahi))
            if float(np.linalg.norm(gap)) >= best:
                continue
            poly = [(a0, b0), (a1, b0), (a1, b1), (a0, b1)]
            poly = _clip(poly, 1.0, -1.0, d)  # s - t <= d
            poly = _clip(poly, -1.0, 1.0, d) if poly else poly  # t - s <= d
            if not poly:
                continue
            img = [
                p0 + (s - a0) / (a1 - a0) * (p1 - p0) - (q0 + (t - b0) / (b1 - b0) * (q1 - q0))
                for s, t in poly
            ]
            origin = np.zeros(3)
            if len(img) < 3:
                best = min(
                    best, float(point_segment_m(origin[None], img[0][None], img[-1][None])[0])
                )
                continue
            for k in range(1, len(img) - 1):
                best = min(best, point_triangle_m(origin, img[0], img[k], img[k + 1]))
    return best
