"""PURE plan -> MAVLink mission items: the one item builder the daemon and the exporters share.

``MissionItem`` is the field set of MISSION_ITEM_INT as an immutable value (NaN-aware equality, so
a NaN yaw compares equal to itself). ``mission_items`` turns a planned path into the item list a
vehicle flies: [ArduPilot home placeholder], takeoff from a ground start, DO_CHANGE_SPEED at the
planned cruise speed, one NAV_WAYPOINT per planned waypoint after the start, then the final action
(a planned final landing column is the NAV_LAND). A waypoint the vehicle must stop on
(``planning.flight.holds``: a corner too sharp to round within the corner budget, a column's end)
carries a hold time in param1, which makes ArduCopter stop there instead of rounding it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.mission.model import Vehicle
from gcs_planner.planning import flight
from gcs_planner.planning.result import VehiclePlan
from gcs_planner.world.geodesy import Origin, enu_to_lla

# The MAVLink numbers this module (and the transfer machines importing these names) use, taken
# from pymavlink's generated dialect rather than copied.
FRAME_GLOBAL = mavlink2.MAV_FRAME_GLOBAL
FRAME_MISSION = mavlink2.MAV_FRAME_MISSION
FRAME_GLOBAL_RELATIVE_ALT = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT
FRAME_GLOBAL_INT = mavlink2.MAV_FRAME_GLOBAL_INT
FRAME_GLOBAL_RELATIVE_ALT_INT = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
FRAME_GLOBAL_TERRAIN_ALT = mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT
FRAME_GLOBAL_TERRAIN_ALT_INT = mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
GLOBAL_FRAMES = frozenset(
    {
        FRAME_GLOBAL,
        FRAME_GLOBAL_RELATIVE_ALT,
        FRAME_GLOBAL_INT,
        FRAME_GLOBAL_RELATIVE_ALT_INT,
        FRAME_GLOBAL_TERRAIN_ALT,
        FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)

CMD_NAV_WAYPOINT = mavlink2.MAV_CMD_NAV_WAYPOINT
CMD_NAV_LOITER_UNLIM = mavlink2.MAV_CMD_NAV_LOITER_UNLIM
CMD_NAV_RETURN_TO_LAUNCH = mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH
CMD_NAV_LAND = mavlink2.MAV_CMD_NAV_LAND
CMD_NAV_TAKEOFF = mavlink2.MAV_CMD_NAV_TAKEOFF
CMD_DO_CHANGE_SPEED = mavlink2.MAV_CMD_DO_CHANGE_SPEED

MISSION_TYPE_MISSION = mavlink2.MAV_MISSION_TYPE_MISSION
MISSION_TYPE_FENCE = mavlink2.MAV_MISSION_TYPE_FENCE
MISSION_TYPE_RALLY = mavlink2.MAV_MISSION_TYPE_RALLY

ON_GROUND_BELOW_M = 1.0  # a start lower than this is on the ground: the mission takes off first
FINAL_ACTIONS = ("land", "loiter", "rtl", "none")


def _nan_key(v: float) -> object:
    return "nan" if isinstance(v, float) and math.isnan(v) else v


@dataclass(frozen=True, eq=False)
class MissionItem:
    """One MISSION_ITEM_INT: x/y are degE7 in global frames, z metres (relative in frame 6)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0

    def _key(self) -> tuple[object, ...]:
        return (
            self.seq,
            self.frame,
            self.command,
            self.current,
            self.autocontinue,
            *(_nan_key(float(p)) for p in self.params),
            self.x,
            self.y,
            _nan_key(float(self.z)),
            self.mission_type,
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MissionItem):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7

    def to_message(self, target_system: int, target_component: int = 1) -> Any:
        return mavlink2.MAVLink_mission_item_int_message(
            target_system,
            target_component,
            self.seq,
            self.frame,
            self.command,
            self.current,
            self.autocontinue,
            float(self.param1),
            float(self.param2),
            float(self.param3),
            float(self.param4),
            int(self.x),
            int(self.y),
            float(self.z),
            self.mission_type,
        )

    @classmethod
    def from_message(cls, msg: Any) -> MissionItem:
        """From MISSION_ITEM_INT, or legacy MISSION_ITEM (float lat/lon -> degE7)."""
        kind = msg.get_type()
        if kind == "MISSION_ITEM_INT":
            x, y = int(msg.x), int(msg.y)
        elif kind == "MISSION_ITEM":
            # MISSION_ITEM_INT's encoding: degE7 in global frames, metres * 1e4 in local ones
            scale = (
                1e7 if msg.frame in GLOBAL_FRAMES else (1.0 if msg.frame == FRAME_MISSION else 1e4)
            )
            x, y = _to_int(msg.x * scale), _to_int(msg.y * scale)
        else:
            raise ValueError(f"not a mission item message: {kind}")
        return cls(
            seq=int(msg.seq),
            frame=int(msg.frame),
            command=int(msg.command),
            current=int(msg.current),
            autocontinue=int(msg.autocontinue),
            param1=float(msg.param1),
            param2=float(msg.param2),
            param3=float(msg.param3),
            param4=float(msg.param4),
            x=x,
            y=y,
            z=float(msg.z),
            mission_type=int(getattr(msg, "mission_type", 0) or 0),
        )


