"""MAVLink 2 signing end to end over real UDP on loopback.

The daemon's hub against a raw pymavlink peer doing pymavlink's own signing (interop both ways),
against unsigned, wrongly keyed and replayed traffic (dropped and counted), and against
``vehicles_sim`` with the same key (discovered, mission uploaded and verified) and another key
(never discovered).
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import json
import socket
import time

import numpy as np
import pytest
from daemon_rig import daemon_with_sim, tiny_mission_file
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.daemon.link import LinkHub
from gcs_planner.daemon.registry import Registry
from gcs_planner.daemon.vehicle import VehicleControl
from gcs_planner.mavlink.items import mission_items_from_waypoints
from gcs_planner.mavlink.retry import UPLOADS
from gcs_planner.mavlink.signing import key_from_text, sign_frame, timestamp_from_unix
from gcs_planner.mission import load
from gcs_planner.mission.model import Vehicle
from gcs_planner.world.geodesy import Origin
from vehicles_sim.runner import SimConfig, Simulation, SimVehicleSpec

pytestmark = pytest.mark.integration
ORIGIN = Origin(47.397742, 8.545594, 488.0)
KEY = hashlib.sha256(b"team secret").digest()
OTHER = hashlib.sha256(b"not the team secret").digest()


class Peer:
    """A vehicle made of a UDP socket and pymavlink's codec, signing with pymavlink's own code."""

    def __init__(self, gcs_port: int, key: bytes | None, sysid: int = 1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.gcs = ("127.0.0.1", gcs_port)
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 3
            self.mav.signing.timestamp = timestamp_from_unix(time.time())
        self.sent: list[bytes] = []

    def send(self, msg) -> None:  # noqa: ANN001
        data = msg.pack(self.mav)
        self.sent.append(data)
        self.sock.sendto(data, self.gcs)

    def heartbeat(self) -> None:
        self.send(mavlink2.MAVLink_heartbeat_message(2, 3, 1, 4, 3, 3))

    def receive(self, seconds: float) -> list:
        out: list = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            out += self.mav.parse_buffer(data) or []
        return out

    def close(self) -> None:
        self.sock.close()


async def _hub(require: bool = True) -> tuple[LinkHub, int, list]:
    hub = LinkHub(signing_key=KEY, signing_require=require)
    link = await hub.add("udpin:127.0.0.1:0")
    got: list = []
    hub.subscribe(got.append)
    hub.start()
    return hub, link.local_port or 0, got


def test_hub_and_pymavlink_signing_interoperate_and_bad_traffic_is_dropped() -> None:
    async def main() -> None:
        hub, port, got = await _hub()
        good, unsigned, forged = Peer(port, KEY, 1), Peer(port, None, 2), Peer(port, OTHER, 3)
        try:
            for peer in (good, unsigned, forged):
                peer.heartbeat()
            await asyncio.sleep(0.2)  # the datagrams are on loopback already
            assert {m.get_srcSystem() for m in got} == {1}
            # our heartbeat and ping reach the good peer signed; pymavlink checks the signature
            # (with a key set and no allow-unsigned callback it refuses anything else)
            answers = await asyncio.to_thread(good.receive, 1.3)
            kinds = {m.get_type() for m in answers}
            assert {"HEARTBEAT", "TIMESYNC"} <= kinds
            assert good.mav.signing.goodsig_count >= 2 and good.mav.signing.badsig_count == 0
            # a replay of the good peer's own frame is dropped and counted
            before = len(got)
            good.sock.sendto(good.sent[0], good.gcs)
            await asyncio.sleep(0.2)
            assert len(got) == before
            counters = hub.stats()[hub.links[0].url]["signing"]
            assert counters["unsigned_dropped"] >= 1 and counters["bad_signature"] >= 1
            assert counters["replayed"] >= 1 and counters["signed_ok"] >= 1
            assert hub.links[0].stats.rx_rejected_signature >= 3
            assert "team secret" not in repr(hub.links[0].signing) and KEY.hex() not in repr(
                hub.links[0].signing
            )
        finally:
            for peer in (good, unsigned, forged):
                peer.close()
            await hub.close()

    asyncio.run(main())


def test_a_forged_frame_does_not_lock_the_real_sender_out() -> None:
    """Forged (badly signed) frames with a far-future timestamp must not move the stream's
    timestamp, else the real sender's next frames would look like replays."""

    async def main() -> None:
        hub, port, got = await _hub()
        good = Peer(port, KEY, 1)
        try:
            hb = mavlink2.MAVLink_heartbeat_message(2, 3, 1, 4, 3, 3)
            mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
            future = timestamp_from_unix(time.time() + 3600)
            good.sock.sendto(sign_frame(bytes(hb.pack(mav)), OTHER, 3, future), good.gcs)
            good.heartbeat()
            await asyncio.sleep(0.2)
            assert [m.get_srcSystem() for m in got if m.get_type() == "HEARTBEAT"] == [1]
        finally:
            good.close()
            await hub.close()

    asyncio.run(main())


