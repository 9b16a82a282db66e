"""Geofence geometry and checks for one vehicle (pure).

Built from the stored fence items (mission_type 1): inclusion and exclusion polygons (5001/5002,
runs of ``param1`` consecutive vertices) and circles (5003/5004, ``param1`` = radius). As in
ArduPilot, a vehicle must stay inside every inclusion zone and outside every exclusion zone; the
altitude limit (``FENCE_ALT_MAX``, metres above home) is checked separately. Also validates an
uploaded fence before it is accepted (polygons need >= 3 vertices and no self-intersection).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .geo import GeoOrigin, lla_to_enu
from .items import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    MissionItem,
)

# FENCE_BREACH
BREACH_NONE = mavlink.FENCE_BREACH_NONE
BREACH_MINALT = mavlink.FENCE_BREACH_MINALT
BREACH_MAXALT = mavlink.FENCE_BREACH_MAXALT
BREACH_BOUNDARY = mavlink.FENCE_BREACH_BOUNDARY


def polygon_runs(items: Sequence[MissionItem]) -> list[list[MissionItem]] | str:
    """Split fence items into polygons and circles; a string explains why the fence is invalid."""
    runs: list[list[MissionItem]] = []
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
            if not math.isfinite(it.param1):
                return f"polygon at seq {it.seq} has vertex count {it.param1}"
            count = int(round(it.param1))
            if count < 3:
                return f"polygon at seq {it.seq} has {count} vertices (needs >= 3)"
            run = list(items[i : i + count])
            if len(run) < count or any(
                v.command != it.command or not abs(v.param1 - it.param1) < 0.5 for v in run
            ):
                return f"polygon at seq {it.seq} is not {count} consecutive vertices"
            runs.append(run)
            i += count
        elif it.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            if not (it.param1 > 0.0 and math.isfinite(it.param1)):
                return f"circle at seq {it.seq} has radius {it.param1}"
            runs.append([it])
            i += 1
        else:
            runs.append([it])  # return point and others: stored, not enforced
            i += 1
    return runs


def _segments_cross(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> float:
        return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    return (o1 * o2 < 0.0) and (o3 * o4 < 0.0)


def self_intersects(poly: np.ndarray) -> bool:
    """True if two non-adjacent edges of the closed polygon ``(V, 2)`` cross."""
    n = len(poly)
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            if _segments_cross(poly[i], poly[(i + 1) % n], poly[j], poly[(j + 1) % n]):
                return True
    return False


def validate_fence(items: Sequence[MissionItem]) -> str | None:
    """None if the fence can be stored, else the reason (ArduPilot answers MAV_MISSION_ERROR)."""
    runs = polygon_runs(items)
    if isinstance(runs, str):
        return runs
    for run in runs:
        if run[0].command in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
            pts = np.array([[v.x * 1e-7, v.y * 1e-7] for v in run])
            if self_intersects(pts):
                return f"polygon at seq {run[0].seq} intersects itself"
    return None


def _inside_polygon(p: np.ndarray, poly: np.ndarray) -> bool:
    x, y = float(p[0]), float(p[1])
    xs, ys = poly[:, 0], poly[:, 1]
    xj, yj = np.roll(xs, 1), np.roll(ys, 1)
    crosses = ((ys > y) != (yj > y)) & (
        x < (xj - xs) * (y - ys) / np.where(yj == ys, 1e-12, yj - ys) + xs
    )
    return bool(np.count_nonzero(crosses) % 2 == 1)


@dataclass
class Fence:
    """Fence zones in ENU metres about the simulation origin."""

    inclusion_polygons: list[np.ndarray] = field(default_factory=list)
    exclusion_polygons: list[np.ndarray] = field(default_factory=list)
    inclusion_circles: list[tuple[np.ndarray, float]] = field(default_factory=list)
    exclusion_circles: list[tuple[np.ndarray, float]] = field(default_factory=list)

    @classmethod
    def from_items(cls, items: Sequence[MissionItem], origin: GeoOrigin) -> Fence:
        fence = cls()
        runs = polygon_runs(items)
        if isinstance(runs, str):
            return fence
        for run in runs:
            lla = np.array([[v.x * 1e-7, v.y * 1e-7, origin.alt_m] for v in run])
            en = lla_to_enu(lla, origin)[:, :2]
            cmd = run[0].command
            if cmd == FENCE_POLYGON_INCLUSION:
                fence.inclusion_polygons.append(en)
            elif cmd == FENCE_POLYGON_EXCLUSION:
                fence.exclusion_polygons.append(en)
            elif cmd == FENCE_CIRCLE_INCLUSION:
                fence.inclusion_circles.append((en[0], float(run[0].param1)))
            elif cmd == FENCE_CIRCLE_EXCLUSION:
                fence.exclusion_circles.append((en[0], float(run[0].param1)))
        return fence

    @property
    def empty(self) -> bool:
        return not (
            self.inclusion_polygons
            or self.exclusion_polygons
            or self.inclusion_circles
            or self.exclusion_circles
        )

    def boundary_breached(self, pos_en_m: np.ndarray) -> bool:
        p = np.asarray(pos_en_m, dtype=float)[:2]
        for poly in self.inclusion_polygons:
            if not _inside_polygon(p, poly):
                return True
        for poly in self.exclusion_polygons:
            if _inside_polygon(p, poly):
                return True
        for centre, radius in self.inclusion_circles:
            if float(np.hypot(*(p - centre))) > radius:
                return True
        for centre, radius in self.exclusion_circles:
            if float(np.hypot(*(p - centre))) < radius:
                return True
        return False

    def check(self, pos_m: np.ndarray, home_up_m: float, alt_max_m: float | None) -> int:
        """The breach type at ``pos_m`` (ENU), ``BREACH_NONE`` when inside."""
        if alt_max_m is not None and float(pos_m[2]) - home_up_m > alt_max_m:
            return BREACH_MAXALT
        if self.boundary_breached(pos_m):
            return BREACH_BOUNDARY
        return BREACH_NONE
