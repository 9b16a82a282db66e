"""PURE shortest cell paths on a corridor grid: compiled A* and jump point search (numba).

The corridor search (``planning.corridor``) asks for the shortest chain of free cells between two
cells of a boolean grid, with 8 moves (the diagonals included) or 16 (the knight's moves too, each
of which must not jump over an occupied cell: the two cells it passes are free as well). A move's
length is ``cell_m * hypot(di, dj)``.

A* settles the goal at its shortest length with an estimate of the remaining length that is never
more than any chain's and consistent (a move never shortens it by more than the move's own
length): the octile distance with 8 moves (the exact length on an empty grid), the straight line
with 16. Among cells of equal estimate the one farthest from the start goes first, so on open
ground the search runs straight at the goal instead of filling the ellipse around the two ends,
let alone the whole grid as a one-to-all Dijkstra does. Ends in different parts of the free cells
are told first by labelling them (a search that cannot reach its goal visits every cell it can).
Nothing else is built per search, so a grid that differs from the last one (a new no-fly zone,
cells near other vehicles' paths closed) costs no graph construction. The remaining ties between
chains of equal length are broken by the order cells were reached: a search is deterministic.

With 8 moves the search is jump point search (``_jps``, Harabor and Grastien 2011): the same A*
over only the cells where a straight or diagonal run must turn (a forced neighbour, the goal),
found by scanning runs instead of pushing every cell on the heap. Its chains are as long as the
A*'s (ties may fall to another chain of that length); on the corridor grids of a replan it is
about 4 times faster.

``close_near_segments`` closes the cells whose centre (at the grid's altitude) is nearer than a
radius to any of a set of segments (other vehicles' paths), ``cells_near_segments`` tells which
of given cells it would close: one distance function for both.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy import ndimage

from gcs_planner.numba_cache import cache_enabled

_CACHE = cache_enabled(__file__)

# half of the moves (the other half are their opposites), with the cells a long move passes
# through: (di, dj, via1_i, via1_j, via2_i, via2_j, has_via)
_HALF = (
    (1, 0, 0, 0, 0, 0, 0),
    (0, 1, 0, 0, 0, 0, 0),
    (1, 1, 0, 0, 0, 0, 0),
    (1, -1, 0, 0, 0, 0, 0),
    (2, 1, 1, 0, 1, 1, 1),
    (1, 2, 0, 1, 1, 1, 1),
    (2, -1, 1, 0, 1, -1, 1),
    (1, -2, 0, -1, 1, -1, 1),
)


def _move_table(moves: int) -> NDArray[np.int64]:
    """Every move of an ``moves``-connected grid (8 or 16) as rows of ``_HALF``'s layout."""
    if moves not in (8, 16):
        raise ValueError(f"moves must be 8 or 16, not {moves}")
    rows = []
    for di, dj, ai, aj, bi, bj, via in _HALF[: moves // 2]:
        rows.append((di, dj, ai, aj, bi, bj, via))
        rows.append((-di, -dj, -ai, -aj, -bi, -bj, via))
    return np.array(rows, dtype=np.int64)


_TABLES = {m: _move_table(m) for m in (8, 16)}
ANY_ANGLE = 0  # ``shortest_cells``' moves for the any-angle search (``_theta``)
_EIGHT = np.ones((3, 3), dtype=bool)


@njit(cache=_CACHE)
def _before(
    key: NDArray[np.float64], deep: NDArray[np.float64], order: NDArray[np.int64], a: int, b: int
) -> bool:
    """Heap order: the smaller estimate first; among equal ones the farther from the start
    (towards the goal: fewer cells looked at), then the one reached first."""
    if key[a] != key[b]:
        return key[a] < key[b]
    if deep[a] != deep[b]:
        return deep[a] > deep[b]
    return order[a] < order[b]


@njit(cache=_CACHE)
def _swap(key, deep, order, node, a: int, b: int) -> None:  # type: ignore[no-untyped-def]
    key[a], key[b] = key[b], key[a]
    deep[a], deep[b] = deep[b], deep[a]
    order[a], order[b] = order[b], order[a]
    node[a], node[b] = node[b], node[a]


@njit(cache=_CACHE)
def _sift_up(key, deep, order, node, k: int) -> None:  # type: ignore[no-untyped-def]
    while k > 0:
        p = (k - 1) // 2
        if not _before(key, deep, order, k, p):
            break
        _swap(key, deep, order, node, p, k)
        k = p


@njit(cache=_CACHE)
def _sift_down(key, deep, order, node, n: int) -> None:  # type: ignore[no-untyped-def]
    k = 0
    while True:
        a = 2 * k + 1
        if a >= n:
            break
        c = a
        if a + 1 < n and _before(key, deep, order, a + 1, a):
            c = a + 1
        if not _before(key, deep, order, c, k):
            break
        _swap(key, deep, order, node, k, c)
        k = c


@njit(cache=_CACHE)
def _pop(key, deep, order, node, size: int) -> tuple[int, int]:  # type: ignore[no-untyped-def]
    """The heap's first node, and its size once that is taken off."""
    u = node[0]
    size -= 1
    key[0], deep[0], order[0], node[0] = key[size], deep[size], order[size], node[size]
    _sift_down(key, deep, order, node, size)
    return u, size


@njit(cache=_CACHE)
def _push(key, deep, order, node, size: int, pushed: int, k: float, d: float, v: int):  # type: ignore[no-untyped-def]
    """Node ``v`` onto the heap with estimate ``k`` and length so far ``d`` (the arrays grow
    when full): the arrays, the new size and the push count."""
    if size == len(key):
        cap = 2 * len(key)
        key = np.concatenate((key, np.empty(cap - size)))
        deep = np.concatenate((deep, np.empty(cap - size)))
        order = np.concatenate((order, np.empty(cap - size, dtype=np.int64)))
        node = np.concatenate((node, np.empty(cap - size, dtype=np.int64)))
    key[size], deep[size], order[size], node[size] = k, d, pushed, v
    _sift_up(key, deep, order, node, size)
    return key, deep, order, node, size + 1, pushed + 1


@njit(cache=_CACHE)
def _begin(n: int, src: int, k0: float):  # type: ignore[no-untyped-def]
    """A search's state over ``n`` cells: lengths (``src`` at 0), parents, settled cells, and
    the heap (estimate, length so far, push number, cell) holding ``src`` with estimate ``k0``."""
    g = np.full(n, np.inf)
    g[src] = 0.0
    parent = np.full(n, -1, dtype=np.int64)
    done = np.zeros(n, dtype=np.bool_)
    key, deep = np.empty(1024), np.empty(1024)
    order, node = np.empty(1024, dtype=np.int64), np.empty(1024, dtype=np.int64)
    key, deep, order, node, size, pushed = _push(key, deep, order, node, 0, 0, k0, 0.0, src)
    return g, parent, done, key, deep, order, node, size, pushed


@njit(cache=_CACHE)
def _estimate(di: float, dj: float, cell_m: float, octile: bool) -> float:
    """The estimate of the remaining length: exact on an empty 8-connected grid (octile), the
    straight line with the knight's moves (shorter than octile, so octile would overestimate)."""
    di, dj = abs(di), abs(dj)
    if octile:
        return cell_m * (max(di, dj) + (math.sqrt(2.0) - 1.0) * min(di, dj))
    return cell_m * math.hypot(di, dj)


@njit(cache=_CACHE)
def _astar(
    free: NDArray[np.bool_],
    si: int,
    sj: int,
    gi: int,
    gj: int,
    table: NDArray[np.int64],
    cell_m: float,
) -> NDArray[np.int64]:
    nx, ny = free.shape
    step = np.empty(len(table))
    for m in range(len(table)):
        step[m] = cell_m * math.sqrt(float(table[m, 0] ** 2 + table[m, 1] ** 2))
    octile = len(table) == 8
    src = si * ny + sj
    dst = gi * ny + gj
    k0 = _estimate(float(gi - si), float(gj - sj), cell_m, octile)
    g, parent, done, key, deep, order, node, size, pushed = _begin(nx * ny, src, k0)
    while size > 0:
        u, size = _pop(key, deep, order, node, size)
        if done[u]:
            continue
        done[u] = True
        if u == dst:
            break
        ui, uj = u // ny, u % ny
        for m in range(len(table)):
            vi, vj = ui + table[m, 0], uj + table[m, 1]
            if vi < 0 or vi >= nx or vj < 0 or vj >= ny or not free[vi, vj]:
                continue
            if table[m, 6] and not (
                free[ui + table[m, 2], uj + table[m, 3]]
                and free[ui + table[m, 4], uj + table[m, 5]]
            ):
                continue
            v = vi * ny + vj
            if done[v]:
                continue
            gv = g[u] + step[m]
            if gv >= g[v]:
                continue
            g[v] = gv
            parent[v] = u
            k = gv + _estimate(float(gi - vi), float(gj - vj), cell_m, octile)
            key, deep, order, node, size, pushed = _push(
                key, deep, order, node, size, pushed, k, gv, v
            )
    if not done[dst]:
        return np.empty((0, 2), dtype=np.int64)
    k = 1
    w = dst
    while w != src:
        w = parent[w]
        k += 1
    out = np.empty((k, 2), dtype=np.int64)
    w = dst
    for r in range(k - 1, -1, -1):
        out[r, 0] = w // ny
        out[r, 1] = w % ny
        w = parent[w]
    return out


@njit(cache=_CACHE)
def _point_segment_distance(
    px: float, py: float, pz: float, a: NDArray[np.float64], b: NDArray[np.float64]
) -> float:
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    wx, wy, wz = px - a[0], py - a[1], pz - a[2]
    ll = dx * dx + dy * dy + dz * dz
    t = 0.0
    if ll > 0.0:
        t = min(max((wx * dx + wy * dy + wz * dz) / ll, 0.0), 1.0)
    ex, ey, ez = wx - t * dx, wy - t * dy, wz - t * dz
    return math.sqrt(ex * ex + ey * ey + ez * ez)


@njit(cache=_CACHE)
def close_near_segments(
    free: NDArray[np.bool_],
    x0: float,
    y0: float,
    cell_m: float,
    altitude_m: float,
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    radius_m: float,
) -> None:
    """In place: every cell whose centre ``(x0 + (i + 0.5) cell, y0 + (j + 0.5) cell,
    altitude)`` is nearer than ``radius_m`` to a segment ``a[k] -> b[k]`` (M, 3) is closed."""
    nx, ny = free.shape
    for k in range(len(a)):
        lo_x = min(a[k, 0], b[k, 0]) - radius_m
        hi_x = max(a[k, 0], b[k, 0]) + radius_m
        lo_y = min(a[k, 1], b[k, 1]) - radius_m
        hi_y = max(a[k, 1], b[k, 1]) + radius_m
        i0 = max(int(math.floor((lo_x - x0) / cell_m)), 0)
        i1 = min(int(math.floor((hi_x - x0) / cell_m)), nx - 1)
        j0 = max(int(math.floor((lo_y - y0) / cell_m)), 0)
        j1 = min(int(math.floor((hi_y - y0) / cell_m)), ny - 1)
        for i in range(i0, i1 + 1):
            px = x0 + (i + 0.5) * cell_m
            for j in range(j0, j1 + 1):
                if free[i, j]:
                    py = y0 + (j + 0.5) * cell_m
                    if _point_segment_distance(px, py, altitude_m, a[k], b[k]) < radius_m:
                        free[i, j] = False


@njit(cache=_CACHE)
def cells_near_segments(
    cells: NDArray[np.int64],
    x0: float,
    y0: float,
    cell_m: float,
    altitude_m: float,
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    radius_m: float,
) -> NDArray[np.bool_]:
    """Per cell (K, 2): ``close_near_segments`` would close it."""
    out = np.zeros(len(cells), dtype=np.bool_)
    for c in range(len(cells)):
        px = x0 + (cells[c, 0] + 0.5) * cell_m
        py = y0 + (cells[c, 1] + 0.5) * cell_m
        for k in range(len(a)):
            if _point_segment_distance(px, py, altitude_m, a[k], b[k]) < radius_m:
                out[c] = True
                break
    return out


@njit(cache=_CACHE)
def _open(free: NDArray[np.bool_], i: int, j: int) -> bool:
    return 0 <= i < free.shape[0] and 0 <= j < free.shape[1] and free[i, j]


@njit(cache=_CACHE)
def _jump_straight(
    free: NDArray[np.bool_], i: int, j: int, di: int, dj: int, gi: int, gj: int
) -> tuple[int, int]:
    """From (i, j) straight along (di, dj) (one of them 0): the first cell that is the goal or
    has a forced neighbour (a free cell diagonally ahead beside an occupied one), or (-1, -1)
    at an occupied cell or the edge."""
    while True:
        i += di
        j += dj
        if not _open(free, i, j):
            return -1, -1
        if i == gi and j == gj:
            return i, j
        if di != 0:
            if (not _open(free, i, j + 1) and _open(free, i + di, j + 1)) or (
                not _open(free, i, j - 1) and _open(free, i + di, j - 1)
            ):
                return i, j
        elif (not _open(free, i + 1, j) and _open(free, i + 1, j + dj)) or (
            not _open(free, i - 1, j) and _open(free, i - 1, j + dj)
        ):
            return i, j


@njit(cache=_CACHE)
def _jump(
    free: NDArray[np.bool_], i: int, j: int, di: int, dj: int, gi: int, gj: int
) -> tuple[int, int]:
    """Jump point search's jump from (i, j) along (di, dj): straight, or diagonal, stopping
    where a forced neighbour appears or where a straight jump from the cell finds one."""
    if di == 0 or dj == 0:
        return _jump_straight(free, i, j, di, dj, gi, gj)
    while True:
        i += di
        j += dj
        if not _open(free, i, j):
            return -1, -1
        if i == gi and j == gj:
            return i, j
        if (not _open(free, i - di, j) and _open(free, i - di, j + dj)) or (
            not _open(free, i, j - dj) and _open(free, i + di, j - dj)
        ):
            return i, j
        if _jump_straight(free, i, j, di, 0, gi, gj)[0] >= 0:
            return i, j
        if _jump_straight(free, i, j, 0, dj, gi, gj)[0] >= 0:
            return i, j


@njit(cache=_CACHE)
def _jps(
    free: NDArray[np.bool_], si: int, sj: int, gi: int, gj: int, cell_m: float
) -> NDArray[np.int64]:
    """A shortest 8-connected chain by jump point search (Harabor and Grastien 2011, diagonal
    moves allowed past corners as in ``_astar``'s table): A* over jump points only, the cells
    between two of them a straight or diagonal run; the same length as ``_astar``'s chain."""
    nx, ny = free.shape
    dirs = np.empty((8, 2), dtype=np.int64)
    src = si * ny + sj
    dst = gi * ny + gj
    k0 = _estimate(float(gi - si), float(gj - sj), cell_m, True)
    g, parent, done, key, deep, order, node, size, pushed = _begin(nx * ny, src, k0)
    while size > 0:
        u, size = _pop(key, deep, order, node, size)
        if done[u]:
            continue
        done[u] = True
        if u == dst:
            break
        ui, uj = u // ny, u % ny
        # the directions worth a jump from u: all 8 at the start, else the natural and forced
        # ones of the move that reached it
        nd = 0
        if parent[u] < 0:
            for a in range(-1, 2):
                for b in range(-1, 2):
                    if a != 0 or b != 0:
                        dirs[nd, 0], dirs[nd, 1] = a, b
                        nd += 1
        else:
            pi, pj = parent[u] // ny, parent[u] % ny
            di = int(ui > pi) - int(ui < pi)
            dj = int(uj > pj) - int(uj < pj)
            if di != 0 and dj != 0:
                dirs[0, 0], dirs[0, 1] = di, 0
                dirs[1, 0], dirs[1, 1] = 0, dj
                dirs[2, 0], dirs[2, 1] = di, dj
                nd = 3
                if not _open(free, ui - di, uj):
                    dirs[nd, 0], dirs[nd, 1] = -di, dj
                    nd += 1
                if not _open(free, ui, uj - dj):
                    dirs[nd, 0], dirs[nd, 1] = di, -dj
                    nd += 1
            elif di != 0:
                dirs[0, 0], dirs[0, 1] = di, 0
                nd = 1
                if not _open(free, ui, uj + 1):
                    dirs[nd, 0], dirs[nd, 1] = di, 1
                    nd += 1
                if not _open(free, ui, uj - 1):
                    dirs[nd, 0], dirs[nd, 1] = di, -1
                    nd += 1
            else:
                dirs[0, 0], dirs[0, 1] = 0, dj
                nd = 1
                if not _open(free, ui + 1, uj):
                    dirs[nd, 0], dirs[nd, 1] = 1, dj
                    nd += 1
                if not _open(free, ui - 1, uj):
                    dirs[nd, 0], dirs[nd, 1] = -1, dj
                    nd += 1
        for m in range(nd):
            vi, vj = _jump(free, ui, uj, dirs[m, 0], dirs[m, 1], gi, gj)
            if vi < 0:
                continue
            v = vi * ny + vj
            if done[v]:
                continue
            gv = g[u] + _estimate(float(vi - ui), float(vj - uj), cell_m, True)
            if gv >= g[v]:
                continue
            g[v] = gv
            parent[v] = u
            k = gv + _estimate(float(gi - vi), float(gj - vj), cell_m, True)
            key, deep, order, node, size, pushed = _push(
                key, deep, order, node, size, pushed, k, gv, v
            )
    if not done[dst]:
        return np.empty((0, 2), dtype=np.int64)
    k = 1  # cells: each run between two jump points, stepped out
    w = dst
    while w != src:
        p = parent[w]
        k += max(abs(w // ny - p // ny), abs(w % ny - p % ny))
        w = p
    out = np.empty((k, 2), dtype=np.int64)
    w = dst
    r = k - 1
    out[r, 0], out[r, 1] = w // ny, w % ny
    while w != src:
        p = parent[w]
        wi, wj, pi, pj = w // ny, w % ny, p // ny, p % ny
        di = int(pi > wi) - int(pi < wi)
        dj = int(pj > wj) - int(pj < wj)
        for _ in range(max(abs(wi - pi), abs(wj - pj))):
            wi += di
            wj += dj
            r -= 1
            out[r, 0], out[r, 1] = wi, wj
        w = p
    return out


@njit(cache=_CACHE)
def _sign(v: int) -> int:
    return int(v > 0) - int(v < 0)


@njit(cache=_CACHE)
def _sight(free: NDArray[np.bool_], i0: int, j0: int, i1: int, j1: int) -> bool:
    """Whether the segment between the centres of cells ``(i0, j0)`` and ``(i1, j1)`` passes
    only through free cells (the first cell is not tested; where it passes exactly through a
    cell corner, both cells beside the corner must be free as well)."""
    si, sj = _sign(i1 - i0), _sign(j1 - j0)
    ni, nj = abs(i1 - i0), abs(j1 - j0)
    i, j, ki, kj = i0, j0, 0, 0
    while ki < ni or kj < nj:
        # the next cell boundary crossed: a column's at t = (2 ki + 1) / (2 ni), a row's at
        # (2 kj + 1) / (2 nj) (cross-multiplied: exact integers)
        d = (1 + 2 * ki) * nj - (1 + 2 * kj) * ni
        if d == 0:
            if not (free[i + si, j] and free[i, j + sj]):
                return False
            i += si
            j += sj
            ki += 1
            kj += 1
        elif d < 0:
            i += si
            ki += 1
        else:
            j += sj
            kj += 1
        if not free[i, j]:
            return False
    return True


@njit(cache=_CACHE)
def _theta(
    free: NDArray[np.bool_], si: int, sj: int, gi: int, gj: int, cell_m: float
) -> NDArray[np.int64]:
    """The turning cells (K, 2), start first, of an any-angle chain by lazy Theta* (Nash,
    Koenig and Tovey 2010): A* over the 8 moves in which a cell's parent may be any cell it
    sees (``_sight``), so the chain's legs are straight lines between its turning cells, each
    through free cells only, instead of runs in the grid's 8 directions. An 8-connected chain
    is up to 8.2 % longer than the line it stands for, and many chains have the same octile
    length: the one the search keeps need not be the one whose string-pulled route is
    shortest. Empty when the goal is not reached."""
    nx, ny = free.shape
    src = si * ny + sj
    dst = gi * ny + gj
    k0 = _estimate(float(gi - si), float(gj - sj), cell_m, False)
    g, parent, done, key, deep, order, node, size, pushed = _begin(nx * ny, src, k0)
    parent[src] = src
    while size > 0:
        u, size = _pop(key, deep, order, node, size)
        if done[u]:
            continue
        ui, uj = u // ny, u % ny
        p = parent[u]
        if p != u and not _sight(free, p // ny, p % ny, ui, uj):
            # the lazy guess failed: the best settled neighbour instead (one exists: the one
            # that reached u)
            best, bp = np.inf, -1
            for a in range(-1, 2):
                for b in range(-1, 2):
                    vi, vj = ui + a, uj + b
                    if (a == 0 and b == 0) or vi < 0 or vi >= nx or vj < 0 or vj >= ny:
                        continue
                    v = vi * ny + vj
                    if not done[v]:
                        continue
                    c = g[v] + cell_m * math.sqrt(float(a * a + b * b))
                    if c < best:
                        best, bp = c, v
            g[u], parent[u] = best, bp
        done[u] = True
        if u == dst:
            break
        pu = parent[u]
        pi, pj = pu // ny, pu % ny
        for a in range(-1, 2):
            for b in range(-1, 2):
                vi, vj = ui + a, uj + b
                if (a == 0 and b == 0) or vi < 0 or vi >= nx or vj < 0 or vj >= ny:
                    continue
                if not free[vi, vj]:
                    continue
                v = vi * ny + vj
                if done[v]:
                    continue
                gv = g[pu] + cell_m * math.hypot(float(vi - pi), float(vj - pj))
                if gv >= g[v]:
                    continue
                g[v] = gv
                parent[v] = pu
                kv = gv + _estimate(float(gi - vi), float(gj - vj), cell_m, False)
                key, deep, order, node, size, pushed = _push(
                    key, deep, order, node, size, pushed, kv, gv, v
                )
    if not done[dst]:
        return np.empty((0, 2), dtype=np.int64)
    cnt = 1
    w = dst
    while w != src:
        p = parent[w]
        cnt += abs(w // ny - p // ny) + abs(w % ny - p % ny)  # a walk's most cells
        w = p
    turns = np.empty((cnt, 2), dtype=np.int64)  # the turning cells, goal first
    n = 0
    w = dst
    while True:
        turns[n, 0], turns[n, 1] = w // ny, w % ny
        n += 1
        if w == src:
            break
        w = parent[w]
    return turns[:n][::-1].copy()


def shortest_cells(
    free: NDArray[np.bool_],
    start: tuple[int, int],
    goal: tuple[int, int],
    cell_m: float,
    moves: int = 8,
) -> NDArray[np.int64] | None:
    """The cells (K, 2) of a shortest chain from ``start`` to ``goal`` through the ``free``
    cells (the two end cells count as free), or None when the free cells do not join them.
    ``moves = ANY_ANGLE``: the turning cells of an any-angle chain (``_theta``; consecutive
    cells need not be neighbours, the straight line between them crosses free cells only)."""
    grid = np.array(free, dtype=np.bool_, order="C")
    grid[start] = grid[goal] = True
    # no chain when the two ends lie in different 8-connected parts of the free cells (a
    # knight's move passes two free neighbours, so 16 moves join no more): labelling the grid
    # costs ~1 ms where a search that cannot reach the goal visits every cell it can reach
    parts, _ = ndimage.label(grid, structure=_EIGHT)
    if parts[start] != parts[goal]:
        return None
    if moves == ANY_ANGLE:
        cells = _theta(grid, start[0], start[1], goal[0], goal[1], float(cell_m))
    elif moves == 8:  # jump point search: the same lengths, far fewer cells on the heap
        cells = _jps(grid, start[0], start[1], goal[0], goal[1], float(cell_m))
    else:
        cells = _astar(grid, start[0], start[1], goal[0], goal[1], _TABLES[moves], float(cell_m))
    return cells if len(cells) else None
