"""Cross-implementation check: our GCS machines against vehicles_sim's vehicle-side MissionStore.

Two independent implementations of the mission protocol (this package never imports the
simulator; only this test joins them), over the same virtual-time lossy link as the transfer tests,
with the simulator's own codec so its MAVLink 2 opaque_id extension reaches our decoder.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
from virtual_link import VEHICLE, Link

from gcs_planner.mavlink.fence import fence_items
from gcs_planner.mavlink.items import mission_items_from_waypoints
from gcs_planner.mavlink.protocol import Done, Failed
from gcs_planner.mavlink.transfer import MissionClear, MissionDownload, MissionUpload
from gcs_planner.mavlink.verified_upload import VerifiedUpload
from gcs_planner.mavlink.verify import items_match
from gcs_planner.mission.model import Vehicle
from gcs_planner.world.geodesy import Origin
from gcs_planner.world.model import NoFlyZone

store_mod = pytest.importorskip("vehicles_sim.mission_store")
sim_items = pytest.importorskip("vehicles_sim.items")
sim_codec = pytest.importorskip("vehicles_sim.codec")

ORIGIN = Origin(47.397742, 8.545594, 488.0)


def sim_vehicle(**kw: object) -> object:
    home = sim_items.MissionItem(seq=0, frame=0, command=16, x=473977000, y=85455000, z=488.4)
    return store_mod.MissionStore(VEHICLE, lambda: home, **kw)


def sim_link(seed: int, loss: float = 0.0) -> Link:
    link = Link(random.Random(seed), loss=loss, dup=0.05 if loss else 0.0, latency_s=(0.001, 0.1))
    link.veh_codec = sim_codec.Codec(VEHICLE)
    return link


def mission(autopilot: str) -> list:
    v = Vehicle(
        name="a",
        sysid=VEHICLE,
        start_m=np.zeros(3),
        goal_m=np.array([400.0, 300.0, 45.0]),
        speed_min_mps=4,
        speed_max_mps=12,
        range_m=4000,
        turn_radius_m=15,
        autopilot=autopilot,
    )
    t = np.linspace(0, 1, 16)
    wps = np.stack([400 * t, 300 * t**2, np.where(t > 0, 30 + 15 * t, 0.0)], axis=1)
    return mission_items_from_waypoints(wps, 9.0, v, ORIGIN, takeoff=True)


@pytest.mark.parametrize("legacy", [False, True])
def test_upload_download_against_sim_store(legacy: bool) -> None:
    items = mission("ardupilot")
    for seed in range(20):
        store = sim_vehicle(legacy_requests=legacy)
        res, _ = sim_link(seed, loss=0.2).run(MissionUpload(items, target_system=VEHICLE), store)
        if isinstance(res, Failed):  # only a lost final ACK, which the daemon settles by download
            assert res.result is None
        else:
            assert isinstance(res, Done) and res.value == store.opaque_id(0) != 0  # PX4-like CRC
        dl, _ = sim_link(1000 + seed, loss=0.2).run(MissionDownload(target_system=VEHICLE), store)
        assert isinstance(dl, Done), (seed, dl)
        assert dl.value.opaque_id == store.opaque_id(0)
        assert items_match(items, dl.value.items, autopilot="ardupilot") == []
        assert dl.value.items[0].z == pytest.approx(488.4, abs=1e-3)  # the real home came back


def test_verified_upload_and_fence_against_sim_store() -> None:
    items = mission("px4")
    zones = [
        NoFlyZone("sq", polygon_m=np.array([[100.0, 0], [200, 0], [200, 80], [100, 80]])),
        NoFlyZone("fire", center_m=np.array([300.0, 200.0]), radius_m=40.0),
    ]
    fence = fence_items(zones, ORIGIN)
    for seed in range(10):
        store = sim_vehicle(home_placeholder=False)
        res, _ = sim_link(seed, 0.2).run(
            VerifiedUpload(items, target_system=VEHICLE, autopilot="px4"), store
        )
        assert isinstance(res, Done), (seed, res)
        res, _ = sim_link(seed + 50, 0.2).run(
            VerifiedUpload(fence, target_system=VEHICLE, autopilot="px4", mission_type=1), store
        )
        assert isinstance(res, Done), (seed, res)
        assert len(store.items(1)) == len(fence) and len(store.items(0)) == len(items)
    cleared, _ = sim_link(7).run(MissionClear(target_system=VEHICLE, mission_type=1), store)
    assert cleared == Done(None) and store.items(1) == [] and len(store.items(0)) == len(items)


def test_sim_store_refuses_bad_fence_polygon_we_would_never_send() -> None:
    """The store rejects a 2-vertex polygon; our builder refuses it before any upload."""
    fence = fence_items(
        [NoFlyZone("sq", polygon_m=np.array([[0.0, 0], [50, 0], [50, 50]]))], ORIGIN
    )
    broken = [fence[0], fence[1]]  # a polygon cut short: p1 still says 3 vertices
    res, _ = sim_link(0).run(
        MissionUpload(broken, target_system=VEHICLE, mission_type=1), sim_vehicle()
    )
    assert isinstance(res, Failed) and res.result == 1  # MAV_MISSION_ERROR, as ArduPilot answers
