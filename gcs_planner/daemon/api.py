"""The control API: HTTP + JSON on 127.0.0.1 with a bearer token, described by OpenAPI 3.1.

Endpoints (all but ``/openapi.json`` need ``Authorization: Bearer TOKEN``, scheme in any case):
GET /status, GET /plan, GET /nofly, POST /nofly, DELETE /nofly/{name}, POST /replan,
GET /events/{id}, POST /hold, POST /resume (the team, or ``{"sysid": N}`` one vehicle). The default
port is 14580 (next to the MAVLink GCS port 14550, outside the SITL ranges); the token is generated
into ``STATE_DIR/api-token`` (mode 0600) unless given.

Every input is validated here, at the edge, before the daemon sees it: the body is at most
``MAX_BODY_BYTES`` and ``MAX_JSON_DEPTH`` deep, parsed strictly (no numbers as strings, no booleans
as numbers, no NaN) by the mission schema's own zone model (one vocabulary for YAML and JSON), and
a zone must lie within ``MAX_ZONE_OUTSIDE_BOUNDS_M`` of the mission's bounds. Anything else is a 4xx
with a one-line ``{"error": ...}``. Calls that make the daemon work (a zone, its removal, a replan,
a hold, a resume) answer at once with 202 and an event id to follow at ``GET /events/{id}``. The
OpenAPI description is generated from the same models and lists every status code a handler can
return.
"""

from __future__ import annotations

import hmac
import logging
from typing import Any, Protocol

import numpy as np
from aiohttp import web
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from gcs_planner.daemon import live
from gcs_planner.daemon.journal import zone_to_json
from gcs_planner.errors import ApiError
from gcs_planner.mission.loader import zone_from_model
from gcs_planner.mission.schema import ApiZoneModel
from gcs_planner.world.geodesy import Origin
from gcs_planner.world.model import NoFlyZone

log = logging.getLogger(__name__)

DEFAULT_API_PORT = 14580
API_HOST = "127.0.0.1"
MAX_BODY_BYTES = 64 * 1024
MAX_JSON_DEPTH = 8
MAX_ZONE_OUTSIDE_BOUNDS_M = 2000.0  # how far past the mission's bounds a zone may reach
MAX_ZONES = 200


class HttpError(ApiError):
    """An API error with its HTTP status (4xx: the request; 503: the daemon cannot take it now)."""

    def __init__(self, status: int, message: str) -> None:
        self.status = status
        super().__init__(message)


class Controller(Protocol):
    """What the API asks of the daemon. The ``submit_*`` calls only record and queue the work
    (raising :class:`HttpError` when it cannot be taken) and return the event id."""

    def status(self) -> dict[str, Any]: ...

    def plan_json(self) -> dict[str, Any]: ...

    def zones_json(self) -> list[dict[str, Any]]: ...

    def next_zone_name(self) -> str: ...

    def submit_zone(self, zone: NoFlyZone) -> str: ...

    def submit_remove_zone(self, name: str) -> str | None: ...

    def submit_replan(self) -> str: ...

    def event_json(self, event_id: str) -> dict[str, Any] | None: ...

    def submit_hold(self, sysid: int | None) -> str: ...

    def submit_resume(self, sysid: int | None) -> str: ...

    def submit_relaunch(self, sysid: int) -> str: ...


# -- response models (for the OpenAPI description) --------------------------------------------
class _Out(BaseModel):
    model_config = ConfigDict(extra="allow")


class ErrorOut(BaseModel):
    error: str


class AcceptedOut(_Out):
    event: str
    status_url: str


class EventOut(_Out):
    id: str
    kind: str
    state: str  # queued | running | done | failed
    result: dict[str, Any] | None = None


class ZonesOut(_Out):
    zones: list[dict[str, Any]]


class VehicleIn(BaseModel):
    """The body of ``POST /hold`` and ``POST /resume``: absent (or ``{}``) for the whole team."""

    model_config = ConfigDict(extra="forbid", strict=True)
    sysid: int | None = Field(
        None, ge=1, le=255, description="the one vehicle to hold or resume; absent: the team"
    )


class OperatorResult(_Out):
    """The ``result`` of a hold or resume event (``GET /events/{id}``)."""

    scope: str  # team | vehicle
    sysid: int | None
    held: list[int] | None = None  # confirmed by each vehicle's heartbeat
    resumed: list[int] | None = None
    deferred: dict[str, str]  # sysid -> why the daemon does it later by itself
    failed: list[int]
    reasons: dict[str, str]  # sysid -> why it failed
    journalled: bool
    error: str | None = None


