"""Three real ArduCopter SITL copters (speed-up 5) flown by the daemon, as an operator runs it.

One flight of the small mission, through everything that went wrong before: readiness before
arming, verified uploads with per-vehicle speeds and the zones as fences (FENCE_TYPE chosen, read
back), launch together, the scheduled pop-up zone with replan and in-flight re-upload, a 10 s cut
of one vehicle's link (a relay dropping every byte), a daemon restart mid-flight, an operator's
zone through the API across a vehicle's remaining path (replanned in flight), the daemon gone
while the vehicles land, and a restart after landing that must recognise them as arrived without
arming anyone. Ground truth comes from each copter's second serial port, not from the daemon.

Skips, saying why, where the SITL binary is absent (``GCS_PLANNER_SITL`` points at another).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from daemon_rig import tiny_mission_file
from sitl_rig import SitlFleet, TcpRelay, Track, Watcher, find_sitl

from gcs_planner.daemon.orchestrator import DaemonConfig, Orchestrator
from gcs_planner.daemon.progress import walk_along
from gcs_planner.mavlink.param import ParamRead
from gcs_planner.mavlink.verify import items_match
from gcs_planner.mission import load
from gcs_planner.mission.model import Mission
from gcs_planner.world.model import NoFlyZone

pytestmark = pytest.mark.integration
BINARY, WHY = find_sitl()
SPEEDUP = 5.0


@pytest.fixture(scope="module")
def mission(tmp_path_factory: pytest.TempPathFactory) -> Mission:
    return load(str(tiny_mission_file(tmp_path_factory.mktemp("m"), keep_events=True)))


@pytest.fixture(scope="module")
def fleet(mission: Mission) -> Iterator[SitlFleet]:
    if BINARY is None:
        pytest.skip(WHY)
    f = SitlFleet(BINARY, mission, speedup=SPEEDUP)
    try:
        f.start()
        yield f
    finally:
        f.close()


def _cfg(state: Path, links: list[str], **kw: Any) -> DaemonConfig:
    return DaemonConfig(
        links=links,
        launch=True,
        api_port=None,
        state_dir=state,
        time_scale=SPEEDUP,
        planner="thread",
        exit_when_done=True,
        wait_vehicles_s=60.0,
        **kw,
    )


async def _until(cond: Any, timeout_s: float, serving: asyncio.Task[Any] | None = None) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        if serving is not None and serving.done():
            serving.result()  # raises what stopped the daemon
            raise AssertionError("the daemon stopped early")
        assert time.monotonic() < end, "timed out"
        await asyncio.sleep(0.05)


def _zone_hits(zone: NoFlyZone, track: Track, since_s: float) -> int:
    """Positions inside the (circular) zone heard after it appeared."""
    c, r = np.asarray(zone.center_m), float(zone.radius_m or 0)
    return sum(
        1
        for p, t in zip(track.positions_m, track.times_s, strict=True)
        if t >= since_s and np.hypot(*(p[:2] - c)) < r and zone.floor_m <= p[2] <= zone.ceiling_m
    )


@pytest.mark.timeout(240)
def test_three_sitl_copters_fly_through_popup_link_cut_and_restarts(
    fleet: SitlFleet, mission: Mission, tmp_path: Path
) -> None:
    watcher = Watcher(fleet)
    watcher.start()
    state = tmp_path / "state"

    async def main() -> dict[str, Any]:
        relays = {s: TcpRelay(si.port) for s, si in fleet.instances.items()}
        ports = {s: await r.start() for s, r in relays.items()}
        links = [f"tcp:127.0.0.1:{ports[s]}" for s in sorted(ports)]
        out: dict[str, Any] = {}
        try:
            # 1. fresh daemon: readiness, uploads, fences, launch, the scheduled pop-up, link cut
            orch = Orchestrator(mission, _cfg(state, links, fresh=True))
            await orch.start()
            serving = asyncio.create_task(orch.serve())
            await _until(lambda: orch.phase == "flying", 90, serving)
            await _until(
                lambda: any(e["kind"] == "add_no_fly_zone" for e in orch.history), 60, serving
            )
            out["zones_since"] = {"fire": time.monotonic()}
            out["fence"] = {  # the pop-up's fence is on board and enforced: read it back
                s: [
                    await vc.run(ParamRead(name, target_system=s))
                    for name in ("FENCE_ENABLE", "FENCE_TYPE", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN")
                ]
                for s, vc in orch.vehicles.items()
            }
            relays[3].cut()
            cut_at = time.monotonic()
            await _until(lambda: not orch.vehicles[3].track.connected, 15, serving)
            await asyncio.sleep(max(0.0, 10.0 - (time.monotonic() - cut_at)))  # a 10 s outage
            relays[3].restore()
            await _until(lambda: orch.vehicles[3].track.connected, 15, serving)
            out["after_cut"] = {
                "losses": orch.vehicles[3].track.losses,
                "reboots": orch.vehicles[3].track.reboots,
            }
            # 2. restart mid-flight
            orch.stop()
            first = await serving
            out["first"] = first
            out["airborne_at_restart"] = [s for s, t in watcher.tracks.items() if t.armed]
            orch = Orchestrator(mission, _cfg(state, links))
            await orch.start()
            serving = asyncio.create_task(orch.serve())
            await _until(lambda: orch.phase == "flying", 60, serving)
            assert orch.team.plan is not None and orch.resumed
            # an operator's zone (the API call) 90 m or more ahead of uav1 on its remaining path,
            # where no other copter is within its stopping distance of it (one that is cannot
            # help entering it: that is not what this step tests)
            vc1 = orch.vehicles[1]
            assert vc1.mission is not None and vc1.track.position_m is not None
            k = vc1.mission.next_waypoint_index(vc1.track.current_seq)
            rest = np.vstack([vc1.track.position_m[None, :], vc1.mission.waypoints_m[k:]])
            keep_m = 15.0 + mission.planner.no_fly_margin_m + 50.0
            others = [
                vc.track.position_m[:2]
                for s, vc in orch.vehicles.items()
                if s != 1 and vc.track.position_m is not None
            ]
            for along_m in np.arange(90.0, 400.0, 10.0):
                ahead, _, _ = walk_along(rest, float(along_m))
                if all(np.hypot(*(p - ahead[:2])) > keep_m for p in others):
                    break
            else:
                raise AssertionError(f"no place for the API zone ahead of uav1: {others}")
            api_zone = NoFlyZone("api", center_m=ahead[:2].copy(), radius_m=15.0, ceiling_m=400.0)
            out["zones_since"]["api"] = time.monotonic()
            out["api_zone"] = api_zone
            out["api_result"] = (await orch.add_zone(api_zone))["result"]
            # 3. the daemon goes away shortly before the arrivals; the copters land without it
            arrival_s = orch.team.plan_t0_s + orch.team.plan.arrival_time_s
            await _until(lambda: orch.mission_time_s() > arrival_s - 15.0, 120, serving)
            # what each flies now, downloaded back and compared with what was verified
            out["download_problems"] = {}
            for s, vc in orch.vehicles.items():
                fm = vc.mission
                assert fm is not None, vc.describe()
                async with vc.lock:
                    got = await vc.download()
                out["download_problems"][s] = items_match(fm.items, got, autopilot="ardupilot")
            orch.stop()
            out["second"] = await serving
            await _until(
                lambda: all(not t.armed and t.armings for t in watcher.tracks.values()), 120
            )
            # 4. a restart after landing: all arrived, nobody armed, and it exits by itself
            orch = Orchestrator(mission, _cfg(state, links))
            await orch.start()
            out["third"] = await asyncio.wait_for(orch.serve(), 60)
            return out
        finally:
            for r in relays.values():
                await r.close()

    try:
        out = asyncio.run(main())
    finally:
        watcher.close()
    first, third = out["first"], out["third"]
    # fences: polygons and circles only (no home circle), read back from the vehicle
    assert all(v[:2] == [1.0, 4.0] for v in out["fence"].values()), out["fence"]
    # the mission's climb and descent rates are the autopilot's own (ArduCopter's defaults are
    # 250 / 150 cm/s): the copters climb and descend at the rates their plans were timed with
    rates = {
        v.sysid: [v.climb_rate_mps * 100.0, v.descent_rate_mps * 100.0] for v in mission.vehicles
    }
    assert all(v[2:] == pytest.approx(rates[s]) for s, v in out["fence"].items()), out["fence"]
    events = first["events"] + out["second"]["events"] + third["events"]
    kinds = [e["kind"] for e in events]
    assert "fence_breach" not in kinds and "foreign_fence_breach" not in kinds, kinds
    assert "reboot" not in kinds and "relaunch" not in kinds, kinds
    popup = next(e for e in first["events"] if e["kind"] == "add_no_fly_zone")
    assert popup["affected"] and "error" not in popup, popup
    assert all(popup["uploads_ok"].values()), popup
    # a held copter came to rest short of the start its new path was planned from (the daemon's
    # bound of ArduCopter's BRAKE, plus its lead): what it flew before that start is its braking
    # line, checked; one that resumed straight on while braking has no rest point to report
    for rec in (popup, out["api_result"]):
        assert all(x <= 1.0 for x in rec.get("stop_past_m", {}).values()), rec
    # the link cut was a loss, not a reboot
    assert out["after_cut"]["losses"] >= 1 and out["after_cut"]["reboots"] == 0, out["after_cut"]
    assert out["airborne_at_restart"], "the mid-flight restart happened after everyone landed"
    # nobody armed twice, everyone landed where planned, nobody entered a zone
    api = out["api_result"]
    assert 1 in api["affected"] and "error" not in api and all(api["uploads_ok"].values()), api
    zones = [
        next(e.zone for e in mission.events if e.zone is not None and e.zone.name == "fire"),
        out["api_zone"],
    ]
    for v in mission.vehicles:
        tr = watcher.tracks[v.sysid]
        assert tr.armings == 1, (v.name, tr.armings, tr.texts[-10:])
        last = tr.positions_m[-1]
        assert np.hypot(*(last[:2] - v.goal_m[:2])) < 5.0 and last[2] < 1.0, (v.name, last)
        for z in zones:
            assert _zone_hits(z, tr, out["zones_since"][z.name]) == 0, (v.name, z.name)
    assert all(x["arrived"] for x in third["vehicles"]), third["vehicles"]
    assert all(not p for p in out["download_problems"].values()), out["download_problems"]
