"""The in-process API (vehicles_sim.runner) over real UDP: lockstep, commands, params, link control.

No pytest-asyncio here: each test runs its coroutine with asyncio.run.
"""

from __future__ import annotations

import asyncio
import struct
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from vehicles_sim.runner import SimConfig, Simulation, SimVehicleSpec

pytestmark = pytest.mark.timeout(60)
LAT, LON, ALT = 47.397742, 8.545594, 488.0


class Gcs(asyncio.DatagramProtocol):
    """A tiny asyncio ground station: pymavlink codec, a queue of (message, raw bytes)."""

    def __init__(self) -> None:
        self.mav = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        self.queue: asyncio.Queue[tuple[object, bytes]] = asyncio.Queue()
        self.transport: asyncio.DatagramTransport | None = None
        self.addr: tuple[str, int] | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        for m in self.mav.parse_buffer(data) or []:
            self.queue.put_nowait((m, data))

    def send(self, msg: object) -> None:
        assert self.transport is not None and self.addr is not None
        self.transport.sendto(msg.pack(self.mav), self.addr)

    async def expect(
        self, kind: str | tuple[str, ...], timeout: float = 5.0, pred=None
    ) -> tuple[object, bytes]:  # noqa: ANN001
        kinds = (kind,) if isinstance(kind, str) else kind
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {kinds} within {timeout} s")
            try:
                m, raw = await asyncio.wait_for(self.queue.get(), left)
            except asyncio.TimeoutError:
                continue
            if m.get_type() in kinds and (pred is None or pred(m)):
                return m, raw

    def drain(self) -> None:
        while not self.queue.empty():
            self.queue.get_nowait()

    async def command(self, cmd: int, *p: float, target: int = 1) -> int:
        params = list(p) + [0.0] * (7 - len(p))
        for confirmation in range(4):
            self.send(mav.MAVLink_command_long_message(target, 1, cmd, confirmation, *params))
            try:
                ack, _ = await self.expect("COMMAND_ACK", 1.0, lambda m: m.command == cmd)
                return int(ack.result)
            except AssertionError:
                continue
        raise AssertionError(f"no ack for {cmd}")

    async def upload(
        self, rows: list[tuple[int, int, int, int, float]], mission_type: int = 0
    ) -> int:
        count = mav.MAVLink_mission_count_message(1, 1, len(rows), mission_type)
        self.send(count)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                m, _ = await self.expect(
                    ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), 1.0
                )
            except AssertionError:
                self.send(count)  # nothing heard: COUNT (or our item) was lost
                continue
            if m.get_type() == "MISSION_ACK":
                return int(m.type)
            frame, cmd, x, y, z = rows[m.seq]
            p1 = 4.0 if cmd == 5001 else 0.0
            self.send(
                mav.MAVLink_mission_item_int_message(
                    1, 1, m.seq, frame, cmd, 0, 1, p1, 0, 0, 0, x, y, z, mission_type
                )
            )
        raise AssertionError("upload timed out")


async def open_gcs(sim: Simulation, sysid: int = 1) -> Gcs:
    loop = asyncio.get_running_loop()
    _, gcs = await loop.create_datagram_endpoint(Gcs, local_addr=("127.0.0.1", 0))
    gcs.addr = ("127.0.0.1", sim.ports[sysid])
    gcs.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    await gcs.expect("HEARTBEAT")
    return gcs


def rows() -> list[tuple[int, int, int, int, float]]:
    lat7, lon7 = int(LAT * 1e7), int(LON * 1e7)
    return [
        (0, 16, 0, 0, 0.0),
        (3, 22, 0, 0, 10.0),
        (3, 16, lat7 + 2000, lon7, 15.0),
        (3, 16, lat7 + 2000, lon7 + 3000, 15.0),
        (3, 21, lat7 + 100, lon7 + 100, 0.0),
    ]


def config(**kw: object) -> SimConfig:
    vehicles = [
        SimVehicleSpec(1, (0.0, 0.0, 0.0), "a"),
        SimVehicleSpec(2, (20.0, 0.0, 0.0), "b", speed_max_mps=8.0),
    ]
    base = dict(gcs_port=0, telemetry_hz=20.0)
    base.update(kw)
    return SimConfig(LAT, LON, ALT, vehicles, **base)  # type: ignore[arg-type]


