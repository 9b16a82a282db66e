"""Mission Planner / MAVProxy ``QGC WPL 110`` waypoint files.

One header line, then one tab-separated line per item:
``seq current frame command p1 p2 p3 p4 lat lon alt autocontinue``. Line 0 is home, as Mission Planner
writes it (frame 0, absolute altitude, current 1); items without an ArduPilot home placeholder get
one inserted from ``home_lla``. Latitude and longitude are degrees with 8 decimals in global frames
(exact to the degE7 unit); NaN is written ``NaN``. No fences in this format.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeVar

from gcs_planner.errors import MissionFileError
from gcs_planner.mavlink.items import (
    CMD_NAV_WAYPOINT,
    FRAME_GLOBAL,
    GLOBAL_FRAMES,
    MISSION_TYPE_MISSION,
    MissionItem,
    deg_e7,
    has_home_placeholder,
)

T = TypeVar("T")

HEADER = "QGC WPL 110"
FIELDS = (
    "seq",
    "current",
    "frame",
    "command",
    "param1",
    "param2",
    "param3",
    "param4",
    "lat",
    "lon",
    "alt",
    "autocontinue",
)


def _f(v: float, digits: int = 8) -> str:
    return "NaN" if math.isnan(v) else f"{v:.{digits}f}"


def _line(it: MissionItem, seq: int, current: int) -> str:
    if it.frame in GLOBAL_FRAMES:
        lat, lon = _f(it.x / 1e7), _f(it.y / 1e7)
    else:
        lat, lon = _f(float(it.x)), _f(float(it.y))
    cols = [
        str(seq),
        str(current),
        str(it.frame),
        str(it.command),
        *(_f(p) for p in it.params),
        lat,
        lon,
        _f(it.z, 6),
        str(it.autocontinue),
    ]
    return "\t".join(cols)


def wpl_text(items: Sequence[MissionItem], *, home_lla: Sequence[float] | None = None) -> str:
    """The WPL 110 text for mission items; a home line is inserted when seq 0 is not home."""
    mission = [it for it in items if it.mission_type == MISSION_TYPE_MISSION]
    lines = [HEADER]
    if not has_home_placeholder(mission):
        if home_lla is None:
            raise ValueError("items have no home entry at seq 0: give home_lla")
        home = MissionItem(
            0,
            FRAME_GLOBAL,
            CMD_NAV_WAYPOINT,
            1,
            1,
            0.0,
            0.0,
            0.0,
            0.0,
            deg_e7(home_lla[0]),
            deg_e7(home_lla[1]),
            float(home_lla[2]),
        )
        mission = [home, *mission]
    for seq, it in enumerate(mission):
        lines.append(_line(it, seq, 1 if seq == 0 else 0))
    return "\n".join(lines) + "\n"


def write_wpl(
    path: str | Path, items: Sequence[MissionItem], *, home_lla: Sequence[float] | None = None
) -> str:
    text = wpl_text(items, home_lla=home_lla)
    Path(path).write_text(text, encoding="utf-8")
    return text


def _column(
    cols: list[str], name: str, conv: Callable[[str], T], what: str, file: str | None, line: int
) -> T:
    text = cols[FIELDS.index(name)]
    try:
        return conv(text)
    except ValueError:
        raise MissionFileError(
            f"{text!r} is not {what}", file=file, line=line, field=name
        ) from None


def parse_wpl(text: str, *, file: str | None = None) -> list[MissionItem]:
    """Items of a WPL 110 text, home line included as seq 0. MissionFileError says where it is wrong."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        got = lines[0].strip()[:40] if lines else "an empty file"
        raise MissionFileError(
            f"not a waypoint file: first line must be {HEADER!r}, got {got!r}", file=file, line=1
        )
    items: list[MissionItem] = []
    for n, raw in enumerate(lines[1:], start=2):
        if not raw.strip():
            continue
        cols = raw.split("\t") if "\t" in raw else raw.split()
        cols = [c.strip() for c in cols]
        if len(cols) != len(FIELDS):
            raise MissionFileError(
                f"expected {len(FIELDS)} tab-separated fields, got {len(cols)}", file=file, line=n
            )
        ints = {
            name: _column(cols, name, int, "an integer", file, n)
            for name in ("seq", "current", "frame", "command", "autocontinue")
        }
        floats = {
            name: _column(cols, name, float, "a number", file, n)
            for name in ("param1", "param2", "param3", "param4", "lat", "lon", "alt")
        }
        if ints["seq"] != len(items):
            raise MissionFileError(
                f"seq {ints['seq']} out of order (expected {len(items)})",
                file=file,
                line=n,
                field="seq",
            )
        frame = ints["frame"]
        lat, lon = floats["lat"], floats["lon"]
        if frame in GLOBAL_FRAMES:
            if not (
                math.isfinite(lat)
                and -90 <= lat <= 90
                and math.isfinite(lon)
                and -180 <= lon <= 180
            ):
                raise MissionFileError(
                    f"latitude/longitude out of range: {lat}, {lon}", file=file, line=n, field="lat"
                )
            x, y = deg_e7(lat), deg_e7(lon)
        else:
            x = int(lat) if math.isfinite(lat) else 0
            y = int(lon) if math.isfinite(lon) else 0
        items.append(
            MissionItem(
                seq=ints["seq"],
                frame=frame,
                command=ints["command"],
                current=ints["current"],
                autocontinue=ints["autocontinue"],
                param1=floats["param1"],
                param2=floats["param2"],
                param3=floats["param3"],
                param4=floats["param4"],
                x=x,
                y=y,
                z=floats["alt"],
            )
        )
    return items


def read_wpl(path: str | Path) -> list[MissionItem]:
    return parse_wpl(Path(path).read_text(encoding="utf-8"), file=str(path))
