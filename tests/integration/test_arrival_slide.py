"""A vehicle held late in its flight cannot make the team's arrival time any more, even at its
top speed: the daemon's arrival trim moves the common arrival later and the others slow down to
arrive with it (``cooperation.slid_arrival_s``), over real UDP with the simulator on loopback."""

from __future__ import annotations

import asyncio
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from daemon_rig import daemon_with_sim, tiny_mission_file

from gcs_planner.mission import load
from gcs_planner.planning import flight

pytestmark = pytest.mark.integration

LEFT_M = 1000.0  # uav1 is held this far from its goal: about 150 s at its ~6.5 m/s
LATE_S = 12.0  # it holds this much longer than it can make up at its top speed (it ends late)


@pytest.mark.timeout(150)
def test_the_team_arrives_with_a_vehicle_held_too_long_to_catch_up(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    mission = load(str(tiny_mission_file(tmp_path)))
    caplog.set_level(logging.INFO, logger="gcs_planner")

    async def main() -> tuple[dict, float]:
        async with daemon_with_sim(mission, tmp_path, speedup=8.0) as (orch, sim, serving):
            v1 = orch.vehicles[1]

            def left_m() -> float:
                w = orch._remaining_path_m(v1)
                return float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum()) if len(w) else 1e9

            end = asyncio.get_running_loop().time() + 90
            while not (orch.clock.launched and v1.flying_mission and left_m() < LEFT_M):
                assert asyncio.get_running_loop().time() < end, "uav1 never got near its goal"
                await asyncio.sleep(0.05)
            assert orch.team.plan is not None
            planned_s = orch.team.plan_t0_s + orch.team.plan.arrival_time_s

            def at(vc: Any, speed_mps: float) -> float:
                climb, descent = orch._vertical_rates_mps(vc)
                return flight.arrival_time_s(orch._remaining_path_m(vc), speed_mps, climb, descent)

            # the others can still arrive that much later (at their slowest): the test has a
            # case the slide can meet, whatever the plan's paths (the hold is sized from them)
            room_s = min(
                at(vc, vc.vehicle.speed_min_mps) - at(vc, vc.mission.speed_mps)
                for vc in orch.vehicles.values()
                if vc is not v1
            )
            assert room_s > LATE_S + 5.0, room_s
            # it could still make the planned arrival after a hold of ``spare_s`` at top speed
            spare_s = planned_s - orch.mission_time_s() - at(v1, v1.vehicle.speed_max_mps)
            hold_s = spare_s + LATE_S
            assert (await orch.hold(1))["held"] == [1]
            t0 = orch.mission_time_s()
            while orch.mission_time_s() - t0 < hold_s:
                await asyncio.sleep(0.05)
            assert (await orch.resume(1))["resumed"] == [1]
            return await asyncio.wait_for(serving, 120), planned_s

    report, planned = asyncio.run(main())
    arrivals = {v["name"]: v["arrival_time_s"] for v in report["vehicles"]}
    assert all(t is not None for t in arrivals.values()), arrivals
    late = arrivals["uav1"] - planned
    assert late > 5.0, (late, arrivals, planned)  # the hold made it late: the test has a case
    spread = max(arrivals.values()) - min(arrivals.values())
    assert spread < 4.0, (spread, arrivals, planned)
    assert "arrival together moved" in caplog.text
