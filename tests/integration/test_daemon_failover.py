"""A re-upload that keeps failing: the vehicle is told to hold instead of flying on into the zone,
the failure is reported, the upload is retried, and the vehicle resumes once it is on board.

Another ground station (system 245) keeps the vehicle's mission store busy with an upload of its
own, so ours is DENIED (ArduPilot: one uploader at a time) until it goes quiet.
"""

from __future__ import annotations

import asyncio
import re
import socket
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.daemon.link import mavlink2
from gcs_planner.daemon.orchestrator import DaemonConfig, Orchestrator
from gcs_planner.daemon.progress import walk_along
from gcs_planner.mission import load
from gcs_planner.world.model import NoFlyZone
from vehicles_sim.runner import SimConfig, Simulation, SimVehicleSpec

pytestmark = pytest.mark.integration
SMALL = Path(__file__).resolve().parents[2] / "gcs_planner" / "missions" / "small.yaml"


@pytest.mark.timeout(120)
def test_denied_reupload_holds_the_vehicle_then_retries_and_resumes(tmp_path: Path) -> None:
    txt = SMALL.read_text()
    txt = re.sub(r"pigeons: \d+", "pigeons: 10", txt)
    txt = re.sub(r"iterations: \{[^}]*\}", "iterations: {geomagnetic: 15, landmark: 8}", txt)
    txt = re.sub(r"waypoints: \d+", "waypoints: 5", txt)
    path = tmp_path / "tiny.yaml"
    path.write_text(txt[: txt.index("events:")])
    mission = load(str(path))
    speedup = 15.0

    async def main() -> tuple[dict, list[str]]:
        cfg = DaemonConfig(
            links=["udpin:127.0.0.1:0"],
            launch=True,
            api_port=None,
            state_dir=tmp_path / "state",
            time_scale=speedup,
            planner="thread",
            fresh=True,
            exit_when_done=True,
            upload_attempts=2,
        )
        orch = Orchestrator(mission, cfg)
        await orch.start()
        o = mission.origin
        sim = Simulation(
            SimConfig(
                o.lat_deg,
                o.lon_deg,
                o.alt_m,
                [
                    SimVehicleSpec(
                        v.sysid, tuple(float(x) for x in v.start_m), v.name, v.speed_max_mps
                    )
                    for v in mission.vehicles
                ],
                gcs_port=orch.gcs_port or 0,
                speedup=speedup,
                stall_timeout_s=1.0,
            )
        )
        await sim.start()
        serving = asyncio.create_task(orch.serve())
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
            vp = orch.plan.vehicle(1)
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
            if not serving.done():
                orch.stop()
                await serving
            await sim.stop()

    report, modes = asyncio.run(main())
    v = {x["sysid"]: x for x in report["vehicles"]}
    failed = [e for e in report["events"] if e["kind"] == "upload_failed"]
    assert failed and failed[0]["affected"] == [1] and "denied" in failed[0]["error"].lower()
    assert "BRAKE" in modes  # told to hold while its new mission could not be uploaded
    assert v[1]["arrived"] and v[1]["uploads"] == 2 and v[1]["upload_failures"] >= 2
    assert not any(x["entered_no_fly_zone"] for x in v.values()), report
