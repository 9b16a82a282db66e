"""PURE exact clearance against buildings as triangle meshes (python-fcl BVHs): true shapes.

A city mesh keeps what prisms lose: a bridge deck leaves the air beneath it open, an overhang or a
tapered tower is where its triangles are. ``MeshWorld`` holds one body (vertices, triangles; ENU
metres, z up) per building and answers the queries the planner asks of a ``PrismSet``, with the
same meaning, so it can stand wherever a ``PrismSet`` of buildings does:

- ``segment_distance_m`` / ``segment_clearance``: the distance from a straight leg to the nearest
  triangle. The leg is handed to fcl as a degenerate triangle (a, b, b) in a BVH of its own, so
  fcl's BVH-BVH distance runs its closed-form triangle-triangle distance on the candidate pairs:
  exact (tested against a brute force). Minus a radius r it is the swept-sphere (capsule) test
  of a vehicle of that radius. Not fcl's ``Capsule``: its GJK distance to a mesh came out up to
  1.9 m too large when a leg's midpoint lay over a triangle edge (a leg across a roof diagonal),
  and ``continuousCollide`` of a moving sphere against a BVH crashes python-fcl 0.7.
- ``signed_distance`` / ``near_pairs`` (points, per body; the planner's sampled cost, slack
  field and corridor grid): exact point-triangle distances, in numpy closed form over every
  triangle of bodies of up to 256 triangles (vectorised, padded per size like the prism set's
  polygons), fcl's sphere-BVH distance (radius 0) for larger bodies; negative inside.

"Inside" is decided by a vertical ray: a point is inside a watertight body when the up- and
down-facing triangles above it do not cancel (half-open edge rules, so a ray through a shared edge
counts once). Bodies that are not watertight (a ground plane, a facade) have no inside: their
distance is never negative. A leg that touches a surface has clearance <= 0, its depth estimated
from samples; a leg wholly inside a body reads minus its distance to the surface.

Every body's axis-aligned bounding box is a ``PrismSet`` box (the index), and the box's signed
distance is a lower bound of the body's: the prism set's grid and ring search find the candidate
bodies, and only the pairs the bound cannot rule out get the exact distance. Legs ask the merged
BVH of all bodies, once per leg the boxes do not put beyond the cap.

``building_obstacles`` picks the fast path: a ``PrismSet`` when every building is a prism, a
``MeshWorld`` as soon as one has a true shape (``Building.solid``). Prism buildings in such a
world keep the prism kernels for points (the same values, at the prism set's cost per pair); for
legs they are their extrusion's triangles in the merged BVH.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence

import fcl
import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from gcs_planner.world.model import Building, Solid
from gcs_planner.world.query import KIND_BOX, PrismSet

FloatArray = NDArray[np.float64]

_RAY_PAIRS = 1 << 21  # most (point, triangle) pairs per vectorised inside test
_VECTOR_TRIS = 256  # bodies of at most this many triangles get numpy point distances, not fcl
_TRI_PAIRS = 1 << 17  # most (point, triangle) pairs per vectorised distance pass
_SAMPLE_M = 0.5  # spacing of the samples that estimate the depth of a leg through a body
_CONTACT_M = 1e-6  # a leg touching a surface reads at most minus this


def _bvh(vertices: FloatArray, faces: NDArray[np.int64]) -> fcl.CollisionObject:
    model = fcl.BVHModel()
    model.beginModel(len(vertices), len(faces))
    model.addSubModel(np.ascontiguousarray(vertices, float), np.ascontiguousarray(faces, np.int32))
    model.endModel()
    return fcl.CollisionObject(model, fcl.Transform())


def _segment_object(a: FloatArray, b: FloatArray) -> fcl.CollisionObject:
    """The leg ``a -> b`` as a degenerate triangle (a, b, b) in a one-triangle BVH: fcl's
    mesh-mesh distance is then the closed-form triangle-triangle distance of each pair, exact."""
    return _bvh(np.stack([a, b, b]), np.array([[0, 1, 2]]))


def _fcl_distance(query: fcl.CollisionObject, target: fcl.CollisionObject) -> float:
    """fcl's distance between two objects: 0 or less (fcl reports -1) when they touch."""
    return float(fcl.distance(query, target, fcl.DistanceRequest(), fcl.DistanceResult()))


