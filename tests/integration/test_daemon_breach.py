"""A zone pops up on top of a flying vehicle (in-process simulator, fence action BRAKE): the
vehicle is flown out by the nearest way and replanned from there; the fence breach it then
reports (FENCE_STATUS, BRAKE) is handled as an event too; everyone arrives."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
from daemon_rig import daemon_with_sim, tiny_mission_file

from gcs_planner.mission import load
from gcs_planner.supervisor.zone_exit import exit_point
from gcs_planner.world.model import NoFlyZone

SMALL = Path(__file__).resolve().parents[2] / "missions" / "small.yaml"


def test_exit_point_is_just_outside_the_grown_zone() -> None:
    z = NoFlyZone("c", center_m=np.array([0.0, 0]), radius_m=20.0, floor_m=0, ceiling_m=100)
    anywhere = lambda a, b: True  # noqa: E731 - no building: every way out is clear
    p = exit_point(z, np.array([5.0, 0, 30]), 5.0, anywhere)
    assert p is not None and 26.5 < p[0] < 28.0 and abs(p[1]) < 1.0 and p[2] == 30.0
    assert exit_point(z, np.array([40.0, 0, 30]), 5.0, anywhere) is None
    assert exit_point(z, np.array([5.0, 0, 150]), 5.0, anywhere) is None  # above the ceiling


@pytest.mark.timeout(120)
def test_zone_popping_up_on_a_vehicle_flies_it_out_and_on(tmp_path: Path) -> None:
    mission = load(str(tiny_mission_file(tmp_path)))
    speedup = 15.0

    async def main() -> dict:
        async with daemon_with_sim(
            mission, tmp_path, speedup=speedup, sim={"fence_action": "brake"}
        ) as (orch, sim, serving):
            while orch.phase != "flying" or orch.mission_time_s() < 40.0:
                assert not serving.done(), serving.result()
                await asyncio.sleep(0.05)
            here = orch.vehicles[1].track.position_m
            zone = NoFlyZone(
                "on-top", center_m=here[:2] + [5.0, 0.0], radius_m=25.0, floor_m=0, ceiling_m=300
            )
            await orch.add_zone(zone)
            return await asyncio.wait_for(serving, 90)

    report = asyncio.run(main())
    v = {x["sysid"]: x for x in report["vehicles"]}
    assert all(x["arrived"] for x in v.values()), report
    added = [e for e in report["events"] if e["kind"] == "add_no_fly_zone"]
    assert added and 1 in added[0]["affected"] and "error" not in added[0], added
    assert v[1]["entered_no_fly_zone"]  # it was inside when the zone appeared
    assert not v[2]["entered_no_fly_zone"] and not v[3]["entered_no_fly_zone"]
    # the fence it was inside of when uploaded is breached: handled as an event, without error
    breaches = [e for e in report["events"] if e["kind"] == "fence_breach"]
    assert all("error" not in e and e["affected"] == [1] for e in breaches), breaches
