"""PURE reference optimum: a certified bracket [lower, upper] on the shortest flyable path length.

Exact 3D shortest paths among obstacles are NP-hard, so this module brackets the optimum of the
geometric problem the planner solves: a path from ``start`` to ``goal`` that keeps the 3D safety
distance from every building prism, stays out of every no-fly zone (grown by its margin), flies
inside the altitude band and inside the world's horizontal bounds. A ground start (below the band)
is a vertical takeoff to ``max(altitude_min, takeoff_altitude)``; a goal below the band is a vertical
descent from ``altitude_min``. Both vertical segments count in both bounds. Wind zones are soft
(a cost term, eq. 9) unless ``wind_zones_hard`` (the planner's default makes entering a wind
zone's own cylinder infeasible: then they are keep-out cylinders with no margin); curvature and climb-angle limits are dynamic: neither enters the bracket, so
the lower bound is also a lower bound of the planner's more constrained problem, while the upper
bound is a geometric path the planner may be unable to match exactly (it has turn limits).

Lower bound. A path whose highest point is ``Z`` avoids, at every altitude it flies, the horizontal
cross-section of each building at ``Z`` (footprint grown by ``sqrt(s^2 - (Z - h)^2)``, the whole
``s`` when ``h >= Z``), and climbs and descends at least ``V(Z) = 2 Z - z_start - z_goal``. By
Minkowski's inequality its length is at least ``sqrt(L2D(Z)^2 + V(Z)^2)`` with ``L2D(Z)`` the exact
2D shortest path among those cross-sections. Over an altitude interval ``[Z_k, Z_k+1]`` the bound
``sqrt(L2D(Z_k+1)^2 + V(Z_k)^2)`` holds; the minimum over the intervals bounds every path. When the
ceiling forbids overflying (``h + s > ceiling``) the top interval reduces to the classic
``sqrt(L2D^2 + dz^2)`` with ``L2D`` around the unflyable buildings. Cross-sections are round buffers
approximated by INSCRIBED polygons (vertices on the true boundary: a subset, so the bound stays
valid); the 2D problem is solved exactly by cutting planes: a visibility graph over the obstacles
found so far, Dijkstra, then add every obstacle the path crosses, until it crosses none. Every
intermediate value is already a valid bound (fewer obstacles), which is what a capped run returns.

Upper bound. For each altitude level ``Z`` a 2D path avoids the CIRCUMSCRIBED cross-sections
(superset of ``footprint + s``) of every building whose ``roof + s`` reaches ``Z``; the lower
buildings it crosses become a 1D terrain of ``roof + s`` along the path, and the altitude profile is
the taut string over that terrain (upper convex hull), so climbs are as gentle as the geometry allows.
The resulting 3D polyline clears every building by at least ``s`` by construction; the best level wins.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.polygon import orient

from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.planning.flown import polyline_length
from gcs_planner.world.model import World

FloatArray = NDArray[np.float64]

_EPS_M = 1e-4  # obstacles are eroded by this for edge tests, so touching a vertex is allowed
_CLEAR_M = 1e-3  # the upper bound keeps this much beyond the safety distance
_BIG_M = 1e7
_LAYERS = (0.5, 0.75, 0.9, 1.0)  # reaches (fractions of the safety distance) of roof-edge layers


@dataclass(frozen=True, eq=False)
class ReferenceBounds:
    """The bracket on the shortest flyable length (metres) and the path achieving the upper bound."""

    lower_m: float
    upper_m: float
    upper_path_m: FloatArray  # (K, 3) flyable polyline, start first, goal last
    gap: float  # (upper - lower) / lower
    straight_m: float = 0.0  # plain 3D distance start -> goal
    vertical_m: float = 0.0  # takeoff + landing vertical segments, in both bounds
    lower_exact: bool = True  # every interval's 2D problem converged (or was cut off by upper)
    lower_level_m: tuple[float, float] = (0.0, 0.0)  # the binding altitude interval
    upper_level_m: float = 0.0  # the cruise level whose path gave the upper bound
    iterations: int = 0  # cutting-plane iterations over all levels
    notes: tuple[str, ...] = field(default_factory=tuple)


@dataclass
class _Solve2D:
    length_m: float  # valid lower bound on the 2D shortest length of this obstacle set
    path_xy: FloatArray | None  # (K, 2), set when converged (feasible for every obstacle)
    iterations: int
    capped: bool


class _Obstacles:
    """One level's 2D obstacle polygons with an index; edge tests use slightly eroded copies."""

    def __init__(self, polys: list[Polygon]) -> None:
        self.polys = np.array(polys, dtype=object)
        eroded = shapely.buffer(self.polys, -_EPS_M, quad_segs=1) if polys else self.polys
        self.eroded = eroded
        self.tree = shapely.STRtree(eroded)

    def crossed(self, line: LineString) -> NDArray[np.int64]:
        if not len(self.polys):
            return np.zeros(0, np.int64)
        return np.asarray(self.tree.query(line, predicate="intersects"), dtype=np.int64)

    def contains(self, xy: FloatArray) -> bool:
        return bool(len(self.polys)) and bool(
            len(self.tree.query(Point(xy), predicate="intersects"))
        )


