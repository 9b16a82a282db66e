"""PURE no-fly zones -> MAVLink fence items (mission_type 1), refusing bad polygons before upload.

Polygons become NAV_FENCE_POLYGON_VERTEX_EXCLUSION (5002) vertices, each carrying the vertex count
in param1; circles become NAV_FENCE_CIRCLE_EXCLUSION (5004) with the radius in param1; an optional
inclusion polygon (5001), e.g. the world bounds, comes first. MAVLink fences are 2D: a zone's floor
and ceiling are not carried (the vehicle keeps out of the whole column; the planner knows better).

A polygon with fewer than 3 vertices or that crosses itself is refused here with ``FenceError``:
on real vehicles an invalid polygon has silently disabled the whole fence.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from shapely.geometry import LinearRing, Polygon
from shapely.validation import explain_validity

from gcs_planner.errors import GcsPlannerError
from gcs_planner.mavlink.items import FRAME_GLOBAL, MISSION_TYPE_FENCE, MissionItem, deg_e7
from gcs_planner.world.geodesy import Origin, en_to_lonlat
from gcs_planner.world.model import NoFlyZone

CMD_FENCE_RETURN_POINT = mavlink2.MAV_CMD_NAV_FENCE_RETURN_POINT
CMD_FENCE_POLYGON_VERTEX_INCLUSION = mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
CMD_FENCE_POLYGON_VERTEX_EXCLUSION = mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CMD_FENCE_CIRCLE_INCLUSION = mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CMD_FENCE_CIRCLE_EXCLUSION = mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
CMD_RALLY_POINT = mavlink2.MAV_CMD_NAV_RALLY_POINT
MAX_FENCE_VERTICES = 70  # ArduPilot's default fence storage (NO_SPACE beyond it)


class FenceError(GcsPlannerError):
    """A no-fly zone cannot be expressed as a valid fence."""

    def __init__(self, reason: str, *, zone: str | None = None) -> None:
        self.reason = reason
        self.zone = zone
        super().__init__(str(self))

    def __str__(self) -> str:
        return f"fence: zone {self.zone!r}: {self.reason}" if self.zone else f"fence: {self.reason}"


def validate_polygon(polygon_m: ArrayLike, name: str = "") -> NDArray[np.float64]:
    """The polygon (V, 2) without a closing duplicate, or FenceError saying what is wrong."""
    p = np.asarray(polygon_m, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise FenceError(
            f"polygon must be a list of [east, north] points, got shape {p.shape}", zone=name
        )
    if not np.all(np.isfinite(p)):
        raise FenceError("polygon has non-finite coordinates", zone=name)
    if len(p) > 1 and np.allclose(p[0], p[-1]):
        p = p[:-1]  # a closed ring: the fence format repeats no vertex
    if len(p) < 3:
        raise FenceError(
            f"polygon has {len(p)} vertices; a fence polygon needs at least 3", zone=name
        )
    if len(np.unique(np.round(p, 6), axis=0)) < len(p):
        raise FenceError("polygon repeats a vertex", zone=name)
    if np.linalg.matrix_rank(p - p.mean(axis=0), tol=1e-6) < 2:
        raise FenceError("polygon has no area (its vertices are collinear)", zone=name)
    ring = LinearRing(p)
    if not ring.is_simple:
        raise FenceError(f"polygon crosses itself ({explain_validity(Polygon(p))})", zone=name)
    return p


def _fence_item(command: int, param1: float, lon_deg: float, lat_deg: float) -> MissionItem:
    return MissionItem(
        seq=0,
        frame=FRAME_GLOBAL,
        command=command,
        current=0,
        autocontinue=1,
        param1=float(param1),
        param2=0.0,
        param3=0.0,
        param4=0.0,
        x=deg_e7(lat_deg),
        y=deg_e7(lon_deg),
        z=0.0,
        mission_type=MISSION_TYPE_FENCE,
    )


def _vertex_items(
    polygon_m: NDArray[np.float64], origin: Origin, command: int
) -> list[MissionItem]:
    # p1 = vertex count, repeated on every vertex (ArduPilot groups consecutive vertices by it)
    n = len(polygon_m)
    return [_fence_item(command, n, lon, lat) for lon, lat in en_to_lonlat(polygon_m, origin)]


def _circle_item(center_m: ArrayLike, radius_m: float, origin: Origin, command: int) -> MissionItem:
    lon, lat = en_to_lonlat(np.asarray(center_m, dtype=float).reshape(1, 2), origin)[0]
    return _fence_item(command, radius_m, lon, lat)


def bounds_polygon_m(bounds_min_m: ArrayLike, bounds_max_m: ArrayLike) -> NDArray[np.float64]:
    """The world bounds' footprint as a counter-clockwise rectangle, for an inclusion fence."""
    lo, hi = np.asarray(bounds_min_m, dtype=float), np.asarray(bounds_max_m, dtype=float)
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])


def fence_items(
    zones: Sequence[NoFlyZone],
    origin: Origin,
    *,
    inclusion_m: ArrayLike | None = None,
    max_items: int | None = None,
) -> list[MissionItem]:
    """Fence items for ``zones`` (exclusions) and an optional inclusion polygon, seq from 0.

    Raises FenceError for an invalid polygon or circle, and when more than ``max_items`` items
    would be needed (pass ``MAX_FENCE_VERTICES`` for ArduPilot's default storage).
    """
    items: list[MissionItem] = []
    if inclusion_m is not None:
        items += _vertex_items(
            validate_polygon(inclusion_m, "inclusion"), origin, CMD_FENCE_POLYGON_VERTEX_INCLUSION
        )
    for zone in zones:
        if zone.polygon_m is not None:
            poly = validate_polygon(zone.polygon_m, zone.name)
            items += _vertex_items(poly, origin, CMD_FENCE_POLYGON_VERTEX_EXCLUSION)
        else:
            if zone.center_m is None or zone.radius_m is None:
                raise FenceError(
                    "zone has neither a polygon nor a centre and radius", zone=zone.name
                )
            c = np.asarray(zone.center_m, dtype=float).reshape(-1)
            if c.shape != (2,) or not np.all(np.isfinite(c)):
                raise FenceError("circle centre must be [east, north]", zone=zone.name)
            if not (np.isfinite(zone.radius_m) and zone.radius_m > 0):
                raise FenceError(
                    f"circle radius must be positive, got {zone.radius_m}", zone=zone.name
                )
            items.append(_circle_item(c, zone.radius_m, origin, CMD_FENCE_CIRCLE_EXCLUSION))
    if max_items is not None and len(items) > max_items:
        raise FenceError(f"{len(items)} fence items needed, the vehicle stores at most {max_items}")
    return [replace(it, seq=i) for i, it in enumerate(items)]  # fence seq 0 is a real item
