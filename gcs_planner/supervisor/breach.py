"""Which fence did a vehicle breach, and is it one of ours (pure)?

FENCE_STATUS.breach_type says altitude (MINALT/MAXALT) or boundary; a STATUSTEXT names the fence
(ArduPilot: ``Circle fence breached``, ``Polygon fence breached``, ``Altitude fence breached``).
The daemon's zones are uploaded as exclusion polygons and circles, so only a boundary breach of
a polygon (or an uploaded circle) near one of our zones is ours to replan around; the home circle
or an altitude limit is the operator's business and is reported, not replanned.
"""

from __future__ import annotations

from enum import Enum

from pymavlink.dialects.v20 import ardupilotmega as mavlink2


class BreachKind(Enum):
    OWN_ZONE = "own zone"
    HOME_CIRCLE = "circle around home"
    ALTITUDE = "altitude limit"
    UNKNOWN = "unknown fence"


def classify(
    breach_type: int, recent_text: str | None, zone_distance_m: float | None, near_m: float
) -> BreachKind:
    """``zone_distance_m``: how far the vehicle is from the nearest of our zones (None: none)."""
    text = (recent_text or "").lower()
    if breach_type in (mavlink2.FENCE_BREACH_MINALT, mavlink2.FENCE_BREACH_MAXALT) or (
        "altitude" in text
    ):
        return BreachKind.ALTITUDE
    if "circle fence" in text and (zone_distance_m is None or zone_distance_m > near_m):
        return BreachKind.HOME_CIRCLE
    if zone_distance_m is not None and zone_distance_m <= near_m:
        return BreachKind.OWN_ZONE
    return BreachKind.UNKNOWN
