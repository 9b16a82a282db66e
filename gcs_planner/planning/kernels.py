"""PURE compiled inner loops of the route-frame cost (numba): one pass per pigeon, no temporaries.

``PathCost.evaluate`` in the route frame spends most of its time on whole-swarm numpy passes
over (P, S) arrays: the spline product, the samples (route + normal x lateral, the vertical
columns), the step lengths, the climb excess and the slack-field lookup, some thirty passes of
tens of thousands of elements per call. These kernels do the same arithmetic sample by sample:

- ``route_paths``: the B-spline samples from the four non-zero basis weights of each row (a
  clamped cubic B-spline row has at most four), the full paths with their columns, the path
  length, the largest step and the climb-angle excess (``PathCost._samples``, ``_climb``);
- ``field_deficit_sum``: ``SlackField.deficit_sum`` (cell floor first, the exact 4-node bound
  only where the floor does not clear the need).

The values equal the numpy path's to rounding (sums are sequential instead of pairwise, dot
products in another order: ~1e-15 relative; ``tests/unit/test_speed_kernels.py`` compares them
within 1e-9). Compiled once per machine and cached where ``gcs_planner.numba_cache`` finds room.

Two leg tests of string pulling are here too, and they give the numpy values bit for bit (they
decide which legs are clear): ``wind_leg_bounds`` (``WorldGeometry.wind_leg_clearance``'s closed
form) and ``tube_leg_margins`` (``flown.tube_margins``: the distance to other vehicles' paths,
its dot products summed in the order numpy's ``einsum`` sums three terms).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from gcs_planner.numba_cache import cache_enabled

_CACHE = cache_enabled(__file__)

FloatArray = NDArray[np.float64]


def band(b0: FloatArray, width: int = 4) -> tuple[NDArray[np.int64], FloatArray]:
    """Per basis row (S, n), the first column ``j0`` of a window of ``width`` columns holding
    all its non-zeros, and the window's weights (S, width): ``b0[s] @ c == w[s] @ c[j0[s]:]``
    up to the order of the sum. Raises when a row has non-zeros farther apart than ``width``."""
    s, n = b0.shape
    w = min(width, n)
    nz = b0 != 0.0
    first = np.where(nz.any(axis=1), nz.argmax(axis=1), 0)
    j0 = np.minimum(first, n - w).astype(np.int64)
    last = n - 1 - nz[:, ::-1].argmax(axis=1)
    if np.any(nz.any(axis=1) & (last >= j0 + w)):
        raise ValueError("a basis row has non-zeros beyond the band")
    cols = j0[:, None] + np.arange(w)[None, :]
    return j0, np.ascontiguousarray(np.take_along_axis(b0, cols, axis=1))


@njit(cache=_CACHE, nogil=True)
def _ends_and_steps(  # type: ignore[no-untyped-def]
    xr, yr, zr, a0, b0, g0, n_s, start, goal, f_start, f_goal, sin_climb, tan_climb
):
    """Both frames' common tail of one path: the straight start and goal pieces joined to the
    spline's ends (in place), then the path's length, its longest step and its climb excess."""
    if a0:
        tx, ty, tz = xr[a0], yr[a0], zr[a0]
        for i in range(a0):
            xr[i] = start[0] + f_start[i] * (tx - start[0])
            yr[i] = start[1] + f_start[i] * (ty - start[1])
            zr[i] = start[2] + f_start[i] * (tz - start[2])
    if g0:
        tx, ty, tz = xr[b0 - 1], yr[b0 - 1], zr[b0 - 1]
        for i in range(g0):
            xr[b0 + i] = tx + f_goal[i] * (goal[0] - tx)
            yr[b0 + i] = ty + f_goal[i] * (goal[1] - ty)
            zr[b0 + i] = tz + f_goal[i] * (goal[2] - tz)
    total = 0.0
    big = 0.0
    up = 0.0
    x0 = xr[0]
    y0 = yr[0]
    z0 = zr[0]
    for i in range(1, n_s):  # the step from sample i - 1 to i
        x1 = xr[i]
        y1 = yr[i]
        z1 = zr[i]
        dx = x1 - x0
        dy = y1 - y0
        dz = z1 - z0
        x0 = x1
        y0 = y1
        z0 = z1
        seg = math.sqrt((dx * dx + dz * dz) + dy * dy)
        total += seg
        big = max(big, seg)
        if abs(dz) > sin_climb * seg and a0 < i < b0:  # a step of the spline
            e = abs(dz) - tan_climb * math.hypot(dx, dy) - 1e-6
            if e > 0.0:
                up += e
    return total, big, up


@njit(cache=_CACHE, nogil=True)
def route_paths(  # type: ignore[no-untyped-def]
    j0,
    w,
    ctrl_lat,
    ctrl_alt,
    route_xy,
    normal_xy,
    start,
    goal,
    f_start,
    f_goal,
    tan_climb,
    sin_climb,
    altitude_lo,
    altitude_hi,
    px,
    py,
    pz,
    lat,
    length,
    gap,
    climb,
    altitude,
):
    """Fill the samples px, py, pz (P, Ns) and the spline's lateral offsets lat (P, S) of the
    route frame's control points (lateral and altitude (P, n)), and per pigeon the length, the
    largest step, the climb excess over the spline's steps and the spline samples' excursion
    out of the altitude band (a sum, not yet weighted; see module docstring). A step climbs
    beyond the limit only if ``|dz| > sin_climb * seg`` (``sin_climb`` a hair below the limit's
    sine): the others skip the hypot, as ``PathCost._climb`` does for a whole swarm."""
    n_p = ctrl_lat.shape[0]
    n_sp = j0.shape[0]
    a0 = f_start.shape[0]
    g0 = f_goal.shape[0]
    b0 = a0 + n_sp
    n_s = b0 + g0
    for p in range(n_p):
        cl = ctrl_lat[p]
        ca = ctrl_alt[p]
        xr = px[p]
        yr = py[p]
        zr = pz[p]
        lr = lat[p]
        out_band = 0.0
        for s in range(n_sp):
            j = j0[s]
            w0 = w[s, 0]
            w1 = w[s, 1]
            w2 = w[s, 2]
            w3 = w[s, 3]
            la = w0 * cl[j] + w1 * cl[j + 1] + w2 * cl[j + 2] + w3 * cl[j + 3]
            al = w0 * ca[j] + w1 * ca[j + 1] + w2 * ca[j + 2] + w3 * ca[j + 3]
            lr[s] = la
            xr[a0 + s] = route_xy[s, 0] + normal_xy[s, 0] * la
            yr[a0 + s] = route_xy[s, 1] + normal_xy[s, 1] * la
            zr[a0 + s] = al
            out_band += max(altitude_lo - al, 0.0) + max(al - altitude_hi, 0.0)
        altitude[p] = out_band
        total, big, up = _ends_and_steps(
            xr, yr, zr, a0, b0, g0, n_s, start, goal, f_start, f_goal, sin_climb, tan_climb
        )
        length[p] = total
        gap[p] = big
        climb[p] = up


@njit(cache=_CACHE, nogil=True)
def field_deficit_sum(  # type: ignore[no-untyped-def]
    lat,
    pz,
    a0,
    need,
    slack,
    floor,
    lateral0,
    altitude0,
    step_l,
    step_a,
):
    """``SlackField.deficit_sum`` (P,) of lateral offsets (P, S) and altitudes ``pz[:, a0:a0 + S]``
    (the full paths' z) for needs (P,): ``slack`` (S, NL, NZ) and its cell floor (S, NL-1, NZ-1)
    (see ``field``)."""
    n_p, n_s = lat.shape
    nl = slack.shape[1]
    nz = slack.shape[2]
    diag = math.hypot(step_l, step_a)
    inv_l = 1.0 / step_l
    inv_a = 1.0 / step_a
    out = np.zeros(n_p)
    for p in range(n_p):
        thr = need[p] + diag
        acc = 0.0
        for s in range(n_s):
            u = (lat[p, s] - lateral0) * inv_l
            v = (pz[p, a0 + s] - altitude0) * inv_a
            fi = min(max(math.floor(u), 0.0), nl - 2.0)
            fk = min(max(math.floor(v), 0.0), nz - 2.0)
            i0 = int(fi)
            k0 = int(fk)
            fl = np.float64(floor[s, i0, k0])
            # a clamped point outside the grid is farther from the nodes than the cell diagonal
            fl -= max(max(fi - u, u - fi - 1.0), 0.0) * step_l
            fl -= max(max(fk - v, v - fk - 1.0), 0.0) * step_a
            if fl < thr:
                fu = (u - fi) * step_l
                fv = (v - fk) * step_a
                best = -np.inf
                for di in range(2):
                    du = fu - di * step_l
                    du2 = du * du
                    for dk in range(2):
                        dv = fv - dk * step_a
                        val = np.float64(slack[s, i0 + di, k0 + dk]) - math.sqrt(du2 + dv * dv)
                        if val > best:
                            best = val
                d = need[p] - best
                if d > 0.0:
                    acc += d
        out[p] = acc
    return out


@njit(cache=_CACHE, nogil=True, error_model="numpy")  # 1 / 0 is inf, as numpy's
def inverse_nearest_sum(path, prism, d, n_paths, n_prisms, eps):  # type: ignore[no-untyped-def]
    """Per path (``n_paths``,), the sum over the prisms it comes near of ``1 / max(l, eps)``,
    ``l`` the smallest ``d`` of its pairs with that prism (the paper's ``l_i``, eqs. 9-10), the
    prisms summed in ascending order: the unique / ``minimum.at`` / ``bincount`` pass of
    ``PathCost.evaluate``. ``path`` must be ascending (pairs sorted by point, points path by
    path), so each path's pairs are one block."""
    out = np.zeros(n_paths)
    lmin = np.full(n_prisms, np.inf)
    touched = np.empty(d.shape[0], np.int64)
    k = 0
    n = d.shape[0]
    while k < n:
        p = path[k]
        m = 0
        while k < n and path[k] == p:
            j = prism[k]
            if lmin[j] == np.inf:
                touched[m] = j
                m += 1
            if d[k] < lmin[j]:
                lmin[j] = d[k]
            k += 1
        ids = np.sort(touched[:m])
        acc = 0.0
        for q in range(m):
            j = ids[q]
            acc += 1.0 / max(lmin[j], eps)
            lmin[j] = np.inf
        out[p] = acc
    return out


@njit(cache=_CACHE, nogil=True)
def box_column_slack(  # type: ignore[no-untyped-def]
    out,
    rows,
    dh,
    floor_m,
    ceiling_m,
    z,
    reach,
    req,
):
    """``out[r, j] = min(out[r, j], min(sd(r, j), reach) - req)`` over the pairs (row ``rows[k]``,
    box k) and altitudes ``z[j]``, with ``sd`` the prism signed distance from the pair's
    horizontal distance ``dh[k]`` and its slab ``floor_m[k]..ceiling_m[k]`` (``sdf.combine_3d``
    of ``sdf.vertical_sd``, the same operations): ``field._box_building_slack``'s combination."""
    nz = z.shape[0]
    for k in range(rows.shape[0]):
        r = rows[k]
        d_h = dh[k]
        oh = max(d_h, 0.0)
        oh2 = oh * oh
        lo = floor_m[k]
        hi = ceiling_m[k]
        for j in range(nz):
            dv = max(lo - z[j], z[j] - hi)
            ov = max(dv, 0.0)
            d = math.sqrt(ov * ov + oh2) + min(max(d_h, dv), 0.0)
            d = min(d, reach) - req
            if d < out[r, j]:
                out[r, j] = d


@njit(cache=_CACHE, nogil=True)
def tube_column_slack(  # type: ignore[no-untyped-def]
    out,
    cxy,
    z,
    a,
    b,
    radius,
):
    """``out[c, j] = min(out[c, j], dist((cxy[c], z[j]), segments) - radius)``: the exact 3D
    distance of every node of grid column ``c`` to the segments ``a[m] -> b[m]`` (other
    vehicles' paths), less the tube radius. A column farther from a segment's bounding box
    than the largest value it could lower (``out``'s own, at most the field's cap) plus the
    radius skips that segment: ``field.SlackField.build``'s tube term."""
    nc = cxy.shape[0]
    nz = z.shape[0]
    top = -math.inf
    for c in range(nc):
        for j in range(nz):
            if out[c, j] > top:
                top = out[c, j]
    reach = top + radius
    for m in range(a.shape[0]):
        ax, ay, az = a[m, 0], a[m, 1], a[m, 2]
        dx, dy, dz = b[m, 0] - ax, b[m, 1] - ay, b[m, 2] - az
        ll = dx * dx + dy * dy + dz * dz
        x0 = min(ax, b[m, 0]) - reach
        x1 = max(ax, b[m, 0]) + reach
        y0 = min(ay, b[m, 1]) - reach
        y1 = max(ay, b[m, 1]) + reach
        for c in range(nc):
            px, py = cxy[c, 0], cxy[c, 1]
            if px < x0 or px > x1 or py < y0 or py > y1:
                continue
            for j in range(nz):
                pz = z[j]
                t = 0.0
                if ll > 0.0:
                    t = ((px - ax) * dx + (py - ay) * dy + (pz - az) * dz) / ll
                    t = min(max(t, 0.0), 1.0)
                ex = ax + t * dx - px
                ey = ay + t * dy - py
                ez = az + t * dz - pz
                d = math.sqrt(ex * ex + ey * ey + ez * ez) - radius
                if d < out[c, j]:
                    out[c, j] = d


@njit(cache=_CACHE, nogil=True)
def line_paths(  # type: ignore[no-untyped-def]
    j0,
    w,
    j1,
    w1,
    j2,
    w2,
    ctrl,
    start,
    goal,
    f_start,
    f_goal,
    tan_climb,
    sin_climb,
    altitude_lo,
    altitude_hi,
    turn_radius,
    px,
    py,
    pz,
    length,
    gap,
    climb,
    altitude,
    curvature,
):
    """The line frame's ``route_paths``: world control points ``ctrl`` (P, n, 3); also the
    curvature term (``turn_radius`` > 0): over the spline's inner samples, how far the
    curvature ``|r' x r''| / |r'|^3`` times the turn radius exceeds 1, times the next step's
    length (``PathCost.evaluate``'s ``parts["curvature"]``, from the derivative bases' bands)."""
    n_p = ctrl.shape[0]
    n_sp = j0.shape[0]
    a0 = f_start.shape[0]
    g0 = f_goal.shape[0]
    b0 = a0 + n_sp
    n_s = b0 + g0
    for p in range(n_p):
        c = ctrl[p]
        xr = px[p]
        yr = py[p]
        zr = pz[p]
        out_band = 0.0
        for s in range(n_sp):
            j = j0[s]
            v0 = w[s, 0]
            v1 = w[s, 1]
            v2 = w[s, 2]
            v3 = w[s, 3]
            xr[a0 + s] = v0 * c[j, 0] + v1 * c[j + 1, 0] + v2 * c[j + 2, 0] + v3 * c[j + 3, 0]
            yr[a0 + s] = v0 * c[j, 1] + v1 * c[j + 1, 1] + v2 * c[j + 2, 1] + v3 * c[j + 3, 1]
            al = v0 * c[j, 2] + v1 * c[j + 1, 2] + v2 * c[j + 2, 2] + v3 * c[j + 3, 2]
            zr[a0 + s] = al
            out_band += max(altitude_lo - al, 0.0) + max(al - altitude_hi, 0.0)
        altitude[p] = out_band
        total, big, up = _ends_and_steps(
            xr, yr, zr, a0, b0, g0, n_s, start, goal, f_start, f_goal, sin_climb, tan_climb
        )
        length[p] = total
        gap[p] = big
        climb[p] = up
        bend = 0.0
        if turn_radius > 0.0:
            for s in range(1, n_sp - 1):
                ja = j1[s]
                jb = j2[s]
                d1x = d1y = d1z = 0.0
                d2x = d2y = d2z = 0.0
                for k in range(4):
                    d1x += w1[s, k] * c[ja + k, 0]
                    d1y += w1[s, k] * c[ja + k, 1]
                    d1z += w1[s, k] * c[ja + k, 2]
                    d2x += w2[s, k] * c[jb + k, 0]
                    d2y += w2[s, k] * c[jb + k, 1]
                    d2z += w2[s, k] * c[jb + k, 2]
                cx = d1y * d2z - d1z * d2y
                cy = d1z * d2x - d1x * d2z
                cz = d1x * d2y - d1y * d2x
                cr = math.sqrt(cx * cx + cy * cy + cz * cz)
                sp = math.sqrt(d1x * d1x + d1y * d1y + d1z * d1z)
                if sp <= 1e-9:
                    continue
                kappa = cr / (sp * sp * sp)
                over = kappa * turn_radius - 1.0 - 1e-6
                if over > 0.0:
                    i = a0 + s
                    dx = xr[i + 1] - xr[i]
                    dy = yr[i + 1] - yr[i]
                    dz = zr[i + 1] - zr[i]
                    bend += over * math.sqrt(dx * dx + dy * dy + dz * dz)
        curvature[p] = bend


@njit(cache=_CACHE, nogil=True)
def wind_leg_bounds(a, b, c, r, lo, hi, cap):  # type: ignore[no-untyped-def]
    """Per leg ``a -> b`` (M, 3), ``WorldGeometry.wind_leg_clearance``'s closed form against
    the cylinders (centres ``c`` (W, 2), radii ``r``, floors ``lo``, ceilings ``hi``): the
    smallest plan-view signed distance to a circle (the closest point's, capped at ``cap``),
    and whether it is exact for every zone (outside it with both ends between its floor and
    ceiling, or at least ``cap`` away). The same operations as the numpy version in the same
    order (its two-term dot products have one order), so the same values bit for bit
    (``tests/unit/test_speed_wind_kernel.py``)."""
    m = a.shape[0]
    out = np.empty(m)
    exact = np.empty(m, np.bool_)
    for i in range(m):
        ax, ay = a[i, 0], a[i, 1]
        abx, aby = b[i, 0] - ax, b[i, 1] - ay
        zmin = min(a[i, 2], b[i, 2])
        zmax = max(a[i, 2], b[i, 2])
        l2 = max(abx * abx + aby * aby, 1e-12)
        best = np.inf
        ok = True
        for w in range(c.shape[0]):
            acx, acy = c[w, 0] - ax, c[w, 1] - ay
            t = min(max((acx * abx + acy * aby) / l2, 0.0), 1.0)
            dx = acx - t * abx
            dy = acy - t * aby
            sd = math.sqrt(dx * dx + dy * dy) - r[w]
            if sd < best:
                best = sd
            if not ((sd >= 0.0 and zmin >= lo[w] and zmax <= hi[w]) or sd >= cap):
                ok = False
        out[i] = min(best, cap)
        exact[i] = ok
    return out, exact


@njit(cache=_CACHE, nogil=True, inline="always")
def _dot3(x0, x1, x2, y0, y1, y2):  # type: ignore[no-untyped-def]
    """A 3-vector dot product in the order numpy's ``einsum("...k,...k->...")`` sums three
    terms: (x0 y0 + x2 y2) + x1 y1 (``tests/unit/test_speed_tube_kernel.py`` holds it to
    ``separation.segment_distances`` bit for bit)."""
    return (x0 * y0 + x2 * y2) + x1 * y1


@njit(cache=_CACHE, nogil=True, inline="always")
def _clip01(v):  # type: ignore[no-untyped-def]
    return min(max(v, 0.0), 1.0)


@njit(cache=_CACHE, nogil=True)
def tube_leg_margins(a, b, qa, qb, radius):  # type: ignore[no-untyped-def]
    """Per leg ``a -> b`` (M, 3), the smallest distance to the segments ``qa -> qb`` (Q, 3)
    less ``radius``: ``flown.tube_margins``, i.e. ``separation.segment_distances(a[:, None],
    b[:, None], qa[None], qb[None]).min(axis=1) - radius`` with the same operations pair by
    pair (Ericson's closest points, ``separation._closest_params``'s selections in order)."""
    m = a.shape[0]
    out = np.empty(m)
    tiny = 1e-12
    for i in range(m):
        p0x, p0y, p0z = a[i, 0], a[i, 1], a[i, 2]
        d1x, d1y, d1z = b[i, 0] - p0x, b[i, 1] - p0y, b[i, 2] - p0z
        aa = _dot3(d1x, d1y, d1z, d1x, d1y, d1z)
        best = np.inf
        for j in range(qa.shape[0]):
            q0x, q0y, q0z = qa[j, 0], qa[j, 1], qa[j, 2]
            d2x, d2y, d2z = qb[j, 0] - q0x, qb[j, 1] - q0y, qb[j, 2] - q0z
            rx, ry, rz = p0x - q0x, p0y - q0y, p0z - q0z
            e = _dot3(d2x, d2y, d2z, d2x, d2y, d2z)
            f = _dot3(d2x, d2y, d2z, rx, ry, rz)
            c = _dot3(d1x, d1y, d1z, rx, ry, rz)
            bb = _dot3(d1x, d1y, d1z, d2x, d2y, d2z)
            denom = aa * e - bb * bb
            s = 0.0
            if denom > tiny * max(aa * e, tiny):
                s = _clip01((bb * f - c * e) / (denom if denom > 0 else 1.0))
            t = (bb * s + f) / e if e > tiny else 0.0
            a_div = aa if aa > tiny else 1.0
            if t < 0:
                s = _clip01(-c / a_div)
            if t > 1:
                s = _clip01((bb - c) / a_div)
            if not e > tiny:
                s = _clip01(-c / a_div)
            if not aa > tiny:
                s = 0.0
            t = _clip01(t)
            ex = (p0x + s * d1x) - (q0x + t * d2x)
            ey = (p0y + s * d1y) - (q0y + t * d2y)
            ez = (p0z + s * d1z) - (q0z + t * d2z)
            d = math.sqrt(_dot3(ex, ey, ez, ex, ey, ez))
            if d < best:
                best = d
        out[i] = best - radius
    return out


@njit(cache=_CACHE, nogil=True)
def upper_hull(s: FloatArray, z: FloatArray) -> NDArray[np.int64]:  # pragma: no cover - compiled
    """Indices of the upper convex hull of the points ``(s, z)`` (``s`` increasing), first and
    last included (Andrew's monotone chain): ``flown.taut_profile``'s taut string."""
    hull = np.empty(len(s), dtype=np.int64)
    n = 0
    for k in range(len(s)):
        while n >= 2:
            o, a = hull[n - 2], hull[n - 1]
            if (s[a] - s[o]) * (z[k] - z[o]) - (z[a] - z[o]) * (s[k] - s[o]) < 0.0:
                break
            n -= 1
        hull[n] = k
        n += 1
    return hull[:n].copy()
