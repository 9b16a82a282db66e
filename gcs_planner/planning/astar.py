"""PURE compiled A* on a corridor grid (numba): the shortest cell route without the whole grid.

``corridor.grid_route`` used to build the graph of every free cell of the world (250,000 cells
on paper.yaml and on a 2 km city at 4 m) and run Dijkstra from the start cell over all of it,
11-27 ms a search, four levels per vehicle. ``grid_path`` walks the grid's cells directly (the
same moves and the same rule for the cells a long move crosses, so the same graph). A* with an admissible, consistent heuristic settles only the cells whose distance
from the start plus their straight distance to the goal is below the route's length: a band
around the route. The heuristic is the octile distance on the 8-connected grid (the exact
grid distance without obstacles) and the Euclidean one otherwise (knight moves are shorter
than octile), both times ``1 - 1e-12`` so that rounding never makes them overestimate.

The route has the same (shortest) length as Dijkstra's; where several routes are equally short
the one found may differ (the frontier is ordered by estimated total, ties by the larger
distance from the start, then by the lower cell number: deterministic).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from gcs_planner.numba_cache import cache_enabled

_CACHE = cache_enabled(__file__)

_SQRT2_M1 = math.sqrt(2.0) - 1.0


@njit(cache=_CACHE)
def _h(i: int, j: int, gi: int, gj: int, cell: float, octile: bool) -> float:
    dx = abs(i - gi)
    dy = abs(j - gj)
    if octile:
        big, small = (dx, dy) if dx >= dy else (dy, dx)
        return cell * (big + _SQRT2_M1 * small) * (1.0 - 1e-12)
    return cell * math.sqrt(dx * dx + dy * dy) * (1.0 - 1e-12)


@njit(cache=_CACHE)
def _less(fa: float, ga: float, na: int, fb: float, gb: float, nb: int) -> bool:
    if fa != fb:
        return fa < fb
    if ga != gb:
        return ga > gb
    return na < nb


@njit(cache=_CACHE)
def grid_path(
    free: NDArray[np.bool_],
    moves: NDArray[np.int64],
    via: NDArray[np.int64],
    si: int,
    sj: int,
    gi: int,
    gj: int,
    cell_m: float,
    octile: bool,
) -> NDArray[np.int64]:
    """Cells (K, 2) of a shortest path from (si, sj) to (gi, gj) over the free cells of a grid,
    start first; (0, 2) when there is none. ``moves`` (M, 2): the steps, both directions, each
    of length ``cell_m * hypot``; ``via`` (M, 2, 2): the cells relative to the step's origin
    that a long step passes through and that must be free too (``(0, 0)`` entries: none)."""
    nx, ny = free.shape
    n = nx * ny
    g = np.full(n, np.inf)
    pred = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    step = np.empty(moves.shape[0])
    for m in range(moves.shape[0]):
        step[m] = cell_m * math.sqrt(moves[m, 0] ** 2 + moves[m, 1] ** 2)
    cap = 1024
    hf = np.empty(cap)  # a binary heap of (f, g, cell), stale entries skipped when popped
    hg = np.empty(cap)
    hn = np.empty(cap, dtype=np.int64)
    src, dst = si * ny + sj, gi * ny + gj
    g[src] = 0.0
    size = 1
    hf[0], hg[0], hn[0] = _h(si, sj, gi, gj, cell_m, octile), 0.0, src
    while size > 0:
        u, gu = hn[0], hg[0]
        size -= 1
        if size > 0:  # sift the last entry down from the root
            f0, g0, n0 = hf[size], hg[size], hn[size]
            k = 0
            while True:
                c = 2 * k + 1
                if c >= size:
                    break
                if c + 1 < size and _less(hf[c + 1], hg[c + 1], hn[c + 1], hf[c], hg[c], hn[c]):
                    c += 1
                if not _less(hf[c], hg[c], hn[c], f0, g0, n0):
                    break
                hf[k], hg[k], hn[k] = hf[c], hg[c], hn[c]
                k = c
            hf[k], hg[k], hn[k] = f0, g0, n0
        if closed[u] or gu > g[u]:
            continue
        closed[u] = True
        if u == dst:
            break
        ui, uj = u // ny, u % ny
        for m in range(moves.shape[0]):
            vi, vj = ui + moves[m, 0], uj + moves[m, 1]
            if vi < 0 or vj < 0 or vi >= nx or vj >= ny or not free[vi, vj]:
                continue
            v = vi * ny + vj
            if closed[v]:
                continue
            ok = True
            for q in range(via.shape[1]):
                ai, aj = via[m, q, 0], via[m, q, 1]
                if (ai != 0 or aj != 0) and not free[ui + ai, uj + aj]:
                    ok = False
            if not ok:
                continue
            gv = gu + step[m]
            if gv < g[v]:
                g[v] = gv
                pred[v] = u
                if size == cap:
                    cap *= 2
                    hf2, hg2, hn2 = np.empty(cap), np.empty(cap), np.empty(cap, dtype=np.int64)
                    hf2[:size], hg2[:size], hn2[:size] = hf[:size], hg[:size], hn[:size]
                    hf, hg, hn = hf2, hg2, hn2
                fv = gv + _h(vi, vj, gi, gj, cell_m, octile)
                k = size  # sift up
                size += 1
                while k > 0:
                    p = (k - 1) // 2
                    if not _less(fv, gv, v, hf[p], hg[p], hn[p]):
                        break
                    hf[k], hg[k], hn[k] = hf[p], hg[p], hn[p]
                    k = p
                hf[k], hg[k], hn[k] = fv, gv, v
    if not closed[dst]:
        return np.zeros((0, 2), dtype=np.int64)
    count = 1
    u = dst
    while u != src:
        u = pred[u]
        count += 1
    out = np.empty((count, 2), dtype=np.int64)
    u = dst
    for k in range(count - 1, -1, -1):
        out[k, 0], out[k, 1] = u // ny, u % ny
        if k > 0:
            u = pred[u]
    return out