def test_unsigned_accepted_and_counted_when_allowed() -> None:
    async def main() -> None:
        hub, port, got = await _hub(require=False)
        unsigned = Peer(port, None, 2)
        try:
            unsigned.heartbeat()
            await asyncio.sleep(0.2)
            assert [m.get_srcSystem() for m in got] == [2]
            assert hub.stats()[hub.links[0].url]["signing"]["unsigned_accepted"] == 1
        finally:
            unsigned.close()
            await hub.close()

    asyncio.run(main())


async def _sim_upload(vehicle_key: bytes) -> tuple[bool, int]:
    hub = LinkHub(signing_key=KEY)
    link = await hub.add("udpin:127.0.0.1:0")
    reg = Registry(hub, {1: "signed"}, ORIGIN)
    hub.start()
    reg.start()
    sim = Simulation(
        SimConfig(
            ORIGIN.lat_deg,
            ORIGIN.lon_deg,
            ORIGIN.alt_m,
            [SimVehicleSpec(1, (0.0, 0.0, 0.0))],
            gcs_port=link.local_port or 0,
            signing_key=vehicle_key,
        )
    )
    await sim.start()
    try:
        if await reg.wait_connected({1}, 3.0) != {1}:
            return False, hub.links[0].stats.rx_rejected_signature
        v = Vehicle("signed", 1, np.zeros(3), np.array([100.0, 0, 20]), 4, 12, 10000, 15)
        wps = np.array([[0.0, 0, 0], [0, 0, 20], [100, 0, 20]])
        items = mission_items_from_waypoints(wps, 8.0, v, ORIGIN, takeoff=True)
        vc = VehicleControl(v, reg.tracks[1], hub, reg)
        await vc.upload_verified(items, policy=UPLOADS.with_attempts(1))
        stored = sim.vehicles[1].store.items(0)
        ok = [(i.command, i.x, i.y) for i in stored[1:]] == [
            (i.command, i.x, i.y) for i in items[1:]
        ]
        counters = sim.vehicles[1].endpoint.codec.signing.counters  # type: ignore[union-attr]
        return ok and counters["signed_ok"] > 10 and counters["unsigned"] == 0, 0
    finally:
        await sim.stop()
        await reg.close()
        await hub.close()


def test_signed_daemon_flies_a_signed_simulator_and_ignores_a_differently_keyed_one() -> None:
    ok, _ = asyncio.run(_sim_upload(KEY))
    assert ok
    ok, rejected = asyncio.run(_sim_upload(OTHER))
    assert not ok and rejected > 0  # never discovered: every frame had a bad signature


def test_key_text_forms() -> None:
    assert key_from_text(KEY.hex()) == KEY
    assert key_from_text("  team secret\n") == KEY


def test_simulator_against_pymavlink_signing_and_setup_signing() -> None:
    """vehicles_sim with a key answers a pymavlink peer that signs with pymavlink's code (and
    pymavlink accepts its signatures); SETUP_SIGNING over the signed link changes the key."""

    async def main() -> None:
        sim = Simulation(
            SimConfig(
                ORIGIN.lat_deg,
                ORIGIN.lon_deg,
                ORIGIN.alt_m,
                [SimVehicleSpec(1, (0.0, 0.0, 0.0))],
                gcs_port=0,
                signing_key=KEY,
            )
        )
        await sim.start()
        peer = Peer(sim.ports[1], KEY, 255)
        try:
            peer.send(mavlink2.MAVLink_param_request_read_message(1, 1, b"FENCE_ENABLE", -1))
            got = await asyncio.to_thread(peer.receive, 0.6)
            assert any(m.get_type() == "PARAM_VALUE" for m in got)
            assert peer.mav.signing.goodsig_count > 0 and peer.mav.signing.badsig_count == 0
            new = hashlib.sha256(b"rotated").digest()
            ts = timestamp_from_unix(time.time())
            peer.send(mavlink2.MAVLink_setup_signing_message(1, 1, list(new), ts))
            await asyncio.sleep(0.2)
            peer.mav.signing.secret_key = new
            peer.mav.signing.timestamp = ts + 1000
            peer.send(mavlink2.MAVLink_param_request_read_message(1, 1, b"FENCE_ENABLE", -1))
            got = await asyncio.to_thread(peer.receive, 0.6)
            assert any(m.get_type() == "PARAM_VALUE" for m in got)
            assert sim.vehicles[1].endpoint.codec.signing.key == new  # type: ignore[union-attr]
        finally:
            peer.close()
            await sim.stop()

    asyncio.run(main())


