"""Links, hub and registry over real UDP on loopback, against scripted pymavlink peers."""

from __future__ import annotations

import asyncio
import logging
import socket
from collections.abc import Callable

import pytest

from gcs_planner.daemon.link import LinkHub, mavlink2, parse_link_url
from gcs_planner.daemon.registry import Registry
from gcs_planner.daemon.trust import CONFIRM_FRAMES
from gcs_planner.errors import LinkError
from gcs_planner.world.geodesy import Origin

ORIGIN = Origin(47.397742, 8.545594, 488.0)


class FakeVehicle:
    """A UDP socket that speaks as system ``sysid`` from its own port."""

    def __init__(self, sysid: int, gcs_port: int) -> None:
        self.sysid = sysid
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.gcs = ("127.0.0.1", gcs_port)
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.parser = mavlink2.MAVLink(None)
        self.boot_ms = 100000

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.gcs)

    def heartbeat(self, mode: int = 4) -> None:
        self.send(mavlink2.MAVLink_heartbeat_message(2, 3, 1, mode, 3, 3))

    def position(self, lat: float, lon: float, rel_m: float) -> None:
        self.boot_ms += 200
        self.send(
            mavlink2.MAVLink_global_position_int_message(
                self.boot_ms,
                int(lat * 1e7),
                int(lon * 1e7),
                0,
                int(rel_m * 1000),
                100,
                200,
                -50,
                9000,
            )
        )

    def received(self) -> list:
        out = []
        while True:
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                return out
            out += self.parser.parse_buffer(data) or []

    def close(self) -> None:
        self.sock.close()


