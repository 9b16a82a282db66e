"""The client commands (status, nofly add/list/remove, hold) against a real control API on loopback:
a person gets aligned tables, ``--json`` gets the daemon's answer verbatim.

The controller behind the API answers with the shapes the daemon's Controller returns (zones through
the journal's zone_to_json, accepted operations as events whose results are replan records with
affected sysids and latency)."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs_planner.cli import main
from gcs_planner.daemon.api import ApiServer
from gcs_planner.daemon.journal import zone_to_json
from gcs_planner.world.geodesy import Origin
from gcs_planner.world.model import NoFlyZone

ORIGIN = Origin(47.397742, 8.545594, 488.0)
pytestmark = pytest.mark.timeout(60)


class ScriptedController:
    """Answers like the daemon's Controller; ``replan`` is the record the next add_zone returns."""

    def __init__(self) -> None:
        self.zones: list[tuple[NoFlyZone, float]] = [
            (NoFlyZone(center_m=np.array([120.0, -40.0]), radius_m=80.0, name="fire"), 12.5)
        ]
        self.replan: dict[str, Any] = {"affected": [2, 1], "replan_latency_s": 0.8123}
        self.events: dict[str, dict[str, Any]] = {}  # what GET /events/{id} answers
        self.asked: list[tuple[str, int | None]] = []  # hold/resume requests, in order

    def status(self) -> dict[str, Any]:
        vehicle = {
            "name": "uav1",
            "sysid": 1,
            "connected": True,
            "mode": "AUTO",
            "armed": True,
            "current_seq": 4,
            "position_enu_m": [10.04, -3.5, 30.0],
            "uploads": 1,
            "replans": 0,
            "state": "flying",
        }
        lost = {"name": "uav2", "sysid": 2, "connected": False, "position_enu_m": None}
        return {
            "mission": "small-city",
            "phase": "flying",
            "plan_revision": 2,
            "mission_time_s": 41.234,
            "zones": [z.name for z, _ in self.zones],
            "vehicles": [vehicle, lost],
        }

    def plan_json(self) -> dict[str, Any]:
        return {"revision": 0, "plan": None}

    def zones_json(self) -> list[dict[str, Any]]:
        return [{**zone_to_json(z), "since_s": t} for z, t in self.zones]

    def next_zone_name(self) -> str:
        return f"zone-{len(self.zones) + 1}"

    def _event(self, kind: str, result: dict[str, Any]) -> str:
        i = str(len(self.events) + 1)
        state = "failed" if result.get("error") else "done"
        self.events[i] = {"id": i, "kind": kind, "state": state, "result": result}
        return i

    def submit_zone(self, zone: NoFlyZone) -> str:
        self.zones.append((zone, 50.0))
        result = {"at_s": 50.0, "kind": "add_no_fly_zone", "zone": zone.name, **self.replan}
        return self._event("add_no_fly_zone", result)

    def submit_remove_zone(self, name: str) -> str | None:
        n = len(self.zones)
        self.zones = [(z, t) for z, t in self.zones if z.name != name]
        return self._event("remove_no_fly_zone", {}) if len(self.zones) < n else None

    def submit_replan(self) -> str:
        return self._event("replan", {"ignored": "no zones to replan around"})

    def event_json(self, event_id: str) -> dict[str, Any] | None:
        return self.events.get(event_id)

    def submit_hold(self, sysid: int | None) -> str:
        self.asked.append(("hold", sysid))
        return self._event(
            "hold",
            {
                "scope": "team",
                "sysid": sysid,
                "held": [1],
                "deferred": {"3": "not connected: it is told to hold when its link is back"},
                "failed": [2],
                "reasons": {"2": "not confirmed: its heartbeat still says AUTO"},
                "journalled": True,
                "error": "uav2: not confirmed: its heartbeat still says AUTO",
            },
        )

    def submit_resume(self, sysid: int | None) -> str:
        self.asked.append(("resume", sysid))
        out = [1, 2] if sysid is None else [sysid]
        return self._event(
            "resume",
            {"scope": "team", "sysid": sysid, "resumed": out, "deferred": {}, "failed": [],
             "reasons": {}, "journalled": True},
        )  # fmt: skip


