"""PURE vectorised, indexed distance queries over sets of vertical prisms (buildings and zones).

``PrismSet`` owns the geometry of a set of prisms (boxes, polygons, circles between a floor and a
ceiling) and answers, for arrays of points, path samples or segments, signed distances (negative
inside), the (point, prism) pairs within a radius, per-path minimum distances to each nearby prism
(the paper's ``l_i``), segment clearances and penetration depths.

Index: a uniform 2D grid per query radius, built lazily and cached. Each cell lists (padded to the
longest list with a far-away dummy prism) the prisms whose bounding box, grown by the radius,
overlaps the cell, so a query is one gather ``points -> cell -> candidates (N, Kmax)`` followed by
elementwise kernels (``world.sdf``). Candidates are first scored against their bounding boxes (exact
for axis-aligned rectangles, a lower bound otherwise); only surviving non-box pairs get the exact
polygon or circle distance. The cost per point depends on the local density, not the city size.

``inflate_m`` grows every prism by a ball of that radius: the signed distance becomes
``sd - inflate_m`` (rounded edges, exact outside).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs_planner.world import kernels, sdf
from gcs_planner.world.grid import BucketGrid
from gcs_planner.world.model import Building, NoFlyZone, WindZone

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

KIND_BOX, KIND_POLYGON, KIND_CIRCLE = 0, 1, 2
_FAR_M = 1e12  # where the padding dummy prism lives: never within any radius
_CHUNK = 32768  # most points per vectorised pass
USE_KERNELS = True  # box and circle sets query through ``kernels``; False: numpy (the reference)
_PAIRS_PER_PASS = 1 << 18  # most (point, candidate) pairs per pass: bounds the temporaries
_FIRST_RING_M = 16.0  # smallest radius of signed_distance's expanding search
_SEGMENT_TOL_M = 0.04  # branch-and-bound tolerance, below the promised 0.05 m


class PrismSet:
    """An immutable set of vertical prisms with indexed distance queries (see module docstring)."""

    def __init__(
        self,
        kinds: Sequence[int],
        boxes: ArrayLike,
        polygons: Sequence[FloatArray | None],
        circles: ArrayLike,
        *,
        inflate_m: float = 0.0,
        cell_m: float | None = None,
    ) -> None:
        """Low level: ``boxes`` (n, 6) rows ``cx, cy, hx, hy, floor, ceiling`` (footprint bounding
        boxes), ``polygons[i]`` the (V, 2) footprint of polygon prisms, ``circles`` (n, 3) rows
        ``cx, cy, r`` of circle prisms. Prefer the ``from_*`` constructors."""
        self.n = len(kinds)
        self.inflate_m = float(inflate_m)
        self._cell_m = cell_m
        dummy = np.array([[_FAR_M, _FAR_M, 0.0, 0.0, 0.0, 0.0]])
        box = np.asarray(boxes, dtype=float).reshape(self.n, 6)
        self._box = np.ascontiguousarray(np.concatenate([box, dummy]))
        self._kind = np.concatenate([np.asarray(kinds, dtype=np.int8), [KIND_BOX]]).astype(np.int8)
        self._circle = np.concatenate(
            [np.asarray(circles, dtype=float).reshape(self.n, 3), [[0, 0, 0]]]
        )
        # Polygons are padded per bucket of edge counts (4, 8, 16, ...) so that one detailed
        # footprint does not make every polygon test pay for its edges.
        self._poly_bucket = np.full(self.n + 1, -1, dtype=np.intp)
        self._poly_row = np.full(self.n + 1, -1, dtype=np.intp)
        self._buckets: list[tuple[FloatArray, FloatArray, FloatArray]] = []
        poly_ids = [int(i) for i in np.flatnonzero(self._kind[: self.n] == KIND_POLYGON)]
        footprints = {i: np.asarray(polygons[i], dtype=float).reshape(-1, 2) for i in poly_ids}
        sizes = {i: len(footprints[i]) for i in poly_ids}
        width = {i: max(4, 1 << (sizes[i] - 1).bit_length()) for i in poly_ids}
        for bucket, e in enumerate(sorted(set(width.values()))):
            members = [i for i in poly_ids if width[i] == e]
            va = np.zeros((len(members), e, 2))
            ve = np.zeros((len(members), e, 2))
            for row, i in enumerate(members):
                v = footprints[i]
                va[row] = v[0]  # padding: degenerate edges sitting on the first vertex
                va[row, : len(v)] = v
                ve[row, : len(v)] = np.roll(v, -1, axis=0) - v
                self._poly_bucket[i], self._poly_row[i] = bucket, row
            len2 = np.einsum("ijk,ijk->ij", ve, ve)
            vinv = np.where(len2 > 0, 1.0 / np.where(len2 > 0, len2, 1.0), 0.0)
            self._buckets.append((va, ve, vinv))
        self._needs_refine = bool((self._kind[: self.n] != KIND_BOX).any())
        self._has_polygons = bool((self._kind[: self.n] == KIND_POLYGON).any())

        self._grids: dict[float, BucketGrid] = {}
        ext = np.maximum(self._box[: self.n, 2], self._box[: self.n, 3]) * 2
        self._typical_m = float(np.median(ext)) if self.n else 10.0

    # ---- constructors -------------------------------------------------------------------------

    @classmethod
    def from_polygons(
        cls,
        polygons: Iterable[ArrayLike],
        floors_m: ArrayLike,
        ceilings_m: ArrayLike,
        *,
        inflate_m: float = 0.0,
        cell_m: float | None = None,
    ) -> PrismSet:
        """Polygon prisms; footprints that fill their bounding box are stored as boxes (fast path)."""
        polys = [np.asarray(p, dtype=float).reshape(-1, 2) for p in polygons]
        n = len(polys)
        boxes = np.zeros((n, 6))
        boxes[:, 4] = np.broadcast_to(np.asarray(floors_m, dtype=float), (n,))
        boxes[:, 5] = np.broadcast_to(np.asarray(ceilings_m, dtype=float), (n,))
        kinds = np.full(n, KIND_POLYGON, dtype=np.int8)
        by_size: dict[int, list[int]] = {}
        for i, p in enumerate(polys):
            by_size.setdefault(len(p), []).append(i)
        for idx in by_size.values():  # vectorised per vertex count: cities have few distinct ones
            v = np.stack([polys[i] for i in idx])
            lo, hi = v.min(axis=1), v.max(axis=1)
            boxes[idx, :2] = (lo + hi) / 2
            boxes[idx, 2:4] = (hi - lo) / 2
            x, y = v[..., 0], v[..., 1]
            area = (
                np.abs(np.sum(x * np.roll(y, -1, axis=1) - y * np.roll(x, -1, axis=1), axis=1)) / 2
            )
            box_area = np.prod(hi - lo, axis=1)
            # a footprint as large as its bounding box is that box: exact on the fast path
            kinds[idx] = np.where(
                np.abs(area - box_area) <= 1e-9 * np.maximum(box_area, 1.0), KIND_BOX, KIND_POLYGON
            )
        circles = np.zeros((n, 3))
        return cls(kinds.tolist(), boxes, polys, circles, inflate_m=inflate_m, cell_m=cell_m)

    @classmethod
    def from_buildings(
        cls, buildings: Iterable[Building], *, inflate_m: float = 0.0, cell_m: float | None = None
    ) -> PrismSet:
        """Buildings as prisms from the ground (floor 0) to their roof."""
        bs = tuple(buildings)
        return cls.from_polygons(
            [b.footprint_m for b in bs],
            0.0,
            [b.height_m for b in bs],
            inflate_m=inflate_m,
            cell_m=cell_m,
        )

    @classmethod
    def from_circles(
        cls,
        centers_m: ArrayLike,
        radii_m: ArrayLike,
        floors_m: ArrayLike,
        ceilings_m: ArrayLike,
        *,
        inflate_m: float = 0.0,
        cell_m: float | None = None,
    ) -> PrismSet:
        c = np.asarray(centers_m, dtype=float).reshape(-1, 2)
        n = len(c)
        r = np.broadcast_to(np.asarray(radii_m, dtype=float), (n,))
        f = np.broadcast_to(np.asarray(floors_m, dtype=float), (n,))
        h = np.broadcast_to(np.asarray(ceilings_m, dtype=float), (n,))
        boxes = np.stack([c[:, 0], c[:, 1], r, r, f, h], axis=-1)
        circles = np.stack([c[:, 0], c[:, 1], r], axis=-1)
        return cls(
            [KIND_CIRCLE] * n, boxes, [None] * n, circles, inflate_m=inflate_m, cell_m=cell_m
        )

    @classmethod
    def from_wind_zones(cls, zones: Iterable[WindZone]) -> PrismSet:
        """Wind zones as circle prisms between their floor and ceiling (no safety margin added)."""
        zs = tuple(zones)
        return cls.from_circles(
            [z.center_m for z in zs],
            [z.radius_m for z in zs],
            [z.floor_m for z in zs],
            [z.ceiling_m for z in zs],
        )

    @classmethod
    def from_no_fly_zones(cls, zones: Iterable[NoFlyZone], *, inflate_m: float = 0.0) -> PrismSet:
        """No-fly zones (polygons or exact circles) between their floor and ceiling."""
        zs = tuple(zones)
        polys = PrismSet.from_polygons(
            [z.polygon_m if z.polygon_m is not None else np.zeros((3, 2)) for z in zs],
            [z.floor_m for z in zs],
            [z.ceiling_m for z in zs],
        )
        kinds = polys._kind[:-1].copy()
        boxes = polys._box[:-1].copy()
        circles = np.zeros((len(zs), 3))
        polygons: list[FloatArray | None] = []
        for i, z in enumerate(zs):
            if z.is_circle:
                assert z.center_m is not None and z.radius_m is not None
                cx, cy = (float(v) for v in z.center_m)
                r = float(z.radius_m)
                kinds[i] = KIND_CIRCLE
                boxes[i, :4] = (cx, cy, r, r)
                circles[i] = (cx, cy, r)
                polygons.append(None)
            else:
                polygons.append(np.asarray(z.polygon_m, dtype=float))
        return cls(kinds.tolist(), boxes, polygons, circles, inflate_m=inflate_m)

    # ---- index --------------------------------------------------------------------------------

    def _grid(self, radius_m: float) -> BucketGrid:
        """The cached grid whose cells list every prism within ``radius_m`` (internal units)."""
        key = round(float(radius_m), 6)
        grid = self._grids.get(key)
        if grid is None:
            r = max(key, 0.0) + 1e-6  # covers radii that round down to this key
            b = self._box[: self.n]
            cell = self._cell_m or max(0.5 * self._typical_m, 0.5 * r, 1.0)
            grid = BucketGrid.build(b[:, :2] - b[:, 2:4], b[:, :2] + b[:, 2:4], r, cell, self.n)
            self._grids[key] = grid
        return grid

    def _rings(self, cap: float) -> list[tuple[NDArray[np.int32], FloatArray]]:
        """``signed_distance``'s expanding radii up to ``cap``, each with its grid's table and
        ``(x0, y0, cell_m, nx, ny, radius)``: what the compiled segment query reads."""
        out = []
        r = min(cap, max(_FIRST_RING_M, self._typical_m))
        while True:
            g = self._grid(r + self.inflate_m)
            out.append((g.table, np.array([g.x0, g.y0, g.cell_m, g.nx, g.ny, r], dtype=float)))
            if r >= cap or len(out) > 2:
                return out
            r = min(4.0 * r, cap)

    # ---- kernels ------------------------------------------------------------------------------

    @property
    def _compiled(self) -> bool:
        """Only boxes and circles (and a plain ``PrismSet``, not a subclass with its own
        kernels): the queries run compiled (``kernels``, the same values; circles take the
        ``*_prisms`` kernels); ``USE_KERNELS = False`` keeps numpy (the reference the kernels
        are tested against)."""
        return USE_KERNELS and type(self) is PrismSet and not self._has_polygons

    def _kernel_min_sd(self, q: FloatArray, grid: BucketGrid, threshold: float) -> FloatArray:
        """``_pair_sd(q, candidates, threshold).min(axis=1)`` compiled (inf where a point has
        no candidate, where the numpy path reads the far dummy: both are far)."""
        q = np.ascontiguousarray(q)
        if self._needs_refine:  # circles among the boxes
            return kernels.min_sd_prisms(  # type: ignore[no-any-return]
                q,
                grid.table,
                grid.x0,
                grid.y0,
                grid.cell_m,
                grid.nx,
                grid.ny,
                self._box,
                self._kind,
                self._circle,
                self.n,
                float(threshold),
            )
        return kernels.min_sd(  # type: ignore[no-any-return]
            q, grid.table, grid.x0, grid.y0, grid.cell_m, grid.nx, grid.ny, self._box, self.n
        )

    def _pair_sd(self, p: FloatArray, ids: NDArray[np.int32], threshold: float) -> FloatArray:
        """Signed distances (internal: not deflated) between points ``p`` (N, 3) and candidate ids
        (N, K); exact where below ``threshold``, a lower bound (>= threshold) elsewhere."""
        b = self._box[ids]
        x, y, z = p[:, 0:1], p[:, 1:2], p[:, 2:3]
        dv = sdf.vertical_sd(z, b[..., 4], b[..., 5])
        d = sdf.combine_3d(sdf.box_sd(x, y, b[..., 0], b[..., 1], b[..., 2], b[..., 3]), dv)
        if self._needs_refine:
            refine = (d < threshold) & (self._kind[ids] != KIND_BOX)
            if refine.any():
                ri, rk = np.nonzero(refine)
                pid = ids[ri, rk]
                px, py = p[ri, 0], p[ri, 1]
                dh = np.empty(pid.size)
                circ = self._kind[pid] == KIND_CIRCLE
                if circ.any():
                    c = self._circle[pid[circ]]
                    dh[circ] = sdf.circle_sd(px[circ], py[circ], c[:, 0], c[:, 1], c[:, 2])
                bucket = self._poly_bucket[pid]
                for k, (va, ve, vinv) in enumerate(self._buckets):
                    sel = np.flatnonzero(bucket == k)
                    if sel.size:
                        row = self._poly_row[pid[sel]]
                        dh[sel] = sdf.polygon_sd(px[sel], py[sel], va[row], ve[row], vinv[row])
                d[ri, rk] = sdf.combine_3d(dh, dv[ri, rk])
        return d

    @staticmethod
    def _slices(n_points: int, grid: BucketGrid) -> list[slice]:
        """Slices of one vectorised pass each, sized so that the (chunk, Kmax, 6) gathers stay a
        few MB whatever the query radius."""
        step = int(min(max(_PAIRS_PER_PASS // grid.kmax, 64), _CHUNK))
        return [slice(i, min(i + step, n_points)) for i in range(0, n_points, step)]

    # ---- queries ------------------------------------------------------------------------------

    def signed_distance(self, points_m: ArrayLike, max_distance_m: float) -> FloatArray:
        """Signed distance ``(...)`` from points ``(..., 3)`` to the nearest prism, capped at
        ``max_distance_m`` (anything farther reads as ``max_distance_m``).

        Large caps are answered ring by ring: a pass with a small radius settles every point
        that has a prism that close, and only the others go on to a 4x larger radius, so a big
        cap costs little where the city is dense."""
        shape = np.shape(points_m)[:-1]
        cap = float(max_distance_m)
        if self.n == 0:
            return np.full(shape, cap)
        p = np.asarray(points_m, dtype=float).reshape(-1, 3)
        out = np.full(len(p), cap)
        todo = np.arange(len(p))
        r = min(cap, max(_FIRST_RING_M, self._typical_m))
        while todo.size:
            grid = self._grid(r + self.inflate_m)
            settled = []
            if self._compiled:
                q = p[todo]
                d = self._kernel_min_sd(q, grid, r + self.inflate_m) - self.inflate_m
                near = d < r
                out[todo[near]] = d[near]
                if r >= cap:
                    break
                todo = todo[~near]
                r = min(4.0 * r, cap)
                continue
            for s in self._slices(todo.size, grid):
                q = p[todo[s]]
                ids = grid.candidates(q[:, 0], q[:, 1])
                d = self._pair_sd(q, ids, r + self.inflate_m).min(axis=1) - self.inflate_m
                near = d < r
                out[todo[s][near]] = d[near]
                settled.append(near)
            if r >= cap:
                break
            todo = todo[~np.concatenate(settled)]
            r = min(4.0 * r, cap)
        return np.minimum(out, cap).reshape(shape)

    def may_be_within(self, points_m: ArrayLike, distance_m: float) -> NDArray[np.bool_]:
        """Per point ``(...)``: it lies within ``distance_m`` (plus the inflation) of some
        prism's bounding box, closed; False proves its signed distance is more than
        ``distance_m`` (a prism lies inside its box, the same floor and ceiling). One pass per
        prism: for the few zones of a world, not for its buildings."""
        shape = np.shape(points_m)[:-1]
        p = np.asarray(points_m, dtype=float).reshape(-1, 3)
        out = np.zeros(len(p), dtype=bool)
        r = float(distance_m) + self.inflate_m
        for cx, cy, hx, hy, lo, hi in self._box[: self.n]:
            out |= (
                (np.abs(p[:, 0] - cx) <= hx + r)
                & (np.abs(p[:, 1] - cy) <= hy + r)
                & (p[:, 2] >= lo - r)
                & (p[:, 2] <= hi + r)
            )
        return out.reshape(shape)

    def boxes_within(self, distance_m: float) -> FloatArray:
        """(n, 6): each prism's bounding box grown by ``distance_m`` (plus the inflation), as
        ``x_lo, x_hi, y_lo, y_hi, z_lo, z_hi``: a point outside all of them is farther than
        ``distance_m`` from every prism (``may_be_within``'s test, for callers that can turn
        the boxes into index ranges of a regular grid instead of testing every point)."""
        b = self._box[: self.n]
        r = float(distance_m) + self.inflate_m
        return np.stack(
            [
                b[:, 0] - b[:, 2] - r,
                b[:, 0] + b[:, 2] + r,
                b[:, 1] - b[:, 3] - r,
                b[:, 1] + b[:, 3] + r,
                b[:, 4] - r,
                b[:, 5] + r,
            ],
            axis=1,
        )

    def penetration(self, points_m: ArrayLike) -> FloatArray:
        """Depth ``(...) >= 0`` of points ``(..., 3)`` inside any prism (0 outside)."""
        return np.maximum(-self.signed_distance(points_m, 0.0), 0.0)

    def near_pairs(
        self, points_m: ArrayLike, radius_m: float
    ) -> tuple[IntArray, IntArray, FloatArray]:
        """All (point, prism) pairs with signed distance below ``radius_m``: ``(idx_point (K,),
        idx_prism (K,), dist (K,))``, sorted by point."""
        if self.n == 0 or np.size(points_m) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
        r = float(radius_m) + self.inflate_m
        grid = self._grid(r)
        p = np.asarray(points_m, dtype=float).reshape(-1, 3)
        if self._compiled and self._needs_refine:  # circles among the boxes
            g = self._kernel_grid(grid)
            return kernels.near_pairs_prisms(  # type: ignore[no-any-return,call-arg]
                np.ascontiguousarray(p), *g[:-1], self._kind, self._circle, g[-1], r,
                float(self.inflate_m),
            )  # fmt: skip
        if self._compiled:
            return kernels.near_pairs(  # type: ignore[no-any-return,call-arg]
                np.ascontiguousarray(p), *self._kernel_grid(grid), r, float(self.inflate_m)
            )
        pts, prs, ds = [], [], []
        for s in self._slices(len(p), grid):
            ids = grid.candidates(p[s, 0], p[s, 1])
            d = self._pair_sd(p[s], ids, r)
            i, k = np.nonzero(d < r)
            pts.append(i + s.start)
            prs.append(ids[i, k])
            ds.append(d[i, k] - self.inflate_m)
        return (
            np.concatenate(pts).astype(np.int64),
            np.concatenate(prs).astype(np.int64),
            np.concatenate(ds),
        )

    def near_pairs_below(
        self,
        points_m: ArrayLike,
        radius_m: float,
        top_m: NDArray[np.float32],
        origin_m: tuple[float, float],
        cell_m: float,
    ) -> tuple[IntArray, IntArray, FloatArray] | None:
        """``near_pairs`` of only the points below ``top_m + radius_m`` of a raster of roof
        heights (cells of ``cell_m`` from ``origin_m``; points outside it are dropped too), with
        the point indices into ``points_m``: one compiled pass (None when this set's queries are
        not compiled, or has circles: the caller filters, then asks ``near_pairs``)."""
        if not self._compiled or self._needs_refine:
            return None
        if self.n == 0 or np.size(points_m) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
        r = float(radius_m) + self.inflate_m
        grid = self._grid(r)
        p = np.asarray(points_m, dtype=float).reshape(-1, 3)
        raster = (top_m, float(origin_m[0]), float(origin_m[1]), float(cell_m), float(radius_m))
        return kernels.near_pairs_below(  # type: ignore[no-any-return,call-arg]
            np.ascontiguousarray(p), *raster, *self._kernel_grid(grid), r, float(self.inflate_m)
        )

    def _kernel_grid(self, grid: BucketGrid) -> tuple[Any, ...]:
        """The bucket grid and the boxes as the pair kernels take them (table, x0, y0, cell,
        nx, ny, boxes, the padding id)."""
        return (grid.table, grid.x0, grid.y0, grid.cell_m, grid.nx, grid.ny, self._box, self.n)

    def path_obstacle_distances(
        self, paths_m: ArrayLike, radius_m: float
    ) -> tuple[IntArray, IntArray, FloatArray]:
        """Per path and per prism within ``radius_m`` of it, the minimum signed distance over the
        path's samples: ``(path_idx (K,), prism_idx (K,), min_dist (K,))`` for paths (P, S, 3),
        sorted by path then prism. ``min_dist`` is the paper's ``l_i`` (eqs. 9-10)."""
        paths = np.asarray(paths_m, dtype=float)
        n_samples = paths.shape[1]
        pt, prism, d = self.near_pairs(paths.reshape(-1, 3), radius_m)
        key = (pt // max(n_samples, 1)) * self.n + prism
        if key.size == 0:
            return key, key.copy(), d
        # sorting the K pairs beats a dense (paths x prisms) scratch array: K << P * n
        order = np.argsort(key)
        key, d = key[order], d[order]
        start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        uk = key[start]
        return uk // self.n, uk % self.n, np.minimum.reduceat(d, start)

    def samples_below(
        self,
        a_m: ArrayLike,
        b_m: ArrayLike,
        n_int: IntArray,
        every: int,
        max_distance_m: float,
        threshold_m: float,
    ) -> NDArray[np.bool_]:
        """Per segment ``a -> b`` ((M, 3) each), whether one of the points ``a + (j / n_int)
        (b - a)`` for ``j = 0, every, 2 every, ...`` up to ``n_int`` (M,) has a signed distance
        (capped at ``max_distance_m``) below ``threshold_m``: a cheap rejection test before
        the full ``segment_clearance``. Compiled for box prisms (each segment's points read
        until one is below: the same booleans)."""
        a = np.asarray(a_m, dtype=float).reshape(-1, 3)
        b = np.asarray(b_m, dtype=float).reshape(-1, 3)
        n_int = np.asarray(n_int, dtype=np.int64)
        cap = float(max_distance_m)
        if self._compiled and not self._needs_refine and self.n and len(a):
            rings = self._rings(cap)
            if len(rings) <= 2:
                (g1, f1), (g2, f2) = rings[0], rings[-1]
                return kernels.samples_below(  # type: ignore[no-any-return]
                    np.ascontiguousarray(a),
                    np.ascontiguousarray(b),
                    n_int,
                    int(every),
                    cap,
                    g1,
                    f1,
                    g2,
                    f2,
                    len(rings),
                    self._box,
                    self.n,
                    self.inflate_m,
                    float(threshold_m),
                )
        m = n_int // every + 1  # points j = 0, every, 2 every, ... of each leg's n_int + 1
        seg = np.repeat(np.arange(len(a)), m)
        j = every * (np.arange(seg.size) - np.repeat(np.cumsum(m) - m, m))
        t = j / n_int[seg]
        d = self.signed_distance(a[seg] + t[:, None] * (b - a)[seg], cap)
        return np.asarray(np.bincount(seg, weights=d < threshold_m, minlength=len(a)) > 0)

    def segment_clearance(
        self,
        a_m: ArrayLike,
        b_m: ArrayLike,
        max_distance_m: float,
        *,
        stop: Callable[[FloatArray], NDArray[np.bool_]] | None = None,
        settle_m: float | None = None,
        stop_below: tuple[float, float] | None = None,
    ) -> FloatArray:
        """Minimum signed distance along each straight segment ``a -> b`` ((M, 3) each), capped at
        ``max_distance_m``. Never above the true minimum by more than 0.05 m.

        Branch and bound on the 1-Lipschitz signed distance: an interval of length ``h`` whose end
        values are ``d0, d1`` cannot dip below ``(d0 + d1 - h) / 2``; intervals that could still
        beat the best sample by more than the tolerance are halved until none remain.

        ``stop`` (for boolean tests): a predicate on the segments' current best values, true
        for those that need no refinement any more; it must stay true as a value decreases
        (e.g. ``best - req < -tol``). Those segments then return an upper bound of their minimum
        for which the predicate holds, so the test reads the same as on the full minimum.
        ``settle_m`` (for tests ``minimum >= t``, with ``settle_m`` a micrometre or so above t):
        intervals whose bound is already at least ``settle_m`` are not refined; the value
        returned may then exceed the minimum, but only where both are at least t.
        ``stop_below = (req, tol)``: ``stop`` as ``best - req < -tol`` (the form the compiled
        path takes; give one of the two).
        """
        a = np.asarray(a_m, dtype=float).reshape(-1, 3)
        b = np.asarray(b_m, dtype=float).reshape(-1, 3)
        cap = float(max_distance_m)
        seg_len = np.linalg.norm(b - a, axis=1)
        # Initial samples every `step`, evaluated with an internal cap of `cap + step`: an interval
        # whose ends both read that internal cap has a bound >= cap and is done in one pass.
        step = min(max(cap, 2.0), 50.0)
        inner = cap + step
        n_int = np.maximum(np.ceil(seg_len / step).astype(np.int64), 1)
        if stop is None and self._compiled and self.n and len(a):
            rings = self._rings(inner)
            if len(rings) <= 2:
                (g1, f1), (g2, f2) = rings[0], rings[-1]
                prisms: tuple[Any, ...] = (self._box,)
                fn: Any = kernels.segment_clearance
                if self._needs_refine:  # circles among the boxes
                    prisms = (self._box, self._kind, self._circle)
                    fn = kernels.segment_clearance_prisms
                return fn(  # type: ignore[no-any-return]
                    np.ascontiguousarray(a),
                    np.ascontiguousarray(b),
                    seg_len,
                    n_int,
                    cap,
                    inner,
                    g1,
                    f1,
                    g2,
                    f2,
                    len(rings),
                    *prisms,
                    self.n,
                    self.inflate_m,
                    _SEGMENT_TOL_M,
                    stop_below is not None,
                    *(stop_below or (0.0, 0.0)),
                    settle_m is not None,
                    0.0 if settle_m is None else float(settle_m),
                )
        if stop_below is not None:
            req, tol = stop_below

            def stop(best: FloatArray) -> NDArray[np.bool_]:
                return np.asarray(best - req < -tol)

        # the n + 1 sample points of each segment once: interval j's right end (j + 1) / n is
        # interval j + 1's left end, the same point (bit for bit) and so the same distance
        n_pt = n_int + 1
        pseg = np.repeat(np.arange(len(a)), n_pt)
        first = np.cumsum(n_pt) - n_pt
        k = np.arange(pseg.size) - np.repeat(first, n_pt)
        tk = k / n_int[pseg]
        dk = self.signed_distance(a[pseg] + tk[:, None] * (b - a)[pseg], inner)
        left = np.flatnonzero(k < n_int[pseg])  # every point but each segment's last
        seg = pseg[left]
        t0, t1 = tk[left], tk[left + 1]
        d0, d1 = dk[left], dk[left + 1]
        best = np.full(len(a), cap)
        np.minimum.at(best, seg, np.minimum(d0, d1))
        while seg.size:
            h = (t1 - t0) * seg_len[seg]
            keep = (d0 + d1 - h) / 2.0 < best[seg] - _SEGMENT_TOL_M
            if stop is not None:
                keep &= ~stop(best)[seg]
            if settle_m is not None:
                keep &= (d0 + d1 - h) / 2.0 < settle_m
            seg, t0, t1, d0, d1 = seg[keep], t0[keep], t1[keep], d0[keep], d1[keep]
            if not seg.size:
                break
            tm = (t0 + t1) / 2.0
            dm = self.signed_distance(a[seg] + tm[:, None] * (b - a)[seg], inner)
            np.minimum.at(best, seg, dm)
            seg = np.concatenate([seg, seg])
            t0, t1 = np.concatenate([t0, tm]), np.concatenate([tm, t1])
            d0, d1 = np.concatenate([d0, dm]), np.concatenate([dm, d1])
        return best

    def polyline_penetration(self, points_m: ArrayLike) -> float:
        """Largest penetration depth along a polyline ``(S, 3)`` (0 if it stays outside)."""
        p = np.asarray(points_m, dtype=float).reshape(-1, 3)
        if len(p) < 2:
            return float(self.penetration(p).max(initial=0.0))
        return float(max(-self.segment_clearance(p[:-1], p[1:], 0.0).min(), 0.0))
