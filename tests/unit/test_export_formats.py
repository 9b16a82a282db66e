"""QGC .plan and WPL 110 exporters: layout, round trips, and clear errors on malformed files."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.errors import MissionFileError
from gcs_planner.export.qgc_plan import qgc_plan, read_qgc_plan, write_qgc_plan
from gcs_planner.export.wpl import parse_wpl, read_wpl, wpl_text, write_wpl
from gcs_planner.mavlink.fence import FenceError
from gcs_planner.mavlink.items import mission_items_from_waypoints
from gcs_planner.mavlink.verify import items_match
from gcs_planner.mission.model import Vehicle
from gcs_planner.world.geodesy import Origin, enu_to_lla, lla_to_enu
from gcs_planner.world.model import NoFlyZone

ORIGIN = Origin(47.397742, 8.545594, 488.0)
WPS = np.array([[0.0, 0.0, 0.0], [100.0, 50.0, 40.0], [300.0, 250.0, 55.0], [500.0, 480.0, 50.0]])
SQUARE = np.array([[100.0, 100.0], [200.0, 100.0], [200.0, 200.0], [100.0, 200.0]])
ZONES = [
    NoFlyZone("square", polygon_m=SQUARE),
    NoFlyZone("fire", center_m=np.array([620.0, 640.0]), radius_m=60.0),
]


def items(autopilot: str = "ardupilot", final: str = "land") -> list:
    v = Vehicle(
        name="a",
        sysid=1,
        start_m=WPS[0],
        goal_m=WPS[-1],
        speed_min_mps=4,
        speed_max_mps=12,
        range_m=4000,
        turn_radius_m=15,
        autopilot=autopilot,
        final_action=final,
    )
    return mission_items_from_waypoints(WPS, 7.5, v, ORIGIN, takeoff=True)


HOME = tuple(enu_to_lla(WPS[0], ORIGIN))


def test_plan_layout() -> None:
    its = items()
    doc = qgc_plan(its, ZONES, ORIGIN, cruise_speed_mps=7.5, home_lla=HOME)
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    m = doc["mission"]
    assert m["version"] == 2 and m["firmwareType"] == 3 and m["vehicleType"] == 2
    assert m["cruiseSpeed"] == 7.5 and m["plannedHomePosition"] == pytest.approx(list(HOME))
    cmds = [it["command"] for it in m["items"]]
    assert cmds == [22, 178, 16, 16, 16, 21]  # home placeholder dropped
    assert [it["doJumpId"] for it in m["items"]] == [1, 2, 3, 4, 5, 6]
    speed = m["items"][1]
    assert speed["frame"] == 2 and speed["params"][:3] == [1.0, 7.5, -1.0]
    wp = m["items"][2]
    assert wp["frame"] == 3 and wp["AltitudeMode"] == 1 and wp["Altitude"] == 40.0
    assert wp["params"][3] is None  # NaN yaw -> null
    assert wp["params"][4] == pytest.approx(its[3].x / 1e7) and wp["params"][6] == 40.0
    fence = doc["geoFence"]
    assert fence["version"] == 2 and len(fence["polygons"]) == 1 and len(fence["circles"]) == 1
    poly = fence["polygons"][0]
    assert poly["inclusion"] is False and len(poly["polygon"]) == 4
    back = lla_to_enu(np.array([[lat, lon, ORIGIN.alt_m] for lat, lon in poly["polygon"]]), ORIGIN)
    assert np.allclose(back[:, :2], SQUARE, atol=0.05)
    assert (
        fence["circles"][0]["circle"]["radius"] == 60.0
        and fence["circles"][0]["inclusion"] is False
    )
    assert doc["rallyPoints"] == {"points": [], "version": 2}
    json.dumps(doc, allow_nan=False)  # strict JSON: no NaN literal anywhere


def test_plan_round_trip(tmp_path: Path) -> None:
    its = items()
    path = tmp_path / "uav1.plan"
    write_qgc_plan(path, its, ZONES, ORIGIN, cruise_speed_mps=7.5, home_lla=HOME)
    back, polygons, circles = read_qgc_plan(path)
    # the file has no home: compare with the home placeholder removed and seqs shifted
    assert len(back) == len(its) - 1
    assert sum(it.current for it in back) == 1 and back[0].current == 1
    shifted = [replace(it, seq=it.seq - 1) for it in its[1:]]
    assert items_match(shifted, back, autopilot="px4") == []
    assert math.isnan(back[2].param4)
    assert [p.inclusion for p in polygons] == [False] and polygons[0].points_deg.shape == (4, 2)
    assert circles[0].radius_m == 60.0 and not circles[0].inclusion


def test_plan_px4_and_default_home() -> None:
    its = items("px4", "rtl")
    doc = qgc_plan(its, [], ORIGIN, cruise_speed_mps=5.0, firmware="px4")
    assert doc["mission"]["firmwareType"] == 12
    assert [it["command"] for it in doc["mission"]["items"]][0] == 22
    assert doc["mission"]["plannedHomePosition"] == [ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m]
    assert doc["geoFence"]["polygons"] == []


def test_plan_refuses_bad_zone_and_bad_files(tmp_path: Path) -> None:
    bow = NoFlyZone("bow", polygon_m=np.array([[0, 0], [10, 10], [10, 0], [0, 10]], dtype=float))
    with pytest.raises(FenceError):
        qgc_plan(items(), [bow], ORIGIN, cruise_speed_mps=5.0)
    bad = tmp_path / "bad.plan"
    bad.write_text("{not json")
    with pytest.raises(MissionFileError, match="not valid JSON"):
        read_qgc_plan(bad)
    bad.write_text(
        json.dumps(
            {
                "fileType": "Plan",
                "version": 1,
                "mission": {
                    "version": 2,
                    "items": [
                        {
                            "type": "SimpleItem",
                            "command": 16,
                            "frame": 3,
                            "autoContinue": True,
                            "params": [0, 0],
                        }
                    ],
                },
            }
        )
    )
    with pytest.raises(MissionFileError, match=r"items\[0\].params"):
        read_qgc_plan(bad)
    bad.write_text(json.dumps({"fileType": "Mission"}))
    with pytest.raises(MissionFileError, match="fileType"):
        read_qgc_plan(bad)


def test_wpl_text_layout() -> None:
    its = items()
    text = wpl_text(its)
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110"
    assert len(lines) == len(its) + 1
    home = lines[1].split("\t")
    assert home[:4] == ["0", "1", "0", "16"] and home[-1] == "1"
    assert home[8] == f"{its[0].x / 1e7:.8f}"
    wp = lines[4].split("\t")
    assert len(wp) == 12 and wp[1] == "0" and wp[2] == "6" and wp[3] == "16" and wp[7] == "NaN"
    assert sum(int(line.split("\t")[1]) for line in lines[1:]) == 1


def test_wpl_round_trip_exact(tmp_path: Path) -> None:
    its = items()
    path = tmp_path / "uav1.waypoints"
    write_wpl(path, its)
    back = read_wpl(path)
    assert items_match(its, back, autopilot="px4", skip_home=False) == []
    # 8 decimals of a degree hold every degE7 unit: positions are exact
    assert [(it.x, it.y) for it in back] == [(it.x, it.y) for it in its]
    assert back == its  # altitudes here need no more than the 6 decimals written


def test_wpl_inserts_home_for_px4() -> None:
    its = items("px4")
    with pytest.raises(ValueError):
        wpl_text(its)
    back = parse_wpl(wpl_text(its, home_lla=HOME))
    assert len(back) == len(its) + 1 and back[0].frame == 0 and back[1].command == 22
    assert back[0].current == 1 and back[1].current == 0


@pytest.mark.parametrize(
    "text,where",
    [
        ("QGC WPL 100\n", "first line"),
        ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.1\t8.5\t488\n", "12 tab-separated"),
        ("QGC WPL 110\n0\t1\tX\t16\t0\t0\t0\t0\t47.1\t8.5\t488\t1\n", "frame"),
        ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\tabc\t47.1\t8.5\t488\t1\n", "param4"),
        ("QGC WPL 110\n1\t1\t0\t16\t0\t0\t0\t0\t47.1\t8.5\t488\t1\n", "out of order"),
        ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t147.1\t8.5\t488\t1\n", "out of range"),
    ],
)
def test_wpl_malformed_lines(text: str, where: str) -> None:
    with pytest.raises(MissionFileError, match=where) as err:
        parse_wpl(text, file="x.waypoints")
    assert str(err.value).startswith("x.waypoints:")


def test_wpl_accepts_mavproxy_spacing() -> None:
    text = "QGC WPL 110\n0 1 0 16 0 0 0 0 47.39774200 8.54559400 488.000000 1\n"
    (home,) = parse_wpl(text)
    assert (home.x, home.y, home.z) == (473977420, 85455940, 488.0)


def test_wpl_interop_with_pymavlink_mavwp(tmp_path: Path) -> None:
    """pymavlink's loader (what MAVProxy's `wp load` uses) reads our file, and we read its file."""
    from pymavlink import mavwp

    its = items()
    ours_path = tmp_path / "ours.waypoints"
    write_wpl(ours_path, its)
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(ours_path)) == len(its)
    for it in its:
        w = loader.wp(it.seq)
        assert (w.seq, w.command, w.frame, w.current, w.autocontinue) == (
            it.seq,
            it.command,
            it.frame,
            it.current,
            it.autocontinue,
        )
        if it.frame != 2:
            assert abs(w.x * 1e7 - it.x) < 0.5 and abs(w.y * 1e7 - it.y) < 0.5
        assert w.z == pytest.approx(it.z, abs=1e-6)
        assert (math.isnan(w.param4) and math.isnan(it.param4)) or w.param4 == it.param4
    theirs_path = tmp_path / "theirs.waypoints"
    loader.save(str(theirs_path))
    back = read_wpl(theirs_path)
    # mavwp writes 6 decimals (0.1 m): positions agree to its rounding, the rest exactly
    assert len(back) == len(its)
    for a, b in zip(its, back, strict=True):
        assert (a.command, a.frame, a.seq) == (b.command, b.frame, b.seq)
        assert abs(a.x - b.x) <= 5 and abs(a.y - b.y) <= 5
    coarse = [replace(b, x=a.x, y=a.y) for a, b in zip(its, back, strict=True)]
    assert items_match(its, coarse, autopilot="px4", skip_home=False) == []


def test_plan_circles_as_polygons() -> None:
    doc = qgc_plan(items(), ZONES, ORIGIN, cruise_speed_mps=5.0, circles_as_polygons=True)
    fence = doc["geoFence"]
    assert fence["circles"] == [] and [len(p["polygon"]) for p in fence["polygons"]] == [4, 48]
    ring = np.array([[lat, lon, ORIGIN.alt_m] for lat, lon in fence["polygons"][1]["polygon"]])
    r = np.linalg.norm(lla_to_enu(ring, ORIGIN)[:, :2] - [620.0, 640.0], axis=1)
    assert np.all(r >= 60.0 - 0.05)  # outscribed: the polygon contains the circle
