"""PURE precomputed slack field of the route frame: the hard constraints as one lookup table.

In the route frame every spline sample i lies on the plane across the reference route at route
sample i, at a lateral offset and an altitude the pigeon chooses. So the hard constraints can be
tabulated once per problem on a (sample, lateral, altitude) grid: the *slack*, i.e. the smallest
of (distance to buildings - required clearance), distance to the grown no-fly zones, distance to
the wind cylinders (when entering them is infeasible) and distance to other vehicles' paths - the
tube radius. An evaluation then reads four grid nodes per sample instead of querying thousands
of prisms. The slack is 1-Lipschitz, so ``max over the 4 nodes of (slack(node) - |x - node|)`` is
a lower bound of the slack at x: the lookup never calls a violating sample clear.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning import kernels
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.world import sdf

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class SlackField:
    slack: NDArray[np.float32]  # (S, NL, NZ)
    lateral0_m: float
    altitude0_m: float
    step_lateral_m: float
    step_altitude_m: float
    _floor: NDArray[np.float32] | None = field(default=None, init=False, repr=False)
    _rows: NDArray[np.intp] | None = field(default=None, init=False, repr=False)

    @classmethod
    def build(
        cls,
        geometry: WorldGeometry,
        route_xy: FloatArray,
        normal_xy: FloatArray,
        lateral_m: float,
        altitude_lo_m: float,
        altitude_hi_m: float,
        *,
        step_m: float = 2.0,
        cap_m: float = 8.0,
        tubes: Sequence[FloatArray] = (),
        tube_radius_m: float = 0.0,
    ) -> SlackField:
        nl = int(np.ceil(2 * lateral_m / step_m)) + 1
        lat = -lateral_m + step_m * np.arange(nl)
        nz = int(np.ceil((altitude_hi_m - altitude_lo_m) / step_m)) + 1
        z = np.minimum(altitude_lo_m + step_m * np.arange(nz), altitude_hi_m)
        s = len(route_xy)
        xy = route_xy[:, None, :] + normal_xy[:, None, :] * lat[None, :, None]  # (S, NL, 2)
        cxy = xy.reshape(-1, 2)  # one row per column of the grid

        def nodes(cols: NDArray[np.intp], keep: NDArray[np.bool_] | None = None) -> FloatArray:
            """3D nodes of the given columns (all altitudes, or where ``keep`` (C, NZ))."""
            p = np.empty((len(cols), nz, 3))
            p[..., :2] = cxy[cols][:, None, :]
            p[..., 2] = z[None, :]
            return p.reshape(-1, 3) if keep is None else p[keep]

        def node_index(cols: NDArray[np.intp]) -> NDArray[np.intp]:
            return (cols[:, None] * nz + np.arange(nz)[None, :]).reshape(-1)

        req = geometry.building_required_m
        by_column = (
            _box_building_slack(geometry, cxy, z, req, cap_m) if geometry.buildings.n else None
        )
        if by_column is not None:
            slack = by_column.reshape(-1)  # (at most the cap already)
        else:
            slack = np.full(s * nl * nz, cap_m)
        if by_column is None and geometry.buildings.n:
            if geometry.cap is not None:
                # the height cap depends on x, y only: read it once per column of the grid
                col = np.zeros((s * nl, 3))
                col[:, :2] = cxy
                col[:, 2] = -np.inf
                radius = min(req + cap_m, geometry.cap.radius_m)
                ok_col = geometry.cap.may_be_near(col, radius)
                ccap = geometry.cap.column_top(col) + radius  # (S * NL,)
                cols = np.flatnonzero(ok_col)
                keep = z[None, :] < ccap[cols, None]
                idx = node_index(cols)[keep.reshape(-1)]
                pts = nodes(cols, keep)
            else:
                idx = np.arange(s * nl * nz)
                pts = nodes(np.arange(s * nl))
            d = geometry.buildings.signed_distance(pts, req + cap_m) - req
            slack[idx] = np.minimum(slack[idx], d)
        if geometry.no_fly is not None:
            # only columns within the cap of a zone's (grown) bounding box can read below it
            lo, hi = _zone_boxes(geometry)
            near_c = np.flatnonzero(
                (
                    (cxy[:, None, 0] > lo[None, :, 0] - cap_m)
                    & (cxy[:, None, 0] < hi[None, :, 0] + cap_m)
                    & (cxy[:, None, 1] > lo[None, :, 1] - cap_m)
                    & (cxy[:, None, 1] < hi[None, :, 1] + cap_m)
                ).any(axis=1)
            )
            if near_c.size:
                ni = node_index(near_c)
                slack[ni] = np.minimum(
                    slack[ni], geometry.no_fly.signed_distance(nodes(near_c), cap_m)
                )
        if geometry.wind is not None and geometry.wind_hard:
            # circle prisms, exactly as PrismSet.from_wind_zones, but horizontally per column;
            # a column farther than the cap (horizontally, a bound of the 3D distance) reads the
            # cap at every altitude, which the table never exceeds: only the others are combined
            w2 = slack.reshape(s * nl, nz)
            for zone in geometry.world.wind_zones:
                dh = np.hypot(xy[..., 0] - zone.center_m[0], xy[..., 1] - zone.center_m[1])
                dh = (dh - zone.radius_m).reshape(-1)
                near_w = np.flatnonzero(dh < cap_m + 1e-6)
                if not near_w.size:
                    continue
                dv = sdf.vertical_sd(
                    z, np.full_like(z, zone.floor_m), np.full_like(z, zone.ceiling_m)
                )
                d3 = sdf.combine_3d(dh[near_w, None], dv[None, :])
                w2[near_w] = np.minimum(w2[near_w], np.minimum(d3, cap_m))
        segs = [np.asarray(t, dtype=float) for t in tubes if len(t) >= 2]
        if segs:
            # the exact distance to each segment of the others' paths (compiled): a column
            # farther than the cap plus the radius reads the cap, which the table never exceeds
            kernels.tube_column_slack(
                slack.reshape(s * nl, nz),
                np.ascontiguousarray(cxy, dtype=float),
                np.ascontiguousarray(z, dtype=float),
                np.ascontiguousarray(np.concatenate([t[:-1] for t in segs])),
                np.ascontiguousarray(np.concatenate([t[1:] for t in segs])),
                float(tube_radius_m),
            )
        return cls(
            slack.reshape(s, nl, nz).astype(np.float32),
            float(-lateral_m),
            float(altitude_lo_m),
            float(step_m),
            float(step_m),
        )

    def cell_floor(self) -> NDArray[np.float32]:
        """Per grid cell (S, NL-1, NZ-1): the smallest slack of its 4 nodes minus the farthest
        a point of the cell (or clamped onto it) can be from a node... as a flat table. A point
        whose cell floor already reaches a threshold needs no exact 4-node bound."""
        if self._floor is None:
            sl = self.slack
            m = np.minimum(
                np.minimum(sl[:, :-1, :-1], sl[:, 1:, :-1]),
                np.minimum(sl[:, :-1, 1:], sl[:, 1:, 1:]),
            )
            object.__setattr__(self, "_floor", np.ascontiguousarray(m).reshape(-1))
        assert self._floor is not None
        return self._floor

    def cell_floor_3d(self) -> NDArray[np.float32]:
        """``cell_floor`` as (S, NL-1, NZ-1) (a view)."""
        s, nl, nz = self.slack.shape
        return self.cell_floor().reshape(s, nl - 1, nz - 1)

    def deficit(
        self, lateral_m: FloatArray, altitude_m: FloatArray, need_m: FloatArray
    ) -> FloatArray:
        """``max(need - lower_bound, 0)`` (P, S) for needs (P,), computing the exact 4-node bound
        only where the cell floor does not already clear the need (the same values, cheaper).

        Outside the grid a point is clamped onto its edge cell, exactly as ``lower_bound``."""
        s, nl, nz = self.slack.shape
        u = (lateral_m - self.lateral0_m) * (1.0 / self.step_lateral_m)
        v = (altitude_m - self.altitude0_m) * (1.0 / self.step_altitude_m)
        i0 = np.clip(np.floor(u).astype(np.intp), 0, nl - 2)
        k0 = np.clip(np.floor(v).astype(np.intp), 0, nz - 2)
        cell = (np.arange(s) * ((nl - 1) * (nz - 1)))[None, :] + i0 * (nz - 1) + k0
        floor = self.cell_floor()[cell]
        # any node of the cell is within the cell diagonal of a point inside it; a clamped
        # point outside is farther: add its distance beyond the cell (rare: skipped if none)
        diag = float(np.hypot(self.step_lateral_m, self.step_altitude_m))
        if u.min() < 0.0 or u.max() > nl - 1:
            floor = floor - np.maximum(np.maximum(i0 - u, u - i0 - 1.0), 0.0) * self.step_lateral_m
        if v.min() < 0.0 or v.max() > nz - 1:
            floor = floor - np.maximum(np.maximum(k0 - v, v - k0 - 1.0), 0.0) * self.step_altitude_m
        out = np.zeros(lateral_m.shape)
        doubt = floor < (need_m + diag)[:, None]
        if doubt.any():
            p_idx, s_idx = np.nonzero(doubt)
            lb = self.lower_bound(lateral_m[doubt], altitude_m[doubt], s_idx)
            out[doubt] = np.maximum(need_m[p_idx] - lb, 0.0)
        return out

    def deficit_sum(
        self,
        lateral_m: FloatArray,
        altitude_m: FloatArray,
        need_m: FloatArray,
        lateral_bound_m: float | None = None,
    ) -> FloatArray:
        """``deficit(...).sum(axis=1)`` (P,) without the (P, S) array (the cost's only use).

        The cells are indexed in floating point (small integers, exact) and cast once; the
        exact bound of the doubtful samples reuses their cell and fractional offsets when the
        steps are powers of two (then ``x * (1 / step) == x / step``, as ``lower_bound``).
        ``lateral_bound_m``: a bound of ``|lateral_m|``; when it keeps every point strictly
        inside the grid's lateral span, the lateral clamp and edge test are skipped (no-ops)."""
        s, nl, nz = self.slack.shape
        u = lateral_m - self.lateral0_m
        u *= 1.0 / self.step_lateral_m
        v = altitude_m - self.altitude0_m
        v *= 1.0 / self.step_altitude_m
        fi = np.floor(u)
        inside = lateral_bound_m is not None and (
            -lateral_bound_m > self.lateral0_m + 1e-6
            and lateral_bound_m < self.lateral0_m + (nl - 1) * self.step_lateral_m - 1e-6
        )
        if not inside:  # (else 0 < u < nl - 1: the clamp changes nothing)
            np.clip(fi, 0, nl - 2, out=fi)
        fk = np.floor(v)
        np.clip(fk, 0, nz - 2, out=fk)
        cell = fi * float(nz - 1)
        cell += fk
        cell += self._row_offsets_f()
        floor: NDArray[np.floating[Any]] = self.cell_floor()[cell.astype(np.intp)]
        diag = float(np.hypot(self.step_lateral_m, self.step_altitude_m))
        if not inside and (u.min() < 0.0 or u.max() > nl - 1):
            floor = floor - np.maximum(np.maximum(fi - u, u - fi - 1.0), 0.0) * self.step_lateral_m
        if v.min() < 0.0 or v.max() > nz - 1:
            floor = floor - np.maximum(np.maximum(fk - v, v - fk - 1.0), 0.0) * self.step_altitude_m
        doubt = np.flatnonzero(floor < (need_m + diag)[:, None])
        if not doubt.size:
            return np.zeros(lateral_m.shape[0])
        p_idx = doubt // s
        s_idx = doubt - p_idx * s
        if _pow2(self.step_lateral_m) and _pow2(self.step_altitude_m):
            lb = self._bound_at(
                u.reshape(-1)[doubt],
                v.reshape(-1)[doubt],
                fi.reshape(-1)[doubt].astype(np.intp),
                fk.reshape(-1)[doubt].astype(np.intp),
                s_idx,
            )
        else:
            lb = self.lower_bound(lateral_m[p_idx, s_idx], altitude_m[p_idx, s_idx], s_idx)
        w = np.maximum(need_m[p_idx] - lb, 0.0)
        return np.bincount(p_idx, weights=w, minlength=lateral_m.shape[0]).astype(float)

    def _row_offsets_f(self) -> FloatArray:
        """Per route sample, the first cell of its row in ``cell_floor`` (as floats, exact)."""
        return self._row_offsets().astype(float)

    def _bound_at(
        self,
        u: FloatArray,
        v: FloatArray,
        i0: NDArray[np.intp],
        k0: NDArray[np.intp],
        sample: NDArray[np.intp],
    ) -> FloatArray:
        """``lower_bound`` of flat points given in grid units ``u, v`` with their clamped cell
        ``i0, k0`` (the same arithmetic from there on)."""
        s, nl, nz = self.slack.shape
        fu = (u - i0) * self.step_lateral_m
        fv = (v - k0) * self.step_altitude_m
        flat = self.slack.reshape(-1)
        base_idx = sample * (nl * nz) + i0 * nz + k0
        best = np.full(u.shape, -np.inf)
        for di in (0, 1):
            du = fu - di * self.step_lateral_m
            du2 = du * du
            for dk in (0, 1):
                dv = fv - dk * self.step_altitude_m
                val = flat[base_idx + (di * nz + dk)] - np.sqrt(du2 + dv * dv)
                np.maximum(best, val, out=best)
        return best

    def _row_offsets(self) -> NDArray[np.intp]:
        s, nl, nz = self.slack.shape
        if self._rows is None:
            object.__setattr__(self, "_rows", np.arange(s, dtype=np.intp) * ((nl - 1) * (nz - 1)))
        assert self._rows is not None
        return self._rows

    def lower_bound(
        self,
        lateral_m: FloatArray,
        altitude_m: FloatArray,
        sample: NDArray[np.intp] | None = None,
    ) -> FloatArray:
        """Slack lower bound (P, S) at offsets (P, S): best of the 4 surrounding nodes. With
        ``sample`` the offsets are flat (K,) and ``sample`` gives each one's route sample."""
        s, nl, nz = self.slack.shape
        u = (lateral_m - self.lateral0_m) / self.step_lateral_m
        v = (altitude_m - self.altitude0_m) / self.step_altitude_m
        i0 = np.clip(np.floor(u).astype(np.intp), 0, nl - 2)
        k0 = np.clip(np.floor(v).astype(np.intp), 0, nz - 2)
        rows = np.broadcast_to(np.arange(s)[None, :], u.shape) if sample is None else sample
        return self._bound_at(u, v, i0, k0, rows)


def _pow2(x: float) -> bool:
    """Whether ``x`` is a power of two (its reciprocal is exact)."""
    return x > 0.0 and math.frexp(x)[0] == 0.5


def _zone_boxes(geometry: WorldGeometry) -> tuple[FloatArray, FloatArray]:
    """Horizontal bounding boxes (Z, 2) lo / hi of the no-fly zones grown by the margin."""
    lo, hi = [], []
    assert geometry.no_fly is not None
    m = float(geometry.no_fly.inflate_m)
    for zone in geometry.world.no_fly_zones:
        o = np.asarray(zone.outline_m(), dtype=float)[:, :2]
        lo.append(o.min(axis=0) - m - 1.0)
        hi.append(o.max(axis=0) + m + 1.0)
    return np.array(lo).reshape(-1, 2), np.array(hi).reshape(-1, 2)


def _box_building_slack(
    geometry: WorldGeometry, cxy: FloatArray, z: FloatArray, req: float, cap_m: float
) -> FloatArray | None:
    """Building slack (C, NZ) of whole grid columns when every building is an upright box
    (the generated cities): the candidate boxes and their horizontal distance are found once
    per column, then combined with every altitude; the same arithmetic as
    ``PrismSet.signed_distance`` (``sdf.box_sd``, ``vertical_sd``, ``combine_3d``), capped the
    same way. None when some footprint needs the exact polygon test."""
    b = geometry.buildings
    if getattr(b, "_needs_refine", True) or getattr(b, "inflate_m", 1.0) != 0.0:
        return None
    box = b._box  # (n + 1, 6): cx, cy, hx, hy, floor, ceiling
    out = np.full((len(cxy), len(z)), cap_m)
    reach = req + cap_m
    # candidates: boxes within ``reach`` horizontally (a point at the ground sees exactly those)
    ground = np.zeros((len(cxy), 3))
    ground[:, :2] = cxy
    ip, ib, _ = b.near_pairs(ground, reach)
    if not ip.size:
        return out
    bx = box[ib]
    dh = sdf.box_sd(cxy[ip, 0], cxy[ip, 1], bx[:, 0], bx[:, 1], bx[:, 2], bx[:, 3])
    # per pair and altitude: combine_3d(dh, vertical_sd(z, floor, ceiling)), capped at the
    # reach, less the requirement, the smallest per column kept (compiled: ``kernels``)
    kernels.box_column_slack(
        out,
        ip,
        dh,
        np.ascontiguousarray(bx[:, 4]),
        np.ascontiguousarray(bx[:, 5]),
        np.ascontiguousarray(z, dtype=float),
        float(reach),
        float(req),
    )
    return out
