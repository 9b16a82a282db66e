"""Autopilot personalities: what differs between ArduPilot and PX4 for a ground station.

``autopilot_for(heartbeat_autopilot, override)`` picks one: the mission's ``autopilot:`` when it
names one, else what the vehicle's HEARTBEAT.autopilot says (ArduPilot where it says nothing we
know). Each personality owns its mode numbers (from pymavlink's mode maps), its launch sequence,
its hold mode, its fence parameters, whether seq 0 is a home placeholder, and how its downloads
compare (``verify_name``).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.autopilots.ardupilot import ArduPilot
from gcs_planner.autopilots.base import (
    Autopilot,
    FenceParam,
    FlightRole,
    LaunchStep,
    ModeRequest,
)
from gcs_planner.autopilots.px4 import PX4

ARDUPILOT = ArduPilot()
PX4_AUTOPILOT = PX4()
BY_NAME: dict[str, Autopilot] = {"ardupilot": ARDUPILOT, "px4": PX4_AUTOPILOT}


def autopilot_for(heartbeat_autopilot: int | None, override: str | None = None) -> Autopilot:
    """The personality for a vehicle: ``override`` (a mission's ``autopilot:``) wins."""
    if override is not None:
        try:
            return BY_NAME[override]
        except KeyError:
            raise ValueError(f"unknown autopilot {override!r}; one of {sorted(BY_NAME)}") from None
    if heartbeat_autopilot == mavlink2.MAV_AUTOPILOT_PX4:
        return PX4_AUTOPILOT
    return ARDUPILOT


__all__ = [
    "ARDUPILOT",
    "BY_NAME",
    "PX4_AUTOPILOT",
    "ArduPilot",
    "Autopilot",
    "FenceParam",
    "FlightRole",
    "LaunchStep",
    "ModeRequest",
    "PX4",
    "autopilot_for",
]
