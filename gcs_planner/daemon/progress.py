"""Following the flight: the mission clock, where each vehicle will be, and who entered a zone.

The mission clock counts seconds since launch on the vehicles' own boot clocks (``time_boot_ms``),
so scheduled events and arrival times are in vehicle time whatever the simulator's speed-up; before
any telemetry (or with none) it falls back to wall time multiplied by ``time_scale``.

Replanning takes time during which the vehicles keep flying, so the planner is given each vehicle
where it will be when the new mission lands (``predict_state``): its position walked ahead along
its remaining waypoints by its ground speed times the expected latency.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from shapely.geometry import Point, Polygon
from shapely.prepared import prep

from gcs_planner.world.model import NoFlyZone


@dataclass
class MissionClock:
    time_scale: float = 1.0
    launched: bool = False
    launch_wall_s: float = 0.0  # time.time() at launch (survives a daemon restart)
    # sysid -> its boot seconds when its launch was confirmed: the mission's time is the longest
    # since any of them (the team's first launch)
    offsets_s: dict[int, float] = field(default_factory=dict)

    def launch(self, boot_s: dict[int, float]) -> None:
        self.launched = True
        self.launch_wall_s = time.time()
        self.offsets_s = {s: b for s, b in boot_s.items() if b > 0}

    def wall_now(self) -> float:
        return (time.time() - self.launch_wall_s) * self.time_scale if self.launched else 0.0

    def now(self, boot_s: dict[int, float]) -> float:
        """Mission seconds since launch (0 before launch)."""
        if not self.launched:
            return 0.0
        vals = [boot_s[s] - off for s, off in self.offsets_s.items() if boot_s.get(s, 0) > 0]
        vals = [v for v in vals if v >= 0]
        return max(vals) if vals else self.wall_now()

    def rebase(self, sysid: int, boot_s: float, now_s: float) -> None:
        """After a reboot: keep this vehicle's clock in step with the mission's."""
        self.offsets_s[sysid] = boot_s - now_s

    def to_json(self) -> dict[str, Any]:
        return {
            "time_scale": self.time_scale,
            "launched": self.launched,
            "launch_wall_s": self.launch_wall_s,
            "offsets_s": {str(k): v for k, v in self.offsets_s.items()},
        }

    @classmethod
    def from_json(cls, d: dict[str, Any], time_scale: float) -> MissionClock:
        return cls(
            time_scale=time_scale,
            launched=bool(d.get("launched")),
            launch_wall_s=float(d.get("launch_wall_s", 0.0)),
            offsets_s={int(k): float(v) for k, v in (d.get("offsets_s") or {}).items()},
        )


class ZoneCheck:
    """Fast point-in-zone tests for the active no-fly zones (each active from ``since_s``)."""

    def __init__(self) -> None:
        self._zones: list[tuple[NoFlyZone, Any, float]] = []

    def set(self, zones: list[tuple[NoFlyZone, float]]) -> None:
        self._zones = [
            (z, prep(Polygon(z.outline_m(96)) if z.is_circle else Polygon(z.polygon_m)), t)
            for z, t in zones
        ]

    def distance_m(self, p: np.ndarray) -> float | None:
        """Plan-view distance from ``p`` to the nearest active zone's footprint (0 inside)."""
        if not self._zones:
            return None
        here = Point(float(p[0]), float(p[1]))
        return min(float(shape.context.distance(here)) for _, shape, _ in self._zones)

    def inside(self, p: np.ndarray, t_s: float) -> list[str]:
        out = []
        for z, shape, since in self._zones:
            if t_s < since or not (z.floor_m <= p[2] <= z.ceiling_m):
                continue
            if z.is_circle:
                assert z.center_m is not None and z.radius_m is not None
                hit = math.hypot(p[0] - z.center_m[0], p[1] - z.center_m[1]) < z.radius_m
            else:
                hit = shape.contains(Point(float(p[0]), float(p[1])))
            if hit:
                out.append(z.name)
        return out


def walk_along(points: np.ndarray, distance_m: float) -> tuple[np.ndarray, int, np.ndarray]:
    """The point ``distance_m`` along the polyline ``points`` (P, 3): (point, index of the next
    vertex after it, unit direction there)."""
    direction = np.zeros(3)
    for i in range(1, len(points)):
        seg = points[i] - points[i - 1]
        n = float(np.linalg.norm(seg))
        if n < 1e-9:
            continue
        direction = seg / n
        if distance_m <= n:
            return points[i - 1] + direction * distance_m, i, direction
        distance_m -= n
    return points[-1].copy(), len(points) - 1, direction


def predict_state(
    position_m: np.ndarray,
    velocity_mps: np.ndarray,
    waypoints_m: np.ndarray,
    next_index: int,
    lead_s: float,
    cruise_speed_mps: float,
    stops: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Where a vehicle flying ``waypoints_m`` from ``position_m`` towards ``waypoints_m[next_index]``
    will be in ``lead_s``: (position, velocity, index of the waypoint it will be flying to).

    ``stops`` (per waypoint, ``planning.flight.stops``): a waypoint the vehicle comes to rest on
    ends the walk, at rest on it (its stop and hold outlast a replan's lead). Walked past such a
    corner at speed, a replanned path started beyond it while the vehicle still rested on it,
    and the leg from there onto the new path cut the building the corner turns round (the tiny
    mission's pop-up replan: 6.8 m inside the safety distance, refused by the resume gate)."""
    speed = float(np.linalg.norm(velocity_mps))
    if speed < 0.5:
        speed = 0.0  # hovering or held: it stays where it is
    speed = min(speed, max(cruise_speed_mps, speed))
    rest = np.asarray(waypoints_m[next_index:], dtype=float)
    if stops is not None and len(rest):
        ahead = np.flatnonzero(np.asarray(stops, dtype=bool)[next_index:])
        if len(ahead):  # the walk ends on the first stop ahead
            rest = rest[: int(ahead[0]) + 1]
    path = np.vstack([position_m[None, :], rest]) if len(rest) else position_m[None, :]
    distance_m = speed * max(lead_s, 0.0)
    point, i, direction = walk_along(path, distance_m)
    at_stop = stops is not None and len(rest) > 0 and distance_m >= _length_m(path)
    if at_stop and bool(np.asarray(stops, dtype=bool)[next_index + len(rest) - 1]):
        return rest[-1].copy(), np.zeros(3), next_index + len(rest) - 1
    if speed == 0.0:
        direction = np.zeros(3)
    idx = min(next_index + max(i - 1, 0), len(waypoints_m) - 1)
    return point, direction * speed, idx


def _length_m(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0