async def _test_lockstep_mission_flight_snapshot_and_extensions() -> None:
    sim = Simulation(config(lockstep=True))
    await sim.start()
    gcs = await open_gcs(sim)
    try:
        snap = sim.snapshot()
        assert set(snap) == {1, 2} and snap[1]["mode"] == "STABILIZE" and snap[1]["landed"]
        assert {
            "position_enu_m",
            "velocity_enu_mps",
            "armed",
            "current_seq",
            "mission_count",
            "fence_breached",
        } <= set(snap[1])
        assert await gcs.upload(rows()) == 0
        # opaque_id rides on MISSION_COUNT as a MAVLink 2 extension (pymavlink 2.4 drops it).
        gcs.drain()
        gcs.send(mav.MAVLink_mission_request_list_message(1, 1, 0))
        count, raw = await gcs.expect("MISSION_COUNT")
        assert count.count == 5 and raw[1] == 9
        opaque = struct.unpack("<I", raw[10 + 5 : 10 + 9])[0]
        assert opaque == sim.vehicles[1].store.opaque_id(0) != 0

        assert await gcs.command(176, 1, 4) == 0  # GUIDED
        assert await gcs.command(400, 1) == 0  # arm
        assert await gcs.command(176, 129, 3) == 0  # AUTO, MAVSDK style p1 = 129
        t0 = sim.sim_time_s
        await asyncio.sleep(0.3)
        assert sim.sim_time_s == t0  # lockstep: nothing moves by itself
        gcs.drain()
        reached = []
        for _ in range(120):
            await sim.advance(1.0)
            while not gcs.queue.empty():
                m, _ = gcs.queue.get_nowait()
                if m.get_type() == "MISSION_ITEM_REACHED":
                    reached.append(m.seq)
            if 4 in reached:
                break
        await asyncio.sleep(0.1)
        while not gcs.queue.empty():
            m, _ = gcs.queue.get_nowait()
            if m.get_type() == "MISSION_ITEM_REACHED":
                reached.append(m.seq)
        assert reached == [1, 2, 3, 4]
        snap = sim.snapshot()[1]
        assert snap["landed"] and not snap["armed"] and snap["mission_count"] == 5
        assert snap["position_enu_m"][1] == pytest.approx(1.1, abs=2.5)
        assert sim.snapshot()[2]["position_enu_m"] == (20.0, 0.0, 0.0)  # the other one stayed put
    finally:
        gcs.transport.close()
        await sim.stop()


