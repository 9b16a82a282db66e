"""PURE domain objects of the world: buildings, wind hazard zones, no-fly zones, bounds.

Everything is in the local ENU frame in metres about the mission origin; z is height above ground
(the city is flat). Geometry queries live in ``world.query``; this module only holds the data.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Solid:
    """A building's true shape: triangles ``faces`` (F, 3) over ``vertices_m`` (V, 3), ENU metres,
    z up (closed bodies have an inside; open ones are surfaces)."""

    vertices_m: FloatArray
    faces: NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class Building:
    """An extruded footprint: a simple polygon (V, 2) in ENU metres, counter-clockwise, not closed.

    ``solid``, when given (buildings from a mesh), is the true shape: overhangs, bridges, sloped
    walls. The footprint and height then describe the prism that encloses it (outline of its
    projection, highest vertex), which the prism-only parts of the planner use; the leg checks
    and the cost measure the solid (``world.mesh``)."""

    footprint_m: FloatArray
    height_m: float
    name: str = ""
    solid: Solid | None = None


@dataclass(frozen=True, eq=False)
class WindZone:
    """The paper's "wind field": a vertical cylinder of hazardous air to keep ``safety_m`` from."""

    center_m: FloatArray  # (2,) east, north
    radius_m: float
    safety_m: float  # l_wind_safe for this zone
    floor_m: float = 0.0
    ceiling_m: float = float("inf")
    name: str = ""


@dataclass(frozen=True, eq=False)
class NoFlyZone:
    """A hard keep-out volume: a polygon (V, 2) or a circle, between ``floor_m`` and ``ceiling_m``."""

    name: str
    polygon_m: FloatArray | None = None  # (V, 2), counter-clockwise, not closed
    center_m: FloatArray | None = None  # (2,) for a circle
    radius_m: float | None = None
    floor_m: float = 0.0
    ceiling_m: float = float("inf")

    @property
    def is_circle(self) -> bool:
        return self.polygon_m is None

    def outline_m(self, segments: int = 48) -> FloatArray:
        """The footprint as a polygon (circles approximated by an outscribed polygon)."""
        if self.polygon_m is not None:
            return np.asarray(self.polygon_m, dtype=float)
        assert self.center_m is not None and self.radius_m is not None
        a = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
        r = self.radius_m / np.cos(np.pi / segments)  # outscribed: the polygon contains the circle
        return np.asarray(self.center_m, dtype=float) + r * np.stack(
            [np.cos(a), np.sin(a)], axis=-1
        )


@dataclass(frozen=True, eq=False)
class World:
    """The static world a mission flies in."""

    buildings: tuple[Building, ...]
    bounds_min_m: FloatArray  # (3,) east, north, up
    bounds_max_m: FloatArray  # (3,)
    wind_zones: tuple[WindZone, ...] = ()
    no_fly_zones: tuple[NoFlyZone, ...] = field(default_factory=tuple)

    def with_no_fly_zone(self, zone: NoFlyZone) -> World:
        return replace(self, no_fly_zones=(*self.no_fly_zones, zone))

    def without_no_fly_zone(self, name: str) -> World:
        return replace(self, no_fly_zones=tuple(z for z in self.no_fly_zones if z.name != name))
