"""Plain, validated domain objects of a mission (what the schema produces, what the rest consumes).

All positions are ENU metres about ``Mission.origin``; z is height above ground (home altitude).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from gcs_planner.world.geodesy import Origin
from gcs_planner.world.model import NoFlyZone, World


@dataclass(frozen=True, eq=False)
class Vehicle:
    name: str
    sysid: int
    start_m: NDArray[np.float64]  # (3,) ENU; z = 0 means on the ground (a takeoff is planned)
    goal_m: NDArray[np.float64]  # (3,)
    speed_min_mps: float
    speed_max_mps: float
    range_m: float
    turn_radius_m: float
    climb_rate_mps: float = 5.0
    descent_rate_mps: float = 3.0
    max_climb_angle_deg: float = 30.0
    takeoff_altitude_m: float = 30.0
    link: str | None = (
        None  # e.g. "udpin:127.0.0.1:14550", "udpout:127.0.0.1:14551", "tcp:127.0.0.1:5760"
    )
    signing_key_file: str | None = None  # its own MAVLink 2 signing key (the file, never the key)
    autopilot: str = "ardupilot"  # "ardupilot" (home placeholder at seq 0) or "px4"
    # what the mission file says (None: the daemon goes by the vehicle's HEARTBEAT.autopilot)
    autopilot_override: str | None = None
    final_action: str = "land"  # "land", "loiter", "rtl", "none"
    acceptance_radius_m: float = 2.0


@dataclass(frozen=True)
class PlannerSettings:
    algorithm: str = "ecm-pio"  # "ecm-pio" | "pio" (baselines in bench/)
    pigeons: int = 50  # M
    iterations_geomagnetic: int = 100  # Nc1
    iterations_landmark: int = 50  # Nc2
    waypoints: int = 10  # D
    velocity_limit: float = 1.2  # |V| clamp in normalised units
    map_compass_factor: float = 0.2  # R
    landmark_halving: bool | None = None  # None: off for ecm-pio, on for pio
    k1: float = 1.0  # weight of f_solid (buildings), eq. 12
    k2: float = 1.0  # weight of f_wind
    k3: float = 10.0  # weight of f_length
    building_safety_m: float = 10.0  # l_solid_safe
    wind_safety_m: float = 30.0  # default l_wind_safe for zones that do not give one
    no_fly_margin_m: float = 5.0  # clearance kept from no-fly zones
    separation_m: float = 20.0
    # "4d": the vehicles keep separation_m at every moment even when either runs up to
    # separation_buffer_s late or early against the plan (paths may cross at different times);
    # "3d": their whole paths keep it (crossing only above or below)
    separation_rule: str = "4d"
    separation_buffer_s: float = 30.0
    altitude_min_m: float = 10.0
    altitude_max_m: float = 120.0
    seed: int = 1


@dataclass(frozen=True, eq=False)
class ScheduledEvent:
    at_s: float  # seconds after launch
    kind: str  # "add_no_fly_zone"
    zone: NoFlyZone


@dataclass(frozen=True, eq=False)
class Mission:
    name: str
    origin: Origin
    world: World
    vehicles: tuple[Vehicle, ...]
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    events: tuple[ScheduledEvent, ...] = ()
    source: str | None = None  # the file it came from
    signing_key_file: str | None = None  # the team's MAVLink 2 signing key file

    def vehicle(self, sysid: int) -> Vehicle:
        for v in self.vehicles:
            if v.sysid == sysid:
                return v
        raise KeyError(sysid)

    def with_world(self, world: World) -> Mission:
        return replace(self, world=world)
