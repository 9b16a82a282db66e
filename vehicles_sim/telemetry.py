"""Telemetry a simulated vehicle sends: HEARTBEAT, position, attitude, status, mission, fence.

Pure builders from a vehicle's current state to pymavlink messages (no sending, no clocks of
their own: times come from the vehicle's simulated clock). Stream sets and the SYS_STATUS
sensor bits (all present, enabled and healthy, so MAVSDK's readiness checks pass) live here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from . import items as it
from .autopilot import Mode
from .geo import enu_to_lla

if TYPE_CHECKING:
    from .vehicle import SimVehicle

M = mav
SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
)
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
FAST_STREAMS = (
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    M.MAVLINK_MSG_ID_ATTITUDE,
    M.MAVLINK_MSG_ID_VFR_HUD,
)
SIM_CLOCK_STREAMS = (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,)  # intervals in simulated seconds
SLOW_STREAMS = (
    M.MAVLINK_MSG_ID_SYS_STATUS,
    M.MAVLINK_MSG_ID_GPS_RAW_INT,
    M.MAVLINK_MSG_ID_MISSION_CURRENT,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    M.MAVLINK_MSG_ID_FENCE_STATUS,
    M.MAVLINK_MSG_ID_HOME_POSITION,
)
GUIDED_LIKE = (Mode.AUTO, Mode.GUIDED, Mode.RTL, Mode.LAND, Mode.LOITER, Mode.BRAKE)


@dataclass
class Kinematics:
    """The vehicle's row of the fleet state, plus its geodetic position, for telemetry."""

    pos_m: np.ndarray
    vel_mps: np.ndarray
    yaw_rad: float
    lla: np.ndarray


def heartbeat(v: SimVehicle) -> mav.MAVLink_message:
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
    if v.ap.mode in GUIDED_LIKE:
        base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
    if v.ap.armed:
        base |= M.MAV_MODE_FLAG_SAFETY_ARMED
    status = M.MAV_STATE_ACTIVE if v.ap.armed else M.MAV_STATE_STANDBY
    return mav.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR,
        v.personality.mav_autopilot,
        base,
        v.personality.custom_mode(v.ap.mode),
        status,
        3,
    )


def autopilot_version(v: SimVehicle) -> mav.MAVLink_message:
    return mav.MAVLink_autopilot_version_message(
        CAPABILITIES, (4 << 24) | (6 << 16) | (0 << 8) | 255, 0, 0, 0,
        b"\0" * 8, b"\0" * 8, b"\0" * 8, 0x1209, 0x5741, 0x5349_4D00 + v.sysid,
    )  # fmt: skip


def home_lla(v: SimVehicle) -> np.ndarray:
    home = v.ap.home_m if v.ap.home_m is not None else np.zeros(3)
    return enu_to_lla(home, v.origin)


def home_item(v: SimVehicle) -> it.MissionItem:
    """What a download returns at seq 0: the real home, absolute altitude (ArduPilot)."""
    if v.ap.home_m is None:
        return it.MissionItem(0, it.FRAME_GLOBAL, it.NAV_WAYPOINT)
    lat, lon, alt = home_lla(v)
    return it.MissionItem(
        0,
        it.FRAME_GLOBAL,
        it.NAV_WAYPOINT,
        x=int(round(lat * 1e7)),
        y=int(round(lon * 1e7)),
        z=float(alt),
    )


def build(v: SimVehicle, msg_id: int) -> mav.MAVLink_message | None:  # noqa: C901 - a flat table
    ap, k = v.ap, v.kin
    if k is None:
        return None
    t_ms = v.boot_ms
    pos, vel = k.pos_m, k.vel_mps
    home = ap.home_m if ap.home_m is not None else pos
    lat7, lon7 = int(round(k.lla[0] * 1e7)), int(round(k.lla[1] * 1e7))
    alt_mm = int(round(k.lla[2] * 1000.0))
    rel_mm = int(round((pos[2] - home[2]) * 1000.0))
    speed = float(math.hypot(vel[0], vel[1]))
    yaw = k.yaw_rad
    hdg_cdeg = int(round(math.degrees(yaw) * 100.0)) % 36000
    if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
        return mav.MAVLink_global_position_int_message(
            t_ms, lat7, lon7, alt_mm, rel_mm,
            int(vel[1] * 100), int(vel[0] * 100), int(-vel[2] * 100), hdg_cdeg,
        )  # fmt: skip
    if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        # Local origin: where the vehicle booted (its EKF origin), as on ArduPilot.
        d = pos - v.ekf_origin_m
        return mav.MAVLink_local_position_ned_message(
            t_ms, d[1], d[0], -d[2], vel[1], vel[0], -vel[2]
        )
    if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
        yaw_ned = (yaw + math.pi) % (2 * math.pi) - math.pi
        return mav.MAVLink_attitude_message(t_ms, 0.0, 0.0, yaw_ned, 0.0, 0.0, 0.0)
    if msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
        throttle = 0 if ap.landed else 50
        return mav.MAVLink_vfr_hud_message(
            speed, speed, hdg_cdeg // 100, throttle, k.lla[2], vel[2]
        )
    if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
        return mav.MAVLink_sys_status_message(
            SENSORS, SENSORS, SENSORS, 100, 12600, 1000 if ap.armed else 0, 100,
            0, 0, 0, 0, 0, 0,
        )  # fmt: skip
    if msg_id == M.MAVLINK_MSG_ID_GPS_RAW_INT:
        cog = int(round(math.degrees(math.atan2(vel[0], vel[1])) * 100)) % 36000
        return mav.MAVLink_gps_raw_int_message(
            int(v.sim_time() * 1e6),
            3,
            lat7,
            lon7,
            alt_mm,
            80,
            120,
            int(speed * 100),
            cog,
            14,
        )
    if msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
        out = mav.MAVLink_mission_current_message(
            ap.current_seq,
            ap.mission_total(),
            ap.mission_state,
            1 if ap.mode == Mode.AUTO else 2,
        )
        out._mission_id = v.store.opaque_id(it.MISSION)
        out._fence_id = v.store.opaque_id(it.FENCE)
        out._rally_id = v.store.opaque_id(it.RALLY)
        return out
    if msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
        return mav.MAVLink_extended_sys_state_message(0, ap.landed_state())
    if msg_id == M.MAVLINK_MSG_ID_FENCE_STATUS:
        # breach_time is in the vehicle's boot time, like time_boot_ms.
        breach_ms = max(0, ap.breach_time_ms - int(v.boot_sim_s * 1000.0)) if ap.breach_count else 0
        mitigation = 1 if int(v.params.get("FENCE_ACTION")) == 0 else 2
        return mav.MAVLink_fence_status_message(
            int(ap.breached), ap.breach_count, ap.breach_type, breach_ms, mitigation
        )
    if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
        lat, lon, alt = home_lla(v)
        d = home - v.ekf_origin_m
        return mav.MAVLink_home_position_message(
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
            d[1], d[0], -d[2], [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(v.sim_time() * 1e6),
        )  # fmt: skip
    if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        return autopilot_version(v)
    if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
        return heartbeat(v)
    return None
