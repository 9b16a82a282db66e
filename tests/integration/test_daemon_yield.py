"""A vehicle holding in the air is an obstacle: the others yield to it (``daemon.yielding``).

Two vehicles whose paths cross, the crossing accepted by the 4D rule (they pass it a minute
apart). The operator holds the first one just at the crossing; the second, flying its mission
towards it, must hold before it comes within the separation, and go on once the first one is
resumed and has left. Measured on the simulator's own positions, not the daemon's telemetry.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
from daemon_rig import daemon_with_sim

from gcs_planner.autopilots import FlightRole
from gcs_planner.mission import load
from gcs_planner.planning.separation import path_distance

pytestmark = pytest.mark.integration

MISSION = """\
name: crossing
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
world:
  bounds: {min_m: [-300, -500, 0], max_m: [800, 500, 150]}
vehicles:
  - {name: a, sysid: 1, start_m: [0, 200, 0], goal_m: [600, 200, 30], speed_mps: {min: 4, max: 12},
     range_m: 4000, turn_radius_m: 15}
  - {name: b, sysid: 2, start_m: [100, -400, 0], goal_m: [100, 350, 30],
     speed_mps: {min: 4, max: 12}, range_m: 4000, turn_radius_m: 15}
planner:
  pigeons: 10
  iterations: {geomagnetic: 15, landmark: 8}
  waypoints: 5
  separation_m: 15
  altitude_m: {min: 25, max: 35}
  seed: 1
"""


async def _until(what: str, cond, timeout_s: float) -> None:  # noqa: ANN001
    end = asyncio.get_running_loop().time() + timeout_s
    while not cond():
        assert asyncio.get_running_loop().time() < end, f"timed out waiting for {what}"
        await asyncio.sleep(0.02)


@pytest.mark.timeout(120)
def test_a_vehicle_yields_to_one_held_on_its_path_and_goes_on_when_it_has_left(
    tmp_path: Path,
) -> None:
    (tmp_path / "crossing.yaml").write_text(MISSION)
    mission = load(str(tmp_path / "crossing.yaml"))
    sep = mission.planner.separation_m

    async def main() -> tuple[dict, float, list[str]]:
        async with daemon_with_sim(mission, tmp_path, speedup=10.0) as (orch, sim, serving):
            a, b = orch.vehicles[1], orch.vehicles[2]
            await _until("the plan", lambda: orch.team.plan is not None, 60)
            assert orch.team.plan is not None
            pa, pb = (orch.team.plan.vehicle(s).waypoints_m for s in (1, 2))
            assert path_distance(pa, pb) < 1.0  # the premise: the paths cross (4D-separated)
            closest = [np.inf]
            stop = asyncio.Event()

            async def watch() -> None:  # the simulator's truth, 50 times a wall second
                while not stop.is_set():
                    pos = sim.fleet.pos_m
                    if min(pos[0, 2], pos[1, 2]) > 5.0:
                        closest[0] = min(closest[0], float(np.linalg.norm(pos[0] - pos[1])))
                    await asyncio.sleep(0.02)

            watcher = asyncio.create_task(watch())
            # held by the operator just at the crossing (it stops within ~15 m of b's path)
            await _until("a nears the crossing", lambda: sim.fleet.pos_m[0, 0] >= 88.0, 60)
            held = await orch.hold(1)
            assert held["held"] == [1], held
            hold_mode = a.mode_for(FlightRole.HOLD).custom_mode
            await _until("b yields", lambda: any(h["kind"] == "yield" for h in orch.history), 60)
            await _until("b holds", lambda: b.track.custom_mode == hold_mode, 10)
            # a holds on b's path: b stays where it stopped, however long a holds
            t_b = orch.mission_time_s()
            await _until("5 s of mission time", lambda: orch.mission_time_s() > t_b + 5.0, 10)
            assert b.track.custom_mode == hold_mode and not b.arrived
            gap = float(np.linalg.norm(sim.fleet.pos_m[0] - sim.fleet.pos_m[1]))
            assert gap >= sep - 1.0, gap
            res = await orch.resume(1)
            assert res["resumed"] == [1], res
            report = await asyncio.wait_for(serving, 90)
            stop.set()
            await watcher
            return report, closest[0], [h["kind"] for h in orch.history]

    report, closest_m, kinds = asyncio.run(main())
    assert closest_m >= sep - 1.0, (closest_m, kinds)  # the simulator's positions
    assert all(v["arrived"] for v in report["vehicles"]), report["vehicles"]
    yields = [e for e in report["events"] if e["kind"] == "yield"]
    ends = [e for e in report["events"] if e["kind"] == "yield_end"]
    assert yields and yields[0]["affected"] == [2] and yields[0]["to"] == 1, yields
    assert ends and ends[-1]["resumed"] is True, ends
