"""The PX4 path end to end: simulated vehicles with the PX4 personality (HEARTBEAT.autopilot PX4,
PX4 custom modes, no home placeholder) flown by a daemon that was told nothing about them: it
picks the PX4 personality from the heartbeat, uploads without a home item (verified by the opaque
mission id), launches with PX4 modes (LOITER, arm, MISSION), holds in AUTO.LOITER for the pop-up
replan and resumes in AUTO.MISSION; everyone arrives."""

from __future__ import annotations

import asyncio
import re
from pathlib import Path

import pytest
from daemon_rig import daemon_with_sim, tiny_mission_file
from pymavlink import mavutil

from gcs_planner.mavlink.items import CMD_NAV_TAKEOFF
from gcs_planner.mission import load

pytestmark = pytest.mark.integration


@pytest.mark.timeout(120)
def test_px4_vehicles_are_flown_with_px4_modes_and_no_home_item(tmp_path: Path) -> None:
    mission = load(str(tiny_mission_file(tmp_path, keep_events=True)))
    assert all(v.autopilot_override is None for v in mission.vehicles)
    modes_seen: dict[int, set[str]] = {1: set(), 2: set(), 3: set()}

    async def main() -> tuple[dict, dict, dict]:
        async with daemon_with_sim(mission, tmp_path, speedup=25.0, sim={"autopilot": "px4"}) as (
            orch,
            sim,
            serving,
        ):

            def seen(msg) -> None:  # noqa: ANN001
                if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() in modes_seen:
                    modes_seen[msg.get_srcSystem()].add(
                        mavutil.interpret_px4_mode(msg.base_mode, msg.custom_mode)
                    )

            orch.hub.subscribe(seen)
            report = await asyncio.wait_for(serving, 100)
            # the mission's climb and descent rates, set through PX4's own parameters
            rates = {
                s: (v.params.get("MPC_Z_VEL_MAX_UP"), v.params.get("MPC_Z_VEL_MAX_DN"))
                for s, v in sim.vehicles.items()
            }
            return report, {s: vc for s, vc in orch.vehicles.items()}, rates

    report, vcs, rates = asyncio.run(main())
    for v in mission.vehicles:
        assert rates[v.sysid] == pytest.approx((v.climb_rate_mps, v.descent_rate_mps)), rates
    assert all(v["arrived"] and not v["entered_no_fly_zone"] for v in report["vehicles"]), report
    popup = next(e for e in report["events"] if e["kind"] == "add_no_fly_zone")
    assert popup["affected"], popup
    # a vehicle refused its way onto the new path (flying on, or braked, and the connecting leg
    # not clear: at speed-up 25 it flies on far while a loaded machine plans) holds and is
    # replanned from there; its rejoin must then upload
    failed = {s for s, ok in popup["uploads_ok"].items() if not ok}
    assert failed <= set(popup["refused"]), popup
    # refused by the gate (no clear leg), not an error the gate caught ("CommandError: ...")
    assert not any(re.match(r"[A-Za-z]+Error: ", popup["refused"][s]) for s in failed), popup
    rejoined = {
        s
        for e in report["events"]
        if e["kind"] == "rejoin"
        for s, ok in (e.get("uploads_ok") or {}).items()
        if ok
    }
    assert failed <= rejoined, (popup, [e for e in report["events"] if e["kind"] == "rejoin"])
    for s, vc in vcs.items():
        assert vc.autopilot.name == "px4"
        assert vc.mission is not None and vc.mission.items[0].command != 16  # no home item
        assert vc.verified_by_id >= 1
        assert {"LOITER", "MISSION"} <= modes_seen[s], modes_seen[s]
        if vc.uploads == 1:  # still the first mission: it begins with its takeoff
            assert vc.mission.items[0].command == CMD_NAV_TAKEOFF
        if s in popup["affected"]:
            assert vc.replans >= 1 and vc.uploads >= 2
