"""PURE single-path cost (paper eqs. 9-12) with hard-constraint penalties, vectorised over pigeons.

    f = k1 f_solid + k2 f_wind + k3 f_length                                (eq. 12)

``f_solid = sum_i 1/l_i`` over buildings closer than ``l_solid_safe`` (eq. 10), ``f_wind`` the same
over wind zones with each zone's ``safety_m`` (eq. 9), ``l`` clamped to ``epsilon_m``;
``f_length = L / L_max`` (eq. 11, L = length of the smoothed path incl. takeoff/landing columns).

Hard constraints (the paper's singular 1/l and "deny the path"): clearance to buildings (the safety
distance when ``solid_clearance_hard``, else 0), no-fly zones grown by ``no_fly_margin_m``, inside of
wind zones (switch), the altitude band, range, climb angle and curvature (1 / turn radius). Their
violations are summed in metre-like units (depth x length, excess climb, excess length) and an
infeasible path costs ``C + 1 + penalty_scale * violation + k3 f_length`` where ``C`` bounds every
feasible cost, so infeasible paths rank below all feasible ones and still among themselves.

Samples are discrete: between two samples ``h`` apart, the distance to a convex obstacle can dip to
``sqrt(d^2 - h^2 / 4)``, so required clearances are raised per path by that sampling margin.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from gcs_planner.mission.model import Vehicle
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.encoding import Encoding
from gcs_planner.planning.field import SlackField
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.smoothing import RouteSmoother, Smoother
from gcs_planner.world import sdf

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Evaluation:
    cost: FloatArray  # (P,)
    feasible: NDArray[np.bool_]  # (P,)
    violation: FloatArray  # (P,) total, metre-like units
    length_m: FloatArray  # (P,)
    f_solid: FloatArray
    f_wind: FloatArray
    f_length: FloatArray
    parts: dict[str, FloatArray]  # violation by constraint, (P,) each
    clip_count: int


def sampling_margin(required_m: FloatArray | float, gap_m: FloatArray | float) -> FloatArray:
    r = np.asarray(required_m, dtype=float)
    return np.sqrt(r * r + (np.asarray(gap_m) / 2.0) ** 2) - r


def point_segment_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distances (N, T) from points (N, 3) to segments a -> b (T, 3)."""
    ab = b - a
    l2 = np.einsum("tk,tk->t", ab, ab)
    ap = p[:, None, :] - a[None]
    t = np.clip(np.einsum("ntk,tk->nt", ap, ab) / np.where(l2 > 0, l2, 1.0), 0.0, 1.0)
    d = ap - t[..., None] * ab[None]
    return np.sqrt(np.einsum("ntk,ntk->nt", d, d))


