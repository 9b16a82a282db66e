"""A zone dropped over a vehicle's goal (real UDP, ``vehicles-sim``): no path can end there, so
its replan fails and it holds. That failure is journalled and retried, also by a daemon
restarted after a SIGKILL; after three failed attempts the vehicle is stranded (a
``stranded`` event, its state says so) and ``run --exit-when-done`` ends with exit code 1
and a report naming the vehicle and why, instead of waiting for ever. And once the operator
removes the zone, the retry succeeds: the held vehicle is planned from where it holds and
arrives."""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from daemon_rig import daemon_with_sim, tiny_mission_file

from gcs_planner.mission import load
from gcs_planner.world.model import NoFlyZone

pytestmark = pytest.mark.integration
SPEEDUP = 30.0
BLOCKED = 3  # uav3: the zone goes over its goal


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _popen(args: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", *args],
        stdout=open(log, "a"),  # noqa: SIM115
        stderr=subprocess.STDOUT,
        start_new_session=True,  # its own process group: the test can always end it all
    )


def _end(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)


def _daemon(mission: Path, port: int, state: Path, log: Path, *extra: str) -> subprocess.Popen:
    return _popen(
        [
            "gcs_planner.cli",
            "-v",
            "run",
            str(mission),
            "--link",
            f"udpin:127.0.0.1:{port}",
            "--launch",
            "--planner-thread",
            "--state-dir",
            str(state),
            "--api-port",
            "0",
            "--time-scale",
            str(SPEEDUP),
            "--report",
            str(state / "report.json"),
            *extra,
        ],
        log,
    )


def _api(state: Path, path: str, method: str = "GET", body: Any = None) -> tuple[int, Any]:
    url = json.loads((state / "api.json").read_text())["url"]
    token = (state / "api-token").read_text().strip()
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url + path, method=method, data=data)
    req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null")


