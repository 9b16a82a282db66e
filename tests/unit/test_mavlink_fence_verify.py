"""Fence items from no-fly zones (validation before upload) and upload verification."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs_planner.mavlink.fence import (
    MAX_FENCE_VERTICES,
    FenceError,
    bounds_polygon_m,
    fence_items,
    validate_polygon,
)
from gcs_planner.mavlink.items import MissionItem, mission_items_from_waypoints
from gcs_planner.mavlink.verify import items_match
from gcs_planner.mission.model import Vehicle
from gcs_planner.world.geodesy import Origin, lla_to_enu
from gcs_planner.world.model import NoFlyZone

ORIGIN = Origin(47.397742, 8.545594, 488.0)
SQUARE = np.array([[100.0, 100.0], [200.0, 100.0], [200.0, 200.0], [100.0, 200.0]])


def test_polygon_and_circle_items() -> None:
    zones = [
        NoFlyZone("square", polygon_m=SQUARE, floor_m=0, ceiling_m=100),
        NoFlyZone("fire", center_m=np.array([620.0, 640.0]), radius_m=60.0),
    ]
    items = fence_items(zones, ORIGIN)
    assert [it.seq for it in items] == list(range(5))
    assert all(it.mission_type == 1 for it in items)
    assert [it.command for it in items] == [5002] * 4 + [5004]
    assert all(it.param1 == 4 for it in items[:4])
    assert items[4].param1 == 60.0
    back = lla_to_enu(np.array([[it.x / 1e7, it.y / 1e7, ORIGIN.alt_m] for it in items]), ORIGIN)
    assert np.allclose(back[:4, :2], SQUARE, atol=0.05)
    assert np.allclose(back[4, :2], [620.0, 640.0], atol=0.05)


def test_inclusion_from_bounds_comes_first() -> None:
    inc = bounds_polygon_m([-100, -100, 0], [1100, 1100, 150])
    items = fence_items([NoFlyZone("square", polygon_m=SQUARE)], ORIGIN, inclusion_m=inc)
    assert [it.command for it in items] == [5001] * 4 + [5002] * 4
    assert items[0].seq == 0


def test_closed_ring_is_accepted_without_duplicate() -> None:
    closed = np.vstack([SQUARE, SQUARE[:1]])
    assert len(validate_polygon(closed)) == 4


@pytest.mark.parametrize(
    "poly,what",
    [
        (SQUARE[:2], "at least 3"),
        (np.array([[0, 0], [10, 10], [10, 0], [0, 10]], dtype=float), "crosses itself"),
        (np.array([[0, 0], [5, 0], [10, 0]], dtype=float), "no area"),
        (np.array([[0, 0], [10, 0], [10, 0], [0, 10]], dtype=float), "repeats"),
        (np.array([[0, 0], [10, np.nan], [0, 10]], dtype=float), "non-finite"),
    ],
)
def test_bad_polygons_are_refused(poly: np.ndarray, what: str) -> None:
    with pytest.raises(FenceError, match=what) as err:
        fence_items([NoFlyZone("bad", polygon_m=poly)], ORIGIN)
    assert "'bad'" in str(err.value)


def test_bad_circles_and_capacity() -> None:
    with pytest.raises(FenceError, match="radius"):
        fence_items([NoFlyZone("c", center_m=np.array([0.0, 0.0]), radius_m=0.0)], ORIGIN)
    with pytest.raises(FenceError, match="neither"):
        fence_items([NoFlyZone("c")], ORIGIN)
    many = [NoFlyZone(f"z{i}", polygon_m=SQUARE + 300 * i) for i in range(18)]
    with pytest.raises(FenceError, match="at most 70"):
        fence_items(many, ORIGIN, max_items=MAX_FENCE_VERTICES)


def _mission() -> list[MissionItem]:
    v = Vehicle(
        name="a",
        sysid=1,
        start_m=np.zeros(3),
        goal_m=np.array([300.0, 300.0, 50.0]),
        speed_min_mps=4,
        speed_max_mps=12,
        range_m=4000,
        turn_radius_m=15,
    )
    wps = np.array([[0, 0, 0], [100, 100, 40], [300, 300, 50.0]])
    return mission_items_from_waypoints(wps, 8.0, v, ORIGIN, takeoff=True, home_placeholder=True)


def ardupilot_download(items: list[MissionItem]) -> list[MissionItem]:
    """What ArduCopter returns (AP_Mission::mission_cmd_to_mavlink_int): the real home at 0,
    float frames, frame 2 as 0 with no position, altitudes in whole centimetres, only the params
    Copter stores (NAV_WAYPOINT: delay; TAKEOFF: pitch; LAND: abort alt and +-1 in param4)."""
    out = [replace(items[0], x=473977000, y=85455000, z=488.3, frame=0)]
    for it in items[1:]:
        frame = {6: 3, 5: 0, 11: 10}.get(it.frame, it.frame)
        x, y, z = it.x, it.y, float(np.float32(int(it.z * 100) / 100.0))
        if it.frame == 2:
            frame, x, y, z = 0, 0, 0, 0.0
        p = [0.0, 0.0, 0.0, 0.0]
        if it.command == 16:
            p[0] = it.param1
        elif it.command == 22:
            p[0] = it.param1
        elif it.command == 21:
            p[0], p[3] = it.param1, 1.0
        else:
            p = [0.0 if np.isnan(v) else float(np.float32(v)) for v in it.params]
        out.append(
            replace(
                it, frame=frame, x=x, y=y, z=z, param1=p[0], param2=p[1], param3=p[2], param4=p[3]
            )
        )
    return out


def test_ardupilot_download_matches() -> None:
    sent = _mission()
    assert items_match(sent, ardupilot_download(sent), autopilot="ardupilot") == []
    # the same download is a mismatch for a PX4, which has no home and keeps NaN
    assert items_match(sent, ardupilot_download(sent), autopilot="px4") != []
    assert items_match(sent, list(sent), autopilot="px4") == []


def test_mismatches_are_reported() -> None:
    sent = _mission()
    got = ardupilot_download(sent)
    assert items_match(sent, got[:-1], autopilot="ardupilot")[0].startswith("count: sent 6")
    moved = list(got)
    moved[3] = replace(moved[3], x=moved[3].x + 2)
    assert any("position" in p for p in items_match(sent, moved, autopilot="ardupilot"))
    one_off = list(got)
    one_off[3] = replace(one_off[3], x=one_off[3].x + 1)  # within 1 degE7: rounding
    assert items_match(sent, one_off, autopilot="ardupilot") == []
    # PX4 keeps the acceptance radius: there a dropped one is a mismatch
    no_radius = [replace(it, param2=0.0) if it.command == 16 else it for it in sent]
    assert any("param2" in p for p in items_match(sent, no_radius, autopilot="px4"))
    speed = list(got)
    speed[2] = replace(speed[2], param2=9.0)
    assert any("seq 2: param2" in p for p in items_match(sent, speed, autopilot="ardupilot"))
    alt = list(got)
    alt[4] = replace(alt[4], z=51.0)
    assert any("altitude" in p for p in items_match(sent, alt, autopilot="ardupilot"))
    cmd = list(got)
    cmd[5] = replace(cmd[5], command=20)
    assert any(
        "command 21 sent, 20 stored" in p for p in items_match(sent, cmd, autopilot="ardupilot")
    )
    frame = list(got)
    frame[3] = replace(frame[3], frame=0)
    assert any(
        "frame 6 sent, 0 stored" in p for p in items_match(sent, frame, autopilot="ardupilot")
    )


def test_fence_seq0_is_not_skipped() -> None:
    sent = fence_items([NoFlyZone("square", polygon_m=SQUARE)], ORIGIN)
    got = list(sent)
    got[0] = replace(got[0], x=got[0].x + 100)
    assert any(p.startswith("seq 0") for p in items_match(sent, got, autopilot="ardupilot"))
