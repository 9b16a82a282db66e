"""PURE world geometry as the planner queries it: indexed prism sets built once per world.

Buildings (raw footprints), no-fly zones grown by the no-fly margin, wind zones (raw cylinders);
``leg_clearance`` is the one conservative test every flown straight leg must pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_planner.world.model import World
from gcs_planner.world.query import PrismSet

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class WorldGeometry:
    world: World
    buildings: PrismSet
    no_fly: PrismSet | None  # inflated by the no-fly margin
    wind: PrismSet | None  # the raw cylinders
    building_required_m: float  # hard clearance to buildings
    wind_hard: bool

    @classmethod
    def build(
        cls,
        world: World,
        *,
        building_required_m: float,
        no_fly_margin_m: float,
        wind_hard: bool = True,
    ) -> WorldGeometry:
        nf = (
            PrismSet.from_no_fly_zones(world.no_fly_zones, inflate_m=no_fly_margin_m)
            if world.no_fly_zones
            else None
        )
        wz = PrismSet.from_wind_zones(world.wind_zones) if world.wind_zones else None
        return cls(
            world,
            PrismSet.from_buildings(world.buildings),
            nf,
            wz,
            float(building_required_m),
            wind_hard,
        )

    def leg_margins(self, a: FloatArray, b: FloatArray) -> FloatArray:
        """Per leg (M,), the smallest slack over all hard constraints, metres: building clearance
        minus the required clearance, clearance to the grown no-fly zones, and (when hard) to the
        inside of wind zones. Non-negative = the leg is clear."""
        a = np.asarray(a, dtype=float).reshape(-1, 3)
        b = np.asarray(b, dtype=float).reshape(-1, 3)
        req = self.building_required_m
        out = self.buildings.segment_clearance(a, b, max(req, 1.0) + 1.0) - req
        if self.no_fly is not None:
            out = np.minimum(out, self.no_fly.segment_clearance(a, b, 1.0))
        if self.wind is not None and self.wind_hard:
            out = np.minimum(out, self.wind.segment_clearance(a, b, 1.0))
        return out

    def building_clearance(self, waypoints_m: FloatArray, cap_m: float = 1000.0) -> float:
        """Smallest distance from the legs of a polyline (K, 3) to any building (capped)."""
        w = np.asarray(waypoints_m, dtype=float)
        if len(w) < 2:
            return float(self.buildings.signed_distance(w, cap_m).min(initial=cap_m))
        return float(self.buildings.segment_clearance(w[:-1], w[1:], cap_m).min())

    def no_fly_clearance(self, waypoints_m: FloatArray, cap_m: float = 1000.0) -> float:
        """Smallest distance from the legs to the grown no-fly zones (capped; negative = inside)."""
        if self.no_fly is None:
            return cap_m
        w = np.asarray(waypoints_m, dtype=float)
        if len(w) < 2:
            return float(self.no_fly.signed_distance(w, cap_m).min(initial=cap_m))
        return float(self.no_fly.segment_clearance(w[:-1], w[1:], cap_m).min())
