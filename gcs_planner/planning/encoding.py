"""PURE pigeon encoding: a normalised vector in [0, 1]^n <-> the control points of one path.

A pigeon is one path: D intermediate waypoints between a fixed start and a fixed goal.

``route``: like ``line``, but the offsets are taken from a reference route (``corridor``) instead
of the straight line, and the smoother adds them to the route (see ``smoothing.RouteSmoother``).

``line`` (default): waypoint k sits on the vertical plane perpendicular to the horizontal
start -> goal line at fraction k / (D + 1); its decision variables are the lateral offset (within
+-``lateral_m``) and the altitude (within the altitude band). In both frames a start below the top
of the band gets one extra
variable, the altitude of a vertical climb column above it (from the ground: the takeoff that
NAV_TAKEOFF flies, at least the takeoff altitude; in the air: a climb of zero or more metres), and a
goal below the top one extra variable, the altitude of the approach point above it from which the
vehicle descends vertically. ``ground_start`` / ``ground_goal`` mean "has such a column".

Decoded points are clipped to the world bounds and the altitude band; ``decode`` counts how many
coordinates the clip moved (the optimisers clip X itself to [0, 1] and count that separately).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Encoding:
    """Maps normalised pigeons (P, n) to control points (P, D + 2, 3) (see module docstring)."""

    start_m: FloatArray  # (3,) where the vehicle is (ground or air)
    goal_m: FloatArray  # (3,)
    waypoints: int  # D
    frame: str  # "line" | "route"
    lateral_m: float  # half width of the line frame's corridor
    altitude_lo_m: float
    altitude_hi_m: float
    takeoff_lo_m: float  # lowest takeoff altitude (NAV_TAKEOFF target) for a ground start
    bounds_min_m: FloatArray  # (3,)
    bounds_max_m: FloatArray  # (3,)
    ground_start: bool
    ground_goal: bool
    approach_lo_m: float = 0.0  # lowest approach altitude above a goal with a column
    lateral_lo_m: float | None = None  # optional corridor restriction (prioritised replanning)
    lateral_hi_m: float | None = None

    @property
    def dim(self) -> int:
        return 2 * self.waypoints + int(self.ground_start) + int(self.ground_goal)

    # ---- frame -----------------------------------------------------------------------------

    @property
    def _axes(self) -> tuple[FloatArray, FloatArray, float]:
        d = np.asarray(self.goal_m[:2] - self.start_m[:2], dtype=float)
        n = float(np.hypot(*d))
        u = d / n if n > 1e-9 else np.array([1.0, 0.0])
        return u, np.array([-u[1], u[0]]), n

    def _lateral_range(self) -> tuple[float, float]:
        lo = -self.lateral_m if self.lateral_lo_m is None else self.lateral_lo_m
        hi = self.lateral_m if self.lateral_hi_m is None else self.lateral_hi_m
        return lo, hi

    def fractions(self) -> FloatArray:
        return np.arange(1, self.waypoints + 1) / (self.waypoints + 1)

    # ---- decode / encode -------------------------------------------------------------------

    def endpoints(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Spline end points (P, 3): the takeoff top (or the start) and the approach point (or goal)."""
        p = x.shape[0]
        a = np.broadcast_to(self.start_m, (p, 3)).copy()
        b = np.broadcast_to(self.goal_m, (p, 3)).copy()
        col = 0
        top = self.altitude_hi_m
        if self.ground_start:
            lo = min(self.takeoff_lo_m, top)
            a[:, 2] = lo + x[:, col] * (top - lo)
            col += 1
        if self.ground_goal:
            lo = min(self.approach_lo_m, top)
            b[:, 2] = lo + x[:, col] * (top - lo)
        return a, b

    def decode(self, x: FloatArray) -> tuple[FloatArray, int]:
        """Control points (P, D + 2, 3) incl. the spline's end points, and the clip count."""
        x = np.asarray(x, dtype=float)
        p = x.shape[0]
        off = int(self.ground_start) + int(self.ground_goal)
        w = x[:, off:]
        a, b = self.endpoints(x)
        if self.frame == "route":
            # offsets from the reference route: (lateral, unused, absolute altitude); the ends sit
            # on the route (lateral 0) at the columns' altitudes
            lo, hi = self._lateral_range()
            lat = lo + w[:, 0::2] * (hi - lo)
            alt = self.altitude_lo_m + w[:, 1::2] * (self.altitude_hi_m - self.altitude_lo_m)
            mid = np.stack([lat, np.zeros_like(lat), alt], axis=-1)
            ends_a = np.stack([np.zeros(p), np.zeros(p), a[:, 2]], axis=-1)
            ends_b = np.stack([np.zeros(p), np.zeros(p), b[:, 2]], axis=-1)
            return np.concatenate([ends_a[:, None], mid, ends_b[:, None]], axis=1), 0
        if self.frame == "line":
            u, v, n = self._axes
            lo, hi = self._lateral_range()
            lat = lo + w[:, 0::2] * (hi - lo)  # (P, D)
            alt = self.altitude_lo_m + w[:, 1::2] * (self.altitude_hi_m - self.altitude_lo_m)
            base = self.start_m[:2] + self.fractions()[:, None] * (n * u)  # (D, 2)
            xy = base[None] + lat[..., None] * v
            mid = np.concatenate([xy, alt[..., None]], axis=-1)
        else:
            raise ValueError(f"unknown frame {self.frame!r}")
        lo3 = np.array([*self.bounds_min_m[:2], self.altitude_lo_m])
        hi3 = np.array([*self.bounds_max_m[:2], self.altitude_hi_m])
        clipped = np.clip(mid, lo3, hi3)
        count = int(np.count_nonzero(clipped != mid))
        ctrl = np.concatenate([a[:, None], clipped, b[:, None]], axis=1)
        return ctrl, count

    def decode_route(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Route frame: the control points' lateral offsets and altitudes, each (P, D + 2)
        contiguous: ``decode(x)[0][..., 0]`` and ``[..., 2]`` with the same arithmetic, without
        the (P, D + 2, 3) array (the compiled cost reads only these two)."""
        assert self.frame == "route"
        x = np.asarray(x, dtype=float)
        p = x.shape[0]
        off = int(self.ground_start) + int(self.ground_goal)
        d = self.waypoints
        lo, hi = self._lateral_range()
        lat = np.zeros((p, d + 2))
        lat[:, 1:-1] = lo + x[:, off::2] * (hi - lo)
        alt = np.empty((p, d + 2))
        alt[:, 1:-1] = self.altitude_lo_m + x[:, off + 1 :: 2] * (
            self.altitude_hi_m - self.altitude_lo_m
        )
        top = self.altitude_hi_m
        col = 0
        alt[:, 0] = self.start_m[2]
        alt[:, -1] = self.goal_m[2]
        if self.ground_start:
            lo_s = min(self.takeoff_lo_m, top)
            alt[:, 0] = lo_s + x[:, col] * (top - lo_s)
            col += 1
        if self.ground_goal:
            lo_g = min(self.approach_lo_m, top)
            alt[:, -1] = lo_g + x[:, col] * (top - lo_g)
        return lat, alt

    def encode(
        self, mid_m: FloatArray, takeoff_m: float | None = None, approach_m: float | None = None
    ) -> FloatArray:
        """Line frame: the normalised vector for D intermediate waypoints (D, 3) (the inverse of
        ``decode`` for points inside the ranges; used to seed the swarm). Out-of-range values are
        clipped."""
        assert self.frame == "line", "encode is the line frame's; the route frame has route_seed"
        parts: list[FloatArray] = []
        top = self.altitude_hi_m
        if self.ground_start:
            lo = min(self.takeoff_lo_m, top)
            t = takeoff_m if takeoff_m is not None else lo
            parts.append(np.array([(t - lo) / max(top - lo, 1e-9)]))
        if self.ground_goal:
            lo = min(self.approach_lo_m, top)
            t = approach_m if approach_m is not None else lo
            parts.append(np.array([(t - lo) / max(top - lo, 1e-9)]))
        span_z = max(self.altitude_hi_m - self.altitude_lo_m, 1e-9)
        _, v, _ = self._axes
        lo, hi = self._lateral_range()
        lat = (mid_m[:, :2] - self.start_m[:2]) @ v
        w = np.stack(
            [(lat - lo) / max(hi - lo, 1e-9), (mid_m[:, 2] - self.altitude_lo_m) / span_z],
            axis=-1,
        )
        parts.append(w.ravel())
        return np.clip(np.concatenate(parts), 0.0, 1.0)

    def route_seed(
        self, altitude_m: float, takeoff_m: float | None = None, approach_m: float | None = None
    ) -> FloatArray:
        """Route frame: the reference route itself (no lateral offset) at one altitude."""
        assert self.frame == "route"
        parts = []
        top = self.altitude_hi_m
        if self.ground_start:
            lo = min(self.takeoff_lo_m, top)
            t = altitude_m if takeoff_m is None else takeoff_m
            parts.append(np.array([(t - lo) / max(top - lo, 1e-9)]))
        if self.ground_goal:
            lo = min(self.approach_lo_m, top)
            t = altitude_m if approach_m is None else approach_m
            parts.append(np.array([(t - lo) / max(top - lo, 1e-9)]))
        lo, hi = self._lateral_range()
        lat = np.full(self.waypoints, (0.0 - lo) / max(hi - lo, 1e-9))
        alt = np.full(
            self.waypoints,
            (altitude_m - self.altitude_lo_m) / max(self.altitude_hi_m - self.altitude_lo_m, 1e-9),
        )
        parts.append(np.stack([lat, alt], axis=-1).ravel())
        return np.clip(np.concatenate(parts), 0.0, 1.0)

    def straight_mid(self, altitude_m: float) -> FloatArray:
        """The D waypoints (D, 3) on the straight horizontal line at one altitude."""
        f = self.fractions()[:, None]
        xy = self.start_m[:2] + f * (self.goal_m[:2] - self.start_m[:2])
        return np.concatenate([xy, np.full((self.waypoints, 1), altitude_m)], axis=1)

    def along_polyline(self, poly_m: FloatArray) -> FloatArray:
        """Line frame: the D waypoints (D, 3) where a polyline (K, 3) crosses each waypoint's
        plane; seeds the swarm from corridor paths."""
        u, _, n = self._axes
        s = (poly_m[:, :2] - self.start_m[:2]) @ u
        target = self.fractions() * n
        s_mono = np.maximum.accumulate(s)
        idx = np.clip(np.searchsorted(s_mono, target), 1, len(poly_m) - 1)
        s0, s1 = s_mono[idx - 1], s_mono[idx]
        t = np.clip((target - s0) / np.where(s1 > s0, s1 - s0, 1.0), 0.0, 1.0)[:, None]
        return poly_m[idx - 1] + t * (poly_m[idx] - poly_m[idx - 1])
