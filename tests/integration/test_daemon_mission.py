"""The daemon end to end over real UDP on loopback, with ``vehicles-sim`` as its own process.

Planner settings are tiny and the simulation fast, so each test takes seconds. Covered: the full
mission with a pop-up zone (replan, re-upload, arrival together, nobody in the zone); 20 % loss
both ways (every upload verified); garbage bytes and unknown system ids on the GCS port; a
simulator that stops answering mid-upload and comes back; a daemon killed mid-flight and
restarted from its journal; the API refusing requests without the token.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from daemon_rig import api_call, stop_process, tiny_mission_file

from gcs_planner.daemon.link import mavlink2
from gcs_planner.daemon.orchestrator import DaemonConfig, Orchestrator
from gcs_planner.daemon.planner_pool import plan_job
from gcs_planner.daemon.progress import walk_along
from gcs_planner.mission import load
from gcs_planner.mission.model import Mission, ScheduledEvent
from gcs_planner.planning.result import Plan
from gcs_planner.world.model import NoFlyZone

SPEEDUP = 15.0


@contextlib.contextmanager
def sim_process(
    mission: Path,
    gcs_port: int,
    tmp_path: Path,
    *,
    speedup: float = SPEEDUP,
    loss: float = 0.0,
    name: str = "sim",
):
    ports = tmp_path / f"{name}-ports.json"
    log = open(tmp_path / f"{name}.log", "w")  # noqa: SIM115
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "vehicles_sim.cli",
            str(mission),
            "--gcs",
            f"127.0.0.1:{gcs_port}",
            "--base-port",
            "0",
            "--speedup",
            str(speedup),
            "--loss",
            str(loss),
            "--seed",
            "3",
            "--fence-action",
            "brake",
            "--ports-file",
            str(ports),
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    try:
        end = time.monotonic() + 20
        while not ports.exists():
            assert proc.poll() is None, (tmp_path / f"{name}.log").read_text()
            assert time.monotonic() < end, "simulator did not start"
            time.sleep(0.05)
        yield proc
    finally:
        stop_process(proc)
        log.close()


@pytest.fixture(scope="module")
def tiny_planned(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Mission, Plan]:
    """The tiny mission's file, the mission and its plan at its own seed, planned once for the
    tests that hand the daemon a plan (what they test starts after planning); read-only."""
    path = tiny_mission_file(tmp_path_factory.mktemp("tiny"))
    mission = load(str(path))
    return path, mission, plan_job(mission, mission.planner.seed)


def zone_on_path(
    plan, sysid: int, fraction: float, radius_m: float, name: str = "popup"
) -> NoFlyZone:
    vp = plan.vehicle(sysid)
    w = np.asarray(vp.waypoints_m, dtype=float)
    centre = walk_along(w, fraction * vp.length_m)[0]
    return NoFlyZone(name, center_m=centre[:2], radius_m=radius_m, floor_m=0.0, ceiling_m=400.0)


def daemon_config(tmp_path: Path, **kw) -> DaemonConfig:
    base = dict(
        links=["udpin:127.0.0.1:0"],
        api_port=0,
        state_dir=tmp_path / "state",
        time_scale=SPEEDUP,
        planner="thread",
        fresh=True,
        wait_vehicles_s=20.0,
        lost_after_s=2.0,
    )
    base.update(kw)
    return DaemonConfig(**base)


def check_all_verified(orch: Orchestrator) -> None:
    for vc in orch.vehicles.values():
        checks = vc.verified_by_id + vc.verified_by_download
        assert checks == vc.uploads + vc.fence_uploads, (vc.vehicle.name, checks, vc.uploads)


@pytest.mark.timeout(150)
def test_full_mission_popup_zone_replan_and_arrival_together(
    tmp_path: Path, tiny_planned: tuple[Path, Mission, Plan]
) -> None:
    path, mission, plan = tiny_planned

    async def main() -> dict:
        zone = zone_on_path(plan, 1, 0.55, 35.0)
        m = replace(mission, events=(ScheduledEvent(35.0, "add_no_fly_zone", zone),))
        orch = Orchestrator(m, daemon_config(tmp_path, launch=True, exit_when_done=True, plan=plan))
        await orch.start()
        with sim_process(path, orch.gcs_port, tmp_path):
            report = await asyncio.wait_for(orch.serve(), 120)
        check_all_verified(orch)
        return report

    report = asyncio.run(main())
    vehicles = {v["sysid"]: v for v in report["vehicles"]}
    assert all(v["arrived"] for v in vehicles.values()), report
    assert not any(v["entered_no_fly_zone"] for v in vehicles.values()), report
    replans = [e for e in report["events"] if e["kind"] == "add_no_fly_zone"]
    assert len(replans) == 1 and 1 in replans[0]["affected"], replans
    assert replans[0]["uploads_ok"]["1"] is True
    # a vehicle refused its way back by the gate (a held one may rest where its leg onto its
    # path is not clear of the others) is replanned from where it holds, and that rejoin may
    # move uav1 again (replanned with it, or re-coordinated with a new path: a new arrival time
    # it meets only with a loiter): each extra replan of uav1 is such a rejoin, one upload
    # each, and no refusal is an error the gate caught
    refused = replans[0].get("refused", {})
    assert not any(re.match(r"[A-Za-z]+Error: ", why) for why in refused.values()), replans
    rejoins = [e for e in report["events"] if e["kind"] == "rejoin"]
    assert all("error" not in e for e in rejoins), rejoins
    moved = sum(
        1 for e in rejoins if 1 in e.get("affected", []) or 1 in e.get("recoordinated_paths", [])
    )
    assert 1 <= vehicles[1]["replans"] <= 1 + moved, report["events"]
    assert vehicles[1]["uploads"] == 1 + vehicles[1]["replans"], report["events"]
    arrivals = [v["arrival_time_s"] for v in vehicles.values()]
    assert max(arrivals) - min(arrivals) < 20.0, arrivals  # one common arrival time (sim s)
    # the last plan's arrival: a rejoin's plan comes in later by the time its vehicles held
    planned = [e for e in (*replans, *rejoins) if "arrival_time_s" in e][-1]["arrival_time_s"]
    assert all(abs(a - planned) < 25.0 for a in arrivals), (arrivals, planned)


@pytest.mark.timeout(90)
def test_lossy_link_garbage_and_unknown_systems_still_upload_verified(
    tmp_path: Path, tiny_planned: tuple[Path, Mission, Plan]
) -> None:
    path, mission, plan = tiny_planned

    async def main() -> None:
        zone = NoFlyZone(
            "z",
            polygon_m=np.array([[1050.0, 50], [1090, 50], [1090, 90], [1050, 90]]),
            floor_m=0,
            ceiling_m=200,
        )
        m = mission.with_world(mission.world.with_no_fly_zone(zone))
        orch = Orchestrator(m, daemon_config(tmp_path, plan=plan, lost_after_s=5.0))
        await orch.start()
        rogue = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rogue_mav = mavlink2.MAVLink(None, srcSystem=77, srcComponent=1)
        stop = asyncio.Event()

        async def pester() -> None:  # garbage and a vehicle nobody asked for, all the while
            rng = np.random.default_rng(5)
            while not stop.is_set():
                rogue.sendto(
                    bytes(rng.integers(0, 256, 300, dtype=np.uint8)), ("127.0.0.1", orch.gcs_port)
                )
                rogue.sendto(
                    b"\xfd\x09\x00\x00\x00\x01\x01\x00\x00\x00" + b"\xff" * 7,
                    ("127.0.0.1", orch.gcs_port),
                )
                rogue.sendto(
                    mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3).pack(rogue_mav),
                    ("127.0.0.1", orch.gcs_port),
                )
                await asyncio.sleep(0.05)

        task = asyncio.create_task(pester())
        try:
            with sim_process(path, orch.gcs_port, tmp_path, loss=0.2):
                serving = asyncio.create_task(orch.serve())
                end = time.monotonic() + 60
                while orch.phase != "ready" and time.monotonic() < end and not serving.done():
                    await asyncio.sleep(0.1)
                assert orch.phase == "ready", orch.status()
                for vc in orch.vehicles.values():
                    assert vc.mission is not None and vc.uploads == 1
                    assert vc.fence_uploads == 1 and vc.fence_items and len(vc.fence_items) == 4
                    # what the vehicle holds, downloaded again through the lossy link, is ours
                    got = await vc.download()
                    assert len(got) == len(vc.mission.items)
                check_all_verified(orch)
                assert 77 not in orch.registry.tracks and orch.registry.unknown_messages > 0
                assert sum(s["rx_bad"] for s in orch.hub.stats().values()) > 0
                orch.stop()
                await asyncio.wait_for(serving, 20)
        finally:
            stop.set()
            await task
            rogue.close()

    asyncio.run(main())


@pytest.mark.timeout(90)
def test_vehicles_that_stop_answering_mid_upload_are_uploaded_when_back(
    tmp_path: Path, tiny_planned: tuple[Path, Mission, Plan]
) -> None:
    path, mission, plan = tiny_planned

    async def main() -> None:
        orch = Orchestrator(mission, daemon_config(tmp_path, plan=plan, upload_attempts=4))
        await orch.start()
        with sim_process(path, orch.gcs_port, tmp_path) as proc:
            frozen: list[float] = []

            def on_msg(msg) -> None:  # freeze the simulator once vehicle 2 asks for item 2
                if (
                    not frozen
                    and msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST")
                    and msg.seq >= 2
                    and getattr(msg, "mission_type", 0) == 0
                ):
                    os.kill(proc.pid, signal.SIGSTOP)
                    frozen.append(time.monotonic())
                    asyncio.get_running_loop().call_later(8.0, os.kill, proc.pid, signal.SIGCONT)

            orch.registry.subscribe(2, on_msg)
            serving = asyncio.create_task(orch.serve())
            end = time.monotonic() + 60
            while orch.phase != "ready" and time.monotonic() < end and not serving.done():
                await asyncio.sleep(0.1)
            assert frozen, "the upload was never interrupted"
            assert orch.phase == "ready", orch.status()
            vc = orch.vehicles[2]
            assert vc.upload_failures >= 1 and vc.uploads == 1 and vc.mission is not None
            assert vc.track.losses >= 1  # it was lost (no heartbeat) and came back
            check_all_verified(orch)
            orch.stop()
            await asyncio.wait_for(serving, 20)

    asyncio.run(main())


def _daemon(path: Path, port: int, state: Path, log: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "-v",
            "run",
            str(path),
            "--link",
            f"udpin:127.0.0.1:{port}",
            "--launch",
            "--state-dir",
            str(state),
            "--api-port",
            "0",
            "--time-scale",
            str(SPEEDUP),
            "--exit-when-done",
            "--planner-thread",
            "--report",
            str(state.parent / "report.json"),
        ],
        stdout=open(log, "a"),
        stderr=subprocess.STDOUT,
    )  # noqa: SIM115


def _wait_api(
    state: Path, proc: subprocess.Popen, log: Path, timeout_s: float = 40
) -> tuple[str, str]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        assert proc.poll() is None, log.read_text()[-3000:]
        try:
            url = json.loads((state / "api.json").read_text())["url"]
            token = (state / "api-token").read_text().strip()
            if api_call(url, token, "/status")[0] == 200:
                return url, token
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.2)
    raise AssertionError("daemon API never came up:\n" + log.read_text()[-3000:])


@pytest.mark.timeout(150)
def test_daemon_killed_mid_flight_resumes_from_its_journal(
    tmp_path: Path, free_udp_port: Callable[[], int]
) -> None:
    path = tiny_mission_file(tmp_path)
    state, log = tmp_path / "state", tmp_path / "daemon.log"
    port = free_udp_port()
    with sim_process(path, port, tmp_path):
        first = _daemon(path, port, state, log)
        try:
            url, token = _wait_api(state, first, log)
            assert (
                api_call(url, None, "/status")[0] == 401
                and api_call(url, "x" + token, "/status")[0] == 401
            )
            end = time.monotonic() + 60
            st = {}
            while time.monotonic() < end:
                st = api_call(url, token, "/status")[1]
                if st["launched"] and st["mission_time_s"] > 60:
                    break
                time.sleep(0.2)
            assert st.get("launched"), st
            code, _ = api_call(
                url,
                token,
                "/nofly",
                "POST",
                {
                    "name": "keep",
                    "circle": {"center_m": [1080, 40], "radius_m": 10},
                    "ceiling_m": 100,
                },
            )
            assert code == 202  # accepted and journalled: killed now, the restart completes it
            seq_before = {
                v["sysid"]: v["current_seq"] for v in api_call(url, token, "/status")[1]["vehicles"]
            }
        finally:
            first.kill()  # no clean shutdown: the journal must already hold everything
            first.wait(10)
        assert (state / "state.json").exists()
        second = _daemon(path, port, state, log)
        try:
            url, token = _wait_api(state, second, log)
            second.wait(120)
        finally:
            if second.poll() is None:
                second.kill()
                second.wait(10)
    assert second.returncode == 0, log.read_text()[-3000:]
    report = json.loads((tmp_path / "report.json").read_text())
    text = log.read_text()
    assert "resumed from" in text
    for v in report["vehicles"]:
        assert v["arrived"], report
        assert v["uploads"] == 1, v  # the restarted daemon found its mission on board: no re-upload
        # the report covers the flight before the kill too (tracks kept in the state dir): the
        # whole planned path was flown, not only the part after mission time 60 s
        assert v["flown_length_m"] >= 0.9 * v["path_length_m"], v
    journal = json.loads((state / "state.json").read_text())
    assert [z["name"] for z in journal["zones"]] == ["keep"]
    assert all(s >= 1 for s in seq_before.values())


def _brake_while_no_daemon(port: int, sysid: int, timeout_s: float = 10.0) -> None:
    """With the daemon dead, another ground station on its port switches ``sysid`` to BRAKE
    (ArduCopter custom mode 17), confirmed by the vehicle's heartbeat."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(0.2)
    gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    end = time.monotonic() + timeout_s
    try:
        while True:
            assert time.monotonic() < end, "the vehicle never showed BRAKE"
            try:
                data, addr = sock.recvfrom(65536)
            except TimeoutError:
                continue
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() != "HEARTBEAT" or msg.get_srcSystem() != sysid:
                    continue
                if msg.custom_mode == 17:
                    return
                cmd = mavlink2.MAVLink_command_long_message(sysid, 1, 176, 0, 1, 17, 0, 0, 0, 0, 0)
                sock.sendto(cmd.pack(gcs), addr)
    finally:
        sock.close()


