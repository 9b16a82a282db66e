"""``gcs-planner status --watch``: a live terminal view of a running daemon (rich), for a headless box.

It reads the live page's own stream (``GET /live/stream``, server-sent events, the CLI's token), so
the terminal shows what the page shows: the mission line (phase, mission time, common arrival,
plan revision, zones), a row per vehicle (link and message rate, mode, armed, position and
altitude, heading, battery, current item, cruise speed, ETA against the common arrival, state) and
the latest events. It redraws at most every ``--watch`` seconds; a dropped connection is shown
and retried, a refused token ends it with the API's error.
"""

from __future__ import annotations

import json
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from typing import Any

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from gcs_planner.daemon.client import ApiClient
from gcs_planner.errors import ApiError


def _f(x: Any, nd: int = 1) -> str:
    return "-" if x is None else f"{x:.{nd}f}" if isinstance(x, float) else str(x)


def _event_text(ev: dict[str, Any]) -> str:
    kind = ev.get("kind", "?")
    who = ",".join(str(s) for s in ev.get("affected") or [])
    if ev.get("error"):
        return f"{kind} {ev.get('zone', '')} FAILED: {ev['error']}"
    if ev.get("replan_latency_s") is not None:
        return (
            f"{kind} {ev.get('zone', '')}: replanned [{who}] in {ev['replan_latency_s']:.2f} s, "
            f"arrival {_f(ev.get('arrival_time_s'))} s"
        )
    if ev.get("vehicle"):
        return f"{kind} {ev['vehicle']}"
    if ev.get("reason"):  # replan_refused, resume_deferred, stranded: why it holds
        return f"{kind} [{who}]: {ev['reason']}"
    return f"{kind} [{who}]" if who else kind


class LiveState:
    """What the stream has said so far (snapshot, then ticks, plans, zones, events)."""

    def __init__(self, mission: str = "") -> None:
        self.mission = mission
        self.tick: dict[str, Any] | None = None
        self.revision: int | None = None
        self.zones: list[str] = []
        self.events: list[dict[str, Any]] = []

    def apply(self, msg: dict[str, Any]) -> None:
        kind = msg.get("type")
        if kind == "snapshot":
            self.revision = msg["plan"].get("revision")
            self.zones = [z["name"] for z in msg["zones"]["zones"]]
            self.events = list(msg["events"])
            self.tick = msg["tick"]
        elif kind == "tick":
            self.tick = msg
        elif kind == "plan":
            self.revision = msg.get("revision")
        elif kind == "zones":
            self.zones = [z["name"] for z in msg["zones"]]
        elif kind == "event":
            self.events.append(msg["event"])


