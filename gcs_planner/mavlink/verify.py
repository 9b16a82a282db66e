"""PURE comparison of an uploaded mission with what the vehicle returns on download.

Autopilots do not echo items byte for byte. Every autopilot may answer a MISSION_ITEM_INT frame
with its float twin (6 -> 3, 5 -> 0, 11 -> 10: the same meaning); ArduPilot also returns a
frame-2 (MISSION) command as frame 0 with zero coordinates, stores seq 0 as the real home (skipped
here for missions; fences have no home), keeps altitudes in centimetres, returns a Copter
NAV_WAYPOINT without its acceptance and pass radii (param2/3 = 0; Plane packs them in whole metres),
returns 0 (or +-1) for a NaN ("unchanged") parameter, and fence items with autocontinue 0.
Floats cross the wire as float32. The readings follow ArduPilot's
``AP_Mission::mission_cmd_to_mavlink_int`` and ``MissionItemProtocol_Fence``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from gcs_planner.mavlink.items import (
    CMD_NAV_WAYPOINT,
    FRAME_GLOBAL,
    FRAME_MISSION,
    MISSION_TYPE_MISSION,
    MissionItem,
)

_FLOAT_TWIN = {6: 3, 5: 0, 11: 10}
REL_TOL = 1e-5
ABS_TOL = 1e-4
ALT_TOL_M = 0.02  # ArduPilot stores centimetres; float32 on the wire
_CIRCLES = frozenset({5003, 5004})  # fence circles: radius in param1
LATLON_TOL_E7 = 1


def _frame(frame: int) -> int:
    return _FLOAT_TWIN.get(frame, frame)


def _close(a: float, b: float, tol: float = ABS_TOL) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return math.isclose(a, b, rel_tol=REL_TOL, abs_tol=tol)


def items_match(
    sent: Sequence[MissionItem],
    received: Sequence[MissionItem],
    *,
    autopilot: str,
    skip_home: bool | None = None,
) -> list[str]:
    """Human-readable differences between ``sent`` and ``received``; empty means they match.

    ``skip_home`` None: skip seq 0 for an ArduPilot mission (mission_type 0), never for fences.
    """
    ardupilot = autopilot == "ardupilot"
    if skip_home is None:
        mtype = sent[0].mission_type if sent else MISSION_TYPE_MISSION
        skip_home = ardupilot and mtype == MISSION_TYPE_MISSION
    problems: list[str] = []
    if len(sent) != len(received):
        problems.append(f"count: sent {len(sent)} items, vehicle has {len(received)}")
    start = 1 if skip_home else 0
    for a, b in zip(sent[start:], received[start:], strict=False):
        problems += _item_problems(a, b, ardupilot)
    return problems


def _item_problems(a: MissionItem, b: MissionItem, ardupilot: bool) -> list[str]:
    where = f"seq {a.seq}"
    out: list[str] = []
    if a.seq != b.seq:
        out.append(f"{where}: vehicle returned seq {b.seq}")
    if a.command != b.command:
        return [*out, f"{where}: command {a.command} sent, {b.command} stored"]
    if a.mission_type != b.mission_type:
        out.append(f"{where}: mission_type {a.mission_type} sent, {b.mission_type} stored")
    if a.mission_type == MISSION_TYPE_MISSION and a.autocontinue != b.autocontinue:
        # fence and rally items have no "continue": vehicles and MAVSDK store 0 or 1
        out.append(f"{where}: autocontinue {a.autocontinue} sent, {b.autocontinue} stored")
    fa, fb = _frame(a.frame), _frame(b.frame)
    no_position = False
    if ardupilot and a.frame == FRAME_MISSION and fb in (FRAME_GLOBAL, FRAME_MISSION):
        no_position = True  # ArduPilot: frame-2 commands come back as frame 0, zero coordinates
    elif fa != fb:
        out.append(f"{where}: frame {a.frame} sent, {b.frame} stored")
    for i, (pa, pb) in enumerate(zip(a.params, b.params, strict=True), start=1):
        if math.isnan(pa) and (ardupilot or math.isnan(pb)):
            continue  # "unchanged": ArduPilot keeps no value for it
        tol = ABS_TOL
        if ardupilot and a.command == CMD_NAV_WAYPOINT and i in (2, 3) and pb == 0.0:
            continue  # Copter does not store acceptance / pass radius (Plane packs them in bytes)
        if ardupilot and (a.command == CMD_NAV_WAYPOINT and i <= 3 or a.command in _CIRCLES):
            tol = 1.0  # whole seconds / metres in ArduPilot's storage
        if not _close(pa, pb, tol):
            out.append(f"{where}: param{i} {pa:g} sent, {pb:g} stored")
    if not no_position:
        if abs(a.x - b.x) > LATLON_TOL_E7 or abs(a.y - b.y) > LATLON_TOL_E7:
            out.append(f"{where}: position ({a.x}, {a.y}) degE7 sent, ({b.x}, {b.y}) stored")
        if not _close(a.z, b.z, ALT_TOL_M):
            out.append(f"{where}: altitude {a.z:g} m sent, {b.z:g} m stored")
    return out
