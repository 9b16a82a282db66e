"""``gcs-planner status --watch``: a live terminal view of a running daemon (rich), for a headless box.

Polls ``GET /status`` (the CLI's client, the same token) every ``--interval`` seconds and redraws
one screen: the mission line (phase, mission time, common arrival, plan revision), a row per
vehicle (link, mode, armed, position and altitude, current item, state, uploads, replans) and
the latest events. A daemon that stops answering is shown as such, and the view keeps trying.
"""

from __future__ import annotations

import time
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
    return f"{kind} [{who}]" if who else kind


def render(st: dict[str, Any] | None, error: str | None = None, events: int = 8) -> Group:
    """One screen of the view from a ``/status`` document (pure; the tests call it)."""
    if st is None:
        return Group(Text(f"no answer from the daemon: {error}", style="bold red"))
    head = Text.assemble(
        (f"{st.get('mission')}", "bold"),
        "  phase ",
        (str(st.get("phase")), "bold green" if st.get("phase") == "flying" else "bold yellow"),
        f"  T {_f(st.get('mission_time_s'))} s  common arrival {_f(st.get('planned_arrival_s'))} s",
        f"  plan rev {st.get('plan_revision')}  zones {', '.join(st.get('zones', [])) or '-'}",
    )
    if error:
        head.append(f"  (last poll failed: {error})", style="red")
    t = Table(expand=True, header_style="bold cyan")
    for col, just in [
        ("vehicle", "left"),
        ("link", "left"),
        ("mode", "left"),
        ("armed", "left"),
        ("east m", "right"),
        ("north m", "right"),
        ("alt m", "right"),
        ("hdg", "right"),
        ("item", "right"),
        ("state", "left"),
        ("uploads", "right"),
        ("replans", "right"),
    ]:
        t.add_column(col, justify=just)  # type: ignore[arg-type]
    for v in st.get("vehicles", []):
        pos = v.get("position_enu_m") or [None, None, None]
        state = v.get("state", "")
        if v.get("entered_no_fly_zone"):
            state = Text("IN NO-FLY ZONE", style="bold red")
        elif v.get("held"):
            state = Text(f"{state} (held)", style="yellow")
        t.add_row(
            f"{v.get('name')} ({v.get('sysid')})",
            Text("up", style="green") if v.get("connected") else Text("LOST", style="bold red"),
            str(v.get("mode", "-")),
            Text("ARMED", style="yellow") if v.get("armed") else "no",
            _f(pos[0]),
            _f(pos[1]),
            _f(pos[2]),
            _f(v.get("heading_deg"), 0),
            f"{v.get('current_seq', -1)}/{v.get('mission_total', 0)}",
            state,
            str(v.get("uploads", 0)),
            str(v.get("replans", 0)),
        )
    ev = Table.grid(padding=(0, 2))
    ev.add_column(justify="right", style="dim")
    ev.add_column()
    for e in (st.get("events") or [])[-events:]:
        ev.add_row(f"{_f(e.get('at_s'))} s", _event_text(e))
    return Group(head, t, Text("events", style="bold cyan"), ev)


def watch(
    client: ApiClient,
    interval_s: float = 0.5,
    frames: int | None = None,
    console: Console | None = None,
) -> int:
    """Redraw until Ctrl-C (or ``frames`` polls, for the tests)."""
    console = console or Console()
    st: dict[str, Any] | None = None
    n = 0
    with Live(render(None, "connecting"), console=console, auto_refresh=False) as live:
        try:
            while frames is None or n < frames:
                error = None
                try:
                    st = client.request("GET", "/status")
                except ApiError as exc:
                    error = str(exc)
                live.update(render(st, error), refresh=True)
                n += 1
                if frames is None or n < frames:
                    time.sleep(interval_s)
        except KeyboardInterrupt:
            pass
    return 0
