"""MAVProxy watches a vehicle through the daemon's forwarding endpoint, and cannot command it.

vehicles_sim --> daemon udpin --(--forward udpout)--> MAVProxy --master=udpin:P --out=udpout:Q
--> pymavlink client udpin:Q. The client sees the vehicle's heartbeat; its arm command travels
back through MAVProxy to the daemon, which refuses it (read-only) and counts it.
"""

from __future__ import annotations

import asyncio
import os
from collections.abc import Callable
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from mavproxy_peer import start_mavproxy, stop_mavproxy  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from gcs_planner.daemon.forward import Forwarder  # noqa: E402
from gcs_planner.daemon.link import LinkHub  # noqa: E402
from vehicles_sim.runner import SimConfig, Simulation, SimVehicleSpec  # noqa: E402

mavutil.set_dialect("ardupilotmega")
pytestmark = [pytest.mark.interop, pytest.mark.timeout(90)]
LAT, LON, ALT = 47.397742, 8.545594, 488.0


def test_mavproxy_watches_through_the_daemon_read_only(
    tmp_path: Path, free_udp_port: Callable[[], int]
) -> None:
    master_port, out_port = free_udp_port(), free_udp_port()

    async def main() -> None:
        hub = LinkHub()
        link = await hub.add("udpin:127.0.0.1:0")
        fwd = Forwarder([f"udpout:127.0.0.1:{master_port}"])
        await fwd.open()
        hub.add_forwarder(fwd)
        hub.start()
        sim = Simulation(
            SimConfig(
                LAT, LON, ALT, [SimVehicleSpec(1, (0.0, 0.0, 0.0))], gcs_port=link.local_port or 0
            )
        )
        await sim.start()
        proxy = start_mavproxy(master_port, out_port, tmp_path)
        conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{out_port}", source_system=255, source_component=190
        )
        try:
            hb = await asyncio.to_thread(
                conn.recv_match, type="HEARTBEAT", blocking=True, timeout=20
            )
            if hb is None and proxy.poll() is not None:
                pytest.skip(f"MAVProxy exited at start: {proxy.communicate()[0].decode()[-500:]}")
            assert hb is not None and hb.get_srcSystem() == 1 and hb.autopilot == 3
            for _ in range(3):  # the client tries to arm the vehicle through MAVProxy
                conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
                await asyncio.sleep(0.3)
            w = fwd.watchers[0]
            assert w.refused.get("COMMAND_LONG", 0) >= 1, w.as_dict()
            assert w.forwarded > 10
            assert not sim.vehicles[1].ap.armed  # nothing reached the vehicle
        finally:
            conn.close()
            stop_mavproxy(proxy)
            await sim.stop()
            await hub.close()

    asyncio.run(main())
