"""PX4: modes from pymavlink's ``px4_map`` (main and sub mode packed into custom_mode).

PX4 arms in any auto mode and takes off by itself on entering AUTO.MISSION, so a launch is: hold
(AUTO.LOITER), arm, AUTO.MISSION. Hold is AUTO.LOITER. PX4 enforces uploaded fence items with
GF_ACTION (here 2: hold); it has no home circle to switch off. Its missions have no home
placeholder at seq 0, and its uploads are confirmed by the opaque mission id it streams.
"""

from __future__ import annotations

from pymavlink import mavutil

from gcs_planner.autopilots.base import Autopilot, FenceParam, FlightRole, LaunchStep, ModeRequest

_ROLES = {FlightRole.MISSION: "MISSION", FlightRole.HOLD: "LOITER", FlightRole.ARM: "LOITER"}
GF_ACTION_HOLD = 2


def custom_mode(main_mode: int, sub_mode: int) -> int:
    """PX4's HEARTBEAT.custom_mode: main mode in bits 16-23, sub mode in bits 24-31."""
    return (int(main_mode) << 16) | (int(sub_mode) << 24)


class PX4(Autopilot):
    name = "px4"
    home_placeholder = False
    atomic_upload = True  # double-buffered mission storage: a completed upload switches at once
    vertical_speed_params = (("MPC_Z_VEL_MAX_UP", 1.0), ("MPC_Z_VEL_MAX_DN", 1.0))
    stop_params = (("MPC_ACC_HOR", 1.0), ("MPC_XY_VEL_MAX", 1.0))
    # not measured on PX4 (no PX4 SITL here): as long a response as ArduCopter's BRAKE, which
    # vehicles_sim's PX4 personality flies too
    hold_response_s = 1.6
    launch_steps = (LaunchStep.MODE_ARM, LaunchStep.ARM, LaunchStep.MODE_MISSION)

    def mode_name(self, custom_mode: int) -> str:
        return str(mavutil.interpret_px4_mode(0, custom_mode))

    def mode(self, name: str) -> ModeRequest:
        entry = mavutil.px4_map.get(name.upper())
        if entry is None:
            raise ValueError(f"PX4 has no mode {name!r}")
        base, main, sub = entry
        return ModeRequest((float(base), float(main), float(sub)), custom_mode(main, sub), name)

    def role_mode(self, role: FlightRole) -> ModeRequest:
        return self.mode(_ROLES[role])

    def autonomous_stop_modes(self) -> frozenset[int]:
        return frozenset(self.mode(n).custom_mode for n in ("RTL", "LAND", "LOITER"))

    def fence_params(self, *, altitude_max_m: float | None) -> list[FenceParam]:
        out = [FenceParam("GF_ACTION", float(GF_ACTION_HOLD))]
        if altitude_max_m is not None:
            out.append(FenceParam("GF_MAX_VER_DIST", float(altitude_max_m)))
        return out
