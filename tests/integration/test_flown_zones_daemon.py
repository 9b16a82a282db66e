"""The daemon's end-of-flight verdict counts the zones that appeared in flight, across a restart.

Two vehicles fly ``vehicles_sim`` through the daemon. Mid-flight the operator's zone ``popup``
goes across uav ``a``'s path (the daemon replans around it) and a zone ``gone`` is added and
removed again; then the daemon is stopped and a new one resumes the flight from the journal on
the same port. The verdict of the resumed daemon (``daemon.verdict``, what ``run
--exit-when-done`` and ``demo`` exit on) must hold both zones with the mission times the first
daemon put them in force (and removed ``gone``), check ``a``'s whole recorded track against
``popup`` from then on, and pass. Then, on the same real recorded tracks, a zone placed on ``b``'s
flown path with an activation time before ``b`` got there must fail the verdict, naming the
vehicle, the zone, when it entered and how deep; and the same zone activated after ``b`` had
passed must not.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from daemon_rig import daemon_with_sim, two_lanes_mission

from gcs_planner.daemon.orchestrator import DaemonConfig, Orchestrator
from gcs_planner.daemon.progress import walk_along
from gcs_planner.daemon.verdict import flown_verdict
from gcs_planner.mission import load
from gcs_planner.world.model import NoFlyZone
from vehicles_sim.runner import SimConfig, Simulation, SimVehicleSpec

pytestmark = pytest.mark.integration

MISSION = two_lanes_mission("zones-in-flight", 700)
SPEEDUP = 10.0


async def _until(what: str, cond: Callable[[], bool], timeout_s: float) -> None:
    end = asyncio.get_running_loop().time() + timeout_s
    while not cond():
        assert asyncio.get_running_loop().time() < end, f"timed out waiting for {what}"
        await asyncio.sleep(0.02)


@pytest.mark.timeout(150)
def test_the_verdict_checks_zones_added_in_flight_across_a_restart_and_fails_an_entry(
    tmp_path: Path, free_udp_port: Callable[[], int]
) -> None:
    (tmp_path / "m.yaml").write_text(MISSION)
    mission = load(str(tmp_path / "m.yaml"))
    port = free_udp_port()

    def cfg(fresh: bool) -> DaemonConfig:
        return DaemonConfig(
            links=[f"udpin:127.0.0.1:{port}"],
            launch=True,
            api_port=None,
            state_dir=tmp_path / "state",
            time_scale=SPEEDUP,
            planner="thread",
            fresh=fresh,
            exit_when_done=True,
        )

    async def main() -> tuple[Orchestrator, dict[str, tuple[float, float]]]:
        o = mission.origin
        sim = Simulation(
            SimConfig(
                o.lat_deg,
                o.lon_deg,
                o.alt_m,
                [
                    SimVehicleSpec(v.sysid, tuple(float(x) for x in v.start_m), v.name, 12.0)
                    for v in mission.vehicles
                ],
                gcs_port=port,
                speedup=SPEEDUP,
            )
        )
        first = Orchestrator(mission, cfg(fresh=True))
        await first.start()
        await sim.start()
        serving = asyncio.create_task(first.serve())
        second: Orchestrator | None = None
        try:
            await _until("the flight", lambda: first.phase == "flying", 60)
            await _until("mission time 15 s", lambda: first.mission_time_s() > 15.0, 60)
            assert first.team.plan is not None
            wa = np.asarray(first.team.plan.vehicle(1).waypoints_m)
            centre = walk_along(wa, 0.65 * first.team.plan.vehicle(1).length_m)[0][:2]
            popup = NoFlyZone("popup", center_m=centre, radius_m=25.0, ceiling_m=200.0)
            res = await first.add_zone(popup)
            assert 1 in res["result"].get("affected", []), res  # across a's path: replanned
            far = NoFlyZone("gone", center_m=np.array([400.0, 420.0]), radius_m=10.0)
            await first.add_zone(far)
            await first.wait_event(first.submit_remove_zone("gone") or "")
            before = {z.name: (t0, t1) for z, t0, t1 in first.team.zone_history()}
            first.stop()  # mid-flight: the next daemon resumes from the journal
            await serving
            assert not all(vc.arrived for vc in first.vehicles.values())
            second = Orchestrator(mission, cfg(fresh=False))
            await second.start()
            serving = asyncio.create_task(second.serve())
            await asyncio.wait_for(asyncio.shield(serving), 90)
            return second, before
        finally:
            for o_ in (first, second):
                if o_ is not None:
                    o_.stop()
            if not serving.done():
                await serving
            await sim.stop()

    orch, before = asyncio.run(main())
    assert orch.resumed and all(vc.arrived for vc in orch.vehicles.values())
    # the journal kept each zone's window: the resumed daemon's history is the first one's
    after = {z.name: (t0, t1) for z, t0, t1 in orch.team.zone_history()}
    assert after == before and before["popup"][1] == np.inf
    assert before["gone"][0] < before["gone"][1] < np.inf
    fs = flown_verdict(orch)
    assert fs.ok, fs.violations
    d = fs.as_dict()
    assert {w["zone"] for w in d["zones_in_force"]} == {"popup", "gone"}
    popup_a = [p for p in fs.zone_passes if p.sysid == 1 and p.window.zone.name == "popup"]
    assert len(popup_a) == 1 and popup_a[0].window.since_s == pytest.approx(before["popup"][0])
    assert 0.0 <= fs.runtime_zone_clearance_m[1] < 200.0  # measured, flown round it
    # the recorded track covers the flight from before the zone to the goal (across the restart)
    ta = np.asarray(orch.trajectories[1])
    assert ta[0, 0] < before["popup"][0] < ta[-1, 0]

    # the same real tracks, a zone on b's flown path at a time b was flying there
    tb = np.asarray(orch.trajectories[2])
    air = tb[tb[:, 3] > 10.0]
    k = len(air) // 2
    t_hit, here = float(air[k, 0]), air[k, 1:3]
    trap = NoFlyZone("trap", center_m=here.copy(), radius_m=20.0, ceiling_m=200.0)
    orch.team.add_zone(trap, t_hit - 15.0)
    fs = flown_verdict(orch)
    assert not fs.ok
    (msg,) = [v for v in fs.violations if "'trap'" in v]
    assert msg.startswith("b entered no-fly zone 'trap' at ") and "m deep" in msg, msg
    (zp,) = [p for p in fs.zone_passes if p.sysid == 2 and p.window.zone.name == "trap"]
    t_in, depth = zp.entries[0]
    assert t_hit - 15.0 < t_in < t_hit and depth > 15.0  # through the middle: ~20 m deep
    # the same zone put in force once b had flown 40 m past it (it flies on to its goal) is none
    far_ = np.flatnonzero(np.hypot(*(air[k:, 1:3] - here).T) > 40.0)
    t_late = float(air[k + far_[0], 0])
    orch.team.add_zone(NoFlyZone("late", center_m=here.copy(), radius_m=20.0), t_late)
    late = flown_verdict(orch)
    assert not any("'late'" in v for v in late.violations), late.violations
    assert [p for p in late.zone_passes if p.sysid == 2 and p.window.zone.name == "late"]


@pytest.mark.timeout(120)
def test_a_zone_popping_up_on_a_vehicle_is_left_by_its_way_out_and_the_verdict_passes(
    tmp_path: Path,
) -> None:
    """The rule for a vehicle inside a zone when it appears: the daemon brakes it and flies it
    out by the nearest safe way; that part of its track is no violation (``inside_at_activation``,
    ``left_at_s``), although the daemon's sampled flag saw it inside (explained, not unsafe)."""
    (tmp_path / "m.yaml").write_text(MISSION)
    mission = load(str(tmp_path / "m.yaml"))

    async def main() -> Orchestrator:
        async with daemon_with_sim(
            mission, tmp_path, speedup=SPEEDUP, sim={"fence_action": "brake"}
        ) as (orch, _sim, serving):
            await _until("mission time 20 s", lambda: orch.mission_time_s() > 20.0, 60)
            here = orch.vehicles[1].track.position_m
            assert here is not None and here[2] > 10.0
            zone = NoFlyZone("on-top", center_m=here[:2] + [5.0, 0.0], radius_m=25.0)
            await orch.add_zone(zone)
            await asyncio.wait_for(asyncio.shield(serving), 90)
            return orch

    orch = asyncio.run(main())
    assert all(vc.arrived for vc in orch.vehicles.values())
    assert orch.vehicles[1].zones_entered == {"on-top"}  # the daemon's own flag saw it inside
    fs = flown_verdict(orch)
    assert fs.ok, fs.violations
    (zp,) = [p for p in fs.zone_passes if p.sysid == 1]
    assert zp.inside_at_activation and zp.left_at_s is not None
    assert zp.window.since_s < zp.left_at_s and zp.depth_at_activation_m > 0 and not zp.entries
    assert fs.as_dict()["inside_at_activation"] == {"1": ["on-top"]}
    # had it been outside when the zone took effect, the same track is an entry
    orch.team.remove_zone("on-top", orch.mission_time_s())
    orch.team.add_zone(replace(zp.window.zone, name="earlier"), 1.0)
    orch.vehicles[1].zones_entered = set()
    fs = flown_verdict(orch)
    assert any(v.startswith("a entered no-fly zone 'earlier'") for v in fs.violations)
