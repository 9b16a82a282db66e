"""The live page's server side over real HTTP on loopback, without a browser: which paths need the
token, the page's security headers, the scene and the server-sent-event stream (a report viewer
here: no daemon needed), and the terminal view's screen."""

from __future__ import annotations

import asyncio
import contextlib
import json
import urllib.error
import urllib.request
from pathlib import Path

import aiohttp
import pytest
from daemon_rig import tiny_mission_file
from rich.console import Console

from gcs_planner.commands.watch import LiveState, render
from gcs_planner.daemon.api import ApiServer
from gcs_planner.daemon.live import page_url
from gcs_planner.daemon.report_view import ReportController
from gcs_planner.mission import load

TOKEN = "http-test-token"


def _get(url: str, token: str | None = None, method: str = "GET") -> tuple[int, dict, bytes]:
    req = urllib.request.Request(url, method=method, data=b"{}" if method == "POST" else None)
    if token is not None:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers), e.read()


def _report(mission) -> dict:
    wps = {
        v.sysid: [list(map(float, v.start_m)), [100.0, 100.0, 40.0], list(map(float, v.goal_m))]
        for v in mission.vehicles
    }
    return {
        "mission": mission.name,
        "arrival_time_s": 200.0,
        "vehicles": [
            {"name": v.name, "sysid": v.sysid, "waypoints_enu_m": wps[v.sysid],
             "cruise_speed_mps": 6.0, "length_m": 1000.0, "min_clearance_m": 9.0}
            for v in mission.vehicles
        ],
    }  # fmt: skip


@pytest.mark.timeout(30)
def test_live_paths_token_headers_and_stream(tmp_path: Path) -> None:
    mission = load(str(tiny_mission_file(tmp_path, keep_events=True)))

    async def main() -> None:
        server = ApiServer(
            ReportController(mission, _report(mission)), TOKEN, mission.origin, port=0
        )
        await server.start()
        try:
            url = server.url
            # the page's own files need no token, and carry a CSP that allows this server only
            for path in ("/live/", "/live/app.js", "/live/style.css"):
                code, headers, body = await asyncio.to_thread(_get, url + path)
                assert code == 200 and body, path
                assert b"http://" not in body and b"https://" not in body, path  # nothing remote
                assert "default-src 'none'" in headers["Content-Security-Policy"]
                assert "connect-src 'self'" in headers["Content-Security-Policy"]
            code, _, body = await asyncio.to_thread(_get, url + "/live/")
            assert b"app.js" in body and b"http" not in body.replace(b"http-equiv", b"")
            # every data path refuses without the token or with a wrong one
            for path, method in [
                ("/live/scene", "GET"),
                ("/live/stream", "GET"),
                ("/hold", "POST"),
                ("/status", "GET"),
                ("/nofly", "POST"),
            ]:
                assert (await asyncio.to_thread(_get, url + path, None, method))[0] == 401
                assert (await asyncio.to_thread(_get, url + path, "nope", method))[0] == 401
            code, _, body = await asyncio.to_thread(_get, url + "/live/scene", TOKEN)
            scene = json.loads(body) if code == 200 else {}
            # the stream: a snapshot first, as server-sent events
            async with aiohttp.ClientSession() as http:
                async with http.get(
                    url + "/live/stream", headers={"Authorization": f"Bearer {TOKEN}"}
                ) as resp:
                    assert resp.status == 200
                    assert resp.headers["Content-Type"].startswith("text/event-stream")
                    assert await resp.content.readline() == b"event: snapshot\n"
                    line = await resp.content.readline()
            assert line.startswith(b"data: ")
            snap = json.loads(line[6:])
            assert [v["sysid"] for v in snap["plan"]["vehicles"]] == [
                v.sysid for v in mission.vehicles
            ]
            assert snap["tick"]["phase"] == "report"
            # a report viewer changes nothing, with a clear error
            code, _, body = await asyncio.to_thread(_get, url + "/hold", TOKEN, "POST")
            assert code == 409 and b"report viewer" in body
        finally:
            await server.stop()
        assert scene.get("mode") == "report" and scene["scheduled"][0]["zone"]["name"] == "fire"
        assert len(scene["buildings"]) == len(mission.world.buildings)

    asyncio.run(main())
    assert page_url("http://127.0.0.1:1", "t0k") == "http://127.0.0.1:1/live/#token=t0k"


