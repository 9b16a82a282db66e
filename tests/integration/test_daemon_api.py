"""The control API over real HTTP on loopback: token required, zones validated, CLI client."""

from __future__ import annotations

import argparse
import asyncio
import json
import urllib.error
import urllib.request

import pytest

from gcs_planner.commands import nofly
from gcs_planner.daemon.api import ApiServer
from gcs_planner.daemon.client import ApiClient
from gcs_planner.daemon.journal import zone_to_json
from gcs_planner.errors import ApiError
from gcs_planner.world.geodesy import Origin

ORIGIN = Origin(47.397742, 8.545594, 488.0)


class FakeController:
    def __init__(self) -> None:
        self.zones: list = []
        self.held = False

    def status(self):
        return {"mission": "m", "vehicles": [], "zones": [z["name"] for z in self.zones_json()]}

    def plan_json(self):
        return {"vehicles": []}

    def zones_json(self):
        return [zone_to_json(z) for z in self.zones]

    async def add_zone(self, zone, source="api"):
        self.zones.append(zone)
        return {"zone": zone_to_json(zone), "queued": True}

    async def remove_zone(self, name):
        n = len(self.zones)
        self.zones = [z for z in self.zones if z.name != name]
        return len(self.zones) < n

    async def replan_now(self):
        return {"queued": True}

    async def hold(self):
        self.held = True
        return {"held": [1]}

    async def resume(self):
        self.held = False
        return {"resumed": [1]}


@pytest.mark.timeout(30)
def test_api_needs_the_token_and_serves_openapi() -> None:
    async def main() -> None:
        ctl = FakeController()
        server = ApiServer(ctl, "s3cret", ORIGIN, port=0)
        await server.start()
        loop = asyncio.get_running_loop()

        def http(path: str, token: str | None, method: str = "GET", body=None) -> tuple[int, dict]:
            req = urllib.request.Request(
                server.url + path,
                method=method,
                data=None if body is None else json.dumps(body).encode(),
            )
            if token is not None:
                req.add_header("Authorization", f"Bearer {token}")
            try:
                with urllib.request.urlopen(req, timeout=5) as r:
                    return r.status, json.loads(r.read())
            except urllib.error.HTTPError as e:
                return e.code, json.loads(e.read())

        async def call(*a, **kw):
            return await loop.run_in_executor(None, lambda: http(*a, **kw))

        try:
            for path, method in [
                ("/status", "GET"),
                ("/plan", "GET"),
                ("/nofly", "GET"),
                ("/nofly", "POST"),
                ("/replan", "POST"),
                ("/hold", "POST"),
                ("/resume", "POST"),
                ("/nofly/x", "DELETE"),
            ]:
                assert (await call(path, None, method))[0] == 401
                assert (await call(path, "wrong", method))[0] == 401
            assert not ctl.held and not ctl.zones
            code, doc = await call("/openapi.json", None)
            assert code == 200 and doc["openapi"].startswith("3.") and "/nofly" in doc["paths"]
            code, st = await call("/status", "s3cret")
            assert code == 200 and st["mission"] == "m"
            code, out = await call(
                "/nofly",
                "s3cret",
                "POST",
                {"name": "a", "circle_enu_m": {"center_m": [1, 2], "radius_m": 5}},
            )
            assert code == 201 and out["zone"]["radius_m"] == 5
            code, out = await call("/nofly", "s3cret", "POST", {"polygon_enu_m": [[0, 0], [1, 1]]})
            assert code == 400 and "3 vertices" in out["error"]
            code, _ = await call(
                "/nofly",
                "s3cret",
                "POST",
                {"name": "a", "circle_enu_m": {"center_m": [1, 2], "radius_m": 5}},
            )
            assert code == 400  # duplicate name
            # the CLI client and the nofly command's body builder
            client = ApiClient(server.url, "s3cret")
            args = argparse.Namespace(
                polygon=[[47.398, 8.546], [47.399, 8.546], [47.399, 8.547]],
                circle=None,
                floor=0.0,
                ceiling=120.0,
                name="poly",
                enu=False,
            )
            out = await loop.run_in_executor(
                None, client.request, "POST", "/nofly", nofly.zone_body(args)
            )
            assert out["zone"]["name"] == "poly" and len(out["zone"]["polygon_m"]) == 3
            zones = await loop.run_in_executor(None, client.request, "GET", "/nofly")
            assert [z["name"] for z in zones["zones"]] == ["a", "poly"]
            await loop.run_in_executor(None, client.request, "DELETE", "/nofly/a")
            with pytest.raises(ApiError, match="404"):
                await loop.run_in_executor(None, client.request, "DELETE", "/nofly/a")
            with pytest.raises(ApiError, match="401"):
                await loop.run_in_executor(
                    None, ApiClient(server.url, "nope").request, "GET", "/status"
                )
            assert (await call("/hold", "s3cret", "POST"))[0] == 200 and ctl.held
        finally:
            await server.stop()

    asyncio.run(main())
