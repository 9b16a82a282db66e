"""Plan -> mission items builder, MissionItem <-> messages, and the codec."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.mavlink.codec import Codec, heartbeat
from gcs_planner.mavlink.items import (
    MissionItem,
    first_waypoint_seq,
    mission_items,
    mission_items_from_waypoints,
    waypoint_seq_for_index,
    waypoint_seqs,
)
from gcs_planner.mission.model import Vehicle
from gcs_planner.planning.result import VehiclePlan
from gcs_planner.world.geodesy import Origin, enu_to_lla

ORIGIN = Origin(47.397742, 8.545594, 488.0)
WPS = np.array([[0.0, 0.0, 0.0], [100.0, 50.0, 40.0], [300.0, 250.0, 55.0], [500.0, 480.0, 50.0]])


def vehicle(**kw: object) -> Vehicle:
    base = dict(
        name="uav1",
        sysid=1,
        start_m=WPS[0],
        goal_m=WPS[-1],
        speed_min_mps=4.0,
        speed_max_mps=12.0,
        range_m=4000.0,
        turn_radius_m=15.0,
    )
    base.update(kw)
    return Vehicle(**base)  # type: ignore[arg-type]


def plan(wps: np.ndarray = WPS, speed: float = 7.25) -> VehiclePlan:
    return VehiclePlan(
        name="uav1",
        sysid=1,
        waypoints_m=wps,
        length_m=700.0,
        cruise_speed_mps=speed,
        feasible=True,
        cost=1.0,
        min_clearance_m=12.0,
        smoothed_m=wps,
        control_points_m=wps,
    )


def test_ardupilot_mission_layout() -> None:
    items = mission_items(plan(), vehicle(), ORIGIN)
    cmds = [it.command for it in items]
    assert cmds == [16, 22, 178, 16, 16, 16, 21]
    assert [it.seq for it in items] == list(range(len(items)))
    assert sum(it.current for it in items) == 1 and items[0].current == 1
    home = items[0]
    assert home.frame == 0 and home.z == pytest.approx(488.0, abs=0.01)
    takeoff = items[1]
    assert takeoff.frame == 6 and takeoff.z == 40.0  # the first waypoint is higher than 30 m
    speed = items[2]
    assert (speed.param1, speed.param2, speed.param3) == (1.0, 7.25, -1.0)
    assert all(it.autocontinue == 1 and it.mission_type == 0 for it in items)


def test_waypoints_match_geodesy() -> None:
    items = mission_items(plan(), vehicle(acceptance_radius_m=3.5), ORIGIN)
    ground = WPS.copy()
    ground[:, 2] = 0.0  # lat/lon of the ground point: the height is above the datum
    lla = enu_to_lla(ground, ORIGIN)
    wps = [it for it in items if it.command == 16 and it.frame == 6]
    assert len(wps) == 3
    for it, ref, enu in zip(wps, lla[1:], WPS[1:], strict=True):
        assert it.x == round(ref[0] * 1e7) and it.y == round(ref[1] * 1e7)
        assert it.z == enu[2]
        assert it.param2 == 3.5 and math.isnan(it.param4)
    land = items[-1]
    assert (land.x, land.y, land.z) == (wps[-1].x, wps[-1].y, 0.0)
    # and the other way: degE7 back to ENU lands within a couple of centimetres
    from gcs_planner.world.geodesy import lla_to_enu

    back = lla_to_enu(np.array([[it.x / 1e7, it.y / 1e7, ORIGIN.alt_m] for it in wps]), ORIGIN)
    assert np.allclose(back[:, :2], WPS[1:, :2], atol=0.02)


def test_px4_has_no_home_and_takeoff_altitude_default() -> None:
    wps = WPS.copy()
    wps[1, 2] = 20.0
    items = mission_items(plan(wps), vehicle(autopilot="px4"), ORIGIN)
    assert [it.command for it in items] == [22, 178, 16, 16, 16, 21]
    assert items[0].current == 1 and items[0].z == 30.0
    forced = mission_items(plan(wps), vehicle(autopilot="px4"), ORIGIN, home_placeholder=True)
    assert forced[0].command == 16 and forced[0].frame == 0


@pytest.mark.parametrize("action,last", [("loiter", 17), ("rtl", 20), ("none", 16)])
def test_final_actions(action: str, last: int) -> None:
    items = mission_items(plan(), vehicle(final_action=action), ORIGIN)
    assert items[-1].command == last
    if action == "loiter":
        assert items[-1].z == 50.0


def test_airborne_start_has_no_takeoff() -> None:
    wps = WPS.copy()
    wps[0, 2] = 35.0
    items = mission_items(plan(wps), vehicle(), ORIGIN)
    assert 22 not in [it.command for it in items]


def test_in_flight_reupload_and_seq_helpers() -> None:
    items = mission_items_from_waypoints(
        WPS[1:], 9.0, vehicle(), ORIGIN, takeoff=False, home_placeholder=True
    )
    assert [it.command for it in items] == [16, 178, 16, 16, 21]
    assert first_waypoint_seq(items) == 2
    assert waypoint_seqs(items) == [2, 3]
    assert waypoint_seq_for_index(items, 1) == 3
    assert waypoint_seq_for_index(items, 7) == 3
    with_start = mission_items_from_waypoints(
        WPS[1:], 9.0, vehicle(), ORIGIN, takeoff=False, home_placeholder=False, include_start=True
    )
    assert [it.command for it in with_start] == [178, 16, 16, 16, 21]
    assert first_waypoint_seq(with_start) == 1
    ground = mission_items(plan(), vehicle(), ORIGIN)
    assert first_waypoint_seq(ground) == 3


def test_builder_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        mission_items(plan(), vehicle(final_action="crash"), ORIGIN)
    bad = WPS.copy()
    bad[2, 0] = np.nan
    with pytest.raises(ValueError):
        mission_items(plan(bad), vehicle(), ORIGIN)


def test_item_message_round_trip_through_the_wire() -> None:
    items = mission_items(plan(), vehicle(), ORIGIN)
    tx, rx = Codec(), Codec(1, 1)
    for it in items:
        msg = rx.decode(tx.encode(it.to_message(1, 1)))[0]
        assert msg.get_type() == "MISSION_ITEM_INT" and msg.target_system == 1
        back = MissionItem.from_message(msg)
        assert (back.seq, back.command, back.frame, back.x, back.y) == (
            it.seq,
            it.command,
            it.frame,
            it.x,
            it.y,
        )
        assert back.z == pytest.approx(it.z, rel=1e-6)
    assert items[3] == MissionItem.from_message(items[3].to_message(1))  # NaN-aware equality
    assert len({items[3], MissionItem.from_message(items[3].to_message(1))}) == 1


def test_from_legacy_mission_item() -> None:
    m = mavlink2.MAVLink_mission_item_message(
        255, 190, 4, 3, 16, 0, 1, 0, 2, 0, 0, 47.5, -122.25, 40.0, 0
    )
    it = MissionItem.from_message(m)
    assert (it.x, it.y, it.frame) == (475000000, -1222500000, 3)
    with pytest.raises(ValueError):
        MissionItem.from_message(heartbeat())


def test_codec_ids_heartbeat_and_garbage() -> None:
    gcs, veh = Codec(), Codec(1, 1)
    hb = veh.decode(gcs.encode(heartbeat()))[0]
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (255, 190)
    assert (hb.type, hb.autopilot) == (mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID)
    rng = random.Random(5)
    got = 0
    for _ in range(300):
        junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
        frame = gcs.encode(heartbeat())
        got += len(veh.decode(junk + frame))
    assert got == 300  # every good frame after garbage still decodes
    assert veh.bad_packets > 0
    corrupt = bytearray(gcs.encode(heartbeat()))
    corrupt[12] ^= 0x55
    before = veh.bad_packets
    assert veh.decode(bytes(corrupt)) == []
    assert veh.bad_packets > before
    # a frame split across reads
    frame = gcs.encode(heartbeat())
    assert veh.decode(frame[:7]) == [] and len(veh.decode(frame[7:])) == 1


def test_codec_sequence_numbers_and_mavlink2() -> None:
    gcs, veh = Codec(), Codec(1, 1)
    frames = [gcs.encode(heartbeat()) for _ in range(3)]
    assert all(f[0] == 0xFD for f in frames)  # MAVLink 2 always
    assert [veh.decode(f)[0].get_seq() for f in frames] == [0, 1, 2]