async def until(
    condition: Callable[[], bool],
    timeout_s: float = 5.0,
    every: Callable[[], None] | None = None,
    period_s: float = 0.05,
) -> None:
    """Wait for ``condition`` (checked every ``period_s``, calling ``every`` first if given);
    fail after ``timeout_s``. Waiting for the event, not for a guessed time."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while True:
        if every is not None:
            every()
        if condition():
            return
        assert loop.time() < end, "condition not met in time"
        await asyncio.sleep(period_s)


def test_bad_urls_are_refused() -> None:
    for url in ("serial:/dev/ttyS0", "udpin:14550", "tcp:host:port"):
        with pytest.raises(LinkError):
            parse_link_url(url)
    assert parse_link_url("tcp:127.0.0.1:5760").kind == "tcp"
    assert parse_link_url("udpout:127.0.0.1:14551").kind == "udpout"


@pytest.mark.timeout(20)
def test_many_vehicles_on_one_socket_routed_by_sysid() -> None:
    async def main() -> None:
        hub = LinkHub(heartbeat_hz=10)
        link = await hub.add("udpin:127.0.0.1:0")
        reg = Registry(hub, {1: "a", 2: "b"}, ORIGIN, lost_after_s=0.6)
        events: list[tuple[str, int]] = []
        reg.listen(lambda kind, t, info: events.append((kind, t.sysid)))
        hub.start()
        reg.start()
        v1, v2, v9 = (FakeVehicle(s, link.local_port) for s in (1, 2, 9))
        try:
            for v in (v1, v2, v9):
                v.heartbeat()
            v1.sock.sendto(b"\xfd\x30garbage that is not mavlink" * 3, v1.gcs)
            v1.position(ORIGIN.lat_deg + 0.001, ORIGIN.lon_deg, 30.0)
            assert await reg.wait_connected({1, 2}, 3.0) == {1, 2}
            inbox: dict[int, list] = {1: [], 2: []}

            def got(v: FakeVehicle, kind: str) -> bool:
                inbox[v.sysid] += v.received()
                return any(m.get_type() == kind for m in inbox[v.sysid])

            await until(
                lambda: (
                    reg.tracks[1].position_m is not None
                    and got(v1, "COMMAND_LONG")
                    and got(v2, "COMMAND_LONG")
                )
            )
            t1 = reg.tracks[1]
            assert t1.position_m is not None
            assert abs(t1.position_m[1] - 111.2) < 1.0 and abs(t1.position_m[2] - 30.0) < 1e-6
            assert t1.velocity_mps[0] == pytest.approx(2.0) and t1.velocity_mps[2] == pytest.approx(
                0.5
            )
            assert 9 not in reg.tracks and reg.unknown_messages >= 1
            assert link.stats.rx_bad >= 1
            # each vehicle got its stream requests and heartbeats at its own address, not the other's
            got1 = [m for m in inbox[1] if m.get_type() == "COMMAND_LONG"]
            got2 = [m for m in inbox[2] if m.get_type() == "COMMAND_LONG"]
            assert got1 and all(m.target_system == 1 for m in got1)
            assert got2 and all(m.target_system == 2 for m in got2)
            hub.send(mavlink2.MAVLink_mission_request_list_message(2, 1, 0), 2)
            await until(lambda: got(v2, "MISSION_REQUEST_LIST"))
            assert not got(v1, "MISSION_REQUEST_LIST")
            # v2 stops: lost (v1 keeps beating and stays); comes back after a reboot
            await until(lambda: ("lost", 2) in events, every=v1.heartbeat)
            assert reg.tracks[1].connected
            v2.boot_ms = 100000
            v2.position(ORIGIN.lat_deg, ORIGIN.lon_deg, 0.0)
            v2.heartbeat()
            await until(lambda: ("back", 2) in events)
            v2.boot_ms = 0  # one frame on a reset clock is not believed (it could be forged) ...
            v2.position(ORIGIN.lat_deg, ORIGIN.lon_deg, 0.0)
            await until(lambda: reg.tracks[2].boot_clock.doubted >= 1)
            assert ("rebooted", 2) not in events and reg.tracks[2].time_boot_ms == 100200
            for _ in range(1, CONFIRM_FRAMES):  # ... a consistent stream on the new clock is
                v2.position(ORIGIN.lat_deg, ORIGIN.lon_deg, 0.0)
            await until(lambda: ("rebooted", 2) in events)
            await until(lambda: hub.heartbeats_sent >= 5)
        finally:
            for v in (v1, v2, v9):
                v.close()
            await reg.close()
            await hub.close()

    asyncio.run(main())


@pytest.mark.timeout(20)
def test_gcs_heartbeat_is_mavlink2_from_255_190_over_udpout() -> None:
    async def main() -> None:
        peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        peer.bind(("127.0.0.1", 0))
        peer.settimeout(3.0)
        hub = LinkHub(heartbeat_hz=5)
        await hub.add(f"udpout:127.0.0.1:{peer.getsockname()[1]}")
        hub.start()
        try:
            data = await asyncio.get_running_loop().run_in_executor(None, peer.recv, 4096)
            assert data[0] == 0xFD  # MAVLink 2 magic
            msg = mavlink2.MAVLink(None).parse_buffer(data)[0]
            assert (msg.get_srcSystem(), msg.get_srcComponent()) == (255, 190)
            assert msg.get_type() == "HEARTBEAT" and msg.type == mavlink2.MAV_TYPE_GCS
        finally:
            peer.close()
            await hub.close()

    asyncio.run(main())


@pytest.mark.timeout(20)
def test_tcp_link_reconnects() -> None:
    async def main() -> None:
        conns: list[asyncio.StreamWriter] = []

        async def on_conn(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            conns.append(writer)
            mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
            writer.write(mavlink2.MAVLink_heartbeat_message(2, 3, 1, 4, 3, 3).pack(mav))
            await writer.drain()

        server = await asyncio.start_server(on_conn, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        hub = LinkHub()
        got: list[int] = []
        hub.subscribe(lambda m: got.append(m.get_srcSystem()))
        link = await hub.add(f"tcp:127.0.0.1:{port}")
        link.retry_s = 0.1
        try:
            await until(lambda: bool(got), timeout_s=2.5)
            assert got == [1]
            conns[0].close()
            await until(lambda: link.stats.connects >= 2 and len(got) >= 2, timeout_s=3.0)
        finally:
            await hub.close()
            server.close()
            await server.wait_closed()

    asyncio.run(main())


@pytest.mark.timeout(20)
def test_refused_tcp_link_is_logged_at_the_default_level_with_address_and_retry() -> None:
    """Nothing listening at the address: the operator sees it at once (WARNING, not -vv), once,
    with the address and the retry; when a server comes up there, the link connects."""

    async def main() -> None:
        records: list[logging.LogRecord] = []
        handler = logging.Handler(logging.DEBUG)
        handler.emit = records.append  # type: ignore[method-assign]
        logger = logging.getLogger("gcs_planner.daemon.link")
        logger.addHandler(handler)
        old_level = logger.level
        logger.setLevel(logging.DEBUG)
        with socket.socket() as s:  # a port nothing listens on (bound, then closed)
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        hub = LinkHub()
        link = await hub.add(f"tcp:127.0.0.1:{port}")
        link.retry_s = 0.05
        server = None
        try:
            await until(lambda: link.stats.connect_failures >= 3, timeout_s=5.0)
            warned = [r for r in records if r.levelno >= logging.WARNING]
            assert len(warned) == 1, [r.getMessage() for r in warned]
            text = warned[0].getMessage()
            assert f"127.0.0.1:{port}" in text and "retrying every 0.05 s" in text, text
            server = await asyncio.start_server(lambda r, w: None, "127.0.0.1", port)
            await until(lambda: link.stats.connects == 1, timeout_s=5.0)
            assert any("connected after" in r.getMessage() for r in records)
        finally:
            logger.removeHandler(handler)
            logger.setLevel(old_level)
            await hub.close()
            if server is not None:
                server.close()
                await server.wait_closed()

    asyncio.run(main())


@pytest.mark.timeout(20)
def test_forged_frames_from_another_address_change_nothing() -> None:
    """A stranger sending CRC-valid frames with a mission vehicle's system id (heartbeats, a far
    position, a reset boot clock, an empty mission) moves neither its route, its clock nor its
    address; the vehicle's own stream goes on being heard."""

    async def main() -> None:
        hub = LinkHub(heartbeat_hz=10)
        link = await hub.add("udpin:127.0.0.1:0")
        reg = Registry(hub, {1: "a"}, ORIGIN, lost_after_s=5.0)
        events: list[str] = []
        reg.listen(lambda kind, t, info: events.append(kind))
        hub.start()
        reg.start()
        real, forger = FakeVehicle(1, link.local_port), FakeVehicle(1, link.local_port)
        try:
            real.heartbeat()
            real.position(ORIGIN.lat_deg + 0.001, ORIGIN.lon_deg, 30.0)
            assert await reg.wait_connected({1}, 3.0) == {1}
            await asyncio.sleep(0.1)
            pinned = dict(link.pins.pinned)
            t = reg.tracks[1]
            boot0, pos0 = t.time_boot_ms, t.position_m.copy()
            forger.boot_ms = 0
            for i in range(200):
                if i % 10 == 0:
                    await asyncio.sleep(0.01)  # let the loop drain the socket: none lost
                forger.heartbeat(mode=17)
                forger.position(ORIGIN.lat_deg - 0.01, ORIGIN.lon_deg + 0.01, 99.0)
                forger.send(mavlink2.MAVLink_mission_current_message(0, 0))
            forger.boot_ms = 10**9
            forger.position(ORIGIN.lat_deg - 0.01, ORIGIN.lon_deg + 0.01, 99.0)
            real.heartbeat()
            real.position(ORIGIN.lat_deg + 0.001, ORIGIN.lon_deg, 31.0)
            await asyncio.sleep(0.3)
            assert link.pins.pinned == pinned and link.stats.rx_foreign == 601
            assert link.stats.rx_packets == 605
            assert t.time_boot_ms == boot0 + 200 and t.custom_mode == 4
            assert abs(t.position_m[1] - pos0[1]) < 1e-6 and t.position_m[2] == pytest.approx(31.0)
            assert "rebooted" not in events and "mode" not in events
        finally:
            for v in (real, forger):
                v.close()
            await reg.close()
            await hub.close()

    asyncio.run(main())
