"""The control API: HTTP + JSON on 127.0.0.1 with a bearer token, described by OpenAPI 3.

Endpoints (all but ``/openapi.json`` need ``Authorization: Bearer TOKEN``):
GET /status, GET /plan, GET /nofly, POST /nofly, DELETE /nofly/{name}, POST /replan, POST /hold,
POST /resume. The default port is 14580 (next to the MAVLink GCS port 14550, outside the SITL
ranges); the token is generated into ``STATE_DIR/api-token`` (mode 0600) unless given.

The API only parses and validates; the :class:`Controller` (the orchestrator) does the work.
"""

from __future__ import annotations

import hmac
import logging
import math
from typing import Any, Protocol

import numpy as np
from aiohttp import web
from shapely.geometry import Polygon

from gcs_planner.errors import ApiError
from gcs_planner.world.geodesy import Origin, lla_to_enu
from gcs_planner.world.model import NoFlyZone

log = logging.getLogger(__name__)

DEFAULT_API_PORT = 14580
API_HOST = "127.0.0.1"


class Controller(Protocol):
    def status(self) -> dict[str, Any]: ...

    def plan_json(self) -> dict[str, Any]: ...

    def zones_json(self) -> list[dict[str, Any]]: ...

    async def add_zone(self, zone: NoFlyZone, source: str = "api") -> dict[str, Any]: ...

    async def remove_zone(self, name: str) -> bool: ...

    async def replan_now(self) -> dict[str, Any]: ...

    async def hold(self) -> dict[str, Any]: ...

    async def resume(self) -> dict[str, Any]: ...


def _latlon_to_en(points: list[list[float]], origin: Origin) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ApiError("coordinates must be [lat, lon] pairs")
    lla = np.column_stack([pts, np.full(len(pts), origin.alt_m)])
    return lla_to_enu(lla, origin)[:, :2]


def zone_from_request(body: dict[str, Any], origin: Origin, default_name: str) -> NoFlyZone:
    """Validate a zone description (see the OpenAPI schema) -> an ENU NoFlyZone."""
    if not isinstance(body, dict):
        raise ApiError("the body must be a JSON object")
    name = str(body.get("name") or default_name)
    try:
        floor = float(body.get("floor_m", 0.0))
        ceiling = math.inf if body.get("ceiling_m") is None else float(body["ceiling_m"])
    except (TypeError, ValueError) as exc:
        raise ApiError("floor_m and ceiling_m must be numbers") from exc
    if not floor < ceiling:
        raise ApiError(f"floor_m ({floor}) must be below ceiling_m ({ceiling})")
    kinds = [k for k in ("polygon", "polygon_enu_m", "circle", "circle_enu_m") if k in body]
    if len(kinds) != 1:
        raise ApiError("give exactly one of polygon, polygon_enu_m, circle, circle_enu_m")
    kind = kinds[0]
    try:
        if kind.startswith("polygon"):
            pts = body[kind]
            poly = _latlon_to_en(pts, origin) if kind == "polygon" else np.asarray(pts, dtype=float)
            if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
                raise ApiError("a polygon needs at least 3 vertices")
            shape = Polygon(poly)
            if not shape.is_valid or shape.area <= 0:
                raise ApiError("the polygon is self-intersecting or degenerate")
            if not shape.exterior.is_ccw:
                poly = poly[::-1].copy()
            return NoFlyZone(name=name, polygon_m=poly, floor_m=floor, ceiling_m=ceiling)
        c = body[kind]
        radius = float(c["radius_m"])
        if not radius > 0:
            raise ApiError("radius_m must be positive")
        if kind == "circle":
            center = _latlon_to_en([[float(c["lat_deg"]), float(c["lon_deg"])]], origin)[0]
        else:
            center = np.asarray(c["center_m"], dtype=float).reshape(2)
        return NoFlyZone(
            name=name, center_m=center, radius_m=radius, floor_m=floor, ceiling_m=ceiling
        )
    except ApiError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise ApiError(f"bad {kind}: {exc}") from exc


_ZONE_SCHEMA = {
    "type": "object",
    "properties": {
        "name": {"type": "string"},
        "polygon": {
            "type": "array",
            "items": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
            "description": "[lat_deg, lon_deg] vertices",
        },
        "polygon_enu_m": {
            "type": "array",
            "items": {"type": "array", "items": {"type": "number"}},
            "description": "[east_m, north_m] vertices about the mission origin",
        },
        "circle": {
            "type": "object",
            "properties": {
                "lat_deg": {"type": "number"},
                "lon_deg": {"type": "number"},
                "radius_m": {"type": "number"},
            },
        },
        "circle_enu_m": {
            "type": "object",
            "properties": {
                "center_m": {"type": "array", "items": {"type": "number"}},
                "radius_m": {"type": "number"},
            },
        },
        "floor_m": {"type": "number", "default": 0},
        "ceiling_m": {"type": "number", "nullable": True, "description": "null: unlimited"},
    },
}


