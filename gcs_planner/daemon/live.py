"""The operator's live page on the control API: its public assets, the scene and the stream.

``install(app, controller)`` (one call in ``api.make_app``) adds to the control API's app:

- ``GET /live/`` and its assets (``gcs_planner/web``: HTML, JS, CSS, no build step, nothing from
  outside the machine). They hold no data, so they are answered before the token check; the page
  asks for the token (a login form, or ``#token=...`` in the URL fragment, which never reaches the
  server or its logs) and sends it as ``Authorization: Bearer`` like the CLI does.
- ``GET /live/scene`` (token): what does not change in flight: the city's footprints and heights,
  wind zones, the scheduled pop-up zones, each vehicle's start and goal.
- ``GET /live/stream`` (token): server-sent events. A ``snapshot`` (plan, zones, events so far,
  flown tracks, replans with their before/after paths), then ``tick`` at ``rate_hz`` (each
  vehicle's position, heading, mode, armed, link quality (message rate, round trip, loss down and
  up), battery, operator hold, current item, cruise speed,
  ETA against the common arrival) and, as they happen, ``plan``, ``zones``, ``event`` and
  ``replan``.

Operator actions from the page go through the control API's own endpoints (``POST /nofly``,
``DELETE /nofly/{name}``, ``POST /hold``, ``POST /resume``, with ``{"sysid": N}`` for one vehicle),
each followed at ``GET /events/{id}``: the same validation and the same answers as the CLI.

What is streamed comes from a feed (``live_feed.py``): an orchestrator's, read-only, or the one a
controller brings with ``live_feed()`` (the static report viewer, ``report_view.py``).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from importlib import resources
from typing import Any

import numpy as np
from aiohttp import web

from gcs_planner.daemon.live_feed import DEFAULT_RATE_HZ, Feed, OrchestratorFeed

log = logging.getLogger(__name__)

_ASSETS = {
    "/live/": ("index.html", "text/html"),
    "/live/app.js": ("app.js", "text/javascript"),
    "/live/style.css": ("style.css", "text/css"),
}
# the page may talk to this server only, and load nothing from anywhere else
_HEADERS = {
    "Content-Security-Policy": "default-src 'none'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "connect-src 'self'; img-src 'self' data:; base-uri 'none'; form-action 'none'",
    "Referrer-Policy": "no-referrer",
    "X-Content-Type-Options": "nosniff",
    "Cache-Control": "no-store",
}
_STOPPING: web.AppKey[asyncio.Event] = web.AppKey("live_stopping", asyncio.Event)
_POLLER: web.AppKey[asyncio.Task[None]] = web.AppKey("live_poller", asyncio.Task)


def _sse(msg: dict[str, Any]) -> bytes:
    data = json.dumps(msg, separators=(",", ":"), allow_nan=False, default=_json_default)
    return f"event: {msg['type']}\ndata: {data}\n\n".encode()


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (set, frozenset, tuple)):
        return list(x)
    return str(x)


def _asset(name: str) -> bytes:
    return (resources.files("gcs_planner.web") / name).read_bytes()


def feed_for(controller: Any, rate_hz: float = DEFAULT_RATE_HZ) -> Feed | None:
    """The controller's own feed (``live_feed()``), an orchestrator's, or none (page only)."""
    own = getattr(controller, "live_feed", None)
    if callable(own):
        feed: Feed = own()
        return feed
    if all(hasattr(controller, a) for a in ("registry", "vehicles", "mission", "history")):
        return OrchestratorFeed(controller, rate_hz)
    return None


def install(app: web.Application, controller: Any, rate_hz: float = DEFAULT_RATE_HZ) -> None:
    """Add the live page to the control API's ``app`` (before it starts)."""
    feed = feed_for(controller, rate_hz)
    stopping = asyncio.Event()
    app[_STOPPING] = stopping

    @web.middleware
    async def public_assets(request: web.Request, handler: Any) -> web.StreamResponse:
        # outermost: the page's files carry no data and the browser must get them to log in
        if request.method in ("GET", "HEAD"):
            if request.path == "/live":
                raise web.HTTPFound("/live/")
            asset = _ASSETS.get(request.path)
            if asset is not None:
                return web.Response(
                    body=_asset(asset[0]), content_type=asset[1], charset="utf-8", headers=_HEADERS
                )
        return await handler(request)

    app.middlewares.insert(0, public_assets)

    def need_feed() -> Feed:
        if feed is None:
            raise web.HTTPNotFound(text="this server has no live feed")
        return feed

    async def scene(_: web.Request) -> web.Response:
        return web.json_response(need_feed().scene(), dumps=_dumps, headers=_HEADERS)

    async def stream(request: web.Request) -> web.StreamResponse:
        f = need_feed()
        resp = web.StreamResponse(
            headers={**_HEADERS, "Content-Type": "text/event-stream", "X-Accel-Buffering": "no"}
        )
        await resp.prepare(request)
        cursor: dict[str, Any] = {}
        period_s = 1.0 / max(f.rate_hz, 0.1)
        try:
            await resp.write(_sse(f.snapshot()))
            f.changes(cursor)
            loop = asyncio.get_running_loop()
            due = loop.time()
            while not stopping.is_set():
                due = max(due + period_s, loop.time())  # a steady rate, not period + work
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(stopping.wait(), due - loop.time())
                if stopping.is_set():
                    break
                msgs = f.changes(cursor)
                if msgs:
                    await resp.write(b"".join(_sse(m) for m in msgs))
                else:
                    await resp.write(b": keep-alive\n\n")
        except ConnectionResetError:
            pass  # the page went away
        return resp

    async def poll_feed() -> None:
        poll = getattr(feed, "poll", None)
        while poll is not None and not stopping.is_set():
            poll()
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(stopping.wait(), 1.0 / max(rate_hz, 0.1))

    async def on_startup(_: web.Application) -> None:
        app[_POLLER] = asyncio.create_task(poll_feed(), name="live feed")

    async def on_shutdown(_: web.Application) -> None:
        stopping.set()
        task = app.get(_POLLER)
        if task is not None:
            await task

    app.on_startup.append(on_startup)
    app.on_shutdown.append(on_shutdown)
    app.router.add_get("/live/scene", scene)
    app.router.add_get("/live/stream", stream)


def page_url(api_url: str, token: str) -> str:
    """The live page's address with the token in the fragment (browsers never send a fragment,
    so it reaches no server log); for the operator's terminal only, never for a log line."""
    return f"{api_url}/live/#token={token}"


def announce(api_url: str, token: str, say: Any, open_browser: bool = False) -> None:
    """Print the live page's address and, if asked, open it in the desktop's browser."""
    url = page_url(api_url, token)
    say(f"live view: {url}")
    if open_browser:
        import webbrowser

        if not webbrowser.open(url):
            say("(no browser could be opened here: open the address above)")


def _dumps(obj: Any) -> str:
    return json.dumps(obj, allow_nan=False, default=_json_default)


__all__ = ["announce", "feed_for", "install", "page_url"]
