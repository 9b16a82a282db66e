"""The daemon never uploads a mission with a leg through a building, whoever built it: over real
UDP with vehicles_sim, a path whose second leg runs into a building is refused before any byte
goes out, the refusal is recorded, and the vehicle holds with the mission it had on board (a
rejoin replan from there is asked for; with no zone to plan around it holds for an operator)."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from daemon_rig import daemon_with_sim, tiny_mission_file

from gcs_planner.daemon.events import EventKind, Record
from gcs_planner.mission import load

pytestmark = pytest.mark.integration


def _through_a_building(orch: Any, p: np.ndarray) -> np.ndarray:
    """A path from ``p``: a first step, then a leg into the middle of the nearest building
    lower than the ceiling, then the vehicle's goal."""
    world = orch.mission.world
    mid = [np.asarray(b.footprint_m, dtype=float).mean(axis=0) for b in world.buildings]
    k = int(np.argmin([np.hypot(*(c - p[:2])) for c in mid]))
    b = world.buildings[k]
    inside = np.array([*mid[k], 0.5 * b.height_m])
    step = p + np.array([5.0, 0.0, 0.0])
    goal = orch.vehicles[1].mission.waypoints_m[-1]
    return np.vstack([p, step, inside, goal])


@pytest.mark.timeout(120)
@pytest.mark.parametrize("gated", [False, True], ids=["flying", "held"])
def test_a_mission_with_a_leg_through_a_building_is_never_uploaded(
    tmp_path: Path, gated: bool
) -> None:
    mission = load(str(tiny_mission_file(tmp_path)))

    async def main() -> tuple[Any, Any, list[Any], list[dict[str, Any]], bool, Any]:
        async with daemon_with_sim(
            mission, tmp_path, speedup=10.0, daemon={"arrival_control_s": None}
        ) as (orch, sim, serving):
            vc = orch.vehicles[1]
            end = asyncio.get_running_loop().time() + 60
            while not (orch.phase == "flying" and orch.mission_time_s() > 25.0):
                assert not serving.done(), serving.result()
                assert asyncio.get_running_loop().time() < end
                await asyncio.sleep(0.05)
            before = vc.mission
            on_board = list(sim.vehicles[1].store.items(0))
            p = np.asarray(vc.track.position_m, dtype=float)
            wps = _through_a_building(orch, p)
            rev = orch.team.new_revision()
            fm = orch._flown(vc, wps, before.speed_mps, rev)
            if gated:
                ok, _, out = await orch._held_apply(vc, wps, before.speed_mps, rev, None, False)
                result: Any = out
            else:
                ok, _ = await orch._timed_apply(vc, fm)
                result = ok
            after = list(sim.vehicles[1].store.items(0))
            t0 = orch.mission_time_s()
            while not vc.held and orch.mission_time_s() - t0 < 10.0:
                await asyncio.sleep(0.05)
            return fm, result, [on_board, after], list(orch.history), vc.held, before

    fm, result, (on_board, after), history, held, before = asyncio.run(main())
    assert fm.unsafe is not None and "inside the safety distance" in fm.unsafe, fm.unsafe
    if gated:
        assert not result.ok and result.uploaded_at_s is None and "not uploaded" in result.refused
    else:
        assert result is False
    assert [(i.command, i.x, i.y, i.z) for i in after] == [
        (i.command, i.x, i.y, i.z) for i in on_board
    ]  # not a byte of it went up: the vehicle holds what it held
    failed = [h for h in history if h["kind"] == Record.UPLOAD_FAILED]
    assert failed and "not uploaded" in str(failed[-1].get("error")), failed
    assert held  # it does not fly on with a mission it should not have
    stuck = [h for h in history if h["kind"] in (EventKind.REJOIN, Record.STRANDED)]
    assert stuck, [h["kind"] for h in history]  # replanned from there, or holding, loudly
