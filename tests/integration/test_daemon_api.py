"""The control API over real HTTP on loopback: token required, every input validated at the edge,
work answered at once (202 + an event), the OpenAPI description true to the codes, CLI client."""

from __future__ import annotations

import argparse
import asyncio
import json
import threading
import urllib.error
import urllib.request
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings

from gcs_planner.commands import nofly
from gcs_planner.daemon.api import MAX_BODY_BYTES, ApiServer, HttpError, build_openapi
from gcs_planner.daemon.client import ApiClient
from gcs_planner.daemon.journal import zone_from_json, zone_to_json
from gcs_planner.errors import ApiError
from gcs_planner.world.geodesy import Origin

ORIGIN = Origin(47.397742, 8.545594, 488.0)
BOUNDS = (np.array([-100.0, -100.0, 0.0]), np.array([1100.0, 1100.0, 300.0]))
TOKEN = "s3cret"


class FakeController:
    """The daemon's side of the API, recording what it was asked; events finish at once."""

    def __init__(self) -> None:
        self.zones: list = []
        self.events: dict[str, dict[str, Any]] = {}
        self.held = False
        self.held_sysid: int | None = None

    def status(self):
        return {"mission": "m", "vehicles": [], "zones": [z.name for z in self.zones]}

    def plan_json(self):
        return {"vehicles": []}

    def zones_json(self):
        return [zone_to_json(z) for z in self.zones]

    def next_zone_name(self):
        return f"zone-{len(self.zones) + 1}"

    def _event(self, kind: str) -> str:
        i = str(len(self.events) + 1)
        self.events[i] = {"id": i, "kind": kind, "state": "done", "result": {}}
        return i

    def submit_zone(self, zone):
        if any(z.name == zone.name for z in self.zones):
            raise HttpError(409, f"a zone named '{zone.name}' exists")
        self.zones.append(zone)
        return self._event("add_no_fly_zone")

    def submit_remove_zone(self, name):
        n = len(self.zones)
        self.zones = [z for z in self.zones if z.name != name]
        return self._event("remove_no_fly_zone") if len(self.zones) < n else None

    def submit_replan(self):
        return self._event("replan")

    def event_json(self, event_id):
        return self.events.get(event_id)

    def submit_hold(self, sysid):
        if sysid not in (None, 1):
            raise HttpError(404, f"no vehicle with system id {sysid} in this mission")
        self.held = True
        self.held_sysid = sysid
        return self._event("hold")

    def submit_resume(self, sysid):
        self.held = False
        return self._event("resume")


@pytest.fixture
def served() -> Iterator[tuple[ApiServer, FakeController]]:
    """The API on a free loopback port, its loop in a thread (the tests' HTTP calls block)."""
    ctl = FakeController()
    loop = asyncio.new_event_loop()
    server = ApiServer(ctl, TOKEN, ORIGIN, port=0, bounds_m=BOUNDS)
    started = threading.Event()

    def run() -> None:
        asyncio.set_event_loop(loop)
        loop.run_until_complete(server.start())
        started.set()
        loop.run_forever()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    assert started.wait(10)
    try:
        yield server, ctl
    finally:
        asyncio.run_coroutine_threadsafe(server.stop(), loop).result(10)
        loop.call_soon_threadsafe(loop.stop)
        t.join(10)
        loop.close()


def http(
    server: ApiServer,
    path: str,
    method: str = "GET",
    body: Any = None,
    auth: str | None = f"Bearer {TOKEN}",
    raw: bytes | None = None,
) -> tuple[int, dict[str, Any], dict[str, str]]:
    data = raw if raw is not None else None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(server.url + path, method=method, data=data)
    if auth is not None:
        req.add_header("Authorization", auth)
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.loads(r.read()), dict(r.headers)
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read()), dict(e.headers)


