"""A zone across a vehicle's path right at the launch, while it is still on the ground in its
takeoff: it is held (BRAKE), its new mission (a takeoff from where it is, then the path around the
zone) is uploaded and verified, and it takes off again on it. It used to stay in BRAKE for good:
a held vehicle below ``ON_GROUND_BELOW_M`` got the plain upload, which resumes only vehicles in
flight (found under load by ``test_daemon_killed_during_an_operator_replan...``)."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
from daemon_rig import daemon_with_sim, streams_for, tiny_mission_file

from gcs_planner.daemon.progress import walk_along
from gcs_planner.mission import load
from gcs_planner.world.model import NoFlyZone


@pytest.mark.timeout(150)
def test_a_vehicle_held_before_it_left_the_ground_takes_off_on_its_new_mission(
    tmp_path: Path,
) -> None:
    mission = load(str(tiny_mission_file(tmp_path)))
    speedup = 10.0

    async def main() -> tuple[dict, list[tuple[str, float]]]:
        async with daemon_with_sim(
            mission, tmp_path, speedup=speedup, daemon={"streams_hz": streams_for(speedup)}
        ) as (orch, sim, serving):
            while not orch.clock.launched:
                assert not serving.done(), serving.result()
                await asyncio.sleep(0.02)
            vp = orch.team.plan.vehicle(1)
            centre = walk_along(np.asarray(vp.waypoints_m), 0.5 * vp.length_m)[0]
            zone = NoFlyZone("early", center_m=centre[:2], radius_m=30.0, floor_m=0, ceiling_m=400)
            low = sim.snapshot()[1]
            assert low["position_enu_m"][2] < 1.0, (
                low
            )  # still on the ground: ArduCopter's takeoff delay
            add = asyncio.create_task(orch.add_zone(zone))
            seen: list[tuple[str, float]] = []
            while not add.done():
                v1 = sim.snapshot()[1]
                seen.append((str(v1["mode"]), float(v1["position_enu_m"][2])))
                await asyncio.sleep(0.05)
            await add
            report = await asyncio.wait_for(serving, 120)
            return report, seen

    report, seen = asyncio.run(main())
    v = {x["sysid"]: x for x in report["vehicles"]}
    replans = [e for e in report["events"] if e["kind"] == "add_no_fly_zone"]
    assert replans and 1 in replans[0]["affected"] and 1 in replans[0]["held"], replans
    assert any(mode == "BRAKE" and alt < 1.0 for mode, alt in seen), seen  # held on the ground
    assert v[1]["arrived"] and v[1]["uploads"] == 2, v[1]
    assert not any(x["entered_no_fly_zone"] for x in v.values()), report
    # flown (telemetry) clear of the buildings within the tracking tolerance
    need_m = mission.planner.building_safety_m - 1.0
    assert all(x["flown_min_clearance_m"] >= need_m for x in v.values()), report["vehicles"]
