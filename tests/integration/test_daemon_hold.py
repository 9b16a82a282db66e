"""The operator's hold of one vehicle over real UDP with the simulator on loopback: answered at
once (an event to follow), confirmed by the vehicle's heartbeat, journalled, kept through a replan
and its verified re-upload (the re-upload must not send the held vehicle back to AUTO), and let go
only by the operator's resume; a vehicle out of reach is held when its link is back; a team resume
during a replan waits for it; the team then arrives with nobody in the zone."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import numpy as np
import pytest
from daemon_rig import daemon_with_sim, tiny_mission_file

from gcs_planner.autopilots import FlightRole
from gcs_planner.daemon.orchestrator import Orchestrator
from gcs_planner.daemon.progress import walk_along
from gcs_planner.mission import load
from gcs_planner.world.model import NoFlyZone

pytestmark = pytest.mark.integration


async def _until(what: str, cond, timeout_s: float) -> None:  # noqa: ANN001
    """Poll the in-process daemon's state for ``cond`` (it changes on telemetry, not on a
    signal a test can await)."""
    end = asyncio.get_running_loop().time() + timeout_s
    while not cond():
        assert asyncio.get_running_loop().time() < end, f"timed out waiting for {what}"
        await asyncio.sleep(0.05)


def _zone_ahead(
    orch: Orchestrator, sysid: int, ahead_m: float, radius_m: float, name: str = "ahead"
) -> NoFlyZone:
    """A circle on the vehicle's remaining path, ``ahead_m`` past where it is now."""
    vc = orch.vehicles[sysid]
    assert vc.mission is not None and vc.track.position_m is not None
    k = vc.mission.next_waypoint_index(vc.track.current_seq)
    rest = np.vstack([vc.track.position_m[None], vc.mission.waypoints_m[k:]])
    centre = walk_along(rest, ahead_m)[0]
    return NoFlyZone(name, center_m=centre[:2], radius_m=radius_m, floor_m=0.0, ceiling_m=400.0)


@pytest.mark.timeout(150)
def test_operator_hold_of_one_vehicle_survives_a_replan_and_only_resume_lets_it_go(
    tmp_path: Path,
) -> None:
    mission = load(str(tiny_mission_file(tmp_path)))

    async def main() -> dict:
        async with daemon_with_sim(
            mission, tmp_path, speedup=8.0, daemon={"lost_after_s": 2.0}
        ) as (orch, sim, serving):
            v1, v2, v3 = orch.vehicles[1], orch.vehicles[2], orch.vehicles[3]
            await _until(
                "both flying their missions",
                lambda: (
                    orch.clock.launched
                    and all(
                        vc.flying_mission and vc.track.current_seq >= 3
                        for vc in orch.vehicles.values()
                    )
                ),
                60,
            )
            hold_mode = v2.mode_for(FlightRole.HOLD).custom_mode
            # out of reach when the operator holds it: it is held as soon as its link is back
            sim.set_link_down(3, True)
            await _until("uav3 lost", lambda: not v3.track.connected, 30)
            res = await orch.hold(3)
            assert res["held"] == [] and res["failed"] == [] and "3" in res["deferred"], res
            sim.set_link_down(3, False)
            await _until(
                "uav3 back and holding",
                lambda: v3.track.connected and v3.track.custom_mode == hold_mode,
                20,
            )
            res = await orch.resume(3)
            assert res["resumed"] == [3] and v3.flying_mission and not orch.team.operator_held, res
            # one vehicle: the answer comes at once, the result once its heartbeat says BRAKE
            event_id = orch.submit_hold(2)
            assert orch.tickets[event_id]["state"] in ("queued", "running")
            assert 2 in orch.team.operator_held  # before any command went out
            res = await orch.wait_event(event_id)
            assert res["held"] == [2] and res["failed"] == [] and res["journalled"], res
            assert v2.track.custom_mode == hold_mode and v1.flying_mission
            journal = json.loads((orch.journal.dir / "state.json").read_text())
            assert journal["operator_held"] == [2]
            status = {v["sysid"]: v for v in orch.status()["vehicles"]}
            assert status[2]["operator_held"] and not status[1]["operator_held"]

            # a zone ahead of the held vehicle: it is replanned and re-uploaded, verified, and
            # stays in its hold; the daemon never commands it back to AUTO
            uploads_before, rev_before = v2.uploads, v2.mission.rev if v2.mission else None
            out = await orch.add_zone(_zone_ahead(orch, 2, 60.0, 25.0))
            rec = out["result"]
            assert 2 in rec["affected"], rec  # uploads_ok says resumed: False, as it must be
            assert "2" in rec["deferred"] and "2" not in rec["refused"], rec  # held, not unsafe
            assert v2.uploads == uploads_before + 1 and v2.mission is not None
            assert v2.mission.rev != rev_before and v2.mission is v2.wanted
            assert v2.commanded_mode == hold_mode  # nothing since the hold asked for AUTO
            t_done = v2.track.last_heartbeat_s
            clock = orch.registry.clock
            await _until(
                "a heartbeat 1.5 s after the re-upload", lambda: clock() - t_done > 1.5, 10
            )
            assert v2.track.last_heartbeat_s > t_done
            assert v2.track.custom_mode == hold_mode and v2.held and 2 in orch.team.operator_held

            # the operator's resume of the vehicle is what lets it go
            res = await orch.resume(2)
            assert res["resumed"] == [2] and res["failed"] == [], res
            assert v2.flying_mission and not v2.held and not orch.team.operator_held
            journal = json.loads((orch.journal.dir / "state.json").read_text())
            assert journal["operator_held"] == []

            # the team held, a zone accepted, the team resumed before its replan ran: the resume
            # waits for the replan (never onto the old paths that cross the zone), then all fly
            res = await orch.hold()
            assert sorted(res["held"]) == [1, 2, 3] and orch.team.team_held, res
            zone_event = orch.submit_zone(_zone_ahead(orch, 1, 60.0, 20.0, "ahead-1"))
            res = await orch.resume()  # at once: the zone is accepted, its replan not yet run
            assert orch.tickets[zone_event]["state"] in ("done", "failed")  # it waited for it
            # a vehicle whose leg from where it rests onto its new path is not clear is refused
            # by the resume gate and replanned from where it holds (a rejoin; seen under load,
            # where the team holds elsewhere): it must then fly on too, and nothing else fails
            rejoining = (
                res["failed"] if "replanning it from where it holds" in res.get("error", "") else []
            )
            assert sorted([*res["resumed"], *rejoining]) == [1, 2, 3], res
            await _until(
                "the team flies its missions",
                lambda: all(vc.flying_mission and not vc.held for vc in orch.vehicles.values()),
                45,
            )
            report = await asyncio.wait_for(serving, 120)
        return report

    report = asyncio.run(main())
    vehicles = {v["sysid"]: v for v in report["vehicles"]}
    assert all(v["arrived"] for v in vehicles.values()), report
    assert not any(v["entered_no_fly_zone"] for v in vehicles.values()), [
        (v["sysid"], v["zones_entered"]) for v in vehicles.values()
    ] + [e for e in report["events"] if e["kind"] in ("add_no_fly_zone", "hold", "resume")]
    kinds = [(e["kind"], e.get("affected")) for e in report["events"]]
    assert ("hold", [2]) in kinds and ("resume", [2]) in kinds
