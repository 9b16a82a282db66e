"""PURE world geometry as the planner queries it: indexed prism sets built once per world.

Buildings (raw footprints), no-fly zones grown by the no-fly margin, wind zones (raw cylinders);
``leg_clearance`` is the one conservative test every flown straight leg must pass.

The parts that do not depend on the no-fly zones (the buildings' index with its lazily built
query grids, the height cap, the wind zones) are remembered per world content (``_STATIC``, a few
worlds): an in-flight replan adds one zone to a world already planned in the same process and
only builds the zones' set. The key is a digest of the arrays those parts are built from, so a
world read afresh (a daemon's planner worker gets a pickled copy per job) finds them, and any
change to a building or wind zone builds anew. The reused parts answer every query exactly as
freshly built ones would (each query grid depends on its radius only).
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import maximum_filter

from gcs_planner.planning import kernels
from gcs_planner.world.mesh import building_obstacles
from gcs_planner.world.model import World
from gcs_planner.world.query import PrismSet

FloatArray = NDArray[np.float64]


_SETTLE_M = 1e-6  # above a test's threshold: intervals that far need no refinement
USE_KERNELS = True  # wind_leg_clearance's closed form compiled; False: numpy (the reference)


def slack_cap(tolerance_m: float) -> float:
    """How much slack (m) the leg tests report for a tolerance: 1 m as always, or half a metre
    more than a negative tolerance asks for (string pulling that must keep ``s`` metres beyond
    the safety distance calls with ``-s``; capped at 1 m, every such leg failed)."""
    return max(1.0, 0.5 - float(tolerance_m))


def _footprint_boxes(world: World) -> tuple[FloatArray, FloatArray]:
    """Per building, the lower and upper corners (n, 2) of its footprint's bounding box
    (vectorised per vertex count: cities have few distinct ones)."""
    fps = [np.asarray(b.footprint_m, dtype=float) for b in world.buildings]
    lo = np.empty((len(fps), 2))
    hi = np.empty((len(fps), 2))
    by_size: dict[int, list[int]] = {}
    for i, p in enumerate(fps):
        by_size.setdefault(len(p), []).append(i)
    for idx in by_size.values():
        v = np.stack([fps[i] for i in idx])
        lo[idx], hi[idx] = v.min(axis=1), v.max(axis=1)
    return lo, hi


@dataclass(frozen=True, eq=False)
class HeightCap:
    """A raster of the tallest roof within ``radius_m`` (plus a cell) of each cell: a point at
    least ``r <= radius_m`` above that roof is farther than ``r`` from every building."""

    x0: float
    y0: float
    cell_m: float
    top_m: NDArray[np.float32]  # (nx, ny)
    radius_m: float

    @classmethod
    def build(cls, world: World, *, radius_m: float, cell_m: float = 5.0) -> HeightCap | None:
        if not world.buildings:
            return None
        pad = radius_m + 2 * cell_m  # the raster must cover every footprint grown by the radius
        fp_lo, fp_hi = _footprint_boxes(world)
        lo = fp_lo.min(axis=0) - pad
        hi = fp_hi.max(axis=0) + pad
        span = hi - lo
        cell = max(cell_m, float(np.sqrt(span[0] * span[1] / 4e6)))
        nx, ny = (int(v) for v in np.ceil(span / cell) + 1)
        top = np.zeros((nx, ny), dtype=np.float32)
        # every raster cell each footprint's bounding box touches, the tallest roof kept
        i0, j0 = np.floor((fp_lo - lo) / cell).astype(int).T
        i1, j1 = np.floor((fp_hi - lo) / cell).astype(int).T
        w = j1 - j0 + 1
        count = (i1 - i0 + 1) * w
        owner = np.repeat(np.arange(len(count)), count)
        local = np.arange(owner.size) - np.repeat(np.cumsum(count) - count, count)
        heights = np.array([b.height_m for b in world.buildings], dtype=np.float32)
        np.maximum.at(
            top, (i0[owner] + local // w[owner], j0[owner] + local % w[owner]), heights[owner]
        )
        k = int(np.ceil(radius_m / cell)) + 1
        top = maximum_filter(top, size=2 * k + 1, mode="constant", cval=0.0)
        return cls(float(lo[0]), float(lo[1]), cell, top, float(radius_m))

    def column_top(self, points_m: FloatArray) -> FloatArray:
        """The capped roof height at the points' x, y (0 outside the raster)."""
        p = np.asarray(points_m, dtype=float).reshape(-1, 3)
        ix = np.floor((p[:, 0] - self.x0) / self.cell_m).astype(np.intp)
        iy = np.floor((p[:, 1] - self.y0) / self.cell_m).astype(np.intp)
        nx, ny = self.top_m.shape
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        top = self.top_m[np.clip(ix, 0, nx - 1), np.clip(iy, 0, ny - 1)]
        return np.where(inside, top, 0.0).astype(float)

    def may_be_near(self, points_m: FloatArray, radius_m: float) -> NDArray[np.bool_]:
        p = np.asarray(points_m, dtype=float).reshape(-1, 3)
        ix = np.floor((p[:, 0] - self.x0) / self.cell_m).astype(np.intp)
        iy = np.floor((p[:, 1] - self.y0) / self.cell_m).astype(np.intp)
        nx, ny = self.top_m.shape
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        top = self.top_m[np.clip(ix, 0, nx - 1), np.clip(iy, 0, ny - 1)]
        # outside the raster there are no buildings (the raster covers every footprint + radius)
        return inside & (p[:, 2] < top + radius_m)