def render(state: LiveState, error: str | None = None, events: int = 8) -> Group:
    """One screen of the view (pure; the tests call it)."""
    t = state.tick
    if t is None:
        return Group(Text(f"waiting for the daemon: {error or 'connecting'}", style="bold yellow"))
    phase = str(t.get("phase"))
    head = Text.assemble(
        (state.mission, "bold"),
        "  phase ",
        (phase, "bold green" if phase in ("flying", "done") else "bold yellow"),
        f"  T {_f(t.get('t_s'))} s  common arrival {_f(t.get('arrival_s'))} s",
        f"  plan rev {state.revision}  zones {', '.join(state.zones) or '-'}",
    )
    if error:
        head.append(f"  (stream: {error})", style="red")
    table = Table(expand=True, header_style="bold cyan")
    for col, right in [
        ("vehicle", False),
        ("link", False),
        ("mode", False),
        ("armed", False),
        ("east m", True),
        ("north m", True),
        ("alt m", True),
        ("hdg", True),
        ("batt", True),
        ("item", True),
        ("cruise m/s", True),
        ("ETA s", True),
        ("vs common", True),
        ("state", False),
    ]:
        table.add_column(col, justify="right" if right else "left")
    arrival = t.get("arrival_s")
    for v in t.get("vehicles", []):
        pos = v.get("p") or [None, None, None]
        state_text: Text | str = str(v.get("state", ""))
        if v.get("in_zone"):
            state_text = Text("IN NO-FLY ZONE", style="bold red")
        elif v.get("op_held"):
            state_text = Text(f"{state_text} (OPERATOR HOLD)", style="bold yellow")
        elif v.get("held"):
            state_text = Text(f"{state_text} (held)", style="yellow")
        eta = v.get("eta_s")
        delta = None if eta is None or arrival is None else eta - arrival
        batt = v.get("batt_pct")
        table.add_row(
            f"{v.get('name')} ({v.get('sysid')})",
            Text(f"{_f(v.get('rx_hz'), 0)}/s", style="green")
            if v.get("conn")
            else Text("LOST", style="bold red"),
            str(v.get("mode", "-")),
            Text("ARMED", style="yellow") if v.get("armed") else "no",
            _f(pos[0]),
            _f(pos[1]),
            _f(pos[2]),
            _f(v.get("hdg"), 0),
            "-" if batt is None else Text(f"{batt}%", style="red" if batt < 25 else ""),
            f"{v.get('seq', -1)}/{v.get('total', 0)}",
            _f(v.get("cruise_mps")),
            _f(eta),
            "-"
            if delta is None
            else Text(f"{delta:+.1f}", style="red" if abs(delta) > 5 else "green"),
            state_text,
        )
    replans = [e for e in state.events if e.get("replan_latency_s") is not None or e.get("error")]
    last = Text(
        "last replan: "
        + (f"{_f(replans[-1].get('at_s'))} s  {_event_text(replans[-1])}" if replans else "none"),
        style="bold",
    )
    ev = Table.grid(padding=(0, 2))
    ev.add_column(justify="right", style="dim")
    ev.add_column()
    for e in state.events[-events:]:
        ev.add_row("pre" if e.get("at_s") is None else f"{_f(e.get('at_s'))} s", _event_text(e))
    return Group(head, table, last, Text("events", style="bold cyan"), ev)


def _messages(client: ApiClient) -> Iterator[dict[str, Any]]:
    req = urllib.request.Request(client.url + "/live/stream")
    req.add_header("Authorization", f"Bearer {client.token}")
    try:
        resp = urllib.request.urlopen(req, timeout=client.timeout_s)
    except urllib.error.HTTPError as exc:
        detail = exc.reason
        if exc.code == 401:
            detail = "the daemon refused the token"
        raise ApiError(f"GET /live/stream: HTTP {exc.code}: {detail}") from exc
    with resp:
        for line in resp:
            if line.startswith(b"data: "):
                yield json.loads(line[6:])


def watch(
    client: ApiClient,
    interval_s: float = 0.5,
    frames: int | None = None,
    console: Console | None = None,
) -> int:
    """Redraw until Ctrl-C (or after ``frames`` redraws, for the tests)."""
    console = console or Console()
    try:
        mission = str(client.request("GET", "/live/scene").get("mission", ""))
    except ApiError as exc:
        if "HTTP 401" in str(exc):
            raise
        mission = ""
    state = LiveState(mission)
    n, error = 0, None
    with Live(render(state), console=console, auto_refresh=False) as live:
        try:
            while frames is None or n < frames:
                drawn = 0.0
                try:
                    for msg in _messages(client):
                        state.apply(msg)
                        error = None
                        now = time.monotonic()
                        if now - drawn >= interval_s:
                            drawn = now
                            live.update(render(state), refresh=True)
                            n += 1
                            if frames is not None and n >= frames:
                                return 0
                    error = "the daemon closed the stream"
                except (urllib.error.URLError, OSError) as exc:
                    error = (
                        f"cannot reach the daemon at {client.url}: {getattr(exc, 'reason', exc)}"
                    )
                live.update(render(state, error), refresh=True)
                n += 1
                time.sleep(max(interval_s, 1.0))
        except KeyboardInterrupt:
            pass
    return 0
