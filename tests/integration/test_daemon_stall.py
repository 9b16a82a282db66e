"""A stall of the daemon's own process (CPU starved, a suspended VM) is not a link loss: the
vehicles' frames of that time wait in the socket, unread, and the liveness watchdog excuses the
time it did not run instead of declaring every vehicle lost (``Registry._watch``). Here the
simulator shares the daemon's process and stalls with it; what is tested is the watchdog's
verdict on a tick that comes seconds late."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import pytest
from daemon_rig import daemon_with_sim, tiny_mission_file

from gcs_planner.mission import load

pytestmark = pytest.mark.integration


@pytest.mark.timeout(90)
def test_the_daemon_stalling_for_seconds_declares_no_vehicle_lost(tmp_path: Path) -> None:
    mission = load(str(tiny_mission_file(tmp_path)))

    async def main() -> list[int]:
        async with daemon_with_sim(
            mission,
            tmp_path,
            speedup=5.0,
            daemon={"launch": False, "exit_when_done": False, "lost_after_s": 3.0},
        ) as (orch, _sim, serving):
            end = asyncio.get_running_loop().time() + 60
            while not all(vc.track.connected for vc in orch.vehicles.values()):
                assert asyncio.get_running_loop().time() < end and not serving.done()
                await asyncio.sleep(0.05)
            await asyncio.sleep(1.0)  # a few heartbeat gaps seen
            time.sleep(6.0)  # the whole process stops, as when it is starved of CPU
            await asyncio.sleep(1.5)  # the watchdog runs again, and the socket is read
            return [vc.track.losses for vc in orch.vehicles.values()]

    assert asyncio.run(main()) == [0, 0, 0]
