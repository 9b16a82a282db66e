"""PURE compiled queries of box prisms (numba): the bucket grid's candidates and the signed
distance to each, point by point, without the (N, K) temporaries of the numpy path.

``PrismSet`` answers ``near_pairs``, ``signed_distance`` and ``segment_clearance`` with these when
every prism is an axis-aligned box (the generated cities, the paper's world): the same operations
as ``sdf.box_sd`` and ``sdf.combine_3d`` of ``sdf.vertical_sd`` in the same order, so the same
values bit for bit (``tests/unit/test_speed_world_kernels.py``), and the same pair order (by
point, then by the grid row's order). Padding entries of a grid row (the far-away dummy prism)
are skipped: it is never within any radius. Compiled once per machine, cached where
``gcs_planner.numba_cache`` finds room.

Sets with circles too (circular no-fly zones, wind zones) take the ``*_prisms`` variants, given
``PrismSet._kind`` and ``._circle``: as the numpy path, a circle's bounding box distance first
and the exact ``sdf.circle_sd`` (``math.hypot``: the libm function ``np.hypot`` calls) only
where that is below the query's threshold, so the same values bit for bit too
(``tests/unit/test_speed_circle_kernels.py``). The box-only kernels stay as they were (a circle
test in their inner loop made the buildings' segment query ~50 % slower).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gcs_planner.numba_cache import cache_enabled

_CACHE = cache_enabled(__file__)


@njit(cache=_CACHE, nogil=True, inline="always")
def _box_sd3(x, y, z, b):  # type: ignore[no-untyped-def]
    qx = abs(x - b[0]) - b[2]
    qy = abs(y - b[1]) - b[3]
    ox = max(qx, 0.0)
    oy = max(qy, 0.0)
    dh = math.sqrt(ox * ox + oy * oy) + min(max(qx, qy), 0.0)
    dv = max(b[4] - z, z - b[5])
    oh = max(dh, 0.0)
    ov = max(dv, 0.0)
    return math.sqrt(oh * oh + ov * ov) + min(max(dh, dv), 0.0)


KIND_CIRCLE = 2  # world.query.KIND_CIRCLE (query imports this module: not imported back)


@njit(cache=_CACHE, nogil=True, inline="always")
def _prism_sd3(x, y, z, j, box, kind, circle, threshold):  # type: ignore[no-untyped-def]
    """Prism ``j``'s signed distance as ``PrismSet._pair_sd`` gives it: its bounding box's,
    made exact for a circle where that is below ``threshold`` (a lower bound elsewhere)."""
    b = box[j]
    d = _box_sd3(x, y, z, b)
    if d < threshold and kind[j] == KIND_CIRCLE:
        dh = math.hypot(x - circle[j, 0], y - circle[j, 1]) - circle[j, 2]
        dv = max(b[4] - z, z - b[5])
        oh = max(dh, 0.0)
        ov = max(dv, 0.0)
        d = math.sqrt(oh * oh + ov * ov) + min(max(dh, dv), 0.0)
    return d


@njit(cache=_CACHE, nogil=True, inline="always")
def _row(x, y, x0, y0, cell_m, nx, ny):  # type: ignore[no-untyped-def]
    ix = math.floor((x - x0) / cell_m)
    iy = math.floor((y - y0) / cell_m)
    if ix >= 0 and ix < nx and iy >= 0 and iy < ny:
        return int(ix * ny + iy)
    return nx * ny


@njit(cache=_CACHE, nogil=True, inline="always")
def _point_pairs(
    i, x, y, z, table, x0, y0, cell_m, nx, ny, box, pad, radius, inflate, pt, pr, dd, m
):  # type: ignore[no-untyped-def]
    """Append point ``i``'s (point, prism, distance - inflate) pairs closer than ``radius`` at
    ``m`` (in its grid row's order); returns the new count."""
    row = _row(x, y, x0, y0, cell_m, nx, ny)
    for k in range(table.shape[1]):
        j = table[row, k]
        if j == pad:
            continue
        d = _box_sd3(x, y, z, box[j])
        if d < radius:
            pt[m] = i
            pr[m] = j
            dd[m] = d - inflate
            m += 1
    return m


@njit(cache=_CACHE, nogil=True)
def near_pairs(p, table, x0, y0, cell_m, nx, ny, box, pad, radius, inflate):  # type: ignore[no-untyped-def]
    """(point, prism, distance - inflate) of every candidate closer than ``radius`` (internal
    units), sorted by point: ``PrismSet.near_pairs`` of box prisms."""
    n = p.shape[0]
    cap = n * table.shape[1]
    pt = np.empty(cap, np.int64)
    pr = np.empty(cap, np.int64)
    dd = np.empty(cap)
    m = 0
    for i in range(n):
        m = _point_pairs(
            i,
            p[i, 0],
            p[i, 1],
            p[i, 2],
            table,
            x0,
            y0,
            cell_m,
            nx,
            ny,
            box,
            pad,
            radius,
            inflate,
            pt,
            pr,
            dd,
            m,
        )
    return pt[:m].copy(), pr[:m].copy(), dd[:m].copy()


@njit(cache=_CACHE, nogil=True)
def near_pairs_prisms(p, table, x0, y0, cell_m, nx, ny, box, kind, circle, pad, radius, inflate):  # type: ignore[no-untyped-def]
    """``near_pairs`` of box and circle prisms."""
    n = p.shape[0]
    cap = n * table.shape[1]
    pt = np.empty(cap, np.int64)
    pr = np.empty(cap, np.int64)
    dd = np.empty(cap)
    m = 0
    for i in range(n):
        x = p[i, 0]
        y = p[i, 1]
        z = p[i, 2]
        row = _row(x, y, x0, y0, cell_m, nx, ny)
        for k in range(table.shape[1]):
            j = table[row, k]
            if j == pad:
                continue
            d = _prism_sd3(x, y, z, j, box, kind, circle, radius)
            if d < radius:
                pt[m] = i
                pr[m] = j
                dd[m] = d - inflate
                m += 1
    return pt[:m].copy(), pr[:m].copy(), dd[:m].copy()


@njit(cache=_CACHE, nogil=True)
def near_pairs_below(  # type: ignore[no-untyped-def]
    p, top, tx0, ty0, tcell, reach, table, x0, y0, cell_m, nx, ny, box, pad, radius, inflate
):
    """``near_pairs`` of only the points below ``top + reach`` of a float32 raster (cell
    ``tcell`` from ``tx0, ty0``; a point outside the raster is dropped too), the pairs' point
    indices into ``p``: ``WorldGeometry.near_buildings``'s height cap (``HeightCap.may_be_near``)
    and ``near_pairs`` of the kept points in one pass, with the same (float32) comparison."""
    n = p.shape[0]
    tnx = top.shape[0]
    tny = top.shape[1]
    lift = np.float32(reach)
    cap = n * table.shape[1]
    pt = np.empty(cap, np.int64)
    pr = np.empty(cap, np.int64)
    dd = np.empty(cap)
    m = 0
    for i in range(n):
        x = p[i, 0]
        y = p[i, 1]
        z = p[i, 2]
        ix = math.floor((x - tx0) / tcell)
        iy = math.floor((y - ty0) / tcell)
        if ix < 0 or ix >= tnx or iy < 0 or iy >= tny:
            continue
        if not z < top[int(ix), int(iy)] + lift:
            continue
        m = _point_pairs(
            i, x, y, z, table, x0, y0, cell_m, nx, ny, box, pad, radius, inflate, pt, pr, dd, m
        )
    return pt[:m].copy(), pr[:m].copy(), dd[:m].copy()


@njit(cache=_CACHE, nogil=True)
def min_sd(p, table, x0, y0, cell_m, nx, ny, box, pad):  # type: ignore[no-untyped-def]
    """Per point, the smallest signed distance (internal units) to its candidates, inf when the
    grid row lists none: ``PrismSet._pair_sd(...).min(axis=1)`` of box prisms."""
    n = p.shape[0]
    kmax = table.shape[1]
    out = np.empty(n)
    for i in range(n):
        x = p[i, 0]
        y = p[i, 1]
        z = p[i, 2]
        row = _row(x, y, x0, y0, cell_m, nx, ny)
        best = np.inf
        for k in range(kmax):
            j = table[row, k]
            if j == pad:
                continue
            d = _box_sd3(x, y, z, box[j])
            if d < best:
                best = d
        out[i] = best
    return out


@njit(cache=_CACHE, nogil=True)
def min_sd_prisms(p, table, x0, y0, cell_m, nx, ny, box, kind, circle, pad, threshold):  # type: ignore[no-untyped-def]
    """``min_sd`` of box and circle prisms: ``PrismSet._pair_sd(..., threshold).min(axis=1)``
    (exact where below ``threshold``)."""
    n = p.shape[0]
    out = np.empty(n)
    for i in range(n):
        out[i] = _point_min_sd_prisms(
            p[i, 0], p[i, 1], p[i, 2], table, x0, y0, cell_m, nx, ny, box, kind, circle, pad,
            threshold,
        )  # fmt: skip
    return out


@njit(cache=_CACHE, nogil=True, inline="always")
def _point_min_sd_prisms(  # type: ignore[no-untyped-def]
    x, y, z, table, x0, y0, cell_m, nx, ny, box, kind, circle, pad, threshold
):
    row = _row(x, y, x0, y0, cell_m, nx, ny)
    best = np.inf
    for k in range(table.shape[1]):
        j = table[row, k]
        if j == pad:
            continue
        d = _prism_sd3(x, y, z, j, box, kind, circle, threshold)
        if d < best:
            best = d
    return best


@njit(cache=_CACHE, nogil=True, inline="always")
def _point_min_sd(x, y, z, table, x0, y0, cell_m, nx, ny, box, pad):  # type: ignore[no-untyped-def]
    row = _row(x, y, x0, y0, cell_m, nx, ny)
    best = np.inf
    for k in range(table.shape[1]):
        j = table[row, k]
        if j == pad:
            continue
        d = _box_sd3(x, y, z, box[j])
        if d < best:
            best = d
    return best


@njit(cache=_CACHE, nogil=True, inline="always")
def _ring_sd(x, y, z, g1, f1, g2, f2, nring, box, pad, inflate, cap):  # type: ignore[no-untyped-def]
    """``PrismSet.signed_distance`` of one point with at most two rings: grid tables g1, g2
    with ``f = (x0, y0, cell_m, nx, ny, ring radius)``."""
    d = _point_min_sd(x, y, z, g1, f1[0], f1[1], f1[2], int(f1[3]), int(f1[4]), box, pad)
    d = d - inflate
    if d < f1[5]:
        return min(d, cap)
    if nring == 1:
        return cap
    d = _point_min_sd(x, y, z, g2, f2[0], f2[1], f2[2], int(f2[3]), int(f2[4]), box, pad)
    d = d - inflate
    if d < f2[5]:
        return min(d, cap)
    return cap


@njit(cache=_CACHE, nogil=True, inline="always")
def _ring_sd_prisms(x, y, z, g1, f1, g2, f2, nring, box, kind, circle, pad, inflate, cap):  # type: ignore[no-untyped-def]
    """``_ring_sd`` of box and circle prisms (each ring's threshold its radius, inflated)."""
    d = _point_min_sd_prisms(
        x, y, z, g1, f1[0], f1[1], f1[2], int(f1[3]), int(f1[4]), box, kind, circle, pad,
        f1[5] + inflate,
    )  # fmt: skip
    d = d - inflate
    if d < f1[5]:
        return min(d, cap)
    if nring == 1:
        return cap
    d = _point_min_sd_prisms(
        x, y, z, g2, f2[0], f2[1], f2[2], int(f2[3]), int(f2[4]), box, kind, circle, pad,
        f2[5] + inflate,
    )  # fmt: skip
    d = d - inflate
    if d < f2[5]:
        return min(d, cap)
    return cap


@njit(cache=_CACHE, nogil=True)
def samples_below(  # type: ignore[no-untyped-def]
    a, b, n_int, every, cap, g1, f1, g2, f2, nring, box, pad, inflate, threshold
):
    """Per segment, whether one of the samples ``j / n_int`` (j = 0, every, 2 every, ... up
    to n_int) of ``a -> b`` is closer than ``threshold`` (``_ring_sd`` capped at ``cap``):
    ``PrismSet.samples_below`` of box prisms, a segment's samples read until one is."""
    m = a.shape[0]
    out = np.zeros(m, np.bool_)
    for i in range(m):
        n = n_int[i]
        ax, ay, az = a[i, 0], a[i, 1], a[i, 2]
        dx, dy, dz = b[i, 0] - ax, b[i, 1] - ay, b[i, 2] - az
        for j in range(0, n + 1, every):
            t = j / n
            d = _ring_sd(
                ax + t * dx, ay + t * dy, az + t * dz, g1, f1, g2, f2, nring, box, pad, inflate,
                cap,
            )  # fmt: skip
            if d < threshold:
                out[i] = True
                break
    return out


@njit(cache=_CACHE, nogil=True)
def segment_clearance(  # type: ignore[no-untyped-def]
    a, b, seg_len, n_int, cap, inner, g1, f1, g2, f2, nring, box, pad, inflate, tol,
    use_stop, stop_req, stop_tol, use_settle, settle,
):  # fmt: skip
    """``PrismSet.segment_clearance`` of box prisms, one segment at a time: the same samples,
    the same branch-and-bound levels (each level's tests read the best value after the level
    before, as the numpy path's do), so the same values bit for bit."""
    m = a.shape[0]
    best = np.full(m, cap)
    for i in range(m):
        n = n_int[i]
        ax, ay, az = a[i, 0], a[i, 1], a[i, 2]
        dx, dy, dz = b[i, 0] - ax, b[i, 1] - ay, b[i, 2] - az
        length = seg_len[i]
        t0 = np.empty(n)
        t1 = np.empty(n)
        d0 = np.empty(n)
        d1 = np.empty(n)
        prev = _ring_sd(ax, ay, az, g1, f1, g2, f2, nring, box, pad, inflate, inner)
        bi = cap
        for k in range(n):
            tk = (k + 1) / n
            dk = _ring_sd(
                ax + tk * dx, ay + tk * dy, az + tk * dz, g1, f1, g2, f2, nring, box, pad,
                inflate, inner,
            )  # fmt: skip
            t0[k] = k / n
            t1[k] = tk
            d0[k] = prev
            d1[k] = dk
            bi = min(bi, min(prev, dk))
            prev = dk
        cnt = n
        while cnt > 0:
            if use_stop and bi - stop_req < -stop_tol:
                break
            kept = 0
            for j in range(cnt):
                h = (t1[j] - t0[j]) * length
                bound = (d0[j] + d1[j] - h) / 2.0
                if bound < bi - tol and (not use_settle or bound < settle):
                    t0[kept] = t0[j]
                    t1[kept] = t1[j]
                    d0[kept] = d0[j]
                    d1[kept] = d1[j]
                    kept += 1
            if kept == 0:
                break
            n0 = np.empty(2 * kept)
            n1 = np.empty(2 * kept)
            e0 = np.empty(2 * kept)
            e1 = np.empty(2 * kept)
            for j in range(kept):
                tm = (t0[j] + t1[j]) / 2.0
                dm = _ring_sd(
                    ax + tm * dx, ay + tm * dy, az + tm * dz, g1, f1, g2, f2, nring, box, pad,
                    inflate, inner,
                )  # fmt: skip
                bi = min(bi, dm)
                n0[j], n1[j], e0[j], e1[j] = t0[j], tm, d0[j], dm
                n0[kept + j], n1[kept + j], e0[kept + j], e1[kept + j] = tm, t1[j], dm, d1[j]
            t0, t1, d0, d1 = n0, n1, e0, e1
            cnt = 2 * kept
        best[i] = bi
    return best


_FEW_PRISMS = 64  # sets up to this size bound a segment's distance prism by prism first


@njit(cache=_CACHE, nogil=True, inline="always")
def _plan_lower_bound(ax, ay, dx, dy, box, kind, circle, pad):  # type: ignore[no-untyped-def]
    """A lower bound of the distance from the segment ``a -> a + d`` to every prism: in plan
    view, to the circle itself, or to the circle round a box's footprint box (which holds the
    footprint); the 3D distance to a prism is never less than the horizontal one."""
    lb = np.inf
    l2 = dx * dx + dy * dy
    for j in range(pad):
        if kind[j] == KIND_CIRCLE:
            cx, cy, r = circle[j, 0], circle[j, 1], circle[j, 2]
        else:
            cx, cy, r = box[j, 0], box[j, 1], math.hypot(box[j, 2], box[j, 3])
        t = 0.0
        if l2 > 0.0:
            t = min(max(((cx - ax) * dx + (cy - ay) * dy) / l2, 0.0), 1.0)
        lb = min(lb, math.hypot(ax + t * dx - cx, ay + t * dy - cy) - r)
    return lb


@njit(cache=_CACHE, nogil=True)
def segment_clearance_prisms(  # type: ignore[no-untyped-def]
    a, b, seg_len, n_int, cap, inner, g1, f1, g2, f2, nring, box, kind, circle, pad, inflate,
    tol, use_stop, stop_req, stop_tol, use_settle, settle,
):  # fmt: skip
    """``segment_clearance`` of box and circle prisms: the same body with ``_ring_sd_prisms``
    for ``_ring_sd`` (a copy: one body given the point query as a function argument was
    slower for the buildings and not cached).

    A set of a few prisms (the zones) first bounds each segment's distance from below in plan
    view (``_plan_lower_bound``): a segment farther than ``inner`` from every prism has every
    sample read ``inner``, so the branch and bound would return ``cap`` at once; it gets
    ``cap`` without sampling (the same value; 0.01 m to spare for the roundings)."""
    m = a.shape[0]
    best = np.full(m, cap)
    few = pad <= _FEW_PRISMS
    for i in range(m):
        n = n_int[i]
        ax, ay, az = a[i, 0], a[i, 1], a[i, 2]
        dx, dy, dz = b[i, 0] - ax, b[i, 1] - ay, b[i, 2] - az
        length = seg_len[i]
        if few and _plan_lower_bound(ax, ay, dx, dy, box, kind, circle, pad) - inflate >= (
            inner + 0.01
        ):
            continue  # best[i] = cap
        t0 = np.empty(n)
        t1 = np.empty(n)
        d0 = np.empty(n)
        d1 = np.empty(n)
        prev = _ring_sd_prisms(
            ax, ay, az, g1, f1, g2, f2, nring, box, kind, circle, pad, inflate, inner
        )
        bi = cap
        for k in range(n):
            tk = (k + 1) / n
            dk = _ring_sd_prisms(
                ax + tk * dx, ay + tk * dy, az + tk * dz, g1, f1, g2, f2, nring, box, kind,
                circle, pad, inflate, inner,
            )  # fmt: skip
            t0[k] = k / n
            t1[k] = tk
            d0[k] = prev
            d1[k] = dk
            bi = min(bi, min(prev, dk))
            prev = dk
        cnt = n
        while cnt > 0:
            if use_stop and bi - stop_req < -stop_tol:
                break
            kept = 0
            for j in range(cnt):
                h = (t1[j] - t0[j]) * length
                bound = (d0[j] + d1[j] - h) / 2.0
                if bound < bi - tol and (not use_settle or bound < settle):
                    t0[kept] = t0[j]
                    t1[kept] = t1[j]
                    d0[kept] = d0[j]
                    d1[kept] = d1[j]
                    kept += 1
            if kept == 0:
                break
            n0 = np.empty(2 * kept)
            n1 = np.empty(2 * kept)
            e0 = np.empty(2 * kept)
            e1 = np.empty(2 * kept)
            for j in range(kept):
                tm = (t0[j] + t1[j]) / 2.0
                dm = _ring_sd_prisms(
                    ax + tm * dx, ay + tm * dy, az + tm * dz, g1, f1, g2, f2, nring, box,
                    kind, circle, pad, inflate, inner,
                )  # fmt: skip
                bi = min(bi, dm)
                n0[j], n1[j], e0[j], e1[j] = t0[j], tm, d0[j], dm
                n0[kept + j], n1[kept + j], e0[kept + j], e1[kept + j] = tm, t1[j], dm, d1[j]
            t0, t1, d0, d1 = n0, n1, e0, e1
            cnt = 2 * kept
        best[i] = bi
    return best