# -- parsing -------------------------------------------------------------------------------------
def json_depth_ok(data: bytes, limit: int = MAX_JSON_DEPTH) -> bool:
    """Whether no array/object in the JSON text ``data`` nests deeper than ``limit`` (strings are
    skipped, so brackets inside them do not count). Checked before any parser recurses."""
    depth, in_str, escaped = 0, False, False
    for b in data:
        if in_str:
            if escaped:
                escaped = False
            elif b == 0x5C:  # backslash
                escaped = True
            elif b == 0x22:
                in_str = False
        elif b == 0x22:
            in_str = True
        elif b in (0x5B, 0x7B):
            depth += 1
            if depth > limit:
                return False
        elif b in (0x5D, 0x7D):
            depth -= 1
    return True


def one_line(exc: ValidationError) -> str:
    """pydantic's errors as one line: the first one's location and message (+ how many more)."""
    errs = exc.errors(include_url=False)
    first = errs[0]
    loc = ".".join(str(x) for x in first["loc"]) or "body"
    msg = str(first["msg"]).replace("Value error, ", "")
    more = f" (and {len(errs) - 1} more)" if len(errs) > 1 else ""
    return f"{loc}: {msg}{more}"


def parse_zone(data: bytes, origin: Origin, default_name: str) -> NoFlyZone:
    """A request body -> an ENU zone, or :class:`HttpError` 400 saying why not."""
    if not data.strip():
        raise HttpError(400, "the body must be a JSON object describing a zone")
    if not json_depth_ok(data):
        raise HttpError(400, f"the body nests deeper than {MAX_JSON_DEPTH} levels")
    try:
        model = ApiZoneModel.model_validate_json(data, strict=True)
    except ValidationError as exc:
        raise HttpError(400, one_line(exc)) from exc
    return zone_from_model(origin, model, model.name or default_name)


def parse_vehicle(data: bytes) -> int | None:
    """A hold/resume body -> the one vehicle's system id, or None for the team (400 if bad)."""
    if not data.strip():
        return None
    if not json_depth_ok(data):
        raise HttpError(400, f"the body nests deeper than {MAX_JSON_DEPTH} levels")
    try:
        return VehicleIn.model_validate_json(data, strict=True).sysid
    except ValidationError as exc:
        raise HttpError(400, one_line(exc)) from exc


def check_zone_reach(
    zone: NoFlyZone, lo_m: np.ndarray, hi_m: np.ndarray, reach_m: float = MAX_ZONE_OUTSIDE_BOUNDS_M
) -> None:
    """Refuse (400) a zone whose footprint reaches more than ``reach_m`` past the bounds."""
    o = zone.outline_m()
    zlo, zhi = o.min(axis=0), o.max(axis=0)
    if np.any(zlo < lo_m[:2] - reach_m) or np.any(zhi > hi_m[:2] + reach_m):
        raise HttpError(
            400,
            f"zone '{zone.name}' reaches beyond {reach_m:.0f} m of the mission's bounds "
            f"(east {lo_m[0]:.0f}..{hi_m[0]:.0f} m, north {lo_m[1]:.0f}..{hi_m[1]:.0f} m "
            "about the origin)",
        )


# -- OpenAPI ---------------------------------------------------------------------------------
def _schema_of(model: type[BaseModel], components: dict[str, Any]) -> dict[str, Any]:
    s = model.model_json_schema(ref_template="#/components/schemas/{model}")
    components.update(s.pop("$defs", {}))
    components[model.__name__] = s
    return {"$ref": f"#/components/schemas/{model.__name__}"}


_REASONS = {
    200: "OK",
    201: "created",
    202: "accepted: the work is queued; follow it at status_url",
    400: "invalid request (one-line reason in error)",
    401: "missing or wrong bearer token",
    404: "no such resource",
    405: "method not allowed",
    409: "conflicts with the daemon's state (e.g. a zone of that name exists)",
    413: f"body larger than {MAX_BODY_BYTES} bytes",
    503: "the daemon cannot take the operation now (no plan yet, or its journal cannot be "
    "written); retry later",
}