def _ellipse(s: FloatArray, g: FloatArray, bound_m: float, quad_segs: int) -> Polygon:
    """A polygon containing {p : |p - s| + |p - g| <= bound}."""
    c = (s + g) / 2
    d = float(np.linalg.norm(g - s))
    a = bound_m / 2
    b = math.sqrt(max(a * a - d * d / 4, 0.0)) + 1e-6
    k = 1.0 / math.cos(math.pi / (4 * quad_segs)) + 1e-6  # circumscribe the unit circle
    unit = np.asarray(Point(0, 0).buffer(1.0, quad_segs=quad_segs).exterior.coords) * k
    ang = math.atan2(g[1] - s[1], g[0] - s[0])
    ca, sa = math.cos(ang), math.sin(ang)
    x, y = unit[:, 0] * (a + 1e-6), unit[:, 1] * b
    return Polygon(np.c_[c[0] + ca * x - sa * y, c[1] + sa * x + ca * y])


def _convex_vertices(geom: shapely.Geometry) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Obstacle-convex vertices of a (multi)polygon, with their ring predecessors and successors."""
    pts, prv, nxt = [], [], []
    for poly in getattr(geom, "geoms", [geom]):
        if poly.is_empty or poly.geom_type != "Polygon":
            continue
        poly = orient(poly, 1.0)  # exterior CCW, holes CW: the obstacle is on the left of both
        for ring in [poly.exterior, *poly.interiors]:
            v = np.asarray(ring.coords)[:-1]
            if len(v) < 3:
                continue
            p, n = np.roll(v, 1, axis=0), np.roll(v, -1, axis=0)
            turn = (v - p)[:, 0] * (n - v)[:, 1] - (v - p)[:, 1] * (n - v)[:, 0]
            keep = turn > 1e-9
            pts.append(v[keep])
            prv.append(p[keep])
            nxt.append(n[keep])
    if not pts:
        z = np.zeros((0, 2))
        return z, z, z
    return np.concatenate(pts), np.concatenate(prv), np.concatenate(nxt)


class _LazyGraph:
    """Tangent visibility graph over the vertices of the obstacles included so far, with edges
    assumed free until tested (optimistic), so its shortest path never exceeds the true one."""

    UNKNOWN, FREE, BLOCKED = 0, 1, 2

    def __init__(self, s: FloatArray, g: FloatArray, obs: _Obstacles, work_m: float) -> None:
        self.s, self.g, self.obs, self.work = s, g, obs, work_m
        self.pts = np.array([s, g])
        self.prv = self.pts.copy()
        self.nxt = self.pts.copy()
        self.owner = np.array([-1, -1])
        self.alive = np.ones(2, dtype=bool)
        self.included = np.zeros(len(obs.polys), dtype=bool)
        self.pi = np.zeros(0, np.int64)
        self.pj = np.zeros(0, np.int64)
        self.pw = np.zeros(0)
        self.status = np.zeros(0, np.int8)
        self.inc_union = shapely.Polygon()
        self._pairs(np.arange(2))

    def widen(self, work_m: float) -> None:
        """Grow the ellipse: regenerate the candidate edges, keeping what was already tested."""
        n = len(self.pts)
        old_key = self.pi * n + self.pj
        old_status = self.status
        self.work = work_m
        self.pi, self.pj = np.zeros(0, np.int64), np.zeros(0, np.int64)
        self.pw, self.status = np.zeros(0), np.zeros(0, np.int8)
        self._pairs(np.flatnonzero(self.alive), all_new=True)
        key = self.pi * n + self.pj
        order = np.argsort(old_key)
        pos = np.clip(np.searchsorted(old_key[order], key), 0, max(len(order) - 1, 0))
        if len(order):
            same = old_key[order][pos] == key
            self.status[same] = old_status[order][pos[same]]

    @property
    def n_alive(self) -> int:
        return int(self.alive.sum())

    def include(self, ids: NDArray[np.int64]) -> None:
        ids = ids[~self.included[ids]]
        if not ids.size:
            return
        self.included[ids] = True
        new_pts, new_prv, new_nxt, new_own = [], [], [], []
        for k in ids:
            v, p, n = _convex_vertices(self.obs.polys[k])
            new_pts.append(v)
            new_prv.append(p)
            new_nxt.append(n)
            new_own.append(np.full(len(v), k))
        v, p, n, own = (np.concatenate(a) for a in (new_pts, new_prv, new_nxt, new_own))
        # old vertices swallowed by the new obstacles, new ones by any included obstacle
        old = np.flatnonzero(self.alive)
        sub = shapely.STRtree(self.obs.eroded[ids])
        hit_pt, hit_ob = sub.query(shapely.points(self.pts[old]), predicate="intersects")
        self.alive[old[hit_pt[ids[hit_ob] != self.owner[old[hit_pt]]]]] = False
        hit_pt, hit_ob = self.obs.tree.query(shapely.points(v), predicate="intersects")
        inside = self.included[hit_ob] & (hit_ob != own[hit_pt])
        keep = np.ones(len(v), dtype=bool)
        keep[hit_pt[inside]] = False
        first = len(self.pts)
        self.pts = np.concatenate([self.pts, v[keep]])
        self.prv = np.concatenate([self.prv, p[keep]])
        self.nxt = np.concatenate([self.nxt, n[keep]])
        self.owner = np.concatenate([self.owner, own[keep]])
        self.alive = np.concatenate([self.alive, np.ones(int(keep.sum()), dtype=bool)])
        # edges free of the old obstacles may cross the new ones: test them again when needed
        self.status[self.status == self.FREE] = self.UNKNOWN
        # one prepared union answers "does this long edge cross anything" without the envelope
        # fan-out an STRtree query of a kilometre-long line suffers
        self.inc_union = shapely.union_all(self.obs.eroded[np.flatnonzero(self.included)])
        shapely.prepare(self.inc_union)
        self._pairs(np.arange(first, len(self.pts)))

    def _lines(self, e: NDArray[np.int64]) -> NDArray[np.object_]:
        return shapely.linestrings(np.stack([self.pts[self.pi[e]], self.pts[self.pj[e]]], axis=1))

    def _pairs(self, new: NDArray[np.int64], all_new: bool = False) -> None:
        """Candidate edges between ``new`` vertices and every alive vertex (ellipse + tangency)."""
        if not new.size:
            return
        pts = self.pts
        ds = np.linalg.norm(pts - self.s, axis=1)
        dg = np.linalg.norm(pts - self.g, axis=1)
        tol = 1e-7 * max(self.work if math.isfinite(self.work) else ds.max() + dg.max(), 1.0)
        inside = ds + dg <= self.work + tol  # a vertex outside the ellipse is on no short path
        others = np.flatnonzero(self.alive & inside)
        new = new[inside[new]]
        ox, oy, ods, odg = pts[others, 0], pts[others, 1], ds[others], dg[others]
        block = max(1, 2_000_000 // max(len(others), 1))
        lo_new = -1 if all_new or not new.size else int(new.min())
        out_i, out_j, out_w = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)], [np.zeros(0)]
        for b0 in range(0, len(new), block):
            i = new[b0 : b0 + block]
            # columns: every old vertex, and the new ones after this block's first (each pair once)
            c = np.flatnonzero((others < lo_new) | (others > i[0]))
            lij = np.hypot(ox[None, c] - pts[i, 0:1], oy[None, c] - pts[i, 1:2])
            via = np.minimum(ds[i, None] + odg[None, c], ods[None, c] + dg[i, None])
            ok = (via + lij <= self.work + tol) & (lij > 1e-9)
            ok &= (others[None, c] < lo_new) | (others[None, c] > i[:, None])
            bi, bj = np.nonzero(ok)
            out_i.append(i[bi])
            out_j.append(others[c[bj]])
            out_w.append(lij[bi, bj])
        ci, cj, cw = np.concatenate(out_i), np.concatenate(out_j), np.concatenate(out_w)
        dd = pts[cj] - pts[ci]
        ok = np.ones(ci.size, dtype=bool)
        for k in (ci, cj):  # tangent at both ends: ring neighbours on one side of the line
            ep, en = self.prv[k] - pts[k], self.nxt[k] - pts[k]
            sp = (dd[:, 0] * ep[:, 1] - dd[:, 1] * ep[:, 0]) / (cw * np.hypot(*ep.T) + 1e-12)
            sn = (dd[:, 0] * en[:, 1] - dd[:, 1] * en[:, 0]) / (cw * np.hypot(*en.T) + 1e-12)
            ok &= sp * sn >= -1e-9
        self.pi = np.concatenate([self.pi, np.minimum(ci, cj)[ok]])
        self.pj = np.concatenate([self.pj, np.maximum(ci, cj)[ok]])
        self.pw = np.concatenate([self.pw, cw[ok]])
        self.status = np.concatenate([self.status, np.zeros(int(ok.sum()), np.int8)])

    def solve(self, slack_m: float) -> tuple[float, FloatArray | None, bool]:
        """One round: optimistic shortest path, then test (against the included obstacles) the
        untested edges of every path within ``slack_m`` of it. Returns (optimistic length, path,
        path verified against the included obstacles)."""
        live = (self.status != self.BLOCKED) & self.alive[self.pi] & self.alive[self.pj]
        n = len(self.pts)
        graph = csr_matrix((self.pw[live] + 1e-12, (self.pi[live], self.pj[live])), shape=(n, n))
        dist, pred = dijkstra(graph, directed=False, indices=[0, 1], return_predecessors=True)
        length = float(dist[0, 1])
        if not math.isfinite(length):
            return math.inf, None, False
        order = [1]
        while order[-1] != 0:
            order.append(int(pred[0, order[-1]]))
        path = self.pts[order[::-1]]
        via = np.minimum(
            dist[0, self.pi] + self.pw + dist[1, self.pj],
            dist[0, self.pj] + self.pw + dist[1, self.pi],
        )
        test = np.flatnonzero(live & (self.status == self.UNKNOWN) & (via <= length + slack_m))
        if not test.size:
            return length, path, True
        blocked = shapely.intersects(self.inc_union, self._lines(test))
        self.status[test] = np.where(blocked, self.BLOCKED, self.FREE)
        return length, path, False


def _shortest_2d(
    s: FloatArray,
    g: FloatArray,
    obs: _Obstacles,
    bound_m: float,
    *,
    max_vertices: int,
    max_iterations: int,
    stop_above_m: float = math.inf,
    prior_m: float = 0.0,
) -> _Solve2D:
    """Exact 2D shortest path among ``obs`` (see the module docstring). ``prior_m``: a length
    already known to be a lower bound (from a subset of these obstacles).

    Lazy visibility graph: vertices of the obstacles found in the way so far, edges optimistic
    until tested, so every round's length is a valid lower bound; a path whose edges all test free
    is the optimum. Only paths within the ellipse of ``work`` are represented; ``work`` starts just
    above the straight line and widens (iterative deepening) up to ``bound_m``: "no path" proves
    the optimum longer than ``work``. Returns early once the length exceeds ``stop_above_m``."""
    if obs.contains(s) or obs.contains(g):
        return _Solve2D(math.inf, None, 0, False)
    straight = float(np.linalg.norm(g - s))
    floor = max(straight, prior_m)  # proven lower bound on the shortest length
    # a known bound is usually tight (it comes from a flyable path): start there, never widen
    work = bound_m if math.isfinite(bound_m) else straight * 1.01 + 10.0
    lazy = _LazyGraph(s, g, obs, work)
    for it in range(1, max_iterations + 1):
        length, path, verified = lazy.solve(slack_m=max(1.0, 0.005 * floor))
        if path is None or length > work:
            # no path of length <= work: the optimum is longer; widen the ellipse and rebuild
            floor = max(floor, work)
            if work >= bound_m or floor > stop_above_m:
                return _Solve2D(floor, None, it, False)
            work = min(
                bound_m, max(work * 1.01 + 10.0, length * 1.001 if path is not None else 0.0)
            )
            lazy.widen(work)
            continue
        floor = max(floor, length)
        if length > stop_above_m:
            return _Solve2D(length, None, it, False)
        if not verified:
            continue
        hit = obs.crossed(LineString(path))
        if hit.size == 0:
            return _Solve2D(length, path, it, False)
        if lazy.n_alive > max_vertices:
            return _Solve2D(floor, None, it, True)
        lazy.include(hit)
    return _Solve2D(floor, None, max_iterations, True)


class _Scene:
    """Buildings and zones as 2D footprints with heights, indexed; builds per-level obstacle sets."""

    def __init__(
        self,
        world: World,
        safety_m: float,
        margin_m: float,
        quad_segs: int,
        z_floor_m: float,
        wind_hard: bool = False,
    ) -> None:
        self.s = float(safety_m)
        self.q = int(quad_segs)
        self.k_out = 1.0 / math.cos(math.pi / (4 * self.q))  # circumscribing factor of a q-buffer
        self.foot = [shapely.make_valid(Polygon(b.footprint_m)) for b in world.buildings]
        self.h = np.array([b.height_m for b in world.buildings], dtype=float)
        self.tree = shapely.STRtree(self.foot) if self.foot else None
        self.zone_in: list[shapely.Geometry] = []
        self.zone_out: list[shapely.Geometry] = []
        floors, ceils, tops = [], [], []
        # (center, radius, polygon, floor, ceiling, margin): no-fly zones, and wind zones' own
        # cylinders when entering them is infeasible (the planner's default)
        shapes = [
            (z.center_m, z.radius_m, z.polygon_m, z.floor_m, z.ceiling_m, margin_m)
            for z in world.no_fly_zones
        ]
        if wind_hard:
            shapes += [
                (z.center_m, z.radius_m, None, z.floor_m, z.ceiling_m, 0.0)
                for z in world.wind_zones
            ]
        for center, radius, polygon, floor, ceiling, m in shapes:
            if polygon is None:
                assert center is not None and radius is not None
                c = Point(float(center[0]), float(center[1]))
                r = float(radius) + m
                self.zone_in.append(c.buffer(r, quad_segs=self.q))
                self.zone_out.append(c.buffer(r * self.k_out + _CLEAR_M, quad_segs=self.q))
            else:
                p = shapely.make_valid(Polygon(np.asarray(polygon, dtype=float)))
                self.zone_in.append(p.buffer(m, quad_segs=self.q) if m > 0 else p)
                self.zone_out.append(p.buffer(m * self.k_out + _CLEAR_M, quad_segs=self.q))
            floors.append(float(floor))
            ceils.append(float(ceiling))
            tops.append(float(ceiling) + m)  # a path over a zone clears ceiling + margin
        self.zone_floor_raw = np.array(floors)
        self.zone_ceil_raw = np.array(ceils)
        self.zone_top = np.array(tops)
        self.z_floor = float(z_floor_m)
        lo, hi = world.bounds_min_m, world.bounds_max_m
        self.bounds = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    def _near(self, region: Polygon | None, reach_m: float) -> NDArray[np.int64]:
        if self.tree is None:
            return np.zeros(0, np.int64)
        if region is None:
            return np.arange(len(self.foot))
        return np.asarray(self.tree.query(region.buffer(reach_m, quad_segs=1)), dtype=np.int64)

    def tops_near(self, line: LineString) -> FloatArray:
        """Roof + safety of the buildings within the safety distance of ``line``."""
        if self.tree is None:
            return np.zeros(0)
        idx = self.tree.query(line, predicate="dwithin", distance=self.s)
        return np.unique(self.h[idx] + self.s)

    def inner(self, level_m: float, region: Polygon | None) -> _Obstacles:
        """Subsets of what a path whose highest point is ``level_m`` must avoid (lower bound)."""
        idx = self._near(region, self.s)
        over = level_m - self.h[idx]
        r = np.sqrt(np.maximum(self.s**2 - np.maximum(over, 0.0) ** 2, 0.0))
        keep = self.h[idx] + self.s > level_m
        polys = list(
            shapely.buffer(np.array(self.foot, dtype=object)[idx[keep]], r[keep], quad_segs=self.q)
        )
        for zi, zp in enumerate(self.zone_in):
            # only zones that no path inside [band floor, level] can pass under or over
            if self.zone_floor_raw[zi] <= self.z_floor and self.zone_ceil_raw[zi] >= level_m:
                polys.append(zp)
        return _Obstacles(polys)

    def outer(
        self, level_m: float, region: Polygon | None
    ) -> tuple[_Obstacles, list[tuple[shapely.Geometry, float]]]:
        """Supersets of every building/zone reaching ``level_m`` (obstacles) and of the others
        (terrain: polygon and the altitude a path must exceed over it), for the upper bound."""
        r_out = self.s * self.k_out + _CLEAR_M
        idx = self._near(region, r_out)
        foot = np.array(self.foot, dtype=object)[idx]
        polys: list[shapely.Geometry] = []
        terrain: list[tuple[shapely.Geometry, float]] = []
        # Rounded roof edges as nested layers: within reach f_j s of the footprint a path must
        # fly above roof + sqrt(s^2 - (f_j-1 s)^2). Layers too high for this level are obstacles
        # (the outermost such one covers the inner ones); the rest are terrain to climb over.
        tops = [
            self.h[idx] + math.sqrt(self.s**2 - (prev * self.s) ** 2) + _CLEAR_M
            for prev in (0.0, *_LAYERS[:-1])
        ]
        for j, f in enumerate(_LAYERS):
            grown = shapely.buffer(foot, f * self.s * self.k_out + _CLEAR_M, quad_segs=self.q)
            block = tops[j] > level_m
            terrain += [(p, float(z)) for p, z in zip(grown[~block], tops[j][~block], strict=True)]
            outermost = block if j == len(_LAYERS) - 1 else block & ~(tops[j + 1] > level_m)
            polys += list(grown[outermost])
        for zi, zp in enumerate(self.zone_out):
            ztop = float(self.zone_top[zi]) + _CLEAR_M
            if ztop > level_m:
                polys.append(zp)
            else:
                terrain.append((zp, ztop))
        x0, y0, x1, y1 = self.bounds
        w = _BIG_M
        polys += [
            shapely.box(x0 - w, y0 - w, x0, y1 + w),
            shapely.box(x1, y0 - w, x1 + w, y1 + w),
            shapely.box(x0, y0 - w, x1, y0),
            shapely.box(x0, y1, x1, y1 + w),
        ]
        return _Obstacles(polys), terrain


def _taut_profile(
    path_xy: FloatArray, z0: float, z1: float, terrain: list[tuple[shapely.Geometry, float]]
) -> FloatArray:
    """3D polyline over ``path_xy``: the shortest altitude profile from z0 to z1 that stays above
    ``top`` wherever the path is inside a terrain polygon (upper convex hull in (arclength, z))."""
    seg = np.linalg.norm(np.diff(path_xy, axis=0), axis=1)
    sig = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(sig[-1])
    line = LineString(path_xy)
    pts = [(0.0, z0), (total, z1)]
    if terrain:
        tpolys = [p for p, _ in terrain]
        tree = shapely.STRtree(tpolys)
        for k in tree.query(line, predicate="intersects"):
            inter = line.intersection(tpolys[k])
            for piece in getattr(inter, "geoms", [inter]):
                for xy in np.asarray(piece.coords) if not piece.is_empty else []:
                    pts.append((float(line.project(Point(xy))), terrain[k][1]))
    pts_a = np.array(sorted(pts))
    hull: list[tuple[float, float]] = []
    for p in pts_a:  # monotone chain, upper hull
        while len(hull) >= 2:
            (ax, ay), (bx, by) = hull[-2], hull[-1]
            if (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax) >= 0:
                hull.pop()
            else:
                break
        hull.append((float(p[0]), float(p[1])))
    hs = np.array(hull)
    knots = np.unique(np.concatenate([sig, hs[:, 0]]))
    xy = np.c_[np.interp(knots, sig, path_xy[:, 0]), np.interp(knots, sig, path_xy[:, 1])]
    z = np.interp(knots, hs[:, 0], hs[:, 1])
    return np.c_[xy, z]


def reference_bounds(
    world: World,
    start_m: FloatArray,
    goal_m: FloatArray,
    *,
    safety_m: float,
    altitude_min_m: float,
    altitude_max_m: float,
    no_fly_margin_m: float = 0.0,
    takeoff_altitude_m: float | None = None,
    wind_zones_hard: bool = False,
    levels: int = 12,
    quad_segs: int = 2,
    max_vertices: int = 6000,
    max_iterations: int = 200,
    effort: int = 30,
    progress: Callable[[int, int, str], None] | None = None,
) -> ReferenceBounds:
    """Bracket the shortest flyable start -> goal length (see the module docstring).

        ``levels`` altitude levels split the band above the endpoints; ``quad_segs`` is the polygon
        resolution of the round safety buffers (segments per quarter circle); the caps bound the work
        of each 2D problem (a capped lower bound is still valid, ``lower_exact`` turns False): the top
        level gets ``max_iterations`` rounds, the others ``effort`` rounds. The top interval's 2D length
        is a floor for every lower interval (more obstacles), so the bound is never weaker than the
        classic ``sqrt(L2D(ceiling)^2 + dz^2)`` plus the vertical segments. ``progress(done, total)`` (if
    given) is called after each altitude level of either bound. Raises InfeasibleMissionError when no
    flyable path exists at any level."""
    s3 = np.asarray(start_m, dtype=float)
    g3 = np.asarray(goal_m, dtype=float)
    zt = max(float(s3[2]), altitude_min_m, takeoff_altitude_m or -math.inf)
    zg = max(float(g3[2]), altitude_min_m)
    if max(zt, zg) > altitude_max_m + 1e-9:
        raise InfeasibleMissionError(
            f"start/goal altitude above the {altitude_max_m:.0f} m ceiling"
        )
    vertical = (zt - float(s3[2])) + (zg - float(g3[2]))
    s, g = s3[:2].copy(), g3[:2].copy()
    scene = _Scene(world, safety_m, no_fly_margin_m, quad_segs, altitude_min_m, wind_zones_hard)
    z0 = max(zt, zg)
    # Levels: a uniform grid plus the tops (roof + s) of the buildings on the straight line, so an
    # interval boundary sits where those buildings stop being obstacles.
    tops = scene.tops_near(LineString([s, g]))
    tops = tops[(tops > z0) & (tops < altitude_max_m)] - 1e-6
    if tops.size > levels:
        tops = np.quantile(tops, np.linspace(0.0, 1.0, max(levels, 1)))
    grid = np.linspace(z0, altitude_max_m, max(levels, 1) + 1)
    zs = np.unique(np.r_[grid, tops, altitude_max_m])
    zs = zs[zs >= z0 - 1e-9]

    def vert(z: float) -> float:
        return (z - zt) + (z - zg)

    intervals = [(zs[k], zs[k + 1]) for k in range(len(zs) - 1)] or [(zs[0], zs[0])]
    steps = len(zs) + len(intervals)
    done = 0

    def step(bound: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, steps, bound)

    # Upper bound: levels from the top down (fewest obstacles first, so the ellipse tightens).
    best_u, best_path, best_level = math.inf, None, float(zs[-1])
    iters = 0
    notes: list[str] = []
    for z in zs[::-1]:
        budget = best_u - vertical
        region = _ellipse(s, g, budget, quad_segs) if math.isfinite(budget) else None
        obs, terrain = scene.outer(float(z), region)
        rounds = max_iterations if best_path is None else effort
        sol = _shortest_2d(s, g, obs, budget, max_vertices=max_vertices, max_iterations=rounds)
        iters += sol.iterations
        step("upper")
        if sol.capped and best_path is None:
            notes.append(f"upper level {z:.0f} m capped")
        if sol.path_xy is None:
            continue
        p3 = _taut_profile(sol.path_xy, zt, zg, terrain)
        length = polyline_length(p3) + vertical
        if length < best_u:
            best_u, best_path, best_level = length, p3, float(z)
    if best_path is None:
        raise InfeasibleMissionError("no flyable path found between start and goal")
    path = [best_path]
    if zt > s3[2]:
        path.insert(0, s3[None, :])
    if zg > g3[2]:
        path.append(g3[None, :])
    upper_path = np.concatenate(path)

    # Lower bound: interval [Z_k, Z_k+1] uses the obstacles at Z_k+1 and the climb V(Z_k).
    best_l, exact, binding = math.inf, True, (float(zs[-1]), float(zs[-1]))
    floor2d = 0.0  # the top interval's 2D length bounds every lower interval's
    for k, (za, zb) in enumerate(intervals[::-1]):
        v = vert(float(za))
        room = best_u - vertical
        if room <= v:
            value = vertical + v
        else:
            bound2d = math.sqrt(room**2 - v**2)
            region = _ellipse(s, g, bound2d, quad_segs)
            sol = _shortest_2d(
                s,
                g,
                scene.inner(float(zb), region),
                bound2d,
                max_vertices=max_vertices,
                max_iterations=max_iterations if k == 0 else effort,
                stop_above_m=bound2d,
                prior_m=floor2d,
            )
            if k == 0:
                floor2d = sol.length_m
            iters += sol.iterations
            if sol.capped:
                exact = False
                notes.append(f"lower interval {za:.0f}-{zb:.0f} m capped")
            value = (
                vertical + math.hypot(sol.length_m, v) if math.isfinite(sol.length_m) else math.inf
            )
        step("lower")
        value = min(value, best_u)  # LB <= optimum <= UB, so capping keeps it valid
        if value < best_l:
            best_l, binding = value, (float(za), float(zb))
    best_l = min(best_l, best_u)
    return ReferenceBounds(
        lower_m=float(best_l),
        upper_m=float(best_u),
        upper_path_m=upper_path,
        gap=float((best_u - best_l) / best_l) if best_l > 0 else 0.0,
        straight_m=float(np.linalg.norm(g3 - s3)),
        vertical_m=float(vertical),
        lower_exact=exact,
        lower_level_m=binding,
        upper_level_m=best_level,
        iterations=iters,
        notes=tuple(notes),
    )