def test_watch_screen_shows_vehicles_events_and_a_lost_link() -> None:
    def veh(sysid, **kw):
        return {"sysid": sysid, "name": f"uav{sysid}", "p": [1.0, 2.0, 30.0], "hdg": 40.0,
                "mode": "AUTO", "armed": True, "conn": True, "rx_hz": 35.0, "batt_pct": 80,
                "seq": 3, "total": 9, "cruise_mps": 6.5, "eta_s": 101.5, "state": "flying",
                "held": False, "in_zone": False, **kw}  # fmt: skip

    tick = {"type": "tick", "t_s": 12.5, "phase": "flying", "arrival_s": 99.0,
            "vehicles": [veh(1), veh(2, conn=False, in_zone=True, batt_pct=12, eta_s=None)]}  # fmt: skip
    state = LiveState("small-city")
    state.apply(
        {"type": "snapshot", "plan": {"revision": 3}, "zones": {"zones": [{"name": "fire"}]},
         "events": [{"at_s": None, "kind": "connected", "vehicle": "uav1"}], "tick": tick}
    )  # fmt: skip
    state.apply(
        {"type": "event", "event": {"at_s": 10.0, "kind": "add_no_fly_zone", "zone": "fire",
         "affected": [1], "replan_latency_s": 0.8, "arrival_time_s": 99.0}}
    )  # fmt: skip
    console = Console(width=160, record=True)
    console.print(render(state))
    text = console.export_text()
    assert "uav1 (1)" in text and "3/9" in text and "LOST" in text and "IN NO-FLY ZONE" in text
    assert "replanned [1] in 0.80 s" in text and "plan rev 3" in text and "zones fire" in text
    assert "+2.5" in text and "12%" in text and "pre" in text  # ETA against the common arrival
    console = Console(width=160, record=True)
    console.print(render(LiveState(), "cannot reach the daemon"))
    assert "waiting for the daemon: cannot reach the daemon" in console.export_text()


def test_view_finds_the_reports_mission_and_refuses_bad_reports(tmp_path: Path) -> None:
    from gcs_planner.commands.view import load_report
    from gcs_planner.errors import GcsPlannerError

    (tmp_path / "report.json").write_text(json.dumps({"source": "small", "vehicles": []}))
    mission, doc = load_report(tmp_path, None)  # an embedded mission's name
    assert mission.name == "small-city" and doc["vehicles"] == []
    (tmp_path / "m.yaml").write_text(tiny_mission_file(tmp_path).read_text())
    (tmp_path / "report.json").write_text(json.dumps({"source": "m.yaml", "vehicles": []}))
    assert load_report(tmp_path / "report.json", None)[0].name == "small-city"  # beside it
    (tmp_path / "report.json").write_text("{not json")
    with pytest.raises(GcsPlannerError, match="is not JSON"):
        load_report(tmp_path, None)
    (tmp_path / "report.json").write_text(json.dumps({"vehicles": []}))
    with pytest.raises(GcsPlannerError, match="give --mission"):
        load_report(tmp_path, None)
    with pytest.raises(GcsPlannerError, match="cannot read"):
        load_report(tmp_path / "missing.json", None)


@pytest.mark.timeout(120)
def test_demo_open_prints_and_opens_a_live_page_address_that_works(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``gcs-planner demo --open``: the desktop's browser (here ``$BROWSER``, a command that notes
    the address it is given) is opened on the address the demo prints, and that address (token in
    the fragment) gets the page and, with its token, the live scene while the demo flies."""
    import sys
    import webbrowser

    from gcs_planner.commands.demo import run_demo

    opened = tmp_path / "opened.txt"
    script = tmp_path / "browser.py"
    script.write_text(f"import sys; open({str(opened)!r}, 'w').write(sys.argv[1])\n")
    monkeypatch.setenv("BROWSER", f"{sys.executable} {script} %s")
    monkeypatch.setattr(webbrowser, "_tryorder", None)  # read $BROWSER again
    monkeypatch.setattr(webbrowser, "_browsers", {})
    mission = load(str(tiny_mission_file(tmp_path)))

    async def main() -> tuple[int, int, dict]:
        demo = asyncio.create_task(
            run_demo(mission, out=tmp_path / "out", speedup=10.0, open_page=True, timeout_s=100)
        )
        try:
            while not opened.exists() or not opened.read_text():
                assert not demo.done(), demo.result()
                await asyncio.sleep(0.05)
            url = opened.read_text()
            page, token = url.split("#token=")
            code_page = (await asyncio.to_thread(_get, page))[0]
            code, _, body = await asyncio.to_thread(_get, page + "scene", token)
            return code_page, code, json.loads(body)
        finally:
            demo.cancel()  # the address works: the rest of the flight is another test's
            with contextlib.suppress(asyncio.CancelledError):
                await demo

    code_page, code_scene, scene = asyncio.run(main())
    assert code_page == 200 and code_scene == 200 and scene["mode"] == "live"
    printed = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("live view: ")]
    assert printed == [f"live view: {opened.read_text()}"]
    assert printed[0].startswith("live view: http://127.0.0.1:") and "/live/#token=" in printed[0]