def _poll(what: str, fn: Any, proc: subprocess.Popen, log: Path, timeout_s: float = 60) -> Any:
    """Until ``fn()`` answers something true (another process's API: nothing local to await)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        assert proc.poll() is None, f"daemon exited waiting for {what}:\n{log.read_text()[-3000:]}"
        try:
            got = fn()
        except (OSError, ValueError, KeyError, urllib.error.URLError):
            got = None
        if got:
            return got
        time.sleep(0.1)
    raise AssertionError(f"never {what}:\n" + log.read_text()[-3000:])


def _open_field(tmp_path: Path) -> Path:
    """The tiny mission without its city: what is tested is the replan's failure and its retries
    across a restart, not buildings, and the flown-safety check ``--exit-when-done`` runs at the
    end is then quick (over the city it takes most of a minute on a loaded machine)."""
    path = tiny_mission_file(tmp_path)
    txt = re.sub(r"\n  city:\n(    .*\n)+", "\n", path.read_text())
    assert "city:" not in txt
    path.write_text(txt)
    return path


def _events(state: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in (state / "events.jsonl").read_text().splitlines() if x]


@pytest.mark.timeout(120)
def test_a_vehicle_whose_goal_a_zone_covers_is_stranded_loudly_across_a_sigkill(
    tmp_path: Path,
) -> None:
    mission_path = _open_field(tmp_path)
    goal = load(str(mission_path)).vehicle(BLOCKED).goal_m
    port = _free_udp_port()
    state, log = tmp_path / "state", tmp_path / "daemon.log"
    ports = tmp_path / "sim-ports.json"
    sim = _popen(
        [
            "vehicles_sim.cli",
            str(mission_path),
            "--gcs",
            f"127.0.0.1:{port}",
            "--base-port",
            "0",
            "--speedup",
            str(SPEEDUP),
            "--fence-action",
            "brake",
            "--ports-file",
            str(ports),
        ],
        tmp_path / "sim.log",
    )
    first = second = None
    try:
        first = _daemon(mission_path, port, state, log)

        def flying() -> bool:
            st = _api(state, "/status")[1]
            return st["phase"] == "flying" and st["mission_time_s"] > 30.0

        _poll("flying", flying, first, log)
        zone = {"name": "over-goal", "circle": {"center_m": list(goal[:2]), "radius_m": 25.0}}
        code, out = _api(state, "/nofly", "POST", zone)
        assert code == 202, out

        def failed() -> Any:
            ev = _api(state, out["status_url"])[1]
            return ev if ev["state"] == "failed" else None

        ev = _poll("the replan failed", failed, first, log)
        assert BLOCKED in ev["result"]["affected"] and "goal" in ev["result"]["error"], ev
        assert ev["result"]["retry"]["attempts"] == 1, ev  # and journalled to be retried
        os.killpg(first.pid, signal.SIGKILL)
        first.wait(10)
        mark = len(_events(state))
        second = _daemon(mission_path, port, state, log, "--exit-when-done")
        second.wait(90)  # was: never, the vehicle held for ever with nobody trying
        assert second.returncode == 1, log.read_text()[-3000:]
    finally:
        for p in (first, second, sim):
            if p is not None:
                _end(p)
    report = json.loads((state / "report.json").read_text())
    v = {x["sysid"]: x for x in report["vehicles"]}
    assert all(v[s]["arrived"] for s in v if s != BLOCKED), report["vehicles"]
    assert not v[BLOCKED]["arrived"] and not v[BLOCKED]["entered_no_fly_zone"]
    nf = report["not_finished"]
    assert [(x["sysid"], x["stranded"], x["held"]) for x in nf] == [(BLOCKED, True, True)], nf
    assert "over-goal" in nf[0]["reason"] and "goal" in nf[0]["reason"], nf
    # the restarted daemon retried it (the journal carried the failure) before giving up
    after = _events(state)[mark:]
    retries = [e for e in after if e["kind"] == "retry_replan"]
    assert retries and all("error" in e for e in retries), after
    assert retries[-1]["retry"]["attempts"] >= 3 and retries[-1]["retry"]["stranded"]
    assert [e["affected"] for e in after if e["kind"] == "stranded"] == [[BLOCKED]]
    assert "over-goal" in {
        z["name"] for z in json.loads((state / "state.json").read_text())["zones"]
    }
    assert "CANNOT FINISH" in log.read_text()


@pytest.mark.timeout(120)
def test_once_the_zone_is_removed_the_retry_plans_the_held_vehicle_and_it_arrives(
    tmp_path: Path,
) -> None:
    mission = load(str(tiny_mission_file(tmp_path)))
    goal = mission.vehicle(BLOCKED).goal_m

    async def main() -> tuple[dict[str, Any], dict[str, Any], str]:
        async with daemon_with_sim(mission, tmp_path, speedup=SPEEDUP) as (orch, sim, serving):
            while orch.phase != "flying" or orch.mission_time_s() < 30.0:
                assert not serving.done(), serving.result()
                await asyncio.sleep(0.05)
            zone = NoFlyZone("over-goal", center_m=np.asarray(goal[:2]), radius_m=25.0)
            failed = await orch.add_zone(zone)
            held_state = orch.vehicles[BLOCKED].describe()
            assert held_state["held"] and "replan failed" in held_state["state"], held_state
            await orch.wait_event(orch.submit_remove_zone("over-goal") or "")
            report = await asyncio.wait_for(serving, 60)
            return failed, report, str(held_state["state"])

    failed, report, held_state = asyncio.run(main())
    assert "error" in failed["result"] and "goal" in failed["result"]["error"], failed
    v = {x["sysid"]: x for x in report["vehicles"]}
    assert all(x["arrived"] for x in v.values()), report["vehicles"]
    assert report["not_finished"] == []
    kinds = [e["kind"] for e in report["events"]]
    assert "replan_retry_succeeded" in kinds and "stranded" not in kinds, kinds
    ok = [e for e in report["events"] if e["kind"] == "retry_replan" and "error" not in e]
    assert ok and BLOCKED in ok[-1]["affected"], ok