def _to_int(v: float) -> int:
    return int(round(v)) if math.isfinite(v) else 0


def deg_e7(deg: float) -> int:
    return int(round(float(deg) * 1e7))


def _lla(enu_m: ArrayLike, origin: Origin) -> np.ndarray:
    return enu_to_lla(np.asarray(enu_m, dtype=float).reshape(-1, 3), origin)


def mission_items(
    vp: VehiclePlan, vehicle: Vehicle, origin: Origin, *, home_placeholder: bool | None = None
) -> list[MissionItem]:
    """The mission for a planned path, flown from the plan's start (takeoff if it is on the ground)."""
    wps = np.asarray(vp.waypoints_m, dtype=float)
    return mission_items_from_waypoints(
        wps,
        vp.cruise_speed_mps,
        vehicle,
        origin,
        takeoff=bool(wps[0, 2] < ON_GROUND_BELOW_M),
        home_placeholder=home_placeholder,
        start_hold_s=float(getattr(vp, "start_hold_s", 0.0)),
    )


def mission_items_from_waypoints(
    waypoints_m: ArrayLike,
    cruise_speed_mps: float,
    vehicle: Vehicle,
    origin: Origin,
    *,
    takeoff: bool,
    home_placeholder: bool | None = None,
    include_start: bool = False,
    start_hold_s: float = 0.0,
) -> list[MissionItem]:
    """Items for ENU waypoints (K, 3), start first, goal last.

    ``start_hold_s``: the plan's start delay, the hold time (param1) of the NAV_WAYPOINT at the
    top of the takeoff column (``flight.start_hold_index``).

    ``waypoints_m[0]`` is where the vehicle is (or will be) when the mission starts: it gets no
    NAV_WAYPOINT unless ``include_start`` (useful for an in-flight re-upload whose start lies a
    turning radius ahead of the vehicle). ``takeoff`` adds NAV_TAKEOFF at the start to the
    vehicle's takeoff altitude, or to the first waypoint's altitude if that is higher.
    ``home_placeholder`` None means: one for ArduPilot (seq 0 is home there), none otherwise.
    """
    wps = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
    if wps.shape[0] < 2 and not include_start:
        raise ValueError("need at least a start and a goal waypoint")
    if not np.all(np.isfinite(wps)):
        raise ValueError("waypoints must be finite")
    if vehicle.final_action not in FINAL_ACTIONS:
        raise ValueError(f"unknown final_action {vehicle.final_action!r}; one of {FINAL_ACTIONS}")
    if home_placeholder is None:
        home_placeholder = vehicle.autopilot == "ardupilot"
    # latitude / longitude of each waypoint's ground point: heights are above the mission datum,
    # so a vertical column in the plan stays vertical (the ENU up of the tangent plane leans away
    # from the local vertical by ~2 cm per 100 m of height per km from the origin)
    ground = wps.copy()
    ground[:, 2] = 0.0
    lla = _lla(ground, origin)
    nan = float("nan")
    out: list[MissionItem] = []

    def add(
        cmd: int, frame: int, p: Sequence[float], lat: int = 0, lon: int = 0, z: float = 0.0
    ) -> None:
        p1, p2, p3, p4 = (float(v) for v in p)
        out.append(
            MissionItem(
                seq=len(out),
                frame=frame,
                command=cmd,
                current=1 if not out else 0,  # MAVSDK's MissionRaw wants exactly one current item
                autocontinue=1,
                param1=p1,
                param2=p2,
                param3=p3,
                param4=p4,
                x=int(lat),
                y=int(lon),
                z=float(z),
                mission_type=MISSION_TYPE_MISSION,
            )
        )

    if home_placeholder:
        # ArduPilot overwrites seq 0 with the real home; send the start, absolute altitude, as
        # Mission Planner does.
        add(
            CMD_NAV_WAYPOINT,
            FRAME_GLOBAL,
            (0, 0, 0, 0),
            deg_e7(lla[0, 0]),
            deg_e7(lla[0, 1]),
            # home is on the ground: the mission's datum plus the start's height above it (the
            # ENU up of the tangent plane drifts from the ground with the Earth's curvature)
            round(float(origin.alt_m) + (float(wps[0, 2]) if takeoff else 0.0), 3),
        )
    if takeoff:
        first_alt = float(wps[1, 2]) if wps.shape[0] > 1 else float(wps[0, 2])
        column = wps.shape[0] > 1 and math.hypot(*(wps[1, :2] - wps[0, :2])) < flight.VERTICAL_H_M
        # a planned takeoff column ends exactly where the plan says; otherwise climb at least
        # to the vehicle's takeoff altitude
        alt = first_alt if column else max(float(vehicle.takeoff_altitude_m), first_alt)
        add(
            CMD_NAV_TAKEOFF,
            FRAME_GLOBAL_RELATIVE_ALT_INT,
            (0, 0, 0, nan),
            deg_e7(lla[0, 0]),
            deg_e7(lla[0, 1]),
            alt,
        )
    add(CMD_DO_CHANGE_SPEED, FRAME_MISSION, (1, float(cruise_speed_mps), -1, 0))
    first = 0 if include_start else 1
    # a final landing column is the NAV_LAND itself (it descends vertically from the goal)
    land_column = vehicle.final_action == "land" and flight.landing_column(wps)
    last = wps.shape[0] - 1 if land_column else wps.shape[0]
    hold = flight.holds(wps, float(vehicle.speed_max_mps))
    if start_hold_s > 0 and not (takeoff and flight.can_hold_at_start(wps)):
        raise ValueError("a start hold needs a takeoff column from the ground")
    for k in range(first, last):
        p1 = flight.STOP_HOLD_S if hold[k] else 0.0
        if start_hold_s > 0 and k == flight.start_hold_index(wps):
            p1 = float(start_hold_s)
        add(
            CMD_NAV_WAYPOINT,
            FRAME_GLOBAL_RELATIVE_ALT_INT,
            (p1, float(vehicle.acceptance_radius_m), 0, nan),
            deg_e7(lla[k, 0]),
            deg_e7(lla[k, 1]),
            float(wps[k, 2]),
        )
    goal_lat, goal_lon = deg_e7(lla[-1, 0]), deg_e7(lla[-1, 1])
    if vehicle.final_action == "land":
        add(CMD_NAV_LAND, FRAME_GLOBAL_RELATIVE_ALT_INT, (0, 0, 0, nan), goal_lat, goal_lon, 0.0)
    elif vehicle.final_action == "loiter":
        add(
            CMD_NAV_LOITER_UNLIM,
            FRAME_GLOBAL_RELATIVE_ALT_INT,
            (0, 0, 0, nan),
            goal_lat,
            goal_lon,
            float(wps[-1, 2]),
        )
    elif vehicle.final_action == "rtl":
        add(CMD_NAV_RETURN_TO_LAUNCH, FRAME_MISSION, (0, 0, 0, 0))

    return out