ENDPOINTS = [
    ("/status", "GET"),
    ("/plan", "GET"),
    ("/nofly", "GET"),
    ("/nofly", "POST"),
    ("/replan", "POST"),
    ("/hold", "POST"),
    ("/resume", "POST"),
    ("/nofly/x", "DELETE"),
    ("/events/1", "GET"),
]


@pytest.mark.timeout(30)
def test_api_needs_the_token_in_any_case_of_the_scheme(served) -> None:
    server, ctl = served
    for path, method in ENDPOINTS:
        assert http(server, path, method, auth=None)[0] == 401
        assert http(server, path, method, auth="Bearer wrong")[0] == 401
        assert http(server, path, method, auth=f"Basic {TOKEN}")[0] == 401
    assert not ctl.held and not ctl.zones
    for scheme in ("bearer", "BEARER", "Bearer"):
        assert http(server, "/status", auth=f"{scheme} {TOKEN}")[0] == 200
    code, doc, _ = http(server, "/openapi.json", auth=None)
    assert code == 200 and doc == json.loads(json.dumps(build_openapi()))


@pytest.mark.timeout(30)
def test_zones_are_accepted_at_once_and_followed_by_event(served) -> None:
    server, ctl = served
    code, out, _ = http(
        server, "/nofly", "POST", {"name": "a", "circle": {"center_m": [1, 2], "radius_m": 5}}
    )
    assert code == 202 and out["zone"]["circle"]["radius_m"] == 5
    code, ev, _ = http(server, out["status_url"])
    assert code == 200 and ev["kind"] == "add_no_fly_zone" and ev["state"] == "done"
    code, out, _ = http(
        server, "/nofly", "POST", {"name": "a", "circle": {"center_m": [9, 9], "radius_m": 5}}
    )
    assert code == 409 and "exists" in out["error"]
    code, out, _ = http(server, "/replan", "POST")
    assert code == 202 and http(server, out["status_url"])[0] == 200
    assert http(server, "/events/999")[0] == 404
    code, out, _ = http(server, "/nofly/a", "DELETE")
    assert code == 202 and out["removed"] == "a"
    assert http(server, "/nofly/a", "DELETE")[0] == 404


@pytest.mark.timeout(30)
def test_every_code_a_vehicle_route_answers_is_documented(served) -> None:
    server, _ = served
    doc = build_openapi()["paths"]["/vehicles/{sysid}/relaunch"]["post"]["responses"]
    code, out, _ = http(server, "/vehicles/abc/relaunch", "POST")
    assert code == 400 and "number" in out["error"] and str(code) in doc


@pytest.mark.timeout(30)
def test_bad_requests_get_a_4xx_with_one_line(served) -> None:
    server, ctl = served
    far = {"circle": {"center_m": [5e6, 0], "radius_m": 5}}
    cases: list[tuple[int, bytes]] = [
        (400, json.dumps(far).encode()),
        (400, json.dumps({"circle": {"center_m": [500, 500], "radius_m": 1.1e78}}).encode()),
        (400, b'{"circle": {"center_m": [NaN, 0], "radius_m": 5}}'),
        (400, b'{"circle": {"center_m": [0, 0], "radius_m": Infinity}}'),
        (400, b'{"circle": {"center_m": ["1", 0], "radius_m": 5}}'),
        (400, b'{"circle": {"center_m": [0, 0], "radius_m": true}}'),
        (400, b'{"polygon_m": [[0, 0], [10, 0], [10, 0], [0, 10]]}'),
        (400, b'{"polygon_lla": [[91, 8], [47.1, 8], [47, 8.1]]}'),
        (400, b'{"circle": {"center_m": [0, 0], "radius_m": 5}, "floor_m": -1e9}'),
        (400, b"[" * 100_0 + b"]" * 100_0),
        (400, b"not json"),
        (400, b""),
        (413, b'{"name": "' + b"x" * (MAX_BODY_BYTES + 10) + b'"}'),
    ]
    for want, raw in cases:
        code, out, headers = http(server, "/nofly", "POST", raw=raw)
        assert code == want, (raw[:80], out)
        assert set(out) == {"error"} and "\n" not in out["error"] and out["error"]
        assert headers["Content-Type"].startswith("application/json")
    assert not ctl.zones
    code, out, headers = http(server, "/status", "POST")
    assert code == 405 and "GET" in headers["Allow"] and out["error"]
    code, out, _ = http(server, "/nowhere")
    assert code == 404 and out["error"]


