"""A re-upload that keeps failing: the vehicle is told to hold instead of flying on into the zone,
the failure is reported, the upload is retried, and the vehicle resumes once it is on board.

Another ground station (system 245) keeps the vehicle's mission store busy with an upload of its
own, so ours is DENIED (ArduPilot: one uploader at a time) until it goes quiet.
"""

from __future__ import annotations

import asyncio
import socket
from pathlib import Path

import numpy as np
import pytest
from daemon_rig import daemon_with_sim, streams_for, tiny_mission_file

from gcs_planner.daemon.link import mavlink2
from gcs_planner.daemon.progress import walk_along
from gcs_planner.mission import load
from gcs_planner.world.model import NoFlyZone

SMALL = Path(__file__).resolve().parents[2] / "missions" / "small.yaml"


@pytest.mark.timeout(120)
def test_denied_reupload_holds_the_vehicle_then_retries_and_resumes(tmp_path: Path) -> None:
    mission = load(str(tiny_mission_file(tmp_path)))
    # twice the rig's reference speed-up (telemetry scaled with it): the zone is 60 % along
    # uav1's path when it is at ~15 %, ~700 m of margin for the denied uploads before the hold
    speedup = 30.0

    async def main() -> tuple[dict, list[str]]:
        async with daemon_with_sim(
            mission,
            tmp_path,
            speedup=speedup,
            daemon={"upload_attempts": 2, "streams_hz": streams_for(speedup)},
            sim={"stall_timeout_s": 1.0},
        ) as (orch, sim, serving):
            rogue = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            other_gcs = mavlink2.MAVLink(None, srcSystem=245, srcComponent=190)
            modes: list[str] = []
            busy = asyncio.Event()

            async def keep_busy() -> None:
                while busy.is_set():
                    rogue.sendto(
                        mavlink2.MAVLink_mission_count_message(1, 1, 30, 0).pack(other_gcs),
                        ("127.0.0.1", sim.ports[1]),
                    )
                    modes.append(sim.snapshot()[1]["mode"])
                    await asyncio.sleep(0.1)

            try:
                while orch.phase != "flying" or orch.mission_time_s() < 30.0:
                    assert not serving.done(), serving.result()
                    await asyncio.sleep(0.05)
                vp = orch.team.plan.vehicle(1)
                centre = walk_along(np.asarray(vp.waypoints_m), 0.6 * vp.length_m)[0]
                busy.set()
                pest = asyncio.create_task(keep_busy())
                await asyncio.sleep(0.3)
                zone = NoFlyZone(
                    "blocked", center_m=centre[:2], radius_m=35.0, floor_m=0, ceiling_m=400
                )
                add = asyncio.create_task(orch.add_zone(zone))
                while not any(e["kind"] == "upload_failed" for e in orch.history):
                    assert not serving.done(), serving.result()
                    await asyncio.sleep(0.05)
                await asyncio.sleep(1.0)  # held for a while, then the other station goes quiet
                busy.clear()
                await pest
                await add
                report = await asyncio.wait_for(serving, 90)
                return report, modes
            finally:
                busy.clear()
                rogue.close()

    report, modes = asyncio.run(main())
    v = {x["sysid"]: x for x in report["vehicles"]}
    failed = [e for e in report["events"] if e["kind"] == "upload_failed"]
    assert failed and failed[0]["affected"] == [1] and "denied" in failed[0]["error"].lower()
    assert "BRAKE" in modes  # told to hold while its new mission could not be uploaded
    assert v[1]["arrived"] and v[1]["uploads"] == 2 and v[1]["upload_failures"] >= 2
    assert not any(x["entered_no_fly_zone"] for x in v.values()), report
