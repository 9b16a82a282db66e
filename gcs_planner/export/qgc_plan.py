"""QGroundControl ``.plan`` files: mission items and no-fly zones out, and back in for round trips.

The JSON layout is QGC's (fileType Plan, version 1; mission version 2 with SimpleItems whose params
are [p1..p4, lat, lon, alt] and ``null`` for NaN; geoFence version 2; rallyPoints version 2), as
MAVSDK's ``MissionRaw.import_qgroundcontrol_mission`` reads it. Like QGC, the file holds no home item:
an ArduPilot home placeholder at seq 0 is dropped and home goes to ``plannedHomePosition``. Frames
are written as QGC writes them (the float twins: 6 -> 3, 5 -> 0, 11 -> 10; the same meaning).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.errors import MissionFileError
from gcs_planner.mavlink.fence import validate_polygon
from gcs_planner.mavlink.items import (
    FRAME_GLOBAL,
    FRAME_GLOBAL_INT,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_GLOBAL_TERRAIN_ALT,
    FRAME_GLOBAL_TERRAIN_ALT_INT,
    GLOBAL_FRAMES,
    MISSION_TYPE_MISSION,
    MissionItem,
    deg_e7,
    has_home_placeholder,
)
from gcs_planner.world.geodesy import Origin, en_to_lonlat
from gcs_planner.world.model import NoFlyZone

FIRMWARE_TYPES = {
    "ardupilot": mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
    "px4": mavlink2.MAV_AUTOPILOT_PX4,
    "generic": mavlink2.MAV_AUTOPILOT_GENERIC,
}
VEHICLE_TYPES = {
    "multirotor": mavlink2.MAV_TYPE_QUADROTOR,
    "fixedwing": mavlink2.MAV_TYPE_FIXED_WING,
    "vtol": mavlink2.MAV_TYPE_VTOL_QUADROTOR,
    "rover": mavlink2.MAV_TYPE_GROUND_ROVER,
}
# the *_INT frame -> its float twin (how QGC writes a frame)
_FLOAT_TWIN = {
    FRAME_GLOBAL_RELATIVE_ALT_INT: FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_GLOBAL_INT: FRAME_GLOBAL,
    FRAME_GLOBAL_TERRAIN_ALT_INT: FRAME_GLOBAL_TERRAIN_ALT,
}
# QGroundControlQmlGlobal::AltMode (QGC's own numbers, not MAVLink's)
ALT_MODE_RELATIVE, ALT_MODE_ABSOLUTE, ALT_MODE_TERRAIN_FRAME = 1, 2, 4
_ALT_MODE = {
    FRAME_GLOBAL_RELATIVE_ALT: ALT_MODE_RELATIVE,
    FRAME_GLOBAL: ALT_MODE_ABSOLUTE,
    FRAME_GLOBAL_TERRAIN_ALT: ALT_MODE_TERRAIN_FRAME,
}


@dataclass(frozen=True)
class PlanPolygon:
    inclusion: bool
    points_deg: NDArray[np.float64]  # (V, 2) latitude, longitude


@dataclass(frozen=True)
class PlanCircle:
    inclusion: bool
    center_deg: tuple[float, float]  # latitude, longitude
    radius_m: float


def _num(v: float) -> float | None:
    return None if math.isnan(v) else float(v)


def _coord(item: MissionItem, v: int) -> float:
    return v / 1e7 if item.frame in GLOBAL_FRAMES else float(v)


def _simple_item(item: MissionItem, jump_id: int) -> dict[str, Any]:
    frame = _FLOAT_TWIN.get(item.frame, item.frame)
    out: dict[str, Any] = {
        "autoContinue": bool(item.autocontinue),
        "command": item.command,
        "doJumpId": jump_id,
        "frame": frame,
        "params": [
            *(_num(p) for p in item.params),
            _coord(item, item.x),
            _coord(item, item.y),
            _num(item.z),
        ],
        "type": "SimpleItem",
    }
    if frame in _ALT_MODE:
        out["AMSLAltAboveTerrain"] = None
        out["Altitude"] = _num(item.z)
        out["AltitudeMode"] = _ALT_MODE[frame]
    return out


def qgc_plan(
    items: Sequence[MissionItem],
    fence_zones: Sequence[NoFlyZone],
    origin: Origin,
    *,
    cruise_speed_mps: float,
    home_lla: Sequence[float] | None = None,
    firmware: str = "ardupilot",
    vehicle_type: str = "multirotor",
    circles_as_polygons: bool = False,
) -> dict[str, Any]:
    """The .plan document (a JSON-ready dict) for ``items`` and exclusion zones ``fence_zones``.

    ``home_lla`` (lat deg, lon deg, alt m AMSL) defaults to the home placeholder when there is one.
    Zone polygons are validated as for a fence upload (FenceError on a bad one). Circular zones are
    geoFence circles, or outscribed 48-gons with ``circles_as_polygons`` (for tools without circles).
    """
    if firmware not in FIRMWARE_TYPES:
        raise ValueError(f"firmware must be one of {sorted(FIRMWARE_TYPES)}")
    if vehicle_type not in VEHICLE_TYPES:
        raise ValueError(f"vehicle_type must be one of {sorted(VEHICLE_TYPES)}")
    mission = [it for it in items if it.mission_type == MISSION_TYPE_MISSION]
    if has_home_placeholder(mission):
        home_item, mission = mission[0], mission[1:]
        if home_lla is None:
            home_lla = (home_item.lat_deg, home_item.lon_deg, home_item.z)
    if home_lla is None:
        home_lla = (origin.lat_deg, origin.lon_deg, origin.alt_m)
    polygons = []
    circles = []
    for zone in fence_zones:
        if zone.polygon_m is not None or circles_as_polygons:
            ll = en_to_lonlat(validate_polygon(zone.outline_m(), zone.name), origin)
            pts = [[float(lat), float(lon)] for lon, lat in ll]
            polygons.append({"inclusion": False, "polygon": pts, "version": 1})
        else:
            assert zone.center_m is not None and zone.radius_m is not None
            lon, lat = en_to_lonlat(np.asarray(zone.center_m, dtype=float).reshape(1, 2), origin)[0]
            circles.append(
                {
                    "circle": {"center": [float(lat), float(lon)], "radius": float(zone.radius_m)},
                    "inclusion": False,
                    "version": 1,
                }
            )
    return {
        "fileType": "Plan",
        "geoFence": {"circles": circles, "polygons": polygons, "version": 2},
        "groundStation": "gcs-planner",
        "mission": {
            "cruiseSpeed": float(cruise_speed_mps),
            "firmwareType": FIRMWARE_TYPES[firmware],
            "globalPlanAltitudeMode": ALT_MODE_RELATIVE,
            "hoverSpeed": float(cruise_speed_mps),
            "items": [_simple_item(it, k + 1) for k, it in enumerate(mission)],
            "plannedHomePosition": [float(v) for v in home_lla],
            "vehicleType": VEHICLE_TYPES[vehicle_type],
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def write_qgc_plan(path: str | Path, *args: Any, **kwargs: Any) -> dict[str, Any]:
    """Write ``qgc_plan(*args, **kwargs)`` to ``path`` (indented JSON, strict: no NaN literals)."""
    doc = qgc_plan(*args, **kwargs)
    Path(path).write_text(json.dumps(doc, indent=4, allow_nan=False) + "\n", encoding="utf-8")
    return doc


def _float(v: Any, where: str, file: str | None) -> float:
    if v is None:
        return float("nan")
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise MissionFileError(f"{where}: expected a number or null, got {v!r}", file=file)
    return float(v)


def _from_coord(frame: int, v: float) -> int:
    if not math.isfinite(v):
        return 0
    # MAVSDK's reading: degrees for global frames, the raw number for MAV_FRAME_MISSION
    return deg_e7(v) if frame in GLOBAL_FRAMES else int(v)


def parse_qgc_plan(
    doc: Any, *, file: str | None = None
) -> tuple[list[MissionItem], list[PlanPolygon], list[PlanCircle]]:
    """Mission items (seq from 0, first one current, no home), fence polygons and circles."""
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise MissionFileError("not a QGroundControl plan (fileType is not 'Plan')", file=file)
    if doc.get("version") != 1:
        raise MissionFileError(
            f"unsupported .plan version {doc.get('version')!r} (need 1)", file=file
        )
    mission = doc.get("mission")
    if not isinstance(mission, dict) or mission.get("version") != 2:
        raise MissionFileError("mission section missing or not version 2", file=file)
    items: list[MissionItem] = []
    for k, raw in enumerate(mission.get("items", [])):
        where = f"mission.items[{k}]"
        if not isinstance(raw, dict) or raw.get("type") != "SimpleItem":
            raise MissionFileError(f"{where}: only SimpleItem is supported", file=file)
        params = raw.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise MissionFileError(f"{where}.params: expected 7 values", file=file)
        for key in ("command", "frame", "autoContinue"):
            if key not in raw:
                raise MissionFileError(f"{where}: missing {key!r}", file=file)
        frame = int(raw["frame"])
        p = [_float(v, f"{where}.params[{i}]", file) for i, v in enumerate(params)]
        x, y = _from_coord(frame, p[4]), _from_coord(frame, p[5])
        items.append(
            MissionItem(
                seq=k,
                frame=frame,
                command=int(raw["command"]),
                current=1 if k == 0 else 0,
                autocontinue=1 if raw["autoContinue"] else 0,
                param1=p[0],
                param2=p[1],
                param3=p[2],
                param4=p[3],
                x=x,
                y=y,
                z=p[6],
                mission_type=MISSION_TYPE_MISSION,
            )
        )
    fence = doc.get("geoFence", {}) or {}
    polygons = [
        PlanPolygon(
            bool(pg.get("inclusion", True)), np.asarray(pg["polygon"], dtype=float).reshape(-1, 2)
        )
        for pg in fence.get("polygons", [])
    ]
    circles = [
        PlanCircle(
            bool(c.get("inclusion", False)),
            (float(c["circle"]["center"][0]), float(c["circle"]["center"][1])),
            float(c["circle"]["radius"]),
        )
        for c in fence.get("circles", [])
    ]
    return items, polygons, circles


def read_qgc_plan(
    path: str | Path,
) -> tuple[list[MissionItem], list[PlanPolygon], list[PlanCircle]]:
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise MissionFileError(f"not valid JSON: {e.msg}", file=str(path), line=e.lineno) from None
    try:
        return parse_qgc_plan(doc, file=str(path))
    except (KeyError, TypeError, ValueError) as e:
        raise MissionFileError(f"malformed plan: {e}", file=str(path)) from None