class PathCost:
    """Evaluates pigeons (P, n) of one vehicle; ``__call__`` returns the costs (P,)."""

    def __init__(
        self,
        vehicle: Vehicle,
        config: PlannerConfig,
        encoding: Encoding,
        smoother: Smoother,
        geometry: WorldGeometry,
        *,
        tubes: Sequence[FloatArray] = (),
        tube_radius_m: float = 0.0,
        field: SlackField | None = None,
    ) -> None:
        s = config.settings
        self.vehicle = vehicle
        self.config = config
        self.encoding = encoding
        self.smoother = smoother
        self.geometry = geometry
        self.field = field
        self.buildings = geometry.buildings
        self.no_fly = geometry.no_fly
        buildings = geometry.buildings
        self.l_solid_safe = float(s.building_safety_m)
        self.solid_required = self.l_solid_safe if config.solid_clearance_hard else 0.0
        self.wind = tuple(geometry.world.wind_zones)
        self.wind_c = np.array([z.center_m for z in self.wind], dtype=float).reshape(-1, 2)
        self.wind_r = np.array([z.radius_m for z in self.wind], dtype=float)
        self.wind_f = np.array([z.floor_m for z in self.wind], dtype=float)
        self.wind_h = np.array([z.ceiling_m for z in self.wind], dtype=float)
        self.wind_safe = np.array(
            [z.safety_m if z.safety_m is not None else s.wind_safety_m for z in self.wind],
            dtype=float,
        )
        self.tubes = tuple(np.asarray(t, dtype=float) for t in tubes)
        self.seed_routes: tuple[FloatArray, ...] = ()  # extra seeds (see single.seeds)
        top = float(geometry.world.bounds_max_m[2])
        self.wind_full_height = bool(
            np.all(self.wind_f <= 0.0) and np.all(self.wind_h >= max(top, s.altitude_max_m))
        )
        segs = [(t[:-1], t[1:]) for t in tubes if len(t) >= 2]
        self.tube_a = np.concatenate([a for a, _ in segs]) if segs else np.zeros((0, 3))
        self.tube_b = np.concatenate([b for _, b in segs]) if segs else np.zeros((0, 3))
        self.tube_radius_m = float(tube_radius_m)
        self.tube_step = max(min(2.0, self.tube_radius_m / 4.0), 0.5)
        if self.tube_a.size:
            seg = np.linalg.norm(self.tube_b - self.tube_a, axis=1)
            k = np.maximum(np.ceil(seg / self.tube_step).astype(int), 1)
            j = np.arange(int(k.sum())) - np.repeat(np.cumsum(k) - k, k)
            i = np.repeat(np.arange(len(k)), k)
            t = (j / k[i])[:, None]
            pts = np.concatenate([self.tube_a[i] + t * (self.tube_b - self.tube_a)[i], self.tube_b])
            self.tube_tree = cKDTree(pts)
            self.tube_lo, self.tube_hi = pts.min(axis=0), pts.max(axis=0)
        # route frame: distance of each route sample to each wind zone's edge (wind prefilter)
        self._route_wind_m: FloatArray | None = None
        if isinstance(smoother, RouteSmoother) and self.wind:
            rxy = smoother.route_xy
            self._route_wind_m = (
                np.hypot(
                    rxy[:, None, 0] - self.wind_c[None, :, 0],
                    rxy[:, None, 1] - self.wind_c[None, :, 1],
                )
                - self.wind_r[None, :]
            )
        eps = config.epsilon_m
        self.bound = s.k1 * max(buildings.n, 1) / eps + s.k2 * max(len(self.wind), 1) / eps + s.k3
        self.tan_climb = float(np.tan(np.radians(vehicle.max_climb_angle_deg)))
        self.gap_cap = 2.0 * config.spacing_m()
        self.evaluations = 0
        self.clip_count = 0
        self.memo_calls = 3  # how many previous calls ``__call__`` remembers
        self._memo: list[dict[bytes, float]] = []

    def __call__(self, x: FloatArray) -> FloatArray:
        """Costs (P,); pigeons identical to one of the last few calls' are not re-evaluated.

        The cost is a pure function of the pigeon, so this changes no value; a converging swarm
        repeats about two thirds of its pigeons exactly (``evaluations`` counts only the new)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        keys = [row.tobytes() for row in x]
        out = np.empty(len(x))
        todo: list[int] = []
        for k, key in enumerate(keys):
            for memo in self._memo:
                got = memo.get(key)
                if got is not None:
                    out[k] = got
                    break
            else:
                todo.append(k)
        fresh: dict[bytes, float] = {}
        if todo:
            costs = self.evaluate(x[todo]).cost
            out[todo] = costs
            fresh = {keys[k]: float(c) for k, c in zip(todo, costs, strict=True)}
        self._memo = [fresh, *self._memo[: self.memo_calls - 1]]
        return out

    def paths(self, x: FloatArray) -> tuple[FloatArray, FloatArray, int]:
        ctrl, clips = self.encoding.decode(x)
        pts = self.smoother.full_path(ctrl, self.encoding.start_m, self.encoding.goal_m)
        return ctrl, pts, clips

    def evaluate(self, x: FloatArray) -> Evaluation:
        x = np.atleast_2d(np.asarray(x, dtype=float))
        n_p = x.shape[0]
        self.evaluations += n_p
        ctrl, clips = self.encoding.decode(x)
        sm = self.smoother
        off = None
        if isinstance(sm, RouteSmoother):
            off = np.matmul(sm.b0, ctrl)  # offsets, read by the slack field below
            sp_all = sm.world_from_offsets(off)
        else:
            sp_all = sm.spline(ctrl)
        pts = sm.with_columns(sp_all, self.encoding.start_m, self.encoding.goal_m)
        self.clip_count += clips
        s = self.config.settings
        n_s = pts.shape[1]
        dpts = np.diff(pts, axis=1)
        seg = np.sqrt(np.einsum("psk,psk->ps", dpts, dpts))  # (P, N-1)
        length = seg.sum(axis=1)
        gap = seg.max(axis=1)
        h = np.maximum(length / max(n_s - 1, 1), 1e-6)  # mean spacing: weight per sample
        parts: dict[str, FloatArray] = {}
        eps = self.config.epsilon_m
        if self.field is not None:
            # route frame: the spline samples read the precomputed slack field; only the vertical
            # columns are queried exactly below
            assert off is not None
            need = np.minimum(
                sampling_margin(max(self.solid_required, 1.0), gap),
                float(sampling_margin(max(self.solid_required, 1.0), self.gap_cap)),
            )
            parts["field"] = self.field.deficit_sum(off[..., 0], off[..., 2], need) * h
            a, b = sm.n_vertical_start, sm.n_vertical_start + sm.n_spline
            exact = np.concatenate([pts[:, :a], pts[:, b:]], axis=1)
        else:
            exact = pts
        n_e = exact.shape[1]
        flat = exact.reshape(-1, 3)
        owner = np.repeat(np.arange(n_p), n_e)

        # buildings: one near_pairs pass gives both the paper's l_i and the per-sample deficits
        # one fixed query radius per problem (the index caches a grid per radius); paths whose
        # sample gaps exceed twice the nominal spacing get a capped margin (they are long detours
        # whose flown legs are checked exactly anyway)
        cap_req = self.solid_required + float(
            sampling_margin(max(self.solid_required, 1.0), self.gap_cap)
        )
        margin = sampling_margin(max(self.solid_required, 1.0), gap)  # (P,)
        req = np.minimum(self.solid_required + margin, cap_req)
        radius = max(self.l_solid_safe, cap_req)
        f_solid = np.zeros(n_p)
        v_solid = np.zeros(n_p)
        if self.buildings.n and n_e:
            ip, ib, d = self.geometry.near_buildings(flat, radius)
            path = owner[ip]
            deficit = np.maximum(req[path] - d, 0.0)
            v_solid = np.bincount(path, weights=deficit, minlength=n_p) * h
            close = d < self.l_solid_safe
            if close.any():
                key = path[close] * self.buildings.n + ib[close]
                uk, inv = np.unique(key, return_inverse=True)
                lmin = np.full(uk.size, np.inf)
                np.minimum.at(lmin, inv, d[close])
                f_solid = np.bincount(
                    uk // self.buildings.n, weights=1.0 / np.maximum(lmin, eps), minlength=n_p
                ).astype(float)
        parts["buildings"] = v_solid

        v_nofly = np.zeros(n_p)
        if self.no_fly is not None and self.no_fly.n and n_e:
            m_cap = float(sampling_margin(max(s.no_fly_margin_m, 1.0), self.gap_cap))
            m = np.minimum(sampling_margin(max(s.no_fly_margin_m, 1.0), gap), m_cap)
            ip, _, d = self.no_fly.near_pairs(flat, m_cap)
            path = owner[ip]
            v_nofly = np.bincount(path, weights=np.maximum(m[path] - d, 0.0), minlength=n_p) * h
        parts["no_fly"] = v_nofly

        f_wind = np.zeros(n_p)
        v_wind = np.zeros(n_p)
        if self.wind and self.wind_full_height:
            # cylinders from the ground to above the band: 2D suffices; squared distances keep
            # the square roots to the per-zone minimum and the few samples near a zone
            mw = sampling_margin(1.0, gap)  # (P,)
            wp = pts
            if off is not None and self._route_wind_m is not None:
                # route frame: a spline sample is within |lateral| of its route sample, so only
                # route samples that close to a zone's reach can matter (the same values)
                assert isinstance(sm, RouteSmoother)
                lat = float(np.abs(off[..., 0]).max())
                reach_m = np.maximum(self.wind_safe, float(mw.max()))
                rel = np.flatnonzero((self._route_wind_m - lat < reach_m).any(axis=1))
                a0, n_sp = sm.n_vertical_start, sm.n_spline
                keep = np.concatenate([np.arange(a0), a0 + rel, np.arange(a0 + n_sp, pts.shape[1])])
                wp = pts[:, keep]
            px, py = wp[..., 0], wp[..., 1]
            d2 = np.empty(wp.shape[:2] + (len(self.wind),))
            for w in range(len(self.wind)):  # a handful of zones; vectorised over samples
                dx = px - self.wind_c[w, 0]
                dy = py - self.wind_c[w, 1]
                np.add(dx * dx, dy * dy, out=d2[..., w])
            lw = np.sqrt(d2.min(axis=1, initial=np.inf)) - self.wind_r  # (P, W)
            f_wind = np.where(lw < self.wind_safe, 1.0 / np.maximum(lw, eps), 0.0).sum(axis=1)
            if self.config.wind_inside_infeasible:
                reach = self.wind_r[None, :] + mw[:, None]  # (P, W)
                hit = d2 < (reach * reach)[:, None, :]
                if hit.any():
                    ip, _, iw = np.nonzero(hit)
                    dw = np.sqrt(d2[hit]) - self.wind_r[iw]
                    v_wind = np.bincount(ip, weights=mw[ip] - dw, minlength=n_p) * h
        elif self.wind:
            dh = np.hypot(
                pts[..., None, 0] - self.wind_c[:, 0], pts[..., None, 1] - self.wind_c[:, 1]
            )
            dv = sdf.vertical_sd(pts[..., None, 2], self.wind_f, self.wind_h)
            dw = sdf.combine_3d(dh - self.wind_r, dv)  # (P, N, W)
            lw = dw.min(axis=1)
            f_wind = np.where(lw < self.wind_safe, 1.0 / np.maximum(lw, eps), 0.0).sum(axis=1)
            if self.config.wind_inside_infeasible:
                mw = sampling_margin(1.0, gap)[:, None, None]
                v_wind = np.maximum(mw - dw, 0.0).sum(axis=(1, 2)) * h
        parts["wind"] = v_wind

        sp = sp_all
        z = sp[..., 2]
        lo, hi = s.altitude_min_m, s.altitude_max_m
        parts["altitude"] = (np.maximum(lo - z, 0.0) + np.maximum(z - hi, 0.0)).sum(axis=1) * h
        parts["range"] = np.maximum(length - self.vehicle.range_m, 0.0)
        dsp = dpts[:, sm.n_vertical_start : sm.n_vertical_start + sm.n_spline - 1]
        parts["climb"] = np.maximum(
            np.abs(dsp[..., 2]) - self.tan_climb * np.hypot(dsp[..., 0], dsp[..., 1]) - 1e-6, 0.0
        ).sum(axis=1)
        if (
            self.config.check_curvature
            and self.vehicle.turn_radius_m > 0
            and not isinstance(sm, RouteSmoother)  # its curvature is zero (route corners)
        ):
            kappa = sm.curvature(ctrl)[:, 1:-1]  # the end points join the vertical columns
            over = np.maximum(kappa * self.vehicle.turn_radius_m - 1.0 - 1e-6, 0.0)
            parts["curvature"] = (over * np.linalg.norm(dsp, axis=-1)[:, 1:]).sum(axis=1)
        else:
            parts["curvature"] = np.zeros(n_p)
        if self.tube_a.size and n_e:
            parts["separation"] = self._tube_violation(flat, owner, n_p, gap) * h
        violation = np.sum(list(parts.values()), axis=0)
        f_length = length / self.vehicle.range_m
        base = s.k1 * f_solid + s.k2 * f_wind + s.k3 * np.minimum(f_length, 1.0)
        feasible = violation <= 0.0
        cost = np.where(
            feasible,
            base,
            self.bound + 1.0 + self.config.penalty_scale * violation + s.k3 * f_length,
        )
        return Evaluation(
            cost, feasible, violation, length, f_solid, f_wind, f_length, parts, clips
        )

    def _tube_violation(
        self, flat: FloatArray, owner: NDArray[np.int64], n_p: int, gap: FloatArray
    ) -> FloatArray:
        """Deficit of distance to the other vehicles' paths (prioritised planning), per pigeon.

        The tubes are sampled every ``tube_step`` metres into a KD-tree; the distance to the
        nearest sample minus half the step is a lower bound of the distance to the polyline."""
        r = self.tube_radius_m
        need = r + np.minimum(sampling_margin(r, gap), float(sampling_margin(r, self.gap_cap)))
        reach = float(need.max()) + self.tube_step
        near = np.flatnonzero(
            np.all((flat >= self.tube_lo - reach) & (flat <= self.tube_hi + reach), axis=1)
        )
        if not near.size:
            return np.zeros(n_p)
        d, _ = self.tube_tree.query(flat[near], k=1, distance_upper_bound=reach)
        d = d - self.tube_step / 2.0
        path = owner[near]
        deficit = np.where(np.isfinite(d), np.maximum(need[path] - d, 0.0), 0.0)
        return np.bincount(path, weights=deficit, minlength=n_p).astype(float)
