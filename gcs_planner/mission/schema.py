"""The mission file schema (pydantic): field types, ranges, defaults and per-object consistency.

Only shapes and single-object rules live here; rules that need the whole mission (duplicate ids,
starts inside buildings, bounds) are in ``mission.checks``. Unknown keys are errors everywhere, so a
typo never passes silently. The loader maps pydantic's error locations back to YAML lines.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator
from shapely.geometry import Polygon

Pos = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]
Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
LatLon = tuple[Annotated[float, Field(ge=-90, le=90)], Annotated[float, Field(ge=-180, le=180)]]
LatLonAlt = tuple[
    Annotated[float, Field(ge=-90, le=90)], Annotated[float, Field(ge=-180, le=180)], float
]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class OriginModel(Strict):
    lat_deg: Annotated[float, Field(ge=-90, le=90)]
    lon_deg: Annotated[float, Field(ge=-180, le=180)]
    alt_m: float = 0.0


class BoundsModel(Strict):
    min_m: Vec3
    max_m: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> BoundsModel:
        for axis, lo, hi in zip("xyz", self.min_m, self.max_m, strict=True):
            if not hi > lo:
                raise ValueError(f"max_m must exceed min_m on every axis ({axis}: {lo} >= {hi})")
        return self


class CityModel(Strict):
    seed: int = 0
    size_m: tuple[Pos, Pos] = (1000.0, 1000.0)
    origin_m: Vec2 = (0.0, 0.0)
    block_m: Pos = 80.0
    street_m: Pos = 25.0
    height_m: tuple[Pos, Pos] = (15.0, 90.0)
    height_spread: NonNeg = 1.0
    density: Annotated[float, Field(ge=0, le=1)] = 0.7
    lots_per_block: Annotated[int, Field(ge=1, le=8)] = 2
    jitter: Annotated[float, Field(ge=0, lt=0.5)] = 0.15
    keep_clear_m: list[tuple[float, float, Pos]] = []

    @model_validator(mode="after")
    def _heights(self) -> CityModel:
        if self.height_m[0] > self.height_m[1]:
            raise ValueError("height_m must be [min, max] with min <= max")
        return self


class BuildingModel(Strict):
    name: str = ""
    footprint_m: Annotated[list[Vec2], Field(min_length=3)]
    height_m: Pos


# No-fly zones: one vocabulary for mission files (YAML) and the control API (JSON). Every number is
# finite (NaN / infinity are refused: no ceiling is ``null`` or absent) and bounded, so a zone can
# neither poison the planner's arithmetic nor size its work; the API also checks the zone lies near
# the mission (``daemon.api.MAX_ZONE_OUTSIDE_BOUNDS_M``).
MAX_ZONE_VERTICES = 1000
MAX_ZONE_RADIUS_M = 100_000.0
ZONE_ALTITUDE_RANGE_M = (-1000.0, 20_000.0)
ZONE_NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9 _.:+-]*$"
Altitude = Annotated[float, Field(ge=ZONE_ALTITUDE_RANGE_M[0], le=ZONE_ALTITUDE_RANGE_M[1])]


class ZoneStrict(Strict):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _polygon_problem(points: list[tuple[float, float]], what: str) -> str | None:
    """Why ``points`` is not a usable polygon (None: it is): >= 3 distinct vertices, a valid
    (simple) shapely polygon of nonzero area."""
    if len(set(points)) < 3:
        return f"{what} needs at least 3 distinct vertices"
    if len(set(points)) != len(points):
        return f"{what} repeats a vertex (list each vertex once; do not close the ring)"
    shape = Polygon(points)
    if not shape.is_valid:
        return f"{what} is not a simple polygon (it crosses itself or repeats a vertex)"
    if not shape.area > 0:
        return f"{what} has no area"
    return None


class CircleModel(ZoneStrict):
    center_m: Vec2 | None = None
    center_lla: LatLon | None = None
    radius_m: Annotated[float, Field(gt=0, le=MAX_ZONE_RADIUS_M)]

    @model_validator(mode="after")
    def _one_center(self) -> CircleModel:
        if (self.center_m is None) == (self.center_lla is None):
            raise ValueError("give exactly one of center_m or center_lla")
        return self


class ZoneModel(ZoneStrict):
    """A no-fly zone: a polygon (ENU metres or [lat, lon] degrees) or a circle, between floor_m
    and ceiling_m (metres above home; no ceiling: unlimited)."""

    name: Annotated[str, Field(min_length=1, max_length=64, pattern=ZONE_NAME_PATTERN)]
    polygon_m: Annotated[list[Vec2], Field(min_length=3, max_length=MAX_ZONE_VERTICES)] | None = (
        None
    )
    polygon_lla: (
        Annotated[list[LatLon], Field(min_length=3, max_length=MAX_ZONE_VERTICES)] | None
    ) = None
    circle: CircleModel | None = None
    floor_m: Altitude = 0.0
    ceiling_m: Altitude | None = None

    @model_validator(mode="after")
    def _one_shape(self) -> ZoneModel:
        given = [k for k in ("polygon_m", "polygon_lla", "circle") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of polygon_m, polygon_lla or circle")
        if self.ceiling_m is not None and not self.ceiling_m > self.floor_m:
            raise ValueError("ceiling_m must be above floor_m")
        if self.polygon_m is not None:
            problem = _polygon_problem(list(self.polygon_m), "polygon_m")
        elif self.polygon_lla is not None:
            problem = _polygon_problem([(lon, lat) for lat, lon in self.polygon_lla], "polygon_lla")
        else:
            problem = None
        if problem:
            raise ValueError(problem)
        return self

    @property
    def ceiling_or_inf_m(self) -> float:
        return math.inf if self.ceiling_m is None else self.ceiling_m


_ZoneName = Annotated[str, Field(min_length=1, max_length=64, pattern=ZONE_NAME_PATTERN)]


class ApiZoneModel(ZoneModel):
    """A no-fly zone as the control API takes it: a mission file's zone whose name may be left
    out (the daemon then names it ``zone-N``)."""

    name: _ZoneName | None = None  # type: ignore[assignment]


class WindZoneModel(Strict):
    name: str = ""
    center_m: Vec2 | None = None
    center_lla: LatLon | None = None
    radius_m: Pos
    safety_m: Pos | None = None
    floor_m: float = 0.0
    ceiling_m: float = math.inf

    @model_validator(mode="after")
    def _one_center(self) -> WindZoneModel:
        if (self.center_m is None) == (self.center_lla is None):
            raise ValueError("give exactly one of center_m or center_lla")
        return self


class WorldModel(Strict):
    bounds: BoundsModel | None = None
    city: CityModel | None = None
    geojson: str | None = None  # path relative to the mission file
    geojson_default_height_m: Pos = 10.0
    geojson_level_height_m: Pos = 3.0
    mesh: str | None = None  # OBJ / STL / PLY / GLB / glTF, relative to the mission file
    mesh_up_axis: Literal["auto", "y", "z"] = "auto"  # auto: y for glTF / GLB, else z
    mesh_unit_m: Pos = 1.0  # metres per mesh file unit
    buildings: list[BuildingModel] = []
    wind_zones: list[WindZoneModel] = []
    no_fly_zones: list[ZoneModel] = []


class SpeedModel(Strict):
    min: Pos
    max: Pos

    @model_validator(mode="after")
    def _ordered(self) -> SpeedModel:
        if self.min > self.max:
            raise ValueError(f"min ({self.min}) must be <= max ({self.max})")
        return self


class VehicleModel(Strict):
    name: Annotated[str, Field(min_length=1)]
    sysid: Annotated[int, Field(ge=1, le=254)]
    start_m: Vec3 | None = None
    start_lla: LatLonAlt | None = None  # altitude relative to the origin (home) altitude
    goal_m: Vec3 | None = None
    goal_lla: LatLonAlt | None = None
    speed_mps: SpeedModel
    range_m: Pos
    turn_radius_m: Pos
    climb_rate_mps: Pos = 5.0
    descent_rate_mps: Pos = 3.0
    max_climb_angle_deg: Annotated[float, Field(gt=0, le=90)] = 30.0
    takeoff_altitude_m: Pos = 30.0
    link: str | None = None
    signing_key_file: str | None = None  # this vehicle's MAVLink 2 key (path from the mission)
    autopilot: Literal["ardupilot", "px4"] | None = None  # None: as the vehicle's HEARTBEAT says
    final_action: Literal["land", "loiter", "rtl", "none"] = "land"
    acceptance_radius_m: Pos = 2.0

    @model_validator(mode="after")
    def _one_each(self) -> VehicleModel:
        if (self.start_m is None) == (self.start_lla is None):
            raise ValueError("give exactly one of start_m or start_lla")
        if (self.goal_m is None) == (self.goal_lla is None):
            raise ValueError("give exactly one of goal_m or goal_lla")
        return self


class IterationsModel(Strict):
    geomagnetic: Annotated[int, Field(ge=1)] = 100
    landmark: Annotated[int, Field(ge=0)] = 50


class WeightsModel(Strict):
    k1: NonNeg = 1.0
    k2: NonNeg = 1.0
    k3: NonNeg = 10.0


class SafetyModel(Strict):
    building: Pos = 10.0
    wind: Pos = 30.0
    no_fly: NonNeg = 5.0


class AltitudeBandModel(Strict):
    min: NonNeg = 10.0
    max: Pos = 120.0

    @model_validator(mode="after")
    def _ordered(self) -> AltitudeBandModel:
        if not self.max > self.min:
            raise ValueError(f"max ({self.max}) must be above min ({self.min})")
        return self


class PlannerModel(Strict):
    algorithm: Literal["ecm-pio", "pio"] = "ecm-pio"
    pigeons: Annotated[int, Field(ge=2, le=10000)] = 50
    iterations: IterationsModel = IterationsModel()
    waypoints: Annotated[int, Field(ge=1, le=60)] = 10
    velocity_limit: Pos = 1.2
    map_compass_factor: NonNeg = 0.2
    landmark_halving: bool | None = None
    weights: WeightsModel = WeightsModel()
    safety_m: SafetyModel = SafetyModel()
    separation_m: NonNeg = 20.0
    separation_rule: Literal["3d", "4d"] = "4d"
    separation_buffer_s: NonNeg = 30.0
    altitude_m: AltitudeBandModel = AltitudeBandModel()
    seed: int = 1


class EventModel(Strict):
    at_s: NonNeg
    add_no_fly_zone: ZoneModel


class MissionModel(Strict):
    name: Annotated[str, Field(min_length=1)]
    description: str = ""
    origin: OriginModel
    world: WorldModel = WorldModel()
    vehicles: Annotated[list[VehicleModel], Field(min_length=1)]
    planner: PlannerModel = PlannerModel()
    events: list[EventModel] = []
    signing_key_file: str | None = None  # the team's MAVLink 2 key (path from the mission)
