"""PURE single-path cost (paper eqs. 9-12) with hard-constraint penalties, vectorised over pigeons.

    f = k1 f_solid + k2 f_wind + k3 f_length                                (eq. 12)

``f_solid = sum_i 1/l_i`` over buildings closer than ``l_solid_safe`` (eq. 10), ``f_wind`` the same
over wind zones with each zone's ``safety_m`` (eq. 9), ``l`` clamped to ``epsilon_m``;
``f_length = L / L_max`` (eq. 11, L = length of the smoothed path incl. takeoff/landing columns).

Hard constraints (the paper's singular 1/l and "deny the path"): clearance to buildings (the safety
distance when ``solid_clearance_hard``, else 0), no-fly zones grown by ``no_fly_margin_m``, inside of
wind zones (switch), the altitude band, range, climb angle and curvature (1 / turn radius). Their
violations are summed in metre-like units (depth x length, excess climb, excess length) and an
infeasible path costs ``C + 1 + violation + k3 f_length`` where ``C`` bounds every
feasible cost, so infeasible paths rank below all feasible ones and still among themselves.

Samples are discrete: between two samples ``h`` apart, the distance to a convex obstacle can dip to
``sqrt(d^2 - h^2 / 4)``, so required clearances are raised per path by that sampling margin.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from gcs_planner.mission.model import Vehicle
from gcs_planner.planning import kernels
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.encoding import Encoding
from gcs_planner.planning.field import SlackField
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.smoothing import RouteSmoother, Smoother
from gcs_planner.world import sdf
from gcs_planner.world.query import PrismSet

FloatArray = NDArray[np.float64]
# the route frame's compiled evaluation (``kernels``); False: numpy everywhere (the reference)
USE_KERNELS = True
Stray = tuple[int, NDArray[np.intp], float]  # column (0 start, 1 goal), positions, stray (m)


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
        self.route_altitude_m: float | None = None  # route frame: the corridor route's level
        top = float(geometry.world.bounds_max_m[2])
        self.wind_full_height = bool(
            np.all(self.wind_f <= 0.0) and np.all(self.wind_h >= max(top, s.altitude_max_m))
        )
        segs = [(t[:-1], t[1:]) for t in tubes if len(t) >= 2]
        self.tube_a = np.concatenate([a for a, _ in segs]) if segs else np.zeros((0, 3))
        self.tube_b = np.concatenate([b for _, b in segs]) if segs else np.zeros((0, 3))
        self.tube_radius_m = float(tube_radius_m)
        self.tube_step = max(min(2.0, self.tube_radius_m / 4.0), 0.5)
        self._tube_hclear_m = (-np.inf, -np.inf)  # horizontal distance start / goal -> tubes
        ends = (encoding.start_m, encoding.goal_m)
        if self.tube_a.size:
            seg = np.linalg.norm(self.tube_b - self.tube_a, axis=1)
            k = np.maximum(np.ceil(seg / self.tube_step).astype(int), 1)
            j = np.arange(int(k.sum())) - np.repeat(np.cumsum(k) - k, k)
            i = np.repeat(np.arange(len(k)), k)
            t = (j / k[i])[:, None]
            pts = np.concatenate([self.tube_a[i] + t * (self.tube_b - self.tube_a)[i], self.tube_b])
            self.tube_tree = cKDTree(pts)
            self.tube_lo, self.tube_hi = pts.min(axis=0), pts.max(axis=0)
            hc = [float(np.hypot(pts[:, 0] - e[0], pts[:, 1] - e[1]).min()) for e in ends]
            self._tube_hclear_m = (hc[0], hc[1])
        self.ends_blocked = self._ends_in_tubes(field is None)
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
        # |spline value| <= max |control value| * max_s sum_j |B_sj|, the product's roundings
        # (~12 ulp) well inside the 1e-9 margin
        self._basis_bound = float(np.abs(smoother.b0).sum(axis=1).max()) * (1.0 + 1e-9)
        self._sin_climb = self.tan_climb / float(np.hypot(1.0, self.tan_climb)) * (1.0 - 1e-9)
        self.gap_cap = 2.0 * config.spacing_m()
        self.evaluations = 0
        self.clip_count = 0
        # how many previous calls ``__call__`` remembers: in the route frame all of them (one
        # problem evaluates ~13,000 pigeons, a few MB of keys; paper.yaml: 21 % fewer computed
        # than remembering 3 calls); elsewhere 3, as the line frame's clip counter
        # (``clip_count``, a reported statistic) counts the pigeons actually decoded
        self.memo_calls = 1 << 30 if encoding.frame == "route" else 3
        a0, g0 = smoother.n_vertical_start, smoother.n_vertical_goal
        self._f_start = np.arange(a0) / a0 if a0 else np.zeros(0)
        self._f_goal = np.arange(1, g0 + 1) / g0 if g0 else np.zeros(0)
        b0 = a0 + smoother.n_spline
        self._column_index = np.r_[np.arange(a0), b0 + np.arange(g0)].astype(np.intp)
        self._hclear_start_m = _horizontal_clearance(buildings, encoding.start_m)
        self._hclear_goal_m = _horizontal_clearance(buildings, encoding.goal_m)
        self._memo: dict[bytes, tuple[float, int]] = {}  # pigeon -> (cost, call number)
        self._memo_log: deque[tuple[int, list[bytes]]] = deque()  # keys each call added
        self._calls = 0
        # the route frame's samples, steps and field lookup run compiled (``kernels``); False
        # takes the numpy path (the reference the kernels are tested against)
        # (the kernels read four weights per basis row: at least four control points)
        self.use_kernels = USE_KERNELS and smoother.b0.shape[1] >= 4
        self._band = kernels.band(smoother.b0) if smoother.b0.shape[1] >= 4 else None
        self._bands12 = (
            (*kernels.band(smoother.b1), *kernels.band(smoother.b2))
            if self._band is not None and not isinstance(smoother, RouteSmoother)
            else None
        )
        self._lat_ctrl_max = 0.0  # largest |lateral| of the last kernel call's control points

    def _ends_in_tubes(self, all_samples: bool) -> bool:
        """True when no pigeon can keep out of the tubes: every path's first and last samples
        are its start and goal, and one of them that the tube test reads (every sample, or in
        the route frame with its slack field a vertical column's only) is nearer a tube than
        the tube radius by that test (``_tube_violation``: the KD-tree distance less half the
        step, against a need of at least the radius), so each pigeon has a separation deficit."""
        if not self.tube_a.size:
            return False
        sm = self.smoother
        ends = [
            e
            for e, read in (
                (self.encoding.start_m, all_samples or sm.n_vertical_start > 0),
                (self.encoding.goal_m, all_samples or sm.n_vertical_goal > 0),
            )
            if read
        ]
        if not ends:
            return False
        d, _ = self.tube_tree.query(np.asarray(ends, dtype=float), k=1)
        return bool((d - self.tube_step / 2.0 < self.tube_radius_m - 1e-6).any())

    def __call__(self, x: FloatArray) -> FloatArray:
        """Costs (P,); pigeons identical to one of the last ``memo_calls`` calls' fresh ones are
        not re-evaluated.

        The cost is a pure function of the pigeon, so this changes no value; a converging swarm
        repeats about two thirds of its pigeons exactly (``evaluations`` counts only the new).
        One dictionary with each entry's call number (and the keys each call added, to expire
        them): a lookup costs the same however many calls are remembered."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        keys = [row.tobytes() for row in x]
        out = np.empty(len(x))
        self._calls += 1
        call = self._calls
        oldest = call - self.memo_calls - 1  # the previous memo_calls calls are remembered
        memo = self._memo
        todo: list[int] = []
        for k, key in enumerate(keys):
            got = memo.get(key)
            if got is not None and got[1] > oldest:
                out[k] = got[0]
            else:
                todo.append(k)
        added: list[bytes] = []
        if todo:
            costs = self.evaluate(x[todo]).cost
            out[todo] = costs
            for k, c in zip(todo, costs, strict=True):
                memo[keys[k]] = (float(c), call)
                added.append(keys[k])
        log = self._memo_log
        log.append((call, added))
        while log and log[0][0] <= call - self.memo_calls:
            old_call, old_keys = log.popleft()
            for key in old_keys:
                entry = memo.get(key)
                if entry is not None and entry[1] == old_call:
                    del memo[key]
        return out

    def paths(self, x: FloatArray) -> tuple[FloatArray, FloatArray, int]:
        ctrl, clips = self.encoding.decode(x)
        pts = self.smoother.full_path(ctrl, self.encoding.start_m, self.encoding.goal_m)
        return ctrl, pts, clips

    def evaluate(self, x: FloatArray) -> Evaluation:
        x = np.atleast_2d(np.asarray(x, dtype=float))
        n_p = x.shape[0]
        self.evaluations += n_p
        sm = self.smoother
        route = isinstance(sm, RouteSmoother)
        if route and self.use_kernels:
            ctrl, clips = np.zeros((0, 0, 3)), 0  # the kernel reads the two offsets only
        else:
            ctrl, clips = self.encoding.decode(x)
        a0, n_sp = sm.n_vertical_start, sm.n_spline
        b0 = a0 + n_sp
        s = self.config.settings
        self.clip_count += clips
        climb: FloatArray | None = None
        out_band: FloatArray | None = None
        bend: FloatArray | None = None
        lat_off: FloatArray | None
        dx: FloatArray | None
        dy: FloatArray | None
        dz: FloatArray | None
        seg: FloatArray | None
        if route and self.use_kernels:
            # compiled: samples, length, largest step and climb excess in one pass per pigeon
            px, py, pz, lat_off, length, gap, climb, out_band = self._route_kernel(x)
            n_s = px.shape[1]
            dx = dy = dz = seg = None
        elif self.use_kernels:
            # compiled, line frame: the same, and the curvature term
            px, py, pz, length, gap, climb, out_band, bend = self._line_kernel(ctrl)
            lat_off = None
            n_s = px.shape[1]
            dx = dy = dz = seg = None
        else:
            comp = spline_components(sm.b0, ctrl)  # route frame: offsets (lateral, -, altitude)
            lat_off = np.ascontiguousarray(comp[0]) if route else None  # read four times
            px, py, pz = self._samples(comp, lat_off)
            n_s = px.shape[1]
            dx, dy, dz = np.diff(px, axis=1), np.diff(py, axis=1), np.diff(pz, axis=1)
            # step lengths (P, N-1), computed in place to spare (P, N-1, 3) temporaries
            sq = dx * dx
            tmp = dz * dz
            sq += tmp
            np.multiply(dy, dy, out=tmp)
            sq += tmp
            np.sqrt(sq, out=sq)  # (P, N-1)
            length = sq.sum(axis=1)
            gap = sq.max(axis=1)
            seg = sq
        h = np.maximum(length / max(n_s - 1, 1), 1e-6)  # mean spacing: weight per sample
        parts: dict[str, FloatArray] = {}
        eps = self.config.epsilon_m
        cols: NDArray[np.intp] | slice = slice(None)
        if self.field is not None:
            # route frame: the spline samples read the precomputed slack field; only the vertical
            # columns are queried exactly below
            assert lat_off is not None
            need = np.minimum(
                sampling_margin(max(self.solid_required, 1.0), gap),
                float(sampling_margin(max(self.solid_required, 1.0), self.gap_cap)),
            )
            # the altitude offsets are the spline samples' z (copied into ``pz``)
            if self.use_kernels:
                fld = self.field
                parts["field"] = (
                    kernels.field_deficit_sum(
                        lat_off,
                        pz,
                        a0,
                        need,
                        fld.slack,
                        fld.cell_floor_3d(),
                        fld.lateral0_m,
                        fld.altitude0_m,
                        fld.step_lateral_m,
                        fld.step_altitude_m,
                    )
                    * h
                )
            else:
                lat_bound = float(np.abs(ctrl[..., 0]).max()) * self._basis_bound
                parts["field"] = self.field.deficit_sum(lat_off, pz[:, a0:b0], need, lat_bound) * h
            cols = self._column_index
        n_e = n_s if isinstance(cols, slice) else cols.size
        flat_cache: list[FloatArray] = []

        def flat_points() -> FloatArray:  # (P * n_e, 3) pigeon by pigeon, as (P, n_e, 3)
            if not flat_cache:
                flat_cache.append(np.stack([px[:, cols], py[:, cols], pz[:, cols]], -1))
            return flat_cache[0].reshape(-1, 3)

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
        strays = self._column_strays(px, py) if self.field is not None else None
        q_cols = (
            self._near_columns(
                strays,
                (self._hclear_start_m, self._hclear_goal_m),
                radius + self.buildings.inflate_m,
            )
            if strays is not None
            else None
        )
        if self.buildings.n and n_e and (q_cols is None or q_cols.size):
            if q_cols is None or q_cols.size == n_e:
                q_flat, q_owner = flat_points(), owner
            else:
                # a column the horizontal bound proves far from every building has no pairs:
                # the others' pairs (and their order within each pigeon) are unchanged
                q_flat = flat_points().reshape(n_p, n_e, 3)[:, q_cols].reshape(-1, 3)
                q_owner = np.repeat(np.arange(n_p), q_cols.size)
            ip, ib, d = self.geometry.near_buildings(q_flat, radius)
            path = q_owner[ip]
            deficit = np.maximum(req[path] - d, 0.0)
            v_solid = np.bincount(path, weights=deficit, minlength=n_p) * h
            close = d < self.l_solid_safe
            if close.any() and self.use_kernels:  # the same sums, compiled
                f_solid = kernels.inverse_nearest_sum(
                    path[close], ib[close], d[close], n_p, self.buildings.n, eps
                )
            elif close.any():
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
            ip, _, d = self.no_fly.near_pairs(flat_points(), m_cap)
            path = owner[ip]
            v_nofly = np.bincount(path, weights=np.maximum(m[path] - d, 0.0), minlength=n_p) * h
        parts["no_fly"] = v_nofly

        f_wind = np.zeros(n_p)
        v_wind = np.zeros(n_p)
        if self.wind and self.wind_full_height:
            # cylinders from the ground to above the band: 2D suffices; squared distances keep
            # the square roots to the per-zone minimum and the few samples near a zone
            mw = sampling_margin(1.0, gap)  # (P,)
            wx, wy = px, py
            if route and self._route_wind_m is not None:
                # route frame: a spline sample is within |lateral| of its route sample, so only
                # route samples that close to a zone's reach can matter (the same values)
                # (any bound >= the largest |lateral| keeps a superset: the same values; the
                # control points' bound holds as every basis row sums to ~1, see __init__)
                lat_c = self._lat_ctrl_max if ctrl.size == 0 else float(np.abs(ctrl[..., 0]).max())
                lat = lat_c * self._basis_bound
                reach_m = np.maximum(self.wind_safe, float(mw.max()))
                rel = np.flatnonzero((self._route_wind_m - lat < reach_m).any(axis=1))
                keep = np.concatenate([np.arange(a0), a0 + rel, np.arange(b0, n_s)])
                wx, wy = px[:, keep], py[:, keep]
            d2 = np.empty(wx.shape + (len(self.wind),))
            for w in range(len(self.wind)):  # a handful of zones; vectorised over samples
                ddx = wx - self.wind_c[w, 0]
                ddy = wy - self.wind_c[w, 1]
                np.add(ddx * ddx, ddy * ddy, out=d2[..., w])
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
            dh = np.hypot(px[..., None] - self.wind_c[:, 0], py[..., None] - self.wind_c[:, 1])
            dv = sdf.vertical_sd(pz[..., None], self.wind_f, self.wind_h)
            dw = sdf.combine_3d(dh - self.wind_r, dv)  # (P, N, W)
            lw = dw.min(axis=1)
            f_wind = np.where(lw < self.wind_safe, 1.0 / np.maximum(lw, eps), 0.0).sum(axis=1)
            if self.config.wind_inside_infeasible:
                mw = sampling_margin(1.0, gap)[:, None, None]
                v_wind = np.maximum(mw - dw, 0.0).sum(axis=(1, 2)) * h
        parts["wind"] = v_wind

        z = pz[:, a0:b0]
        lo, hi = s.altitude_min_m, s.altitude_max_m
        if out_band is not None:
            parts["altitude"] = out_band * h
        elif z.size and z.min() >= lo and z.max() <= hi:
            parts["altitude"] = np.zeros(n_p)  # a sum of zeros: the same value, no pass
        else:
            parts["altitude"] = (np.maximum(lo - z, 0.0) + np.maximum(z - hi, 0.0)).sum(axis=1) * h
        parts["range"] = np.maximum(length - self.vehicle.range_m, 0.0)
        if climb is not None:
            parts["climb"] = climb
        else:
            assert dx is not None and dy is not None and dz is not None and seg is not None
            sx, sy, sz = (d[:, a0 : a0 + n_sp - 1] for d in (dx, dy, dz))
            parts["climb"] = self._climb(sx, sy, sz, seg[:, a0 : a0 + n_sp - 1])
        if bend is not None:
            parts["curvature"] = bend if self.vehicle.turn_radius_m > 0 else np.zeros(n_p)
        elif (
            self.vehicle.turn_radius_m > 0
            and not isinstance(sm, RouteSmoother)  # its curvature is zero (route corners)
        ):
            dsp = np.stack([sx, sy, sz], axis=-1)
            kappa = sm.curvature(ctrl)[:, 1:-1]  # the end points join the vertical columns
            over = np.maximum(kappa * self.vehicle.turn_radius_m - 1.0 - 1e-6, 0.0)
            parts["curvature"] = (over * np.linalg.norm(dsp, axis=-1)[:, 1:]).sum(axis=1)
        else:
            parts["curvature"] = np.zeros(n_p)
        if self.tube_a.size and n_e:
            parts["separation"] = self._tube_violation(flat_points(), owner, n_p, gap, strays) * h
        violation = np.sum(list(parts.values()), axis=0)
        f_length = length / self.vehicle.range_m
        base = s.k1 * f_solid + s.k2 * f_wind + s.k3 * np.minimum(f_length, 1.0)
        feasible = violation <= 0.0
        cost = np.where(
            feasible,
            base,
            self.bound + 1.0 + violation + s.k3 * f_length,
        )
        return Evaluation(
            cost, feasible, violation, length, f_solid, f_wind, f_length, parts, clips
        )

    def _route_kernel(self, x: FloatArray) -> tuple[FloatArray, ...]:
        """Route frame, compiled (``kernels.route_paths``): the samples x, y, z (P, N), the
        spline's lateral offsets (P, S), and per pigeon the length, largest step and climb
        excess, and the spline samples' unweighted excursion out of the altitude band: what
        ``_samples``, the step lengths, ``_climb`` and the altitude term give."""
        sm = self.smoother
        assert isinstance(sm, RouteSmoother) and self._band is not None
        c_lat, c_alt = self.encoding.decode_route(x)
        n_p = x.shape[0]
        n_s = sm.n_vertical_start + sm.n_spline + sm.n_vertical_goal
        px, py, pz = np.empty((3, n_p, n_s))
        lat = np.empty((n_p, sm.n_spline))
        length, gap, climb, altitude = np.empty((4, n_p))
        kernels.route_paths(
            self._band[0],
            self._band[1],
            c_lat,
            c_alt,
            sm.route_xy,
            sm.normal_xy,
            self.encoding.start_m,
            self.encoding.goal_m,
            self._f_start,
            self._f_goal,
            self.tan_climb,
            self._sin_climb,
            self.config.settings.altitude_min_m,
            self.config.settings.altitude_max_m,
            px,
            py,
            pz,
            lat,
            length,
            gap,
            climb,
            altitude,
        )
        self._lat_ctrl_max = float(np.abs(c_lat).max())
        return px, py, pz, lat, length, gap, climb, altitude

    def _line_kernel(self, ctrl: FloatArray) -> tuple[FloatArray, ...]:
        """Line frame, compiled (``kernels.line_paths``): the samples x, y, z (P, N), and per
        pigeon the length, largest step, climb excess, unweighted altitude-band excursion and
        curvature term."""
        sm = self.smoother
        assert self._band is not None and self._bands12 is not None
        n_p = ctrl.shape[0]
        n_s = sm.n_vertical_start + sm.n_spline + sm.n_vertical_goal
        px, py, pz = np.empty((3, n_p, n_s))
        length, gap, climb, altitude, bend = np.empty((5, n_p))
        kernels.line_paths(
            self._band[0],
            self._band[1],
            *self._bands12,
            np.ascontiguousarray(ctrl),
            self.encoding.start_m,
            self.encoding.goal_m,
            self._f_start,
            self._f_goal,
            self.tan_climb,
            self._sin_climb,
            self.config.settings.altitude_min_m,
            self.config.settings.altitude_max_m,
            float(self.vehicle.turn_radius_m),
            px,
            py,
            pz,
            length,
            gap,
            climb,
            altitude,
            bend,
        )
        return px, py, pz, length, gap, climb, altitude, bend

    def _samples(
        self, comp: tuple[FloatArray, FloatArray, FloatArray], lateral: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The full paths (vertical columns and spline) as three contiguous (P, N) arrays x, y,
        z, element by element the same arithmetic as ``Smoother.full_path``, from the spline's
        components (``spline_components``; in the route frame its offsets), several times
        cheaper to work on than strided (P, N, 3) views. ``lateral``: ``comp[0]`` contiguous."""
        sm = self.smoother
        a0, n_sp = sm.n_vertical_start, sm.n_spline
        b0 = a0 + n_sp
        n_p = comp[0].shape[0]
        n_s = b0 + sm.n_vertical_goal
        out = np.empty((3, n_p, n_s))
        if isinstance(sm, RouteSmoother):  # ``world_from_offsets``: route + normal * lateral
            lat = comp[0] if lateral is None else lateral
            for k in (0, 1):
                part = out[k][:, a0:b0]
                np.multiply(sm.normal_xy[:, k], lat, out=part)
                np.add(sm.route_xy[:, k], part, out=part)
            out[2][:, a0:b0] = comp[2]
        else:
            for k in range(3):
                out[k][:, a0:b0] = comp[k]
        # ``with_columns``, the three components at once (the same elementwise arithmetic)
        if a0:
            s0 = self.encoding.start_m[:, None, None]
            out[:, :, :a0] = s0 + self._f_start[None, None, :] * (out[:, :, a0 : a0 + 1] - s0)
        if sm.n_vertical_goal:
            g0 = self.encoding.goal_m[:, None, None]
            top = out[:, :, b0 - 1 : b0]
            out[:, :, b0:] = top + self._f_goal[None, None, :] * (g0 - top)
        return out[0], out[1], out[2]

    def _column_strays(self, px: FloatArray, py: FloatArray) -> list[Stray]:
        """Route frame: per vertical column (0 start, 1 goal), its sample positions in
        ``_column_index`` and how far its samples stray horizontally from the column's end
        point (a bound used to skip exact queries of columns far from everything)."""
        sm = self.smoother
        a0, b0 = sm.n_vertical_start, sm.n_vertical_start + sm.n_spline
        out = []
        for end, sel, pos, (cx, cy) in (
            (0, slice(0, a0), np.arange(a0), self.encoding.start_m[:2]),
            (1, slice(b0, None), a0 + np.arange(sm.n_vertical_goal), self.encoding.goal_m[:2]),
        ):
            bx, by = px[:, sel], py[:, sel]
            if bx.size:
                stray = float(np.hypot(np.abs(bx - cx).max(), np.abs(by - cy).max()))
                out.append((end, pos, stray))
        return out

    @staticmethod
    def _near_columns(
        strays: list[Stray], clear_m: tuple[float, float], reach_m: float
    ) -> NDArray[np.intp] | None:
        """The positions of the columns' samples that may lie within ``reach_m`` of an obstacle
        whose horizontal distance from the start (goal) point is ``clear_m``, or None for all.
        A column is skipped when that distance less its stray exceeds the reach by a metre: the
        3D distance is at least the horizontal one, so no query would find it that close."""
        keep = [pos for end, pos, stray in strays if clear_m[end] - stray <= reach_m + 1.0]
        if len(keep) == len(strays):
            return None
        return np.concatenate(keep) if keep else np.zeros(0, dtype=np.intp)

    def _climb(self, sx: FloatArray, sy: FloatArray, sz: FloatArray, seg: FloatArray) -> FloatArray:
        """How far each pigeon's path climbs or descends beyond the climb-angle limit: the sum
        over its steps of ``max(|dz| - tan * hypot(dx, dy) - 1e-6, 0)`` (P,).

        Most swarms have no steep step at all, and a steep step has ``|dz| > sin * seg``; so when
        no step passes that cheap test the answer is zero without the hypot."""
        if not (np.abs(sz) > self._sin_climb * seg).any():
            return np.zeros(sx.shape[0])
        t = self.tan_climb
        return np.maximum(np.abs(sz) - t * np.hypot(sx, sy) - 1e-6, 0.0).sum(axis=1)

    def _tube_violation(
        self,
        flat: FloatArray,
        owner: NDArray[np.int64],
        n_p: int,
        gap: FloatArray,
        strays: list[Stray] | None = None,
    ) -> FloatArray:
        """Deficit of distance to the other vehicles' paths (prioritised planning), per pigeon.

        The tubes are sampled every ``tube_step`` metres into a KD-tree; the distance to the
        nearest sample minus half the step is a lower bound of the distance to the polyline.
        Samples farther than the query's reach read no neighbour and add zero, so columns
        (``strays``, route frame) horizontally beyond it are not queried: the same sums."""
        r = self.tube_radius_m
        need = r + np.minimum(sampling_margin(r, gap), float(sampling_margin(r, self.gap_cap)))
        reach = float(need.max()) + self.tube_step
        inside = np.all((flat >= self.tube_lo - reach) & (flat <= self.tube_hi + reach), axis=1)
        if strays is not None:
            cols = self._near_columns(strays, self._tube_hclear_m, reach)
            if cols is not None:
                n_e = self._column_index.size
                mask = np.zeros(n_e, dtype=bool)
                mask[cols] = True
                inside &= np.tile(mask, n_p)
        near = np.flatnonzero(inside)
        if not near.size:
            return np.zeros(n_p)
        d, _ = self.tube_tree.query(flat[near], k=1, distance_upper_bound=reach)
        d = d - self.tube_step / 2.0
        path = owner[near]
        deficit = np.where(np.isfinite(d), np.maximum(need[path] - d, 0.0), 0.0)
        return np.bincount(path, weights=deficit, minlength=n_p).astype(float)


def spline_components(
    basis: FloatArray, ctrl: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The sampled spline's x, y and z (each (P, S), views) for control points (P, n, 3).

    One stacked (S, n) @ (n, 3) product per pigeon rather than a single large product: the large
    one is faster alone but big enough for OpenBLAS to start its threads, whose spinning doubled
    a plan's CPU time and competes with the other pool workers."""
    out = np.matmul(basis, ctrl)
    return out[..., 0], out[..., 1], out[..., 2]


def _horizontal_clearance(buildings: PrismSet, point_m: FloatArray) -> float:
    """Smallest signed 2D distance from a point's x, y to the buildings' bounding boxes (the
    index's boxes, a lower bound of every footprint's distance); inf without buildings."""
    if not buildings.n:
        return float("inf")
    b = buildings._box[: buildings.n]
    px, py = np.full(1, float(point_m[0])), np.full(1, float(point_m[1]))
    d = sdf.box_sd(px, py, b[:, 0], b[:, 1], b[:, 2], b[:, 3])
    return float(d.min())