def test_per_vehicle_keys_on_one_socket() -> None:
    """Two vehicles, each with its own key, on one daemon port: both discovered, each answers our
    pings (the broadcast is signed once per key), and a vehicle using another's key is refused."""
    key2 = hashlib.sha256(b"uav2").digest()

    async def main(keys_of_sims: dict[int, bytes]) -> tuple[set[int], dict[int, int]]:
        hub = LinkHub(signing_keys={1: KEY, 2: key2})
        link = await hub.add("udpin:127.0.0.1:0")
        reg = Registry(hub, {1: "a", 2: "b"}, ORIGIN)
        hub.start()
        reg.start()
        sims = [
            Simulation(
                SimConfig(
                    ORIGIN.lat_deg,
                    ORIGIN.lon_deg,
                    ORIGIN.alt_m,
                    [SimVehicleSpec(s, (10.0 * s, 0.0, 0.0))],
                    gcs_port=link.local_port or 0,
                    signing_key=k,
                )
            )
            for s, k in keys_of_sims.items()
        ]
        for sim in sims:
            await sim.start()
        try:
            found = await reg.wait_connected({1, 2}, 3.0)
            if found == {1, 2}:
                await asyncio.sleep(2.2)  # two pings
            return found, {s: hub.quality(s).pings_answered for s in (1, 2)}
        finally:
            for sim in sims:
                await sim.stop()
            await reg.close()
            await hub.close()

    found, answered = asyncio.run(main({1: KEY, 2: key2}))
    assert found == {1, 2} and answered[1] >= 1 and answered[2] >= 1
    found, _ = asyncio.run(main({1: KEY, 2: KEY}))
    assert found == {1}


def test_signed_daemon_uploads_a_signed_team_and_never_writes_the_key(tmp_path) -> None:  # noqa: ANN001
    """The whole daemon with a key against vehicles_sim with it: every vehicle gets its mission,
    verified, over signed frames only (nothing unsigned either way), and the key appears in no
    file of the state directory and not in the report."""
    mission = load(str(tiny_mission_file(tmp_path)))

    async def main() -> dict:
        async with daemon_with_sim(
            mission,
            tmp_path,
            speedup=4.0,
            daemon={"signing_key": KEY, "launch": False, "exit_when_done": False},
            sim={"signing_key": KEY},
        ) as (orch, sim, serving):
            end = time.monotonic() + 60
            while orch.phase != "ready" and time.monotonic() < end and not serving.done():
                await asyncio.sleep(0.1)
            assert orch.phase == "ready", orch.phase
            assert all(vc.mission is not None for vc in orch.vehicles.values())
            for v in sim.vehicles.values():
                c = v.endpoint.codec.signing.counters  # type: ignore[union-attr]
                assert c["signed_ok"] > 10 and c["unsigned"] == 0 and c["bad_signature"] == 0
            return orch.report()

    report = asyncio.run(main())
    link = next(iter(report["links"].values()))
    assert link["signing"]["signed_ok"] > 50 and link["rx_rejected_signature"] == 0
    text = json.dumps(report, default=str)
    assert KEY.hex() not in text
    for f in (tmp_path / "state").rglob("*"):
        if f.is_file():
            data = f.read_bytes()
            assert KEY not in data and KEY.hex().encode() not in data, f


@pytest.mark.parametrize("require", [True, False])
def test_tcp_link_provisions_a_vehicle_heard_unsigned(require: bool) -> None:
    """A vehicle behind a TCP server sending unsigned heartbeats gets SETUP_SIGNING with our key,
    whether unsigned frames are dropped or (``--signing-allow-unsigned``) accepted."""

    async def main() -> list:
        got: list = []

        async def vehicle(r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
            mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
            with contextlib.suppress(OSError):
                for _ in range(20):
                    w.write(mavlink2.MAVLink_heartbeat_message(2, 3, 1, 4, 3, 3).pack(mav))
                    with contextlib.suppress(asyncio.TimeoutError):
                        got.extend(
                            mav.parse_buffer(await asyncio.wait_for(r.read(4096), 0.1)) or []
                        )
            w.close()

        server = await asyncio.start_server(vehicle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        hub = LinkHub(signing_key=KEY, signing_require=require, signing_provision=True)
        await hub.add(f"tcp:127.0.0.1:{port}")
        try:
            end = time.monotonic() + 3.0
            while not any(m.get_type() == "SETUP_SIGNING" for m in got) and time.monotonic() < end:
                await asyncio.sleep(0.05)
        finally:
            await hub.close()
            server.close()
        return got

    setups = [m for m in asyncio.run(main()) if m.get_type() == "SETUP_SIGNING"]
    assert setups and bytes(setups[0].secret_key) == KEY and setups[0].target_system == 1
