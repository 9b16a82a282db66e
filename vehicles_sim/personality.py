"""Which autopilot a simulated vehicle pretends to be on the wire (pure).

The flight logic is one (``autopilot.py``, ArduCopter-like); a personality changes only what a
ground station sees of it: HEARTBEAT.autopilot and the custom-mode numbering (ArduCopter's
``mode_mapping_acm`` numbers, or PX4's main/sub modes packed into custom_mode as pymavlink's
``px4_map`` has them), how DO_SET_MODE is read, whether seq 0 of a mission is home, and which
parameters set the climb and descent rates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from .autopilot_types import Mode

# PX4 mode name (pymavlink's px4_map) for each flight mode of the simulator, and back
_PX4_NAME = {
    Mode.STABILIZE: "MANUAL",
    Mode.AUTO: "MISSION",
    Mode.GUIDED: "OFFBOARD",
    Mode.LOITER: "LOITER",
    Mode.BRAKE: "LOITER",  # PX4 holds in AUTO.LOITER
    Mode.RTL: "RTL",
    Mode.LAND: "LAND",
}
_PX4_MODE = {
    "MANUAL": Mode.STABILIZE,
    "MISSION": Mode.AUTO,
    "OFFBOARD": Mode.GUIDED,
    "LOITER": Mode.LOITER,
    "POSCTL": Mode.LOITER,
    "RTL": Mode.RTL,
    "LAND": Mode.LAND,
}


def _px4_custom(main: int, sub: int) -> int:
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class Personality:
    name: str
    mav_autopilot: int
    home_placeholder: bool
    # the parameters that set the climb and descent rates it flies missions at, and their unit
    # in m/s (ArduCopter: WPNAV_SPEED_UP/DN in cm/s; PX4: MPC_Z_VEL_MAX_UP/DN in m/s)
    vertical_speed_params: tuple[tuple[str, float], tuple[str, float]] = (
        ("WPNAV_SPEED_UP", 0.01),
        ("WPNAV_SPEED_DN", 0.01),
    )

    def custom_mode(self, mode: Mode) -> int:
        """HEARTBEAT.custom_mode of a flight mode."""
        if self.name == "px4":
            _, main, sub = mavutil.px4_map[_PX4_NAME[mode]]
            return _px4_custom(main, sub)
        return int(mode)

    def requested_mode(self, p1: float, p2: float, p3: float) -> Mode | None:
        """The flight mode a DO_SET_MODE asks for (None: not one we fly, or garbage)."""
        if not all(math.isfinite(x) and 0 <= x < 2**31 for x in (p1, p2, p3)):
            return None
        if not int(p1) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        if self.name == "px4":
            if p2 > 255 or p3 > 255:
                return None
            name = mavutil.interpret_px4_mode(0, _px4_custom(int(p2), int(p3)))
            return _PX4_MODE.get(name)
        try:
            return Mode(int(p2))
        except ValueError:
            return None


ARDUPILOT = Personality("ardupilot", mav.MAV_AUTOPILOT_ARDUPILOTMEGA, home_placeholder=True)
PX4 = Personality(
    "px4",
    mav.MAV_AUTOPILOT_PX4,
    home_placeholder=False,
    vertical_speed_params=(("MPC_Z_VEL_MAX_UP", 1.0), ("MPC_Z_VEL_MAX_DN", 1.0)),
)
PERSONALITIES = {"ardupilot": ARDUPILOT, "px4": PX4}
