"""Interop: our QGC .plan files import with MAVSDK's MissionRaw.import_qgroundcontrol_mission.

MAVSDK 4's native binding needs a System for its plugins; we give it one without sockets through a
``raw://`` connection fed with one autopilot HEARTBEAT (ArduPilot or PX4, which changes what the
import does: for ArduPilot MAVSDK inserts home at seq 0 from ``plannedHomePosition``).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.export.qgc_plan import write_qgc_plan
from gcs_planner.mavlink.fence import fence_items
from gcs_planner.mavlink.items import MissionItem, mission_items
from gcs_planner.mavlink.verify import items_match
from gcs_planner.mission.model import Vehicle
from gcs_planner.planning.result import VehiclePlan
from gcs_planner.world.geodesy import Origin, enu_to_lla
from gcs_planner.world.model import NoFlyZone

mavsdk = pytest.importorskip("mavsdk.mavsdk")
from mavsdk.component_type import ComponentType  # noqa: E402
from mavsdk.plugins.mission_raw.mission_raw import MissionRaw, MissionRawError  # noqa: E402

pytestmark = pytest.mark.timeout(60)

ORIGIN = Origin(47.397742, 8.545594, 488.0)
WPS = np.array([[0.0, 0.0, 0.0], [100.0, 50.0, 40.0], [300.0, 250.0, 55.0], [500.0, 480.0, 50.0]])
ZONES = [
    NoFlyZone(
        "square",
        polygon_m=np.array([[100.0, 100.0], [200.0, 100.0], [200.0, 200.0], [100.0, 200.0]]),
    ),
    NoFlyZone("fire", center_m=np.array([620.0, 640.0]), radius_m=60.0),
]
AUTOPILOTS = {"ardupilot": mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, "px4": mavlink2.MAV_AUTOPILOT_PX4}


def mission_raw(autopilot: str) -> Iterator[MissionRaw]:
    cfg = mavsdk.Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(cfg)
    try:
        assert int(sdk.add_any_connection("raw://")) == 0
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        hb = mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_QUADROTOR, AUTOPILOTS[autopilot], 0, 0, mavlink2.MAV_STATE_STANDBY, 3
        )
        system = None
        for _ in range(20):
            sdk.pass_received_raw_bytes(bytes(hb.pack(mav)))
            system = sdk.first_autopilot(0.1)
            if system is not None:
                break
        assert system is not None, "MAVSDK did not discover the fake autopilot"
        plugin = MissionRaw(system)
        try:
            yield plugin
        finally:
            plugin.destroy()
    finally:
        sdk.destroy()
        cfg.destroy()


@pytest.fixture(params=["ardupilot", "px4"])
def autopilot(request: pytest.FixtureRequest) -> str:
    return str(request.param)


def ours(item: Any) -> MissionItem:
    return MissionItem(
        seq=item.seq,
        frame=item.frame,
        command=item.command,
        current=item.current,
        autocontinue=item.autocontinue,
        param1=item.param1,
        param2=item.param2,
        param3=item.param3,
        param4=item.param4,
        x=item.x,
        y=item.y,
        z=item.z,
        mission_type=item.mission_type,
    )


def planned_items(autopilot: str = "ardupilot") -> list[MissionItem]:
    """The mission items of one planned path along WPS."""
    v = Vehicle(
        name="uav1",
        sysid=1,
        start_m=WPS[0],
        goal_m=WPS[-1],
        speed_min_mps=4,
        speed_max_mps=12,
        range_m=4000,
        turn_radius_m=15,
        autopilot=autopilot,
    )
    vp = VehiclePlan(
        name="uav1",
        sysid=1,
        waypoints_m=WPS,
        length_m=700.0,
        cruise_speed_mps=7.5,
        feasible=True,
        cost=1.0,
        min_clearance_m=12.0,
        smoothed_m=WPS,
        control_points_m=WPS,
    )
    return mission_items(vp, v, ORIGIN)


def test_plan_imports_and_matches(tmp_path: Path, autopilot: str) -> None:
    items = planned_items(autopilot)
    path = tmp_path / "uav1.plan"
    home = tuple(enu_to_lla(WPS[0], ORIGIN))
    write_qgc_plan(
        path, items, ZONES, ORIGIN, cruise_speed_mps=7.5, home_lla=home, firmware=autopilot
    )

    for plugin in mission_raw(autopilot):
        data = plugin.import_qgroundcontrol_mission(str(path))
        imported = [ours(it) for it in data.mission_items]
        fence = [ours(it) for it in data.geofence_items]

    # ArduPilot: MAVSDK rebuilt our home placeholder from plannedHomePosition; PX4: no home at all
    assert [it.command for it in imported] == [it.command for it in items]
    assert items_match(items, imported, autopilot="px4", skip_home=False) == []
    assert sum(it.current for it in imported) == 1
    assert [it.seq for it in imported] == list(range(len(items)))
    expected_fence = fence_items(ZONES, ORIGIN)
    assert items_match(expected_fence, fence, autopilot="px4") == []
    assert all(it.mission_type == 1 for it in fence)


def test_mavsdk_really_validates(tmp_path: Path) -> None:
    """The import is a real check: a plan without its geoFence section is refused."""
    path = tmp_path / "broken.plan"
    doc = write_qgc_plan(path, planned_items(), [], ORIGIN, cruise_speed_mps=7.5)
    del doc["geoFence"]
    path.write_text(json.dumps(doc))
    for plugin in mission_raw("px4"):
        with pytest.raises(MissionRawError):
            plugin.import_qgroundcontrol_mission(str(path))