@dataclass(frozen=True, eq=False)
class _Static:
    """What ``WorldGeometry.build`` makes from the buildings and wind zones alone."""

    buildings: PrismSet
    wind: PrismSet | None
    cap: HeightCap | None
    memo: dict[Any, Any] = field(default_factory=dict)  # see WorldGeometry.clear_of_buildings


_STATIC: OrderedDict[bytes, _Static] = OrderedDict()
_STATIC_WORLDS = 4  # a worker plans a few worlds at a time: bound the memory
_MEMO_ENTRIES = 16  # corridor grids' building tests kept per world (altitudes x cells)


def _digest_arrays(h: Any, *arrays: Any) -> None:
    for a in arrays:
        b = np.ascontiguousarray(a, dtype=float) if a is not None else np.zeros(0)
        h.update(str(b.shape).encode())
        h.update(b.tobytes())


def static_key(world: World, building_required_m: float) -> bytes:
    """A digest of everything the zone-independent parts are built from: every building's
    footprint, height and solid, every wind zone's cylinder, and the required clearance (the
    height cap's radius)."""
    h = hashlib.blake2b(digest_size=20)
    h.update(np.float64(building_required_m).tobytes())
    h.update(np.int64(len(world.buildings)).tobytes())
    if world.buildings:
        # the footprints in one pass (their vertex counts say where each ends): a city of
        # thousands of buildings is digested in ~2 ms instead of ~9 ms one by one
        feet = [np.asarray(b.footprint_m, dtype=float).reshape(-1, 2) for b in world.buildings]
        h.update(np.asarray([len(f) for f in feet], dtype=np.int64).tobytes())
        h.update(np.asarray([b.height_m for b in world.buildings], dtype=float).tobytes())
        h.update(np.ascontiguousarray(np.concatenate(feet)).tobytes())
    for k, b in enumerate(world.buildings):
        if b.solid is not None:
            h.update(np.int64(k).tobytes())
            _digest_arrays(h, b.solid.vertices_m, b.solid.faces)
    h.update(np.int64(len(world.wind_zones)).tobytes())
    for z in world.wind_zones:
        _digest_arrays(h, z.center_m, [z.radius_m, z.floor_m, z.ceiling_m])
    return h.digest()


