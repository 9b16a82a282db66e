"""MAVSDK (the native 4.x binding) flies a vehicles-sim vehicle: MissionRaw, Geofence, Action.

MAVSDK listens as a ground station (udpin on a free port); the simulator's vehicle sends its
telemetry there, MAVSDK answers from that socket.
"""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

try:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.geofence import GeofenceAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.geofence import FenceType, GeofenceData, Point, Polygon
except Exception as exc:  # pragma: no cover - only when the binding cannot load here
    pytest.skip(f"mavsdk 4.x native binding cannot be imported: {exc}", allow_module_level=True)

pytestmark = pytest.mark.timeout(120)
LAT, LON, ALT = 47.397742, 8.545594, 488.0


def raw(
    seq: int, cmd: int, frame: int, dlat: float = 0.0, dlon: float = 0.0, z: float = 0.0, **p: float
) -> MissionItem:
    x = int(round((LAT + dlat) * 1e7)) if (dlat or dlon) else 0
    y = int(round((LON + dlon) * 1e7)) if (dlat or dlon) else 0
    return MissionItem(
        seq, frame, cmd, 1 if seq == 0 else 0, 1,
        p.get("p1", 0.0), p.get("p2", 0.0), p.get("p3", 0.0), p.get("p4", 0.0), x, y, z, 0,
    )  # fmt: skip


def mission() -> list[MissionItem]:
    return [
        raw(
            0, 16, 0, 1e-9, 1e-9, 0.0
        ),  # home placeholder (ArduPilot seq 0); MissionRaw wants one current
        raw(1, 22, 3, z=12.0),
        raw(2, 178, 2, p1=1.0, p2=10.0, p3=-1.0),
        raw(3, 16, 3, 0.0006, 0.0, 15.0, p2=2.0),
        raw(4, 16, 3, 0.0006, 0.0008, 18.0, p2=2.0),
        raw(5, 21, 3, 0.00005, 0.00005, 0.0),
    ]


def fields(m: MissionItem) -> tuple[object, ...]:
    return (
        m.seq,
        m.frame,
        m.command,
        m.x,
        m.y,
        round(m.z, 3),
        round(m.param1, 3),
        round(m.param2, 3),
    )


async def fly_with_mavsdk(gcs_port: int) -> dict[str, object]:
    out: dict[str, object] = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{gcs_port}")
        system = await mavsdk.first_autopilot(timeout_s=15.0)
        assert system is not None, "MAVSDK found no autopilot"
        out["autopilot"] = int(await system.autopilot_type())
        mission_raw, geofence = MissionRawAsync(system), GeofenceAsync(system)
        action, telemetry = ActionAsync(system), TelemetryAsync(system)

        uploaded = mission()
        await mission_raw.upload_mission(uploaded)
        fence = Polygon(
            [
                Point(LAT - 0.01, LON - 0.01),
                Point(LAT + 0.01, LON - 0.01),
                Point(LAT + 0.01, LON + 0.01),
                Point(LAT - 0.01, LON + 0.01),
            ],
            FenceType.INCLUSION,
        )
        await geofence.upload_geofence(GeofenceData([fence], []))
        out["uploaded"] = [fields(m) for m in uploaded]
        out["downloaded"] = [fields(m) for m in await mission_raw.download_mission()]
        out["fence"] = [
            (m.command, m.param1, m.x, m.y) for m in await mission_raw.download_geofence()
        ]

        async def armable() -> None:
            async for health in telemetry.subscribe_health():
                if (
                    health.is_armable
                    and health.is_global_position_ok
                    and health.is_home_position_ok
                ):
                    return

        await asyncio.wait_for(armable(), 20)
        start_pos = await asyncio.wait_for(telemetry.position(), 10)
        await action.arm()
        await mission_raw.start_mission()

        progress: list[tuple[int, int]] = []
        positions: list[tuple[float, float, float]] = []

        async def watch_progress() -> None:
            async for p in mission_raw.subscribe_mission_progress():
                progress.append((p.current, p.total))
                if p.total and p.current == p.total:
                    return

        async def watch_position() -> None:
            async for pos in telemetry.subscribe_position():
                positions.append((pos.latitude_deg, pos.longitude_deg, pos.relative_altitude_m))

        pos_task = asyncio.create_task(watch_position())
        try:
            await asyncio.wait_for(watch_progress(), 60)
        finally:
            pos_task.cancel()
        # MAVSDK updates its "finished" state from MISSION_ITEM_REACHED / MISSION_CURRENT on its
        # own thread; the progress stream can report (n, n) a moment before it: wait for it.
        finished = False
        for _ in range(50):
            finished = await mission_raw.is_mission_finished()
            if finished:
                break
            await asyncio.sleep(0.1)
        out["finished"] = finished
        out["progress"] = progress
        out["positions"] = positions
        out["start"] = (start_pos.latitude_deg, start_pos.longitude_deg)
    return out


def test_mavsdk_uploads_flies_and_downloads(
    tmp_path: Path, free_udp_port: Callable[[], int]
) -> None:
    gcs_port = free_udp_port()
    ports_file = tmp_path / "ports.json"
    cmd = [
        sys.executable, "-m", "vehicles_sim.cli", "--vehicles", "1", "--origin", f"{LAT},{LON},{ALT}",
        "--base-port", "0", "--ports-file", str(ports_file), "--gcs", f"127.0.0.1:{gcs_port}",
        "--speedup", "10",
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 20
        while not ports_file.exists():
            assert proc.poll() is None and time.monotonic() < deadline, "simulator did not start"
            time.sleep(0.05)
        assert json.loads(ports_file.read_text())
        out = asyncio.run(fly_with_mavsdk(gcs_port))
    finally:
        proc.terminate()
        try:
            _, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()  # never leak the simulator; the returncode check below then fails
            _, err = proc.communicate()
    assert proc.returncode == 0, err.decode()[-2000:]

    # Seq 0 comes back as the real home (ArduPilot convention); everything else as uploaded.
    assert out["downloaded"][1:] == out["uploaded"][1:]
    home = out["downloaded"][0]
    assert home[2] == 16 and abs(home[3] - round(LAT * 1e7)) < 5 and home[5] == pytest.approx(ALT)
    assert len(out["fence"]) == 4 and all(c == 5001 and p1 == 4 for c, p1, _, _ in out["fence"])

    progress = out["progress"]
    n = len(mission())  # MissionRaw counts seq 0 too
    assert progress[-1] == (n, n) and out["finished"] is True
    currents = [c for c, _ in progress]
    assert currents == sorted(currents)  # progress only moves forward
    positions = out["positions"]
    assert max(p[2] for p in positions) > 14.0  # climbed to the mission altitude
    north_m = max((p[0] - LAT) * 111_195.0 for p in positions)
    east_m = max((p[1] - LON) * 111_195.0 * math.cos(math.radians(LAT)) for p in positions)
    assert north_m > 60.0 and east_m > 55.0  # it went to the far waypoint
    assert b"reached item 5" in err
