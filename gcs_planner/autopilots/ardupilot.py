"""ArduPilot (Copter): modes from pymavlink's ``mode_mapping_acm``, GUIDED-arm-AUTO launch.

Copter refuses to arm in AUTO (unless AUTO_OPTIONS bit 0), so a launch is GUIDED, arm, AUTO,
MISSION_START. Hold is BRAKE. A fence is enforced with FENCE_ENABLE=1 and FENCE_TYPE choosing
which fences: bit 4 (polygons and circles uploaded) for the daemon's zones, bit 1 (maximum
altitude) only when a ceiling is asked for; never bit 2 (the FENCE_RADIUS circle around home,
on in the firmware default 7, which vehicles flying farther than 150 m breach). Seq 0 of a
mission is home (a placeholder is uploaded and the real home comes back on download).
"""

from __future__ import annotations

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.autopilots.base import Autopilot, FenceParam, FlightRole, LaunchStep, ModeRequest

_BY_NAME = {name: num for num, name in mavutil.mode_mapping_acm.items()}
# AC_Fence's FENCE_TYPE bits
FENCE_TYPE_ALT_MAX = mavlink2.FENCE_TYPE_ALT_MAX
FENCE_TYPE_CIRCLE = mavlink2.FENCE_TYPE_CIRCLE
FENCE_TYPE_POLYGON = mavlink2.FENCE_TYPE_POLYGON
_ROLES = {FlightRole.MISSION: "AUTO", FlightRole.HOLD: "BRAKE", FlightRole.ARM: "GUIDED"}


class ArduPilot(Autopilot):
    name = "ardupilot"
    home_placeholder = True
    atomic_upload = False  # the old mission is truncated at MISSION_COUNT
    vertical_speed_params = (("WPNAV_SPEED_UP", 0.01), ("WPNAV_SPEED_DN", 0.01))  # cm/s
    stop_params = (("WPNAV_ACCEL", 0.01), ("WPNAV_SPEED", 0.01))  # cm/s/s, cm/s
    # BRAKE does not brake at WPNAV_ACCEL: it runs the position controller to a stop (firmware
    # limit 7.5 m/s^2, jerk-limited), which from slow speeds takes far longer than v^2/(2a).
    # Measured in SITL (``bench/brake.py``, 4.7-dev): from 1.5, 3.0, 5.1, 7.2 and 10.1 m/s it
    # came to rest 2.3, 5.2, 9.3, 13.7 and 21.0 m on (vehicles_sim, which models BRAKE on these
    # runs: 2.5, 4.8, 9.2, 13.7, 21.2 m); this bound gives 2.6, 5.8, 10.8, 16.6 and 26.5 m. From
    # 12.2 and 15.0 m/s (ANGLE_MAX raised so that GUIDED flies that fast) it rested 26.4 and
    # 34.3-34.5 m on (vehicles_sim 25.4-27.8 and 35.3 m); the bound gives 34.6 and 46.7 m
    hold_response_s = 1.6
    hold_decel_mps2 = 5.0
    launch_steps = (
        LaunchStep.MODE_ARM,
        LaunchStep.ARM,
        LaunchStep.MODE_MISSION,
        LaunchStep.MISSION_START,
    )

    def mode_name(self, custom_mode: int) -> str:
        return mavutil.mode_mapping_acm.get(custom_mode, str(custom_mode))

    def mode(self, name: str) -> ModeRequest:
        num = _BY_NAME.get(name.upper())
        if num is None:
            raise ValueError(f"ArduCopter has no mode {name!r}")
        flags = float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        return ModeRequest((flags, float(num), 0.0), num, name.upper())

    def role_mode(self, role: FlightRole) -> ModeRequest:
        return self.mode(_ROLES[role])

    def autonomous_stop_modes(self) -> frozenset[int]:
        return frozenset(_BY_NAME[n] for n in ("RTL", "LAND", "BRAKE", "SMART_RTL", "AUTO_RTL"))

    def fence_params(self, *, altitude_max_m: float | None) -> list[FenceParam]:
        out = []
        fence_type = FENCE_TYPE_POLYGON
        if altitude_max_m is not None:
            fence_type |= FENCE_TYPE_ALT_MAX
            out.append(FenceParam("FENCE_ALT_MAX", float(altitude_max_m)))
        # the type first: enabling with the default type would switch the home circle on
        return [FenceParam("FENCE_TYPE", float(fence_type)), *out, FenceParam("FENCE_ENABLE", 1.0)]
