"""A vehicle moved only to keep the paths apart flies on into its new path (no hold), over real
UDP with vehicles_sim: ``_apply_replanned(fly_on=True)`` uploads the new mission while it
cruises, and it never brakes; a connecting leg that would take it across another vehicle's
path (in 4D: to where the other will be) is refused, and it is held instead (then brought back
through its gate, or holding)."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from daemon_rig import daemon_with_sim, two_lanes_mission

from gcs_planner.mission import load
from vehicles_sim.autopilot_types import Mode

pytestmark = pytest.mark.integration

SPEEDUP = 10.0
LANE_SHIFT_M = 25.0  # the new path: a's lane moved this far north


def _record(sim: Any, sysid: int, modes: list[int], track: list[np.ndarray]) -> None:
    """Every mode the simulated vehicle is put in, and the true positions (the physics state)
    of it and of vehicle 2 after every simulation step, (2, 3) each."""
    v, b = sim.vehicles[sysid], sim.vehicles[2]
    real_mode, real_step = v.ap.set_mode, sim._step

    def set_mode(mode: int, now: float, reason: str = "GCS") -> bool:
        modes.append(int(mode))
        return real_mode(mode, now, reason)

    def step() -> None:
        real_step()
        track.append(np.array(sim.fleet.pos_m[[v.index, b.index]], dtype=float))

    v.ap.set_mode = set_mode
    sim._step = step


async def _cruising(orch: Any, serving: asyncio.Task[Any], sysid: int, t_s: float) -> None:
    vc = orch.vehicles[sysid]
    end = asyncio.get_running_loop().time() + 60
    while not (
        orch.phase == "flying"
        and orch.mission_time_s() >= t_s
        and vc.flying_mission
        and float(np.hypot(*vc.track.velocity_mps[:2])) > 3.0
    ):
        assert not serving.done(), serving.result()
        assert asyncio.get_running_loop().time() < end, "a never cruised"
        await asyncio.sleep(0.05)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("across", [False, True], ids=["clear-leg", "leg-across-b"])
def test_a_vehicle_moved_for_separation_flies_on_or_is_held(tmp_path: Path, across: bool) -> None:
    (tmp_path / "m.yaml").write_text(two_lanes_mission("fly-on", 800))
    mission = load(str(tmp_path / "m.yaml"))

    async def main() -> tuple[list[int], list[np.ndarray], Any, bool, int]:
        async with daemon_with_sim(
            mission, tmp_path, speedup=SPEEDUP, daemon={"arrival_control_s": None}
        ) as (orch, sim, serving):
            await _cruising(orch, serving, 1, 25.0)
            modes: list[int] = []
            track: list[np.ndarray] = []
            _record(sim, 1, modes, track)
            vc, fm = orch.vehicles[1], orch.vehicles[1].mission
            p = np.asarray(vc.track.position_m, dtype=float)
            goal = np.asarray(fm.waypoints_m[-1], dtype=float)
            speed = fm.speed_mps
            if across:  # onto b's lane, at its top speed to where b will be when it gets there
                speed = mission.vehicles[0].speed_max_mps
                b = np.asarray(orch.vehicles[2].track.position_m, dtype=float)
                vb = np.asarray(orch.vehicles[2].track.velocity_mps, dtype=float)
                assert float(np.linalg.norm(vb)) < 0.8 * speed  # a can catch it up
                first = b
                for _ in range(30):
                    first = b + vb * float(np.linalg.norm(first - p)) / speed
            else:
                first = np.array([p[0] + 120.0, p[1] + LANE_SHIFT_M, p[2]])
            wps = np.vstack([p, first, [goal[0], first[1], first[2]], goal])
            rev = orch.team.new_revision()
            apply = orch._apply_replanned(vc, wps, speed, rev, None, False, fly_on=True)
            await apply
            await asyncio.sleep(1.0)  # 10 simulated seconds on the new mission (or held)
            return modes, track, vc.mission, vc.held, rev

    modes, track, mission_now, held, rev = asyncio.run(main())
    both = np.array(track)
    pts = both[:, 0]
    assert len(pts) > 10
    apart_m = np.linalg.norm(both[:, 0] - both[:, 1], axis=1).min()
    assert apart_m >= mission.planner.separation_m, apart_m
    if not across:
        assert int(Mode.BRAKE) not in modes and not held, modes  # it never stopped
        assert mission_now is not None and mission_now.rev == rev  # the new one, verified
        assert pts[-1, 1] > pts[0, 1] + 5.0  # and it flies it: turned north onto the new lane
        speeds = np.linalg.norm(np.diff(pts[:, :2], axis=0), axis=1)
        assert speeds.min() > 0.0  # kept moving at every step
    else:
        # refused: held first (then back through its gate from where it stopped, if that leg
        # checks out; the 4D meeting with b is behind it by then)
        assert modes and modes[0] == int(Mode.BRAKE), modes