@pytest.fixture
def cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> Callable[..., tuple[int, str]]:
    """``cli(*args)`` runs ``gcs-planner ARGS --api URL --token-file F`` against the API; returns
    (exit code, stdout)."""
    ctl = ScriptedController()
    token = tmp_path / "token"
    token.write_text("s3cret\n", encoding="utf-8")
    loop = asyncio.new_event_loop()
    server = ApiServer(ctl, "s3cret", ORIGIN, port=0)  # type: ignore[arg-type]
    loop.run_until_complete(server.start())

    def run(*args: str, replan: dict[str, Any] | None = None) -> tuple[int, str]:
        if replan is not None:
            ctl.replan = replan
        argv = [*args, "--api", server.url, "--token-file", str(token)]
        capsys.readouterr()
        rc = loop.run_until_complete(loop.run_in_executor(None, main, argv))
        return rc, capsys.readouterr().out

    try:
        yield run  # type: ignore[misc]
    finally:
        loop.run_until_complete(server.stop())
        loop.close()


def test_status_is_a_table(cli: Callable[..., tuple[int, str]]) -> None:
    rc, out = cli("status")
    lines = out.splitlines()
    assert rc == 0
    assert lines[0] == (
        "mission small-city  phase flying  plan revision 2  mission time 41.2 s  zones fire"
    )
    assert lines[1].split() == [
        "vehicle", "sysid", "link", "mode", "armed", "seq",
        "east", "m", "north", "m", "up", "m", "uploads", "replans", "rtt", "ms", "loss", "dn/up",
        "state",
    ]  # fmt: skip
    assert lines[2].split() == ["uav1", "1", "up", "AUTO", "yes", "4"] + [
        "10.0", "-3.5", "30.0", "1", "0", "-", "-/-", "flying",
    ]  # fmt: skip
    assert lines[3].split()[:4] == ["uav2", "2", "LOST", "-"] and "None" not in out
    for col in ("sysid", "north m", "replans"):  # numbers right-aligned under their header
        end = lines[1].index(col) + len(col)
        assert all(line[end - 1].isdigit() or line[end - 1] == "-" for line in lines[2:]), col


def test_nofly_list_says_unlimited_not_none(cli: Callable[..., tuple[int, str]]) -> None:
    rc, out = cli("nofly", "list")
    assert rc == 0 and "None" not in out
    head, row = out.splitlines()
    assert head.split()[:2] == ["zone", "shape"]
    assert row.split() == [
        "fire", "circle", "r", "80", "m", "at", "E", "120", "N", "-40", "0", "unlimited", "12.5",
    ]  # fmt: skip
    rc, raw = cli("nofly", "list", "--json")
    assert json.loads(raw)["zones"][0]["ceiling_m"] is None


def test_nofly_add_says_what_the_daemon_did(cli: Callable[..., tuple[int, str]]) -> None:
    add = ("nofly", "add", "--circle", "47.3985,8.5460,50", "--ceiling", "120", "--name", "smoke")
    rc, out = cli(*add)
    assert rc == 0 and "{" not in out
    table_head, row, said = out.splitlines()
    assert row.split()[0] == "smoke" and row.split()[-2:] == ["0", "120"]
    assert said == "replanned sysid 2, 1 in 0.81 s"
    rc, out = cli(*add[:-1], "calm", replan={"affected": [], "replan_latency_s": None})
    assert out.splitlines()[-1].startswith("the zone crosses no remaining path")
    rc, out = cli(*add[:-1], "bad", replan={"affected": [1], "error": "no path"})
    assert rc == 1 and "replanning FAILED: no path" in out
    rc, raw = cli(*add[:-1], "raw", "--json", replan={"affected": [3], "replan_latency_s": 1})
    assert json.loads(raw)["result"]["affected"] == [3]


def test_nofly_remove_and_hold(cli: Callable[..., tuple[int, str]]) -> None:
    assert cli("nofly", "remove", "fire") == (0, "removed zone fire\n")
    rc, out = cli("hold")
    assert rc == 1  # a vehicle did not confirm: an error, not a silent 0
    assert [line.split()[:3] for line in out.splitlines()] == [
        ["sysid", "result"],
        ["1", "holding", "(confirmed)"],
        ["2", "FAILED:", "not"],
        ["3", "later:", "not"],
    ]
    assert "heartbeat still says AUTO" in out and "when its link is back" in out
    rc, out = cli("hold", "--resume")
    assert rc == 0 and [line.split()[1] for line in out.splitlines()[1:]] == ["resumed"] * 2
    rc, out = cli("resume", "--sysid", "2")
    assert rc == 0 and [line.split()[0] for line in out.splitlines()[1:]] == ["2"]
    rc, raw = cli("hold", "--json", "--sysid", "1")
    ev = json.loads(raw)
    assert ev["state"] == "failed" and ev["result"]["failed"] == [2]
    rc, out = cli("hold", "--no-wait")
    assert rc == 0 and out.startswith("accepted as event")