@pytest.mark.timeout(180)
def test_a_vehicle_found_braked_after_a_restart_is_held_and_resumed_through_its_gate(
    tmp_path: Path, free_udp_port: Callable[[], int]
) -> None:
    """SIGKILL mid-flight, nothing pending; while no daemon runs, uav1 is put in BRAKE. The
    restarted daemon takes it for held (never for one flying its mission), brings it back to
    its verified mission through its resume gate, and the team arrives."""
    path = tiny_mission_file(tmp_path)
    state, log = tmp_path / "state", tmp_path / "daemon.log"
    port = free_udp_port()
    with sim_process(path, port, tmp_path):
        first = _daemon(path, port, state, log)
        try:
            url, token = _wait_api(state, first, log)
            end = time.monotonic() + 60
            while True:  # airborne, well into its mission
                st = api_call(url, token, "/status")[1]
                v1 = {v["sysid"]: v for v in st["vehicles"]}[1]
                if st["launched"] and st["mission_time_s"] > 40 and v1["current_seq"] >= 2:
                    break
                assert time.monotonic() < end, st
                time.sleep(0.2)
        finally:
            first.kill()
            first.wait(10)
        assert json.loads((state / "state.json").read_text())["pending"] == []
        _brake_while_no_daemon(port, 1)
        second = _daemon(path, port, state, log)
        try:
            url, token = _wait_api(state, second, log)
            second.wait(150)
        finally:
            if second.poll() is None:
                second.kill()
                second.wait(10)
    text = log.read_text()
    assert second.returncode == 0, text[-3000:]
    assert "uav1 is holding (BRAKE) as the previous run left it" in text, text[-3000:]
    assert "vehicle uav1 resumes its verified mission through its gate" in text, text[-3000:]
    report = json.loads((tmp_path / "report.json").read_text())
    assert all(v["arrived"] for v in report["vehicles"]), report
    assert report["flown_safety"]["ok"], report["flown_safety"]