def _static_parts(world: World, building_required_m: float, reuse: bool) -> _Static:
    key = static_key(world, building_required_m) if reuse else b""
    if reuse and key in _STATIC:
        _STATIC.move_to_end(key)
        return _STATIC[key]
    part = _Static(
        building_obstacles(world.buildings),  # a mesh world's buildings as triangles
        PrismSet.from_wind_zones(world.wind_zones) if world.wind_zones else None,
        HeightCap.build(world, radius_m=max(building_required_m, 10.0) + 15.0),
    )
    if reuse:
        _STATIC[key] = part
        while len(_STATIC) > _STATIC_WORLDS:
            _STATIC.popitem(last=False)
    return part


@dataclass(frozen=True, eq=False)
class WorldGeometry:
    world: World
    buildings: PrismSet  # a world.mesh.MeshWorld (exact triangles) when buildings have solids
    no_fly: PrismSet | None  # inflated by the no-fly margin
    wind: PrismSet | None  # the raw cylinders
    building_required_m: float  # hard clearance to buildings
    wind_hard: bool
    cap: HeightCap | None = None
    route_cache: dict[tuple[float, float], Any] = field(default_factory=dict)  # corridor grids
    static_memo: dict[Any, Any] = field(default_factory=dict)  # shared by the same world's builds

    def clear_of_buildings(
        self,
        points_m: FloatArray | Callable[[], FloatArray],
        need_m: float,
        key: Any = None,
    ) -> NDArray[np.bool_]:
        """Per point (N,), the signed distance to the buildings is at least ``need_m`` (points
        the height cap proves clear are not queried). With ``key`` (which must determine the
        points, e.g. a corridor grid's bounds, cell and altitude), the answer is remembered with
        the world's zone-independent parts: a replan's corridor grid (the same cells, one zone
        more) only tests the zones. ``points_m`` may be a function making the points, called
        only when the answer is not remembered. Returns a new array."""
        memo_key = None if key is None else (key, float(need_m))
        if memo_key is not None and memo_key in self.static_memo:
            return np.array(self.static_memo[memo_key])
        made = points_m() if callable(points_m) else points_m
        pts = np.asarray(made, dtype=float).reshape(-1, 3)
        need = float(need_m)
        ok = np.ones(len(pts), dtype=bool)
        if self.cap is not None:
            near = self.cap.may_be_near(pts, min(need, self.cap.radius_m))
            idx = np.flatnonzero(near)
            ok[idx] = self.buildings.signed_distance(pts[idx], need + 1.0) >= need
        elif self.buildings.n:
            ok = self.buildings.signed_distance(pts, need + 1.0) >= need
        if memo_key is not None:
            while len(self.static_memo) >= _MEMO_ENTRIES:
                self.static_memo.pop(next(iter(self.static_memo), None), None)
            self.static_memo[memo_key] = ok.copy()
        return ok

    def near_buildings(
        self, points_m: FloatArray, radius_m: float
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray]:
        """``PrismSet.near_pairs`` for the buildings, after dropping the points that the height
        cap proves clear (most samples of a path flying over the roofs)."""
        if self.cap is None or radius_m > self.cap.radius_m:
            return self.buildings.near_pairs(points_m, radius_m)
        cap = self.cap
        fused = self.buildings.near_pairs_below(  # a Python float: the cap's float32 test
            points_m, float(radius_m), cap.top_m, (cap.x0, cap.y0), cap.cell_m
        )
        if fused is not None:
            return fused
        keep = np.flatnonzero(self.cap.may_be_near(points_m, float(radius_m)))
        ip, ib, d = self.buildings.near_pairs(points_m[keep], radius_m)
        return keep[ip], ib, d

    @classmethod
    def build(
        cls,
        world: World,
        *,
        building_required_m: float,
        no_fly_margin_m: float,
        wind_hard: bool = True,
        reuse: bool = True,
    ) -> WorldGeometry:
        """The geometry of ``world``; with ``reuse``, its zone-independent parts come from
        ``_STATIC`` when a world with the same buildings and wind zones was built before."""
        nf = (
            PrismSet.from_no_fly_zones(world.no_fly_zones, inflate_m=no_fly_margin_m)
            if world.no_fly_zones
            else None
        )
        part = _static_parts(world, float(building_required_m), reuse)
        return cls(
            world,
            part.buildings,
            nf,
            part.wind,
            float(building_required_m),
            wind_hard,
            part.cap,
            static_memo=part.memo,
        )

    def leg_margins(self, a: FloatArray, b: FloatArray, slack_cap_m: float = 1.0) -> FloatArray:
        """Per leg (M,), the smallest slack over all hard constraints, metres: building clearance
        minus the required clearance, clearance to the grown no-fly zones, and (when hard) to the
        inside of wind zones. Non-negative = the leg is clear. Slack is reported up to about
        ``slack_cap_m`` (larger slack reads as that much): enough to tell a leg that must keep
        ``s`` metres more than the safety distance needs ``slack_cap(-s)``."""
        a = np.asarray(a, dtype=float).reshape(-1, 3)
        b = np.asarray(b, dtype=float).reshape(-1, 3)
        req = self.building_required_m
        cap = float(slack_cap_m)
        out = self.buildings.segment_clearance(a, b, max(req, 1.0) + cap) - req
        if self.no_fly is not None:
            out = np.minimum(out, self.no_fly.segment_clearance(a, b, cap))
        if self.wind is not None and self.wind_hard:
            out = np.minimum(out, self.wind_leg_clearance(a, b, cap))
        return out

    def legs_clear(self, a: FloatArray, b: FloatArray, tolerance_m: float) -> NDArray[np.bool_]:
        """``leg_margins(a, b, slack_cap(tolerance_m)) >= -tolerance_m`` (M,), the same booleans
        (a negative tolerance asks for that much slack beyond the safety distance: the margins
        are then reported far enough), cheaper for legs that fail: every 4th point of ``segment_clearance``'s first building pass is read first,
        and a leg with one of them closer than the threshold fails (that query's result is the
        minimum over points including these). Only the other legs get the full margins."""
        a = np.asarray(a, dtype=float).reshape(-1, 3)
        b = np.asarray(b, dtype=float).reshape(-1, 3)
        out = np.zeros(len(a), dtype=bool)
        todo = self._not_failed(a, b, tolerance_m)
        if todo.size:
            out[todo] = self._margins_clear(a[todo], b[todo], tolerance_m)
        return out

    def last_clear(
        self,
        a: FloatArray,
        b: FloatArray,
        tolerance_m: float,
        extra: Callable[[FloatArray, FloatArray], FloatArray] | None = None,
        chunk: int = 4,
    ) -> int:
        """The largest k with ``legs_clear(a, b)[k]`` (and ``extra(a, b)[k] >= -tolerance_m``),
        or -1: what string pulling asks of a batch of chords. The legs the cheap test does not
        reject get their full margins from the last one back, ``chunk`` at a time, until one
        passes (each leg's test is independent of the others: the same answer)."""
        a = np.asarray(a, dtype=float).reshape(-1, 3)
        b = np.asarray(b, dtype=float).reshape(-1, 3)
        todo = self._not_failed(a, b, tolerance_m)
        for end in range(todo.size, 0, -chunk):
            idx = todo[max(end - chunk, 0) : end]
            ok = self._margins_clear(a[idx], b[idx], tolerance_m)
            if extra is not None and ok.any():
                sel = np.flatnonzero(ok)
                ok[sel] = extra(a[idx[sel]], b[idx[sel]]) >= -tolerance_m
            if ok.any():
                return int(idx[np.flatnonzero(ok)[-1]])
        return -1

    def _not_failed(self, a: FloatArray, b: FloatArray, tolerance_m: float) -> NDArray[np.intp]:
        """The legs (indices, ascending) that the cheap every-4th-point test (see
        ``legs_clear``) does not already reject."""
        if not len(a):
            return np.zeros(0, dtype=np.intp)
        req = self.building_required_m
        cap = max(req, 1.0) + slack_cap(tolerance_m)
        threshold = req - tolerance_m
        if self.buildings.n and threshold > cap:  # pragma: no cover - slack_cap keeps it below
            return np.zeros(0, dtype=np.intp)  # the clearance is capped at ``cap``: none passes
        if not (self.buildings.n and threshold < cap):
            return np.arange(len(a))
        step = min(max(cap, 2.0), 50.0)
        seg_len = np.linalg.norm(b - a, axis=1)
        n_int = np.maximum(np.ceil(seg_len / step).astype(np.int64), 1)
        # points j = 0, 4, 8, ... of each leg's n_int + 1 (compiled for box buildings)
        bad = self.buildings.samples_below(a, b, n_int, 4, cap + step, threshold)
        return np.flatnonzero(~bad)

    def _margins_clear(self, a: FloatArray, b: FloatArray, tolerance_m: float) -> NDArray[np.bool_]:
        """``leg_margins(a, b) >= -tolerance_m``: the minimum of the parts clears the threshold
        iff each part does, so a leg whose building part fails skips the other queries, and its
        building refinement stops once its best sample already fails (the minimum can only be
        lower: the same boolean)."""
        req = self.building_required_m
        tol = float(tolerance_m)
        sc = slack_cap(tol)
        # intervals already proven farther than the threshold (by a micrometre: the distances'
        # roundings are ~1e-12 m) need no refinement for the boolean
        settle = _SETTLE_M - tol
        ok = (
            self.buildings.segment_clearance(
                a, b, max(req, 1.0) + sc, stop_below=(req, tol), settle_m=req + settle
            )
            - req
            >= -tol
        )
        if self.no_fly is not None and ok.any():
            i = np.flatnonzero(ok)
            ok[i] = self.no_fly.segment_clearance(a[i], b[i], sc, settle_m=settle) >= -tol
        if self.wind is not None and self.wind_hard and ok.any():
            i = np.flatnonzero(ok)
            ok[i] = self.wind_leg_clearance(a[i], b[i], sc, settle) >= -tol
        return ok

    def wind_leg_clearance(
        self, a: FloatArray, b: FloatArray, cap_m: float, settle_m: float | None = None
    ) -> FloatArray:
        """``wind.segment_clearance(a, b, cap_m)`` of the legs (M,), in closed form where it
        is exact: the horizontal signed distance to a circle is smallest at the leg's point
        closest to the centre, and a leg outside a cylinder whose end points lie within the
        zone's floor and ceiling is that far from it. Other legs (entering a zone, or passing
        above or below one) take the sampled query."""
        assert self.wind is not None
        if USE_KERNELS:
            c, r, lo, hi = self._wind_cylinders
            out, exact_all = kernels.wind_leg_bounds(
                np.ascontiguousarray(a, dtype=float),
                np.ascontiguousarray(b, dtype=float),
                c,
                r,
                lo,
                hi,
                float(cap_m),
            )
            redo = np.flatnonzero(~exact_all)
            if redo.size:
                out[redo] = self.wind.segment_clearance(a[redo], b[redo], cap_m, settle_m=settle_m)
            return np.asarray(out)
        zones = self.world.wind_zones
        c = np.array([z.center_m for z in zones], dtype=float).reshape(-1, 2)
        r = np.array([z.radius_m for z in zones], dtype=float)
        lo = np.array([z.floor_m for z in zones], dtype=float)
        hi = np.array([z.ceiling_m for z in zones], dtype=float)
        ab = (b - a)[:, None, :2]
        ac = c[None] - a[:, None, :2]  # (M, W, 2)
        l2 = np.einsum("mwk,mwk->mw", np.broadcast_to(ab, ac.shape), np.broadcast_to(ab, ac.shape))
        t = np.clip(
            np.einsum("mwk,mwk->mw", ac, np.broadcast_to(ab, ac.shape)) / np.maximum(l2, 1e-12),
            0.0,
            1.0,
        )
        d = ac - t[..., None] * ab
        sd = np.sqrt(np.einsum("mwk,mwk->mw", d, d)) - r[None]
        zmin = np.minimum(a[:, 2], b[:, 2])[:, None]
        zmax = np.maximum(a[:, 2], b[:, 2])[:, None]
        exact = ((sd >= 0.0) & (zmin >= lo[None]) & (zmax <= hi[None])) | (sd >= cap_m)
        out = np.minimum(sd.min(axis=1), cap_m)
        redo = np.flatnonzero(~exact.all(axis=1))
        if redo.size:
            out[redo] = self.wind.segment_clearance(a[redo], b[redo], cap_m, settle_m=settle_m)
        return out

    @cached_property
    def _wind_cylinders(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The wind zones' centres (W, 2), radii, floors and ceilings (W,), for
        ``wind_leg_clearance``."""
        zones = self.world.wind_zones
        return (
            np.array([z.center_m for z in zones], dtype=float).reshape(-1, 2),
            np.array([z.radius_m for z in zones], dtype=float),
            np.array([z.floor_m for z in zones], dtype=float),
            np.array([z.ceiling_m for z in zones], dtype=float),
        )

    def building_clearance(self, waypoints_m: FloatArray, cap_m: float = 1000.0) -> float:
        """Smallest distance from the legs of a polyline (K, 3) to any building (capped)."""
        w = np.asarray(waypoints_m, dtype=float)
        if len(w) < 2:
            return float(self.buildings.signed_distance(w, cap_m).min(initial=cap_m))
        return float(self.buildings.segment_clearance(w[:-1], w[1:], cap_m).min())

    def no_fly_clearance(self, waypoints_m: FloatArray, cap_m: float = 1000.0) -> float:
        """Smallest distance from the legs to the grown no-fly zones (capped; negative = inside;
        infinite when the world has no zones)."""
        if self.no_fly is None:
            return float("inf")  # no zones at all
        w = np.asarray(waypoints_m, dtype=float)
        if len(w) < 2:
            return float(self.no_fly.signed_distance(w, cap_m).min(initial=cap_m))
        return float(self.no_fly.segment_clearance(w[:-1], w[1:], cap_m).min())


def warm_leg_kernels() -> bool:
    """Run the leg tests' compiled kernels once, with the signatures a (re)plan uses: string
    pulling past a circular no-fly zone and a wind zone, clear of another vehicle's path, and
    the zones' point queries (``world.kernels``' ``*_prisms`` and ``samples_below``,
    ``planning.kernels``' ``wind_leg_bounds`` and ``tube_leg_margins``). For a planner
    worker's warm-up, so that its first replan neither loads nor compiles them."""
    from gcs_planner.planning.flown import select_legs, tube_margins
    from gcs_planner.world.model import Building, NoFlyZone, WindZone

    square = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]])
    world = World(
        (Building(square + [40.0, 40.0], 30.0), Building(square + [40.0, 100.0], 50.0)),
        np.array([0.0, 0.0, 0.0]),
        np.array([160.0, 160.0, 100.0]),
        wind_zones=(WindZone(np.array([120.0, 40.0]), 10.0, 10.0, 0.0, 60.0),),
        no_fly_zones=(NoFlyZone("warm", center_m=np.array([110.0, 110.0]), radius_m=12.0),),
    )
    geo = WorldGeometry.build(world, building_required_m=5.0, no_fly_margin_m=5.0, reuse=False)
    t = np.linspace(0.0, 1.0, 40)[:, None]
    samples = np.array([10.0, 10.0, 40.0]) + t * np.array([140.0, 140.0, 20.0])
    tube = np.array([[10.0, 150.0, 40.0], [150.0, 10.0, 40.0]])  # another vehicle's path
    select_legs(samples, geo, tolerance_m=0.25, extra=tube_margins([tube], 16.0))
    select_legs(samples, geo, tolerance_m=-1.0)
    geo.leg_margins(samples[:-1], samples[1:])
    for zones in (geo.no_fly, geo.wind):
        assert zones is not None
        zones.signed_distance(samples, 50.0)
        zones.near_pairs(samples, 5.0)
        zones.segment_clearance(samples[:-1], samples[1:], 1.0, stop_below=(0.0, 0.25))
    return True