def build_openapi() -> dict[str, Any]:
    comps: dict[str, Any] = {}
    err = _schema_of(ErrorOut, comps)
    zone = _schema_of(ApiZoneModel, comps)
    out = {
        name: _schema_of(m, comps)
        for name, m in (
            ("accepted", AcceptedOut),
            ("event", EventOut),
            ("zones", ZonesOut),
            ("vehicle", VehicleIn),
            ("operator", OperatorResult),
        )
    }
    free = {"type": "object"}

    def op(
        summary: str,
        ok: int,
        ok_schema: dict[str, Any],
        errors: tuple[int, ...] = (),
        body: dict[str, Any] | None = None,
        params: list[dict[str, Any]] | None = None,
        body_required: bool = True,
    ) -> dict[str, Any]:
        codes = sorted({401, 405, *errors} | ({400, 413} if body is not None else set()))
        responses: dict[str, Any] = {
            str(ok): {
                "description": _REASONS[ok],
                "content": {"application/json": {"schema": ok_schema}},
            }
        }
        for c in codes:
            responses[str(c)] = {
                "description": _REASONS[c],
                "content": {"application/json": {"schema": err}},
            }
        o: dict[str, Any] = {
            "summary": summary,
            "security": [{"bearer": []}],
            "responses": responses,
        }
        if body is not None:
            o["requestBody"] = {
                "required": body_required,
                "content": {"application/json": {"schema": body}},
            }
        if params:
            o["parameters"] = params
        return o

    def path_param(name: str) -> list[dict[str, Any]]:
        return [{"name": name, "in": "path", "required": True, "schema": {"type": "string"}}]

    return {
        "openapi": "3.1.0",
        "info": {"title": "gcs-planner control API", "version": "2"},
        "components": {
            "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer"}},
            "schemas": comps,
        },
        "paths": {
            "/status": {
                "get": op("every vehicle (link, mode, position, progress) and the plan", 200, free)
            },
            "/plan": {
                "get": op("the current plan: paths (ENU m), speeds, arrival time", 200, free)
            },
            "/nofly": {
                "get": op("list the no-fly zones", 200, out["zones"]),
                "post": op(
                    "add a no-fly zone (the mission file's zone vocabulary); the daemon replans "
                    "the vehicles whose remaining path it crosses",
                    202,
                    out["accepted"],
                    (409, 503),
                    body=zone,
                ),
            },
            "/nofly/{name}": {
                "delete": op(
                    "remove a no-fly zone (the fence is re-uploaded)",
                    202,
                    out["accepted"],
                    (404, 503),
                    params=path_param("name"),
                )
            },
            "/replan": {
                "post": op(
                    "replan every vehicle's remaining path now", 202, out["accepted"], (503,)
                )
            },
            "/events/{id}": {
                "get": op(
                    "the state and result of an accepted operation",
                    200,
                    out["event"],
                    (404,),
                    params=path_param("id"),
                )
            },
            "/hold": {
                "post": op(
                    'the operator holds the team (no body) or one vehicle ({"sysid": N}) in '
                    "position (BRAKE); it stays held through replans and re-uploads until the "
                    "operator resumes it; the event's result (OperatorResult) says which "
                    "vehicles confirmed the hold by their heartbeat, and why the others did not",
                    202,
                    out["accepted"],
                    (404, 409),
                    body=out["vehicle"],
                    body_required=False,
                )
            },
            "/resume": {
                "post": op(
                    "the operator resumes the team (no body) or one vehicle: each held one "
                    "whose verified mission is the plan's goes back to it (AUTO); the event's "
                    "result (OperatorResult) says which confirmed, which the daemon resumes "
                    "later by itself (deferred) and why any failed",
                    202,
                    out["accepted"],
                    (404,),
                    body=out["vehicle"],
                    body_required=False,
                )
            },
            "/vehicles/{sysid}/relaunch": {
                "post": op(
                    "confirm the relaunch of a vehicle that came down away from its goal (it "
                    "flies what is left of its path); refused for any other vehicle",
                    202,
                    out["accepted"],
                    (400, 404, 409, 503),  # 400: a system id that is not a number
                    params=path_param("sysid"),
                )
            },
        },
    }


OPENAPI = build_openapi()


def _token_ok(header: str, token: bytes) -> bool:
    scheme, _, cred = header.strip().partition(" ")
    return scheme.lower() == "bearer" and hmac.compare_digest(cred.strip().encode(), token)


def _error(status: int, message: str, **headers: str) -> web.Response:
    return web.json_response({"error": message}, status=status, headers=headers or None)