async def _test_commands_params_targets_link_down_and_reboot() -> None:
    sim = Simulation(config(speedup=20.0))
    await sim.start()
    gcs = await open_gcs(sim)
    try:
        assert await gcs.command(31999) == 3  # unknown -> UNSUPPORTED
        assert await gcs.command(179, 0, 0, 0, 0, LAT + 0.001, LON, ALT + 5) == 0  # DO_SET_HOME
        home, _ = await gcs.expect(
            "HOME_POSITION",
            pred=lambda m: abs(m.latitude - (LAT + 0.001) * 1e7) < 60,  # float32 params
        )
        assert home.altitude == pytest.approx((ALT + 5) * 1000, abs=20)
        assert sim.vehicles[1].ap.home_m[1] == pytest.approx(111.2, abs=0.5)
        assert await gcs.command(179, 1) == 0  # home = here again
        assert await gcs.command(300) == 2  # MISSION_START with no mission -> DENIED
        assert await gcs.command(400, 1, target=0) == 0  # broadcast target is ours too
        assert await gcs.command(400, 0) == 0
        assert await gcs.command(512, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        ver, _ = await gcs.expect("AUTOPILOT_VERSION")
        for bit in (
            mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
            mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
            mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
        ):
            assert ver.capabilities & bit
        assert await gcs.command(511, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, -1) == 0  # stop it
        await asyncio.sleep(0.2)
        gcs.drain()
        await asyncio.sleep(0.5)
        kinds = set()
        while not gcs.queue.empty():
            kinds.add(gcs.queue.get_nowait()[0].get_type())
        assert "GLOBAL_POSITION_INT" not in kinds and "ATTITUDE" in kinds

        gcs.send(mav.MAVLink_param_request_list_message(1, 1))
        names = set()
        while len(names) < 5:
            p, _ = await gcs.expect("PARAM_VALUE")
            names.add(p.param_id)
        gcs.send(mav.MAVLink_param_set_message(1, 1, b"FENCE_ENABLE", 1.0, 2))
        p, _ = await gcs.expect("PARAM_VALUE", pred=lambda m: m.param_id == "FENCE_ENABLE")
        assert p.param_value == 1.0 and sim.vehicles[1].params["FENCE_ENABLE"] == 1.0

        # A command for vehicle 2 arriving at vehicle 1 is neither obeyed nor acknowledged.
        gcs.drain()
        gcs.send(mav.MAVLink_command_long_message(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        with pytest.raises(AssertionError):
            await gcs.expect("COMMAND_ACK", 0.5)
        assert not sim.snapshot()[2]["armed"] and sim.snapshot()[1]["other_target"] >= 1

        # Fence upload with a bad polygon (two vertices) is refused, a good one stored.
        lat7, lon7 = int(LAT * 1e7), int(LON * 1e7)
        bad = [(5, 5001, lat7, lon7, 0.0), (5, 5001, lat7 + 100, lon7, 0.0)]
        assert await gcs.upload(bad, mission_type=1) == 1
        good = [(5, 5001, lat7 - 1000, lon7 - 1000, 0.0), (5, 5001, lat7 + 1000, lon7 - 1000, 0.0),
                (5, 5001, lat7 + 1000, lon7 + 1000, 0.0), (5, 5001, lat7 - 1000, lon7 + 1000, 0.0)]  # fmt: skip
        assert await gcs.upload(good, mission_type=1) == 0
        assert sim.snapshot()[1]["fence_count"] == 4
        assert await gcs.upload(rows()) == 0

        sim.set_impairment(1, loss=1.0)  # a per-vehicle impairment: everything lost
        await asyncio.sleep(0.2)
        gcs.drain()
        await asyncio.sleep(1.2)
        assert gcs.queue.empty()
        sim.set_impairment(1)
        await gcs.expect("HEARTBEAT", 3.0)

        sim.set_link_down(1, True)
        await asyncio.sleep(0.2)
        gcs.drain()
        await asyncio.sleep(1.2)
        assert gcs.queue.empty()
        sim.set_link_down(1, False)
        await gcs.expect("HEARTBEAT", 3.0)

        assert await gcs.command(246, 1) == 0  # PREFLIGHT_REBOOT_SHUTDOWN: reboot
        snap = sim.snapshot()[1]
        assert snap["mission_count"] == 0 and snap["mode"] == "STABILIZE" and not snap["armed"]
        assert sim.vehicles[1].params["FENCE_ENABLE"] == 1.0  # params survive a reboot
        await gcs.expect("HEARTBEAT", 3.0)
        assert sim.sim_time_s > 1.0  # real-time mode advances by itself
    finally:
        gcs.transport.close()
        await sim.stop()


async def _test_upload_survives_an_impaired_link() -> None:
    sim = Simulation(config(loss=0.15, duplicate=0.2, reorder=0.2, latency_s=0.02, seed=4))
    await sim.start()
    loop = asyncio.get_running_loop()
    _, gcs = await loop.create_datagram_endpoint(Gcs, local_addr=("127.0.0.1", 0))
    gcs.addr = ("127.0.0.1", sim.ports[1])
    try:
        for _ in range(20):
            gcs.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
            try:
                await gcs.expect("HEARTBEAT", 0.5)
                break
            except AssertionError:
                continue
        result = None
        for _ in range(3):  # a GCS retries a whole upload whose final ACK was lost
            try:
                result = await gcs.upload(rows())
                break
            except AssertionError:
                continue
        assert result == 0
        assert sim.snapshot()[1]["mission_count"] == 5
        assert sim.vehicles[1].endpoint.counters["dropped"] > 0
    finally:
        gcs.transport.close()
        await sim.stop()


def test_lockstep_mission_flight_snapshot_and_extensions() -> None:
    asyncio.run(_test_lockstep_mission_flight_snapshot_and_extensions())


def test_commands_params_targets_link_down_and_reboot() -> None:
    asyncio.run(_test_commands_params_targets_link_down_and_reboot())


def test_upload_survives_an_impaired_link() -> None:
    asyncio.run(_test_upload_survives_an_impaired_link())


async def _test_climb_and_descent_rates_follow_wpnav_speed_up_and_dn() -> None:
    # as in ArduCopter: a ground station's PARAM_SET of WPNAV_SPEED_UP / _DN (cm/s) is the rate
    # the vehicle then climbs and descends at in AUTO (the daemon sets them to the mission's)
    sim = Simulation(config(lockstep=True))
    await sim.start()
    gcs = await open_gcs(sim)
    lat7, lon7 = int(LAT * 1e7), int(LON * 1e7)
    climb = [(0, 16, 0, 0, 0.0), (3, 22, 0, 0, 40.0), (3, 16, lat7 + 100, lon7, 40.0)]
    try:
        for name, value in ((b"WPNAV_SPEED_UP", 150.0), (b"WPNAV_SPEED_DN", 120.0)):
            gcs.send(mav.MAVLink_param_set_message(1, 1, name, value, 9))
            p, _ = await gcs.expect("PARAM_VALUE", pred=lambda m, n=name: m.param_id == n.decode())
            assert p.param_value == value
        assert await gcs.upload(climb) == 0
        assert await gcs.command(176, 1, 4) == 0  # GUIDED
        assert await gcs.command(400, 1) == 0  # arm
        assert await gcs.command(176, 1, 3) == 0  # AUTO: the takeoff to 40 m
        rates = []
        for _ in range(20):  # 10 s: 15 m of the 40 m climb
            await sim.advance(0.5)
            rates.append(float(sim.fleet.vel_mps[0, 2]))
        assert max(rates) == pytest.approx(1.5, abs=0.02)  # not its 5 m/s spec rate
        # ... and the new value takes effect in flight too
        gcs.send(mav.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED_UP", 300.0, 9))
        await gcs.expect("PARAM_VALUE", pred=lambda m: m.param_id == "WPNAV_SPEED_UP")
        await sim.advance(1.5)
        assert float(sim.fleet.vel_mps[0, 2]) == pytest.approx(3.0, abs=0.02)
        assert float(sim.fleet.descent_rate_mps[0]) == pytest.approx(1.2)
        assert float(sim.fleet.climb_rate_mps[1]) == pytest.approx(5.0)  # the other: its own
    finally:
        gcs.transport.close()  # type: ignore[union-attr]
        await sim.stop()


def test_climb_and_descent_rates_follow_wpnav_speed_up_and_dn() -> None:
    asyncio.run(_test_climb_and_descent_rates_follow_wpnav_speed_up_and_dn())


async def _test_px4_rates_follow_mpc_z_vel_max() -> None:
    # a PX4 personality climbs and descends at its MPC_Z_VEL_MAX_UP / _DN (m/s), as PX4 does;
    # ArduCopter's WPNAV_SPEED_UP means nothing to it
    sim = Simulation(config(lockstep=True, autopilot="px4"))
    await sim.start()
    gcs = await open_gcs(sim)
    try:
        for name, value in (
            (b"MPC_Z_VEL_MAX_UP", 1.5),
            (b"MPC_Z_VEL_MAX_DN", 1.2),
            (b"WPNAV_SPEED_UP", 400.0),
        ):
            gcs.send(mav.MAVLink_param_set_message(1, 1, name, value, 9))
            p, _ = await gcs.expect("PARAM_VALUE", pred=lambda m, n=name: m.param_id == n.decode())
            assert p.param_value == pytest.approx(value)
        await sim.advance(0.1)
        assert float(sim.fleet.climb_rate_mps[0]) == pytest.approx(1.5)
        assert float(sim.fleet.descent_rate_mps[0]) == pytest.approx(1.2)
        assert float(sim.fleet.climb_rate_mps[1]) == pytest.approx(5.0)  # the other: its own
    finally:
        gcs.transport.close()  # type: ignore[union-attr]
        await sim.stop()


def test_px4_rates_follow_mpc_z_vel_max() -> None:
    asyncio.run(_test_px4_rates_follow_mpc_z_vel_max())