def _follow(url: str, token: str, accepted: dict, timeout_s: float = 30.0) -> dict:
    end = time.monotonic() + timeout_s
    while True:
        ev = api_call(url, token, accepted["status_url"])[1]
        if ev["state"] in ("done", "failed"):
            return ev
        assert time.monotonic() < end, ev
        time.sleep(0.05)


@pytest.mark.timeout(180)
def test_daemon_killed_during_an_operator_replan_redoes_it_and_keeps_the_operators_hold(
    tmp_path: Path, free_udp_port: Callable[[], int]
) -> None:
    """SIGKILL while ``POST /replan`` holds the team (its vehicles stopped, the replan not done),
    with uav2 held by the operator: the journal holds the replan as an intent and the operator's
    hold; the restarted daemon redoes the replan and resumes the vehicles it held, but uav2 stays
    in its hold (its new mission on board) until the operator resumes it; then the team arrives
    and nothing is left pending."""
    path = tiny_mission_file(tmp_path)
    state, log = tmp_path / "state", tmp_path / "daemon.log"
    port = free_udp_port()
    with sim_process(path, port, tmp_path):
        first = _daemon(path, port, state, log)
        try:
            url, token = _wait_api(state, first, log)
            end = time.monotonic() + 60
            while not api_call(url, token, "/status")[1]["launched"]:
                assert time.monotonic() < end, "never launched"
                time.sleep(0.1)
            body = {"name": "far", "circle": {"center_m": [1080, 40], "radius_m": 10}}
            assert api_call(url, token, "/nofly", "POST", body)[0] == 202  # a zone to replan around
            code, accepted = api_call(url, token, "/hold", "POST", {"sysid": 2})
            assert code == 202
            assert _follow(url, token, accepted)["result"]["held"] == [2]
            code, accepted = api_call(url, token, "/replan", "POST")
            assert code == 202
            end = time.monotonic() + 30
            while True:  # until the replan has stopped another vehicle, then kill -9 at once
                vehicles = api_call(url, token, "/status")[1]["vehicles"]
                if any(v["held"] for v in vehicles if v["sysid"] != 2):
                    break
                ev = api_call(url, token, accepted["status_url"])[1]
                assert ev["state"] in ("queued", "running"), ev
                assert time.monotonic() < end, "the replan never held a vehicle"
                time.sleep(0.02)
        finally:
            first.kill()  # no clean shutdown
            first.wait(10)
        killed = json.loads((state / "state.json").read_text())
        intents = [(p["kind"], p.get("reason")) for p in killed["pending"]]
        assert ("replan", "operator") in intents, killed["pending"]
        assert killed["operator_held"] == [2]
        second = _daemon(path, port, state, log)
        try:
            url, token = _wait_api(state, second, log)
            end = time.monotonic() + 60
            while True:  # until the replan is redone and the others fly on (heartbeats say so)
                st = api_call(url, token, "/status")[1]
                v = {x["sysid"]: x for x in st["vehicles"]}
                redone = any(
                    e["kind"] == "replan" and e.get("source") == "journal" for e in st["events"]
                )
                flying = all(v[s]["mode"] == "AUTO" and not v[s]["held"] for s in (1, 3))
                if redone and not st["pending"] and flying:
                    break
                assert time.monotonic() < end, (st["pending"], v)
                time.sleep(0.1)
            assert v[2]["operator_held"] and v[2]["held"] and v[2]["mode"] == "BRAKE", v[2]
            code, accepted = api_call(url, token, "/resume", "POST", {"sysid": 2})
            assert code == 202
            assert _follow(url, token, accepted)["result"]["resumed"] == [2]
            second.wait(120)
        finally:
            if second.poll() is None:
                second.kill()
                second.wait(10)
    assert second.returncode == 0, log.read_text()[-3000:]
    text = log.read_text()
    assert "completing replan (operator)" in text, text[-3000:]
    report = json.loads((tmp_path / "report.json").read_text())
    assert all(v["arrived"] for v in report["vehicles"]), report
    assert not any(v["entered_no_fly_zone"] for v in report["vehicles"]), report
    redone = [e for e in report["events"] if e["kind"] == "replan" and e["source"] == "journal"]
    assert len(redone) == 1 and sorted(redone[0]["affected"]) == [1, 2, 3], redone
    assert json.loads((state / "state.json").read_text())["pending"] == []
