"""A replan's way back to AUTO, daemon against vehicles_sim over real UDP: the affected vehicle
holds, gets its new mission verified, and only then (current item set on a checked leg) flies it;
a connecting leg that cannot be made safe keeps it holding, loudly."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from daemon_rig import daemon_with_sim, tiny_mission_file

from gcs_planner.daemon.progress import walk_along
from gcs_planner.mission import load
from gcs_planner.world.model import NoFlyZone
from vehicles_sim.autopilot_types import Mode


def _spy_modes(
    sim: Any, sysid: int, log: list[tuple[int, list[tuple[int, int, int]], int]]
) -> None:
    """Record every mode the simulated vehicle is put in, with the mission it holds then."""
    ap = sim.vehicles[sysid].ap
    store = sim.vehicles[sysid].store
    real = ap.set_mode

    def set_mode(mode: int, now: float, reason: str = "GCS") -> bool:
        items = [(i.command, i.x, i.y) for i in store.items(0)]
        log.append((int(mode), items, int(ap.current_seq)))
        return real(mode, now, reason)

    ap.set_mode = set_mode


def _zone_on_path(orch: Any) -> NoFlyZone:
    """Across uav1's path, 60 % along it (as test_daemon_failover's zone, which the tiny
    planner budget replans reliably)."""
    vp = orch.team.plan.vehicle(1)
    c = walk_along(np.asarray(vp.waypoints_m), 0.6 * vp.length_m)[0]
    return NoFlyZone("popup", center_m=c[:2], radius_m=35.0, floor_m=0, ceiling_m=400)


async def _fly_to(orch: Any, serving: asyncio.Task[Any], t_s: float) -> None:
    while orch.phase != "flying" or orch.mission_time_s() < t_s:
        assert not serving.done(), serving.result()
        await asyncio.sleep(0.05)


async def _until(orch: Any, serving: asyncio.Task[Any], cond: Any, wall_s: float) -> None:
    """Until ``cond()``, failing with what happened (the history's kinds) after ``wall_s``."""
    end = asyncio.get_running_loop().time() + wall_s
    while not cond():
        assert not serving.done(), serving.result()
        assert asyncio.get_running_loop().time() < end, [e["kind"] for e in orch.history]
        await asyncio.sleep(0.05)


@pytest.mark.timeout(120)
def test_the_held_vehicle_flies_its_new_mission_only_once_it_is_verified(tmp_path: Path) -> None:
    mission = load(str(tiny_mission_file(tmp_path)))

    async def main() -> tuple[dict[str, Any], list[Any], Any, Any]:
        async with daemon_with_sim(
            mission,
            tmp_path,
            speedup=10.0,
            # no arrival trim: a DO_CHANGE_SPEED of it in flight when the test stops the daemon
            # has been seen to keep close() waiting (run_machine under a cancel, see the report)
            daemon={"arrival_control_s": None},
            sim={"loss": 0.2, "seed": 3},
        ) as (orch, sim, serving):
            await _fly_to(orch, serving, 30.0)
            modes: list[Any] = []
            _spy_modes(sim, 1, modes)
            out = (await orch.add_zone(_zone_on_path(orch)))["result"]
            vc = orch.vehicles[1]
            # the resume does not wait for its mode in telemetry (confirm=False): at 20 % loss
            # the next HEARTBEAT that shows AUTO may come a few of its periods later
            end = time.monotonic() + 5.0
            while vc.track.mode_name != "AUTO" and time.monotonic() < end:
                await asyncio.sleep(0.05)
            return out, modes, vc.mission, vc.track.mode_name

    out, modes, fm, mode = asyncio.run(main())
    assert 1 in out["held"] and not out["refused"], out
    assert out["resumed_from"]["1"] in ("hold", "stopping point"), out
    assert out["hold_s"] is not None and out["resumed_s"] >= out["uploaded_s"], out
    assert [m for m, _, _ in modes][:1] == [int(Mode.BRAKE)], modes  # held first
    autos = [(items, cur) for m, items, cur in modes if m == int(Mode.AUTO)]
    assert autos, modes
    items, current = autos[0]
    # at the moment it was put back in AUTO it held the new mission, and its current item was
    # one of the new waypoints, not the start of the old mission
    # (seq 0 is home: the vehicle keeps its own there)
    assert fm is not None and items[1:] == [(i.command, i.x, i.y) for i in fm.items][1:]
    assert current >= 1 and items[current][0] == 16
    assert mode == "AUTO"


@pytest.mark.timeout(120)
def test_a_connecting_leg_that_cannot_be_made_safe_keeps_the_vehicle_holding(
    tmp_path: Path,
) -> None:
    mission = load(str(tiny_mission_file(tmp_path)))

    async def main() -> tuple[dict[str, Any], list[dict[str, Any]], dict[str, Any], list[Any]]:
        async with daemon_with_sim(mission, tmp_path, speedup=10.0) as (orch, sim, serving):
            await _fly_to(orch, serving, 30.0)
            # the world check of every connecting leg says "not clear" (a city where the vehicle
            # stopped boxed in): nothing may resume
            orch._leg_check = lambda vc, speed: lambda a, b, extra: False
            modes: list[Any] = []
            _spy_modes(sim, 1, modes)
            out = (await orch.add_zone(_zone_on_path(orch)))["result"]
            t_end = orch.mission_time_s() + 5.0
            while orch.mission_time_s() < t_end:  # it stays where it stopped
                await asyncio.sleep(0.05)
            # replanned from where it holds, each way back refused too, until it is given up on
            # (uav2 or uav3, moved to keep clear of uav1's new paths, may be given up on first)
            await _until(
                orch,
                serving,
                lambda: any(e["kind"] == "stranded" and 1 in e["affected"] for e in orch.history),
                60.0,
            )
            return out, list(orch.history), orch.vehicles[1].describe(), modes

    out, history, vehicle, modes = asyncio.run(main())
    assert "refused" in out, out
    assert "1" in out["refused"] and "no clear leg" in out["refused"]["1"], out
    assert out["uploads_ok"]["1"] is False
    # uav1's own refusal (another vehicle moved by separation may be refused before it)
    refusals = [e for e in history if e["kind"] == "replan_refused" and 1 in e["affected"]]
    assert refusals and refusals[0]["affected"] == [1], history
    rejoins = [e for e in history if e["kind"] == "rejoin" and 1 in e["affected"]]
    stranded = next(e for e in history if e["kind"] == "stranded" and 1 in e["affected"])
    # three times from where it holds (the third one's record follows the verdict), then no more
    assert stranded["affected"] == [1] and stranded["rejoins"] == 3, stranded
    assert len(rejoins) >= 2, history
    assert vehicle["held"] and vehicle["mode"] == "BRAKE", vehicle
    # on board, verified: the last rejoin that planned (one may fail to: then it holds as it was)
    planned = [e["plan_revision"] for e in rejoins if "plan_revision" in e]
    assert planned and vehicle["mission_rev"] >= planned[-1], rejoins
    assert np.linalg.norm(vehicle["velocity_enu_mps"]) < 0.3, vehicle
    assert int(Mode.AUTO) not in [m for m, _, _ in modes], modes


@pytest.mark.timeout(120)
def test_a_refused_way_back_is_replanned_from_where_it_holds(tmp_path: Path) -> None:
    """The way back from where it stopped is refused once (as when it stopped far from where
    the replan assumed, boxed in): the daemon plans it a new path from there (a journalled
    ``rejoin`` replan) and it resumes that, instead of holding until an operator comes."""
    mission = load(str(tiny_mission_file(tmp_path)))

    async def main() -> tuple[Any, ...]:
        async with daemon_with_sim(mission, tmp_path, speedup=10.0) as (orch, _sim, serving):
            await _fly_to(orch, serving, 30.0)
            real = orch._leg_check
            # first every way back is refused; then every way onto the refused path's vertices
            # (as if boxed in towards them): only a path planned anew from where it holds passes
            blocked: dict[str, Any] = {"all": True, "to": np.empty((0, 3))}

            def check(vc: Any, speed: float) -> Any:
                ok = real(vc, speed)

                def leg(a: np.ndarray, b: np.ndarray, extra: float) -> bool:
                    if vc.sysid == 1 and (
                        blocked["all"]
                        or np.linalg.norm(blocked["to"] - np.asarray(b), axis=1).min(initial=9e9)
                        < 1.0
                    ):
                        return False
                    return ok(a, b, extra)

                return leg

            orch._leg_check = check
            out = (await orch.add_zone(_zone_on_path(orch)))["result"]
            vc = orch.vehicles[1]
            assert vc.mission is not None
            refused_path = np.asarray(vc.mission.waypoints_m, dtype=float)
            blocked.update({"all": False, "to": refused_path})
            await _until(orch, serving, lambda: not vc.held and vc.flying_mission, 60.0)
            # recorded once done (the rejoin that resumed it: a later one if the first was
            # refused too)
            await _until(
                orch,
                serving,
                lambda: any(
                    e["kind"] == "rejoin" and "1" in e.get("resumed_from", {}) for e in orch.history
                ),
                30.0,
            )
            assert vc.mission is not None
            return out, list(orch.history), vc.describe(), refused_path, vc.mission.waypoints_m

    out, history, vehicle, refused_path, flown_path = asyncio.run(main())
    # it flies a new path: some of its waypoints away from where it held are none of the refused
    # ones (a corridor vertex may recur: the gate then resumes it onto a later one)
    fp = np.asarray(flown_path, dtype=float)
    away = fp[np.linalg.norm(fp - fp[0], axis=1) > 2.0]
    apart = [np.linalg.norm(refused_path - p, axis=1).min() for p in away]
    assert max(apart) >= 1.0, (away, refused_path)
    assert "1" in out["refused"], out
    kinds = [e["kind"] for e in history]
    assert kinds.index("replan_refused") < kinds.index("rejoin"), kinds
    rejoins = [e for e in history if e["kind"] == "rejoin" and 1 in e["affected"]]
    assert rejoins and rejoins[0]["replan_latency_s"] is not None, rejoins
    # back on a new path through the gate, after one of its rejoins (at most 3; a rejoin that
    # finds the blocked vertices again is refused too: 1 in 10 runs needed a second one)
    assert any("1" in e["resumed_from"] for e in rejoins), rejoins
    assert "stranded" not in kinds, kinds
    assert vehicle["mode"] == "AUTO" and not vehicle["held"], vehicle