def _op(summary: str, body: dict[str, Any] | None = None) -> dict[str, Any]:
    op: dict[str, Any] = {
        "summary": summary,
        "security": [{"bearer": []}],
        "responses": {
            "200": {"description": "OK", "content": {"application/json": {}}},
            "401": {"description": "missing or wrong token"},
        },
    }
    if body is not None:
        op["requestBody"] = {"required": True, "content": {"application/json": {"schema": body}}}
        op["responses"]["400"] = {"description": "invalid request"}
    return op


OPENAPI: dict[str, Any] = {
    "openapi": "3.0.3",
    "info": {"title": "gcs-planner control API", "version": "1"},
    "components": {
        "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer"}},
        "schemas": {"NoFlyZone": _ZONE_SCHEMA},
    },
    "paths": {
        "/status": {
            "get": _op("every vehicle (link, mode, position, mission progress) and the plan")
        },
        "/plan": {"get": _op("the current plan: paths (ENU m), cruise speeds, arrival time")},
        "/nofly": {
            "get": _op("list the no-fly zones"),
            "post": _op(
                "add a no-fly zone; replans the vehicles whose remaining path it crosses",
                {"$ref": "#/components/schemas/NoFlyZone"},
            ),
        },
        "/nofly/{name}": {
            "delete": {
                **_op("remove a no-fly zone (the fence is re-uploaded)"),
                "parameters": [
                    {"name": "name", "in": "path", "required": True, "schema": {"type": "string"}}
                ],
            }
        },
        "/replan": {"post": _op("replan every vehicle's remaining path now")},
        "/hold": {"post": _op("every vehicle holds position (BRAKE)")},
        "/resume": {"post": _op("every held vehicle resumes its mission (AUTO)")},
    },
}


def make_app(controller: Controller, token: str, origin: Origin) -> web.Application:
    expected = f"Bearer {token}".encode()

    @web.middleware
    async def auth(request: web.Request, handler: Any) -> web.StreamResponse:
        if request.path != "/openapi.json":
            got = request.headers.get("Authorization", "").encode()
            if not hmac.compare_digest(got, expected):
                return web.json_response(
                    {"error": "missing or wrong bearer token"},
                    status=401,
                    headers={"WWW-Authenticate": "Bearer"},
                )
        try:
            return await handler(request)
        except ApiError as exc:
            return web.json_response({"error": str(exc)}, status=400)

    async def body_of(request: web.Request) -> Any:
        try:
            return await request.json()
        except ValueError as exc:
            raise ApiError("the body is not valid JSON") from exc

    async def openapi(_: web.Request) -> web.Response:
        return web.json_response(OPENAPI)

    async def status(_: web.Request) -> web.Response:
        return web.json_response(controller.status())

    async def plan(_: web.Request) -> web.Response:
        return web.json_response(controller.plan_json())

    async def list_zones(_: web.Request) -> web.Response:
        return web.json_response({"zones": controller.zones_json()})

    async def add_zone(request: web.Request) -> web.Response:
        body = await body_of(request)
        n = len(controller.zones_json()) + 1
        zone = zone_from_request(body, origin, default_name=f"zone-{n}")
        if any(z["name"] == zone.name for z in controller.zones_json()):
            raise ApiError(
                f"a zone named '{zone.name}' exists; remove it first or pick another name"
            )
        return web.json_response(await controller.add_zone(zone, source="api"), status=201)

    async def remove_zone(request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if not await controller.remove_zone(name):
            return web.json_response({"error": f"no zone named '{name}'"}, status=404)
        return web.json_response({"removed": name})

    async def replan(_: web.Request) -> web.Response:
        return web.json_response(await controller.replan_now())

    async def hold(_: web.Request) -> web.Response:
        return web.json_response(await controller.hold())

    async def resume(_: web.Request) -> web.Response:
        return web.json_response(await controller.resume())

    app = web.Application(middlewares=[auth])
    app.router.add_get("/openapi.json", openapi)
    app.router.add_get("/status", status)
    app.router.add_get("/plan", plan)
    app.router.add_get("/nofly", list_zones)
    app.router.add_post("/nofly", add_zone)
    app.router.add_delete("/nofly/{name}", remove_zone)
    app.router.add_post("/replan", replan)
    app.router.add_post("/hold", hold)
    app.router.add_post("/resume", resume)
    return app


class ApiServer:
    """Runs the app on 127.0.0.1:port (0: a free port, see ``port`` after start)."""

    def __init__(
        self,
        controller: Controller,
        token: str,
        origin: Origin,
        port: int = DEFAULT_API_PORT,
        host: str = API_HOST,
    ) -> None:
        self.app = make_app(controller, token, origin)
        self.host, self.port = host, port
        self._runner: web.AppRunner | None = None

    async def start(self) -> None:
        self._runner = web.AppRunner(self.app, access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        try:
            await site.start()
        except OSError as exc:
            await self._runner.cleanup()
            raise ApiError(
                f"cannot listen on {self.host}:{self.port}: {exc.strerror or exc}"
            ) from exc
        server = getattr(site, "_server", None)
        if self.port == 0 and server is not None and server.sockets:
            self.port = int(server.sockets[0].getsockname()[1])
        log.info("control API on http://%s:%d", self.host, self.port)

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    async def stop(self) -> None:
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None
