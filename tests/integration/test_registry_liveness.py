"""The registry over real UDP: any frame of a vehicle's autopilot proves its link up.

Heartbeats lost in a row on a lossy link while its telemetry still arrives are no loss (the
flown matrix declared 2 of 66 lossy flights' vehicles lost that way); frames of another
component on the vehicle's system id do not stand in for its autopilot.
"""

from __future__ import annotations

import asyncio

import pytest
from test_daemon_link import ORIGIN, FakeVehicle, until

from gcs_planner.daemon.link import LinkHub, mavlink2
from gcs_planner.daemon.registry import Registry

pytestmark = pytest.mark.integration


@pytest.mark.timeout(20)
def test_telemetry_without_heartbeats_keeps_a_vehicle_and_silence_loses_it() -> None:
    async def main() -> None:
        hub = LinkHub(heartbeat_hz=1)
        link = await hub.add("udpin:127.0.0.1:0")
        reg = Registry(hub, {1: "a"}, ORIGIN, lost_after_s=2.0)
        events: list[str] = []
        reg.listen(lambda kind, t, info: events.append(kind))
        hub.start()
        reg.start()
        v = FakeVehicle(1, link.local_port)
        camera = mavlink2.MAVLink(None, srcSystem=1, srcComponent=100)
        try:
            v.heartbeat()
            assert await reg.wait_connected({1}, 3.0) == {1}
            loop = asyncio.get_running_loop()
            end = loop.time() + 3.0  # 1.5 timeouts of heartbeats lost, the telemetry through
            while loop.time() < end:
                v.position(ORIGIN.lat_deg, ORIGIN.lon_deg, 30.0)
                await asyncio.sleep(0.1)
            assert "lost" not in events and reg.tracks[1].connected
            assert reg.tracks[1].link.silence_s(loop.time()) < 0.5

            def camera_frame() -> None:  # another component: no proof of the autopilot
                v.sock.sendto(
                    mavlink2.MAVLink_heartbeat_message(30, 8, 0, 0, 0, 3).pack(camera), v.gcs
                )
                v.sock.sendto(
                    mavlink2.MAVLink_system_time_message(0, v.boot_ms).pack(camera), v.gcs
                )

            await until(lambda: "lost" in events, every=camera_frame, period_s=0.1)
            assert not reg.tracks[1].connected and reg.tracks[1].losses == 1
            v.heartbeat()
            await until(lambda: "back" in events)
        finally:
            v.close()
            await reg.close()
            await hub.close()

    asyncio.run(main())