def make_app(
    controller: Controller,
    token: str,
    origin: Origin,
    bounds_m: tuple[np.ndarray, np.ndarray] | None = None,
) -> web.Application:
    """The aiohttp app. ``bounds_m`` (lo, hi ENU metres): zones must lie near them (see module)."""
    secret = token.encode()

    @web.middleware
    async def edge(request: web.Request, handler: Any) -> web.StreamResponse:
        if request.path != "/openapi.json" and not _token_ok(
            request.headers.get("Authorization", ""), secret
        ):
            return _error(401, "missing or wrong bearer token", **{"WWW-Authenticate": "Bearer"})
        try:
            return await handler(request)
        except HttpError as exc:
            return _error(exc.status, str(exc))
        except ApiError as exc:
            return _error(400, str(exc))
        except web.HTTPRequestEntityTooLarge:
            return _error(413, f"the body is larger than {MAX_BODY_BYTES} bytes")
        except web.HTTPMethodNotAllowed as exc:
            return _error(
                405,
                f"{request.method} is not allowed here",
                Allow=",".join(sorted(exc.allowed_methods)),
            )
        except web.HTTPNotFound:
            return _error(404, f"no such resource: {request.path}")
        except web.HTTPException as exc:
            return _error(exc.status, exc.reason)

    async def body_of(request: web.Request) -> bytes:
        if request.content_length is not None and request.content_length > MAX_BODY_BYTES:
            raise HttpError(413, f"the body is larger than {MAX_BODY_BYTES} bytes")
        return await request.read()

    async def openapi(_: web.Request) -> web.Response:
        return web.json_response(OPENAPI)

    async def status(_: web.Request) -> web.Response:
        return web.json_response(controller.status())

    async def plan(_: web.Request) -> web.Response:
        return web.json_response(controller.plan_json())

    async def list_zones(_: web.Request) -> web.Response:
        return web.json_response({"zones": controller.zones_json()})

    def accepted(event_id: str, **extra: Any) -> web.Response:
        return web.json_response(
            {"event": event_id, "status_url": f"/events/{event_id}", **extra}, status=202
        )

    async def add_zone(request: web.Request) -> web.Response:
        zone = parse_zone(await body_of(request), origin, controller.next_zone_name())
        if bounds_m is not None:
            check_zone_reach(zone, np.asarray(bounds_m[0]), np.asarray(bounds_m[1]))
        if len(controller.zones_json()) >= MAX_ZONES:
            raise HttpError(409, f"the daemon already has {MAX_ZONES} zones; remove some first")
        event_id = controller.submit_zone(zone)
        return accepted(event_id, zone=zone_to_json(zone))

    async def remove_zone(request: web.Request) -> web.Response:
        name = request.match_info["name"]
        event_id = controller.submit_remove_zone(name)
        if event_id is None:
            raise HttpError(404, f"no zone named '{name}'")
        return accepted(event_id, removed=name)

    async def replan(_: web.Request) -> web.Response:
        return accepted(controller.submit_replan())

    async def event(request: web.Request) -> web.Response:
        ev = controller.event_json(request.match_info["id"])
        if ev is None:
            raise HttpError(404, f"no event {request.match_info['id']!r}")
        return web.json_response(ev)

    async def hold(request: web.Request) -> web.Response:
        sysid = parse_vehicle(await body_of(request))
        return accepted(controller.submit_hold(sysid), sysid=sysid)

    async def resume(request: web.Request) -> web.Response:
        sysid = parse_vehicle(await body_of(request))
        return accepted(controller.submit_resume(sysid), sysid=sysid)

    async def relaunch(request: web.Request) -> web.Response:
        raw = request.match_info["sysid"]
        if not raw.isdigit():
            raise HttpError(400, f"system id must be a number, not {raw!r}")
        return accepted(controller.submit_relaunch(int(raw)))

    app = web.Application(middlewares=[edge], client_max_size=MAX_BODY_BYTES)
    app.router.add_get("/openapi.json", openapi)
    app.router.add_get("/status", status)
    app.router.add_get("/plan", plan)
    app.router.add_get("/nofly", list_zones)
    app.router.add_post("/nofly", add_zone)
    app.router.add_delete("/nofly/{name}", remove_zone)
    app.router.add_post("/replan", replan)
    app.router.add_get("/events/{id}", event)
    app.router.add_post("/hold", hold)
    app.router.add_post("/resume", resume)
    app.router.add_post("/vehicles/{sysid}/relaunch", relaunch)
    live.install(app, controller)  # the operator's live page: /live/ (gcs_planner.daemon.live)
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
        bounds_m: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        self.app = make_app(controller, token, origin, bounds_m)
        self.host, self.port = host, port
        self._runner: web.AppRunner | None = None

    async def start(self) -> None:
        # a short shutdown: a stop must not wait for idle keep-alive connections
        self._runner = web.AppRunner(self.app, access_log=None, shutdown_timeout=0.25)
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
