"""The forwarding endpoint over real UDP: a pymavlink ground station watches through the daemon.

Vehicle frames reach the watcher byte for byte (its own sysid, its sequence numbers); what the
watcher sends (an arm command, a mission upload) never reaches the vehicle and is counted.
"""

from __future__ import annotations

import asyncio
import socket
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.daemon.forward import Forwarder
from gcs_planner.daemon.link import LinkHub
from gcs_planner.errors import LinkError

pytestmark = pytest.mark.integration


def test_watcher_sees_vehicles_and_cannot_command_them() -> None:
    async def main() -> None:
        watcher = mavutil.mavlink_connection(
            "udpin:127.0.0.1:0", source_system=255, source_component=190, dialect="ardupilotmega"
        )
        port = watcher.port.getsockname()[1]
        hub = LinkHub(ping=False)
        link = await hub.add("udpin:127.0.0.1:0")
        fwd = Forwarder([f"udpout:127.0.0.1:{port}"])
        await fwd.open()
        hub.add_forwarder(fwd)
        vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        vehicle.bind(("127.0.0.1", 0))
        vehicle.settimeout(0.05)
        vmav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
        try:
            frames = []
            for _ in range(3):
                frames.append(
                    bytes(mavlink2.MAVLink_heartbeat_message(2, 3, 1, 4, 3, 3).pack(vmav))
                )
                vmav.seq += 1
                vehicle.sendto(frames[-1], ("127.0.0.1", link.local_port or 0))

            def watch() -> list:
                got, end = [], time.monotonic() + 1.0
                while time.monotonic() < end and len(got) < 3:
                    m = watcher.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
                    if m is not None:
                        got.append(m)
                return got

            seen = await asyncio.to_thread(watch)
            assert [m.get_srcSystem() for m in seen] == [7, 7, 7]
            assert [m.get_msgbuf() for m in seen] == frames  # byte for byte
            # the watcher answers (to our forwarding socket) and tries to take control
            watcher.mav.heartbeat_send(6, 8, 0, 0, 4)
            watcher.mav.command_long_send(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            watcher.mav.mission_count_send(7, 1, 3, 0)
            await asyncio.sleep(0.2)
            w = fwd.watchers[0]
            assert w.heartbeats == 1
            assert w.refused == {"COMMAND_LONG": 1, "MISSION_COUNT": 1}
            leaked = []
            while True:
                try:
                    leaked.append(vehicle.recv(65536))
                except TimeoutError:
                    break
            assert leaked == []  # nothing reached the vehicle
            stats = hub.stats()[f"forward udpout:127.0.0.1:{port}"]
            assert stats["forwarded"] == 3 and stats["policy"] == "read-only"
        finally:
            vehicle.close()
            watcher.close()
            await hub.close()

    asyncio.run(main())


def test_bad_forward_url_is_one_line_error() -> None:
    with pytest.raises(LinkError, match="expected udpout:HOST:PORT"):
        Forwarder(["tcp:127.0.0.1:5760"])