def _closed(n_vertices: int, faces: NDArray[np.int64]) -> bool:
    """Whether triangles over shared vertex indices close a consistently oriented surface: each
    directed edge occurs once and its reverse once (so every edge joins exactly two faces)."""
    if len(faces) < 4:
        return False
    a = faces.reshape(-1)
    b = np.roll(faces, -1, axis=1).reshape(-1)
    fwd = a.astype(np.int64) * n_vertices + b
    if np.unique(fwd).size != fwd.size:
        return False
    return bool(np.isin(b.astype(np.int64) * n_vertices + a, fwd).all())


class _VerticalRays:
    """The non-vertical triangles of one closed body, arranged for the vertical-ray inside test."""

    def __init__(self, vertices: FloatArray, faces: NDArray[np.int64]) -> None:
        tri = vertices[faces]  # (F, 3, 3)
        e1, e2 = tri[:, 1, :2] - tri[:, 0, :2], tri[:, 2, :2] - tri[:, 0, :2]
        area2 = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        keep = area2 != 0.0
        tri, area2 = tri[keep], area2[keep]
        self.facing = np.sign(area2)  # +1 up-facing, -1 down-facing (for outward normals)
        cw = area2 < 0
        tri[cw] = tri[cw][:, [0, 2, 1]]  # every projection counter-clockwise
        self.xy = tri[..., :2]  # (F, 3, 2)
        self.z = tri[..., 2]  # (F, 3)

    def inside(self, points: FloatArray) -> NDArray[np.bool_]:
        """Whether each point (N, 3) is inside: the signed count of triangles the upward ray
        from it crosses is odd-signed (+1 or -1) for inside, 0 outside."""
        n_f = len(self.facing)
        out = np.zeros(len(points), dtype=bool)
        if not n_f or not len(points):
            return out
        step = max(1, _RAY_PAIRS // n_f)
        for s in range(0, len(points), step):
            p = points[s : s + step]
            px, py, pz = p[:, None, 0], p[:, None, 1], p[:, None, 2]
            w = []
            covered = np.ones((len(p), n_f), dtype=bool)
            for i in range(3):
                a, b = self.xy[:, (i + 1) % 3], self.xy[:, (i + 2) % 3]  # edge opposite vertex i
                # evaluate from the lexicographically smaller end, so the two triangles sharing
                # an edge compute the same number (negated): a ray through it counts once
                swap = (a[:, 0] > b[:, 0]) | ((a[:, 0] == b[:, 0]) & (a[:, 1] > b[:, 1]))
                lo = np.where(swap[:, None], b, a)
                hi = np.where(swap[:, None], a, b)
                sgn = np.where(swap, -1.0, 1.0)
                wi = sgn * (
                    (hi[:, 0] - lo[:, 0]) * (py - lo[:, 1])
                    - (hi[:, 1] - lo[:, 1]) * (px - lo[:, 0])
                )
                dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
                owns = (dy > 0) | ((dy == 0) & (dx < 0))  # top-left rule: one side owns the edge
                covered &= (wi > 0) | ((wi == 0) & owns)
                w.append(wi)
            total = w[0] + w[1] + w[2]
            z_hit = (w[0] * self.z[:, 0] + w[1] * self.z[:, 1] + w[2] * self.z[:, 2]) / np.where(
                total != 0, total, 1.0
            )
            crossing = covered & (z_hit > pz)
            out[s : s + step] = (crossing * self.facing).sum(axis=1) != 0
        return out


class _Triangles:
    """Bodies of few triangles, padded to one width, for vectorised exact point distances."""

    def __init__(self, tris: Sequence[FloatArray], width: int) -> None:
        t = np.empty((len(tris), width, 3, 3))
        for row, tri in enumerate(tris):
            t[row] = tri[0]  # padding: copies of the first triangle change no minimum
            t[row, : len(tri)] = tri
        self.t = t  # (B, W, 3 vertices, 3)
        self.e = np.roll(t, -1, axis=2) - t  # edge i from vertex i to i + 1
        len2 = np.einsum("bwik,bwik->bwi", self.e, self.e)
        self.einv = np.where(len2 > 0, 1.0 / np.where(len2 > 0, len2, 1.0), 0.0)
        n = np.cross(self.e[:, :, 0], self.e[:, :, 1])
        nn = np.linalg.norm(n, axis=-1)
        self.flat = nn > 1e-12 * np.maximum(len2.max(axis=-1), 1e-300)  # has an area
        self.n = n / np.where(self.flat, nn, 1.0)[..., None]
        self.m = np.cross(self.n[:, :, None, :], self.e)  # in-plane edge normals, pointing in

    def distance(self, p: FloatArray, row: NDArray[np.intp]) -> FloatArray:
        """Unsigned distance from points (K, 3) to the triangles of their bodies ``row`` (K,):
        the plane distance where the foot falls inside a triangle, else the nearest edge."""
        d = p[:, None, None, :] - self.t[row]  # (K, W, 3, 3): from each vertex
        h = np.einsum("kwj,kwj->kw", d[:, :, 0], self.n[row])
        inside = self.flat[row] & np.all(np.einsum("kwij,kwij->kwi", d, self.m[row]) >= 0, -1)
        e = self.e[row]
        t = np.clip(np.einsum("kwij,kwij->kwi", d, e) * self.einv[row], 0.0, 1.0)
        r = d - t[..., None] * e
        edge = np.sqrt(np.einsum("kwij,kwij->kwi", r, r).min(axis=-1))
        return np.where(inside, np.abs(h), edge).min(axis=1)


class MeshWorld(PrismSet):
    """Buildings as triangle bodies with exact fcl distance queries (see module docstring)."""

    def __init__(
        self,
        bodies: Sequence[tuple[ArrayLike, ArrayLike]],
        *,
        prisms: Sequence[Building | None] | None = None,
        inflate_m: float = 0.0,
        cell_m: float | None = None,
    ) -> None:
        """``bodies``: per building, vertices (V, 3) in ENU metres and triangles (F, 3);
        ``prisms[i]``, when given, says body i is exactly that building's extruded footprint:
        its point distances then take the prism kernels (same values, the prism set's speed).
        ``inflate_m`` grows every body by a ball of that radius (distances read that much less)."""
        verts = [np.asarray(v, dtype=float).reshape(-1, 3) for v, _ in bodies]
        faces = [np.asarray(f, dtype=np.int64).reshape(-1, 3) for _, f in bodies]
        n = len(verts)
        boxes = np.zeros((n, 6))
        for i, v in enumerate(verts):
            lo, hi = v.min(axis=0), v.max(axis=0)
            boxes[i] = [*(lo[:2] + hi[:2]) / 2, *(hi[:2] - lo[:2]) / 2, lo[2], hi[2]]
        kinds = np.full(n, KIND_BOX, dtype=np.int8)
        polygons: list[FloatArray | None] = [None] * n
        exact = np.zeros(n + 1, dtype=bool)  # body i measured by the prism kernels
        given = [(i, b) for i, b in enumerate(prisms or ()) if b is not None]
        if given:
            idx = [i for i, _ in given]
            fp = [np.asarray(b.footprint_m, dtype=float) for _, b in given]
            ps = PrismSet.from_polygons(fp, 0.0, [b.height_m for _, b in given])
            kinds[idx] = ps._kind[:-1]
            boxes[idx] = ps._box[:-1]
            for i, f in zip(idx, fp, strict=True):
                polygons[i] = f
            exact[idx] = True
        super().__init__(
            kinds.tolist(), boxes, polygons, np.zeros((n, 3)), inflate_m=inflate_m, cell_m=cell_m
        )
        # not all boxes: the prism-only fast paths (planning.field) must not read the index so
        self._needs_refine = True
        self._prism_body = exact
        self._aabbs = PrismSet([KIND_BOX] * n, boxes, [None] * n, np.zeros((n, 3)), cell_m=cell_m)
        self.vertices_m = tuple(verts)
        self.faces = tuple(faces)
        # per-body BVHs for the point distances of large mesh bodies (prisms and small bodies
        # are measured in numpy; legs ask the merged BVH)
        self._objects = {
            i: _bvh(verts[i], faces[i])
            for i in range(n)
            if not exact[i] and len(faces[i]) > _VECTOR_TRIS
        }
        offsets = np.cumsum([0] + [len(v) for v in verts])[:-1]
        self._merged = (
            _bvh(
                np.concatenate(verts),
                np.concatenate([f + o for f, o in zip(faces, offsets, strict=True)]),
            )
            if n
            else None
        )
        self._rays: list[_VerticalRays | None] = []
        for v, f in zip(verts, faces, strict=True):
            closed = _closed(len(v), f)
            if not closed and len(f) >= 4:  # perhaps only its duplicated vertices hide it
                t = trimesh.Trimesh(v, f, process=True)
                closed = t.is_watertight and t.is_winding_consistent
            self._rays.append(_VerticalRays(v, f) if closed else None)
        self._probe = fcl.CollisionObject(fcl.Sphere(0.0), fcl.Transform())
        # small bodies (a prism is 4 V - 4 triangles) by padded width: 16, 32, ... triangles
        self._tri_bucket = np.full(n, -1, dtype=np.intp)
        self._tri_row = np.zeros(n, dtype=np.intp)
        widths = {i: max(16, 1 << (len(f) - 1).bit_length()) for i, f in enumerate(faces)}
        self._tables: list[_Triangles] = []
        for w in sorted({w for w in widths.values() if w <= _VECTOR_TRIS}):
            members = [i for i in range(n) if widths[i] == w and len(faces[i]) and not exact[i]]
            if not members:
                continue
            self._tables.append(_Triangles([verts[i][faces[i]] for i in members], w))
            self._tri_bucket[members] = len(self._tables) - 1
            self._tri_row[members] = np.arange(len(members))

    # ---- constructors -------------------------------------------------------------------------

    @classmethod
    def from_buildings(
        cls, buildings: Iterable[Building], *, inflate_m: float = 0.0, cell_m: float | None = None
    ) -> MeshWorld:
        """One body per building: its ``solid`` when it has one (parts of one outline sharing a
        solid give one body), else its extruded footprint."""
        from gcs_planner.world.importers import prism_solid

        bodies: list[tuple[FloatArray, NDArray[np.int64]]] = []
        prisms: list[Building | None] = []
        seen: set[int] = set()
        for b in buildings:
            if b.solid is None:
                s = prism_solid(b)
            elif id(b.solid) in seen:  # (the building holds it: its id is not reused)
                continue
            else:
                s = b.solid
                seen.add(id(s))
            bodies.append((s.vertices_m, s.faces))
            prisms.append(b if b.solid is None else None)
        return cls(bodies, prisms=prisms, inflate_m=inflate_m, cell_m=cell_m)

    @property
    def watertight(self) -> tuple[bool, ...]:
        """Per body, whether it is closed (and so has an inside)."""
        return tuple(r is not None for r in self._rays)

    # ---- exact primitives ---------------------------------------------------------------------

    def _inside(self, points: FloatArray, body: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Whether each point (K, 3) is inside its body (K,) (never for open bodies)."""
        out = np.zeros(len(points), dtype=bool)
        for k in np.unique(body):
            rays = self._rays[int(k)]
            if rays is not None:
                sel = np.flatnonzero(body == k)
                out[sel] = rays.inside(points[sel])
        return out

    def _point_body_sd(self, points: FloatArray, body: NDArray[np.int64]) -> FloatArray:
        """Exact signed distance from each point (K, 3) to its body (K,): numpy closed forms
        for bodies of few triangles, fcl's sphere-BVH distance for the others."""
        u = np.empty(len(points))
        bucket = self._tri_bucket[body]
        for k, table in enumerate(self._tables):
            sel = np.flatnonzero(bucket == k)
            step = max(1, _TRI_PAIRS // table.t.shape[1])
            for s in range(0, sel.size, step):
                part = sel[s : s + step]
                u[part] = table.distance(points[part], self._tri_row[body[part]])
        probe = self._probe
        for j in np.flatnonzero(bucket < 0):
            probe.setTranslation(points[j])
            u[j] = max(_fcl_distance(probe, self._objects[int(body[j])]), 0.0)
        b = self._box[body]
        in_box = (
            (np.abs(points[:, 0] - b[:, 0]) <= b[:, 2])
            & (np.abs(points[:, 1] - b[:, 1]) <= b[:, 3])
            & (points[:, 2] >= b[:, 4])
            & (points[:, 2] <= b[:, 5])
        )
        sel = np.flatnonzero(in_box)
        if sel.size:
            u[sel] = np.where(self._inside(points[sel], body[sel]), -u[sel], u[sel])
        return u

    def point_distance_m(self, point_m: ArrayLike) -> float:
        """Exact signed distance from one point to the nearest body (negative inside; inf
        without bodies)."""
        p = np.asarray(point_m, dtype=float).reshape(1, 3)
        if self._merged is None:
            return math.inf
        self._probe.setTranslation(p[0])
        d = max(_fcl_distance(self._probe, self._merged), 0.0)
        _, ib, _ = self._aabbs.near_pairs(p, 0.0)
        inside = bool(self._inside(np.repeat(p, ib.size, axis=0), ib).any())
        return (-d if inside else d) - self.inflate_m

    def segment_distance_m(self, p0_m: ArrayLike, p1_m: ArrayLike, radius_m: float = 0.0) -> float:
        """Exact distance from the straight leg ``p0 -> p1`` (ENU metres) to the nearest
        triangle, minus ``radius_m`` (a vehicle of that radius swept along the leg): positive =
        clear by that much. A leg that touches a body reads below 0 (at most -1 micrometre, its
        depth estimated from samples 0.5 m apart); a leg wholly inside a closed body reads minus
        its distance to the surface. ``inf`` without bodies."""
        a = np.asarray(p0_m, dtype=float).reshape(1, 3)
        b = np.asarray(p1_m, dtype=float).reshape(1, 3)
        if self._merged is None:
            return math.inf
        return float(self._segment_distances(a, b)[0]) - float(radius_m) - self.inflate_m

    def _segment_distances(self, a: FloatArray, b: FloatArray) -> FloatArray:
        """``segment_distance_m`` (radius 0) of legs (M, 3) -> (M, 3); needs a body."""
        assert self._merged is not None
        merged = self._merged
        d = np.array(
            [_fcl_distance(_segment_object(p, q), merged) for p, q in zip(a, b, strict=True)]
        )
        contact = np.flatnonzero(d <= 0.0)
        clear = np.flatnonzero(d > 0.0)
        # a leg clear of every surface is inside a body iff its first end is
        inbox = clear[self._aabbs.signed_distance(a[clear], 0.0) < 0.0]
        if inbox.size:
            ip, ib, _ = self._aabbs.near_pairs(a[inbox], 0.0)
            hit = self._inside(a[inbox][ip], ib)
            d[inbox[np.unique(ip[hit])]] *= -1.0
        if contact.size:  # depth from samples of every touching leg, in one query
            seg_len = np.linalg.norm(b[contact] - a[contact], axis=1)
            k = np.maximum(np.ceil(seg_len / _SAMPLE_M).astype(np.int64), 1) + 1
            leg = np.repeat(np.arange(contact.size), k)
            t = (np.arange(leg.size) - np.repeat(np.cumsum(k) - k, k)) / (k[leg] - 1)
            ia = contact[leg]
            pts = a[ia] + t[:, None] * (b[ia] - a[ia])
            sd = self.signed_distance(pts, 0.0) + self.inflate_m
            depth = np.minimum.reduceat(sd, np.cumsum(k) - k)
            d[contact] = np.minimum(depth, -_CONTACT_M)
        return d

    # ---- the PrismSet queries -----------------------------------------------------------------

    def _pair_sd(self, p: FloatArray, ids: NDArray[np.int32], threshold: float) -> FloatArray:
        """Signed distances between points (N, 3) and candidate bodies (N, K): exact where below
        ``threshold``, a lower bound (>= threshold) elsewhere. Prism bodies get the prism set's
        kernels; the others their bounding box, then triangles where the box is closer."""
        d = PrismSet._pair_sd(self, p, ids, threshold)
        ri, rk = np.nonzero((d < threshold) & ~self._prism_body[ids])
        if ri.size:
            d[ri, rk] = self._point_body_sd(p[ri], ids[ri, rk].astype(np.int64))
        return d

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
        """``segment_distance_m`` of each leg ``a -> b`` ((M, 3) each), capped at
        ``max_distance_m``: exact, so ``stop``, ``stop_below`` and ``settle_m`` (the prism set's shortcuts for
        boolean tests) change nothing and are accepted for the same interface."""
        a = np.asarray(a_m, dtype=float).reshape(-1, 3)
        b = np.asarray(b_m, dtype=float).reshape(-1, 3)
        cap = float(max_distance_m) + self.inflate_m
        out = np.full(len(a), cap)
        if not self.n:
            return out - self.inflate_m
        # legs whose bounding box is beyond the cap from every body's box need no fcl query
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        far = self._aabbs.signed_distance(mid, cap + float(np.linalg.norm(half, axis=1).max()))
        near = np.flatnonzero(far - np.linalg.norm(half, axis=1) < cap)
        if near.size:
            out[near] = np.minimum(self._segment_distances(a[near], b[near]), cap)
        return out - self.inflate_m


def building_obstacles(buildings: Iterable[Building]) -> PrismSet:
    """The buildings' distance queries: a ``PrismSet`` (fast) when all are prisms, a
    ``MeshWorld`` (exact triangles) when any has a true shape."""
    bs = tuple(buildings)
    if any(b.solid is not None for b in bs):
        return MeshWorld.from_buildings(bs)
    return PrismSet.from_buildings(bs)


__all__ = ["MeshWorld", "Solid", "building_obstacles"]
