"""Interop: our sans-IO transfer machines against MAVSDK's vehicle-side MissionRawServer.

A third-party implementation of the vehicle side of the mission protocol, reached without sockets:
MAVSDK 4 configured as an autopilot on a ``raw://`` connection; we pass it our encoded frames and
decode what it wants to send. Time is the real monotonic clock here (MAVSDK runs its own timers);
loss is injected by dropping frames in both directions with a seeded generator.
"""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from gcs_planner.mavlink.codec import Codec, heartbeat
from gcs_planner.mavlink.items import mission_items_from_waypoints
from gcs_planner.mavlink.protocol import Done, Failed, Send
from gcs_planner.mavlink.transfer import DownloadResult, MissionDownload, MissionUpload, SetCurrent
from gcs_planner.mavlink.verified_upload import VerifiedBy, VerifiedUpload
from gcs_planner.mavlink.verify import items_match
from gcs_planner.mission.model import Vehicle
from gcs_planner.world.geodesy import Origin

mavsdk = pytest.importorskip("mavsdk.mavsdk")
from mavsdk.component_type import ComponentType  # noqa: E402
from mavsdk.plugins.mission_raw_server.mission_raw_server import MissionRawServer  # noqa: E402

pytestmark = pytest.mark.timeout(120)

ORIGIN = Origin(47.397742, 8.545594, 488.0)


class MavsdkVehicle:
    """MAVSDK as the autopilot (system 1, component 1) behind a lossy in-memory pipe."""

    def __init__(self, loss: float = 0.0, seed: int = 0) -> None:
        self.cfg = mavsdk.Configuration.create_with_component_type(ComponentType.AUTOPILOT)
        self.sdk = mavsdk.Mavsdk(self.cfg)
        assert int(self.sdk.add_any_connection("raw://")) == 0
        self._lock = threading.Lock()
        self._outbox: list[bytes] = []
        self.sdk.subscribe_raw_bytes_to_be_sent(self._collect)
        self.server = MissionRawServer(self.sdk.server_component())
        self.incoming: list[Any] = []
        self.server.subscribe_incoming_mission(
            lambda result, plan, _ud=None: self.incoming.append(plan)
        )
        self.codec = Codec()
        self.rng = random.Random(seed)
        self.loss = loss
        self._next_heartbeat = 0.0

    def _collect(self, data: bytes) -> None:
        with self._lock:
            self._outbox.append(bytes(data))

    def send(self, msg: Any) -> None:
        if self.rng.random() >= self.loss:
            self.sdk.pass_received_raw_bytes(self.codec.encode(msg))

    def poll(self, now: float) -> list[Any]:
        if now >= self._next_heartbeat:  # MAVSDK forgets a GCS that stops heartbeating
            self._next_heartbeat = now + 0.5
            self.sdk.pass_received_raw_bytes(self.codec.encode(heartbeat()))
        with self._lock:
            frames, self._outbox = self._outbox, []
        out = []
        for f in frames:
            if self.rng.random() >= self.loss:
                out += self.codec.decode(f)
        return out

    def run(self, machine: Any, limit_s: float = 60.0) -> Done | Failed:
        start = time.monotonic()
        events = machine.start(start)
        while True:
            for ev in events:
                if isinstance(ev, Send):
                    self.send(ev.message)
                elif isinstance(ev, (Done, Failed)):
                    return ev
            now = time.monotonic()
            assert now - start < limit_s, "transfer did not finish"
            events = []
            for msg in self.poll(now):
                events += machine.receive(msg, now)
            events += machine.on_timer(time.monotonic())
            time.sleep(0.002)

    def close(self) -> None:
        self.server.destroy()
        self.sdk.destroy()
        self.cfg.destroy()


@pytest.fixture
def vehicle_factory() -> Iterator[Any]:
    made: list[MavsdkVehicle] = []

    def make(**kw: Any) -> MavsdkVehicle:
        v = MavsdkVehicle(**kw)
        made.append(v)
        v.poll(time.monotonic())
        time.sleep(0.2)  # let MAVSDK discover the ground station
        return v

    try:
        yield make
    finally:
        for v in made:
            v.close()


def px4_mission(n_waypoints: int = 12) -> list:
    v = Vehicle(
        name="a",
        sysid=1,
        start_m=np.zeros(3),
        goal_m=np.array([500.0, 500.0, 50.0]),
        speed_min_mps=4,
        speed_max_mps=12,
        range_m=4000,
        turn_radius_m=15,
        autopilot="px4",
    )
    t = np.linspace(0.0, 1.0, n_waypoints + 1)
    wps = np.stack([500 * t, 500 * t**2, np.where(t > 0, 40 + 10 * t, 0.0)], axis=1)
    return mission_items_from_waypoints(wps, 8.0, v, ORIGIN, takeoff=True)


def test_upload_download_set_current(vehicle_factory: Any) -> None:
    veh = vehicle_factory()
    items = px4_mission()
    assert veh.run(MissionUpload(items, target_system=1)) == Done(0)
    deadline = time.monotonic() + 5.0
    while not veh.incoming and time.monotonic() < deadline:
        veh.poll(time.monotonic())
        time.sleep(0.01)
    assert len(veh.incoming) == 1 and len(veh.incoming[0].mission_items) == len(items)
    res = veh.run(MissionDownload(target_system=1))
    assert isinstance(res, Done) and isinstance(res.value, DownloadResult)
    assert items_match(items, res.value.items, autopilot="px4") == []
    assert veh.run(SetCurrent(4, target_system=1)) == Done(4)


def test_verified_upload_with_loss(vehicle_factory: Any) -> None:
    """15 % loss each way. MAVSDK's server does not re-ack a repeated last item, so a lost final
    ACK leaves a plain upload unconfirmed: VerifiedUpload settles it by download."""
    items = px4_mission(8)
    for seed in range(3):
        veh = vehicle_factory(loss=0.15, seed=seed)
        vu = VerifiedUpload(
            items, target_system=1, autopilot="px4", item_timeout_s=0.5, max_retries=10
        )
        res = veh.run(vu)
        assert isinstance(res, Done), (seed, res)
        assert res.value.verified_by is VerifiedBy.DOWNLOAD
        assert items_match(items, res.value.stored, autopilot="px4") == []