@pytest.mark.timeout(60)
def test_cli_client_and_nofly_body(served) -> None:
    server, ctl = served
    client = ApiClient(server.url, TOKEN)
    args = argparse.Namespace(
        polygon=[[47.398, 8.546], [47.399, 8.546], [47.399, 8.547]],
        circle=None,
        floor=0.0,
        ceiling=120.0,
        name="poly",
        enu=False,
    )
    out = client.request("POST", "/nofly", nofly.zone_body(args))
    assert out["zone"]["name"] == "poly" and len(out["zone"]["polygon_m"]) == 3
    assert nofly.follow(client, out, 5.0)["state"] == "done"
    assert [z["name"] for z in client.request("GET", "/nofly")["zones"]] == ["poly"]
    with pytest.raises(ApiError, match="HTTP 400: circle.radius_m"):
        args = argparse.Namespace(
            polygon=None, circle=[1.0, 2.0, -5.0], floor=0.0, ceiling=None, name=None, enu=True
        )
        client.request("POST", "/nofly", nofly.zone_body(args))
    with pytest.raises(ApiError, match="401"):
        ApiClient(server.url, "nope").request("GET", "/status")
    code, out, _ = http(server, "/hold", "POST")
    assert code == 202 and out["status_url"] == f"/events/{out['event']}" and ctl.held
    assert ctl.held_sysid is None  # no body: the team
    code, out, _ = http(server, "/hold", "POST", {"sysid": 1})
    assert code == 202 and ctl.held_sysid == 1 and out["sysid"] == 1
    for bad in ({"sysid": "1"}, {"sysid": 0}, {"sysid": 256}, {"sysid": True}, {"who": 1}, [1]):
        code, out, _ = http(server, "/hold", "POST", bad)
        assert code == 400 and "\n" not in out["error"], bad
    assert http(server, "/resume", "POST", {"sysid": 1})[0] == 202 and not ctl.held
    assert http(server, "/hold", "POST", {"sysid": 7})[0] == 404 and not ctl.held


@pytest.mark.timeout(120)
def test_fuzzed_zone_bodies_never_5xx_and_every_accepted_zone_is_valid(served) -> None:
    """A bounded schemathesis run (positive and negative bodies) against the real server: no
    5xx, every status code documented, every accepted zone one the mission schema accepts."""
    server, ctl = served
    schema = schemathesis.openapi.from_dict(build_openapi())
    op = schema["/nofly"]["POST"]
    documented = {int(c) for c in build_openapi()["paths"]["/nofly"]["post"]["responses"]}
    strategy = op.as_strategy(generation_mode=schemathesis.GenerationMode.POSITIVE) | (
        op.as_strategy(generation_mode=schemathesis.GenerationMode.NEGATIVE)
    )
    seen: set[int] = set()

    @settings(
        max_examples=120,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        database=None,
    )
    @given(case=strategy)
    def check(case: Any) -> None:
        ctl.zones.clear()
        resp = case.call(base_url=server.url, headers={"Authorization": f"Bearer {TOKEN}"})
        seen.add(resp.status_code)
        assert resp.status_code < 500, resp.text
        assert resp.status_code in documented, (resp.status_code, resp.text)
        if resp.status_code == 202:
            for z in ctl.zones:  # what the daemon was given round-trips through the schema
                zone_from_json(zone_to_json(z))
                assert np.all(np.isfinite(z.outline_m()))

    check()
    assert 400 in seen  # the negative bodies were refused
