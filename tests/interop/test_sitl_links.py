"""The daemon's transfers and MAVLink 2 signing against real ArduCopter SITL (ArduPilot firmware).

Over TCP to SITL's serial1 (serial0, channel 0, always accepts unsigned frames: ArduPilot treats
it as the secure USB port): a 100-item mission uploaded and verified by download with the
RTT-timed machines (ArduCopter answers with legacy MISSION_REQUEST and returns float frames);
the key provisioned with SETUP_SIGNING; then a daemon hub with the key gets ArduCopter's signed
frames through its check and a PARAM_SET confirmed, while a hub without the key hears nothing.

The firmware is ../shared/ardupilot-sitl/arducopter from the project root, or $GCS_PLANNER_SITL (as tests/integration/sitl_rig.py).
Each run has its own directory (eeprom.bin), probed free ports, and is killed by process group.
"""

from __future__ import annotations

import asyncio
import hashlib
import os
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.daemon.link import LinkHub, mavlink2
from gcs_planner.daemon.registry import Registry
from gcs_planner.daemon.vehicle import VehicleControl
from gcs_planner.errors import MissionTransferError
from gcs_planner.mavlink.items import mission_items_from_waypoints
from gcs_planner.mavlink.param import ParamSet
from gcs_planner.mission.model import Vehicle
from gcs_planner.world.geodesy import Origin

pytestmark = [pytest.mark.interop, pytest.mark.timeout(150)]
ROOT = Path(__file__).resolve().parents[2]
_CANDIDATES = [ROOT.parent / "shared", ROOT.parent.parent / "shared"]  # main checkout, worktree
SITL = Path(
    os.environ.get("GCS_PLANNER_SITL")
    or next(
        (str(c / "ardupilot-sitl" / "arducopter") for c in _CANDIDATES if c.exists()),
        str(_CANDIDATES[0] / "ardupilot-sitl" / "arducopter"),
    )
)
ORIGIN = Origin(47.397742, 8.545594, 488.0)
KEY = hashlib.sha256(b"gcs-planner sitl test key").digest()


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


@pytest.fixture
def sitl(tmp_path: Path) -> Iterator[int]:
    """One ArduCopter SITL instance; yields its serial1 TCP port."""
    if not SITL.exists():
        pytest.skip(f"ArduCopter SITL not found at {SITL} (set GCS_PLANNER_SITL)")
    parm = SITL.parent / "copter.parm"
    for inst in range(7, 40):
        ports = [5760 + 10 * inst + k for k in (0, 2, 3)] + [5501 + 10 * inst, 9002 + 10 * inst]
        if all(_port_free(p) for p in ports):
            break
    else:
        pytest.skip("no free SITL instance ports")
    cmd = (
        f"exec {SITL} --model + --speedup 1 --defaults {parm} -I {inst} --sysid 1 "
        f"--home 47.397742,8.545594,488,0 --serial0 tcp:0 --serial1 tcp:2 "
        f"< /dev/null > sitl.out 2>&1"
    )
    proc = subprocess.Popen(["setsid", "bash", "-c", cmd], cwd=tmp_path)
    try:
        yield 5762 + 10 * inst
    finally:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)


async def _connect(
    port: int, key: bytes | None, seconds: float, provision: bool = False
) -> tuple[LinkHub, Registry, bool]:
    hub = LinkHub(signing_key=key, signing_provision=provision)
    await hub.add(f"tcp:127.0.0.1:{port}")
    reg = Registry(hub, {1: "copter"}, ORIGIN)
    hub.start()
    reg.start()
    ok = await reg.wait_connected({1}, seconds) == {1}
    return hub, reg, ok


async def _close(hub: LinkHub, reg: Registry) -> None:
    await reg.close()
    await hub.close()


def test_rtt_timed_upload_and_signing_against_arducopter(sitl: int) -> None:
    async def main() -> None:
        # 1. unsigned: upload 100 items, verified by download
        hub, reg, ok = await _connect(sitl, None, 60.0)
        try:
            assert ok, "no heartbeat from ArduCopter SITL"
            v = Vehicle("copter", 1, np.zeros(3), np.array([900.0, 900, 40]), 4, 12, 10000, 15)
            t = np.linspace(0.0, 1.0, 96)[:, None]
            wps = np.vstack([[0.0, 0, 0], np.hstack([900 * t, 900 * t**2, 30 + 10 * t])])
            items = mission_items_from_waypoints(wps, 8.0, v, ORIGIN, takeoff=True)
            vc = VehicleControl(v, reg.tracks[1], hub, reg)
            end = time.monotonic() + 40.0
            while True:  # right after boot ArduCopter answers NO_SPACE until its storage is up
                try:
                    await vc.upload_verified(items)
                    break
                except MissionTransferError as exc:
                    if exc.result != 4 or time.monotonic() > end:
                        raise
                    await asyncio.sleep(1.0)
            assert vc.verified_by_download == 1
            assert hub.quality(1).rtt.samples > 50  # the estimator learnt from the transfer
        finally:
            await _close(hub, reg)
        # 2. a hub with the key provisions it (SETUP_SIGNING on the TCP wire: the vehicle is heard
        # unsigned), then ArduCopter's signed frames pass our check and our signed PARAM_SET is
        # obeyed
        hub, reg, ok = await _connect(sitl, KEY, 20.0, provision=True)
        try:
            assert ok, "no signed heartbeat from ArduCopter after SETUP_SIGNING"
            counters = hub.links[0].signing.counters  # type: ignore[union-attr]
            assert counters.signed_ok > 0
            vc = VehicleControl(
                Vehicle("copter", 1, np.zeros(3), np.zeros(3), 4, 12, 10000, 15),
                reg.tracks[1],
                hub,
                reg,
            )
            assert await vc.run(ParamSet("FENCE_ALT_MAX", 95.0, target_system=1)) == 95.0
        finally:
            await _close(hub, reg)
        # 3. a hub without the key: it still parses ArduCopter's (signed) heartbeats, but on
        # serial1 ArduCopter now refuses our unsigned request
        hub = LinkHub()
        await hub.add(f"tcp:127.0.0.1:{sitl}")
        got: list = []
        hub.subscribe(got.append)
        try:
            await asyncio.sleep(1.5)  # connect and hear its (signed) heartbeats
            hub.send(mavlink2.MAVLink_param_request_read_message(1, 1, b"FENCE_ALT_MAX", -1), 1)
            await asyncio.sleep(1.5)
            assert any(m.get_type() == "HEARTBEAT" for m in got)
            assert not any(m.get_type() == "PARAM_VALUE" for m in got)  # unsigned: refused
        finally:
            await hub.close()

    asyncio.run(main())