def has_home_placeholder(items: Sequence[MissionItem]) -> bool:
    """True when seq 0 is a home entry: a NAV_WAYPOINT in an absolute frame (our waypoints use 6)."""
    return (
        bool(items)
        and items[0].command == CMD_NAV_WAYPOINT
        and items[0].frame
        in (
            FRAME_GLOBAL,
            FRAME_GLOBAL_INT,
        )
    )


def waypoint_seqs(items: Sequence[MissionItem]) -> list[int]:
    """The seq of every NAV_WAYPOINT that is not the home entry, in order."""
    skip = 1 if has_home_placeholder(items) else 0
    return [it.seq for it in items[skip:] if it.command == CMD_NAV_WAYPOINT]


def waypoint_seq_for_index(items: Sequence[MissionItem], k: int) -> int:
    """Seq of the k-th (0-based) NAV_WAYPOINT item, home excluded.

    With the default builder (start not included) item k flies to ``waypoints_m[k + 1]``.
    A k past the last waypoint gives the last waypoint's seq.
    """
    seqs = waypoint_seqs(items)
    if not seqs:
        raise ValueError("mission has no NAV_WAYPOINT items")
    if k < 0:
        raise ValueError("k must be >= 0")
    return seqs[min(k, len(seqs) - 1)]


def first_waypoint_seq(items: Sequence[MissionItem]) -> int:
    """Seq of the first NAV_WAYPOINT (what to make current after an in-flight re-upload)."""
    return waypoint_seq_for_index(items, 0)
