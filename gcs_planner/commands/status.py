"""``gcs-planner status``: each vehicle and the plan, from a running daemon's control API."""

from __future__ import annotations

import argparse
import json
from typing import Any

from gcs_planner.console import table
from gcs_planner.daemon.client import ApiClient, add_client_arguments

HELP = "status of a running daemon (control API)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_client_arguments(p)
    p.add_argument("--json", action="store_true", help="print the daemon's JSON answer instead")
    p.add_argument(
        "--watch",
        nargs="?",
        const=0.5,
        type=float,
        metavar="S",
        help="a live terminal view, redrawn every S seconds (default 0.5) until Ctrl-C",
    )


def _fmt(x: object, nd: int = 1) -> str:
    return "-" if x is None else f"{x:.{nd}f}" if isinstance(x, float) else str(x)


def _loss(lq: dict[str, Any]) -> str:
    """Estimated loss on the way down and up, in percent ('-' until measured)."""

    def pct(x: float | None) -> str:
        return "-" if x is None else f"{100 * x:.0f}%"

    return f"{pct(lq.get('loss_down'))}/{pct(lq.get('loss_up'))}"


def render(st: dict[str, Any]) -> str:
    """The status answer as a person reads it: one summary line, then a table of vehicles."""
    zones = st.get("zones", [])
    head = (
        f"mission {st.get('mission')}  phase {st.get('phase', '-')}  "
        f"plan revision {st.get('plan_revision', '-')}  "
        f"mission time {_fmt(st.get('mission_time_s'))} s  "
        f"zones {', '.join(zones) if zones else 'none'}"
    )
    journal = st.get("journal") or {}
    if journal.get("ok") is False:
        head += f"\nJOURNAL CANNOT BE WRITTEN ({journal.get('error')}): new operations are refused"
    if st.get("pending"):
        head += f"\npending operations: {', '.join(st['pending'])}"
    rows = []
    for v in st.get("vehicles", []):
        pos = v.get("position_enu_m") or [None, None, None]
        lq = v.get("link") or {}  # the daemon's link-quality estimate of this vehicle
        rows.append(
            [
                v["name"],
                v["sysid"],
                "up" if v.get("connected") else "LOST",
                v.get("mode") or "-",
                "yes" if v.get("armed") else "no",
                v.get("current_seq", "-"),
                _fmt(pos[0]),
                _fmt(pos[1]),
                _fmt(pos[2]),
                v.get("uploads", 0),
                v.get("replans", 0),
                _fmt(lq.get("rtt_ms")),
                _loss(lq),
                _state(v),
            ]
        )
    if not rows:
        return head + "\nno vehicles"
    header = [
        "vehicle", "sysid", "link", "mode", "armed", "seq",
        "east m", "north m", "up m", "uploads", "replans", "rtt ms", "loss dn/up", "state",
    ]  # fmt: skip
    right = {"sysid", "seq", "east m", "north m", "up m", "uploads", "replans", "rtt ms"}
    return head + "\n" + table(header, rows, right=right)


def _state(v: dict[str, Any]) -> str:
    """The vehicle's state, and whether the operator holds it (only a resume lets it go)."""
    state = str(v.get("state", ""))
    return f"{state} (OPERATOR HOLD)" if v.get("operator_held") else state


def run(args: argparse.Namespace) -> int:
    if args.watch is not None:
        from gcs_planner.commands.watch import watch

        return watch(ApiClient.from_args(args), interval_s=max(args.watch, 0.05))
    st = ApiClient.from_args(args).request("GET", "/status")
    print(json.dumps(st, indent=2) if args.json else render(st))
    return 0
