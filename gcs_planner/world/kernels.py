"""PURE compiled queries of box prisms (numba): the bucket grid's candidates and the signed
distance to each, point by point, without the (N, K) temporaries of the numpy path.

``PrismSet`` answers ``near_pairs`` and ``signed_distance`` with these when every prism is an
axis-aligned box (the generated cities, the paper's world): the same operations as
``sdf.box_sd`` and ``sdf.combine_3d`` of ``sdf.vertical_sd`` in the same order, so the same
values bit for bit (``tests/unit/test_speed_world_kernels.py``), and the same pair order (by
point, then by the grid row's order). Padding entries of a grid row (the far-away dummy prism)
are skipped: it is never within any radius. Compiled once per machine, cached where
``gcs_planner.numba_cache`` finds room.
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


@njit(cache=_CACHE, nogil=True, inline="always")
def _row(x, y, x0, y0, cell_m, nx, ny):  # type: ignore[no-untyped-def]
    ix = math.floor((x - x0) / cell_m)
    iy = math.floor((y - y0) / cell_m)
    if ix >= 0 and ix < nx and iy >= 0 and iy < ny:
        return int(ix * ny + iy)
    return nx * ny


@njit(cache=_CACHE, nogil=True)
def near_pairs(p, table, x0, y0, cell_m, nx, ny, box, pad, radius, inflate):  # type: ignore[no-untyped-def]
    """(point, prism, distance - inflate) of every candidate closer than ``radius`` (internal
    units), sorted by point: ``PrismSet.near_pairs`` of box prisms."""
    n = p.shape[0]
    kmax = table.shape[1]
    cap = n * kmax
    pt = np.empty(cap, np.int64)
    pr = np.empty(cap, np.int64)
    dd = np.empty(cap)
    m = 0
    for i in range(n):
        x = p[i, 0]
        y = p[i, 1]
        z = p[i, 2]
        row = _row(x, y, x0, y0, cell_m, nx, ny)
        for k in range(kmax):
            j = table[row, k]
            if j == pad:
                continue
            d = _box_sd3(x, y, z, box[j])
            if d < radius:
                pt[m] = i
                pr[m] = j
                dd[m] = d - inflate
                m += 1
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
