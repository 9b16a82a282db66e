"""``gcs-planner hold [--sysid N]`` / ``gcs-planner resume [--sysid N]`` (or ``hold --resume``):
the team, or one vehicle, holds position (BRAKE) or resumes its mission (AUTO).

The daemon answers at once (202 and an event id); the command follows the event
(``GET /events/ID``) until every vehicle has confirmed by its heartbeat or failed, prints which
did what, and exits 1 when any failed (``--no-wait``: return once accepted). A vehicle held by the
operator stays held through replans and re-uploads until the operator resumes it.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from gcs_planner.commands.nofly import follow
from gcs_planner.console import table
from gcs_planner.daemon.client import ApiClient, add_client_arguments

HELP = "tell a running daemon to hold the team or one vehicle (or resume it)"


def add_arguments(p: argparse.ArgumentParser, resume: bool = False) -> None:
    add_client_arguments(p)
    if not resume:
        p.add_argument(
            "--resume", action="store_true", help="resume the missions instead of holding"
        )
    p.add_argument("--sysid", type=int, metavar="N", help="only this vehicle (default: the team)")
    p.add_argument(
        "--no-wait", action="store_true", help="return once accepted; do not follow the event"
    )
    p.add_argument(
        "--wait", type=float, default=30.0, metavar="S", help="follow the event this long at most"
    )
    p.add_argument("--json", action="store_true", help="print the daemon's JSON answer instead")


def render(result: dict[str, Any], resume: bool) -> str:
    """The event's result as a table: each vehicle it concerned and what became of it."""
    done_key, verb = ("resumed", "resumed (AUTO)") if resume else ("held", "holding (confirmed)")
    rows: list[list[Any]] = [[s, verb] for s in result.get(done_key) or []]
    rows += [[int(s), f"later: {why}"] for s, why in (result.get("deferred") or {}).items()]
    reasons = result.get("reasons") or {}
    rows += [[s, f"FAILED: {reasons.get(str(s), 'no confirmation')}"] for s in result["failed"]]
    if not rows:
        return (
            "no vehicle to resume (none is held)"
            if resume
            else "no vehicle to hold (none is still flying)"
        )
    text = table(["sysid", "result"], sorted(rows), right={"sysid"})
    if result.get("warning"):
        text += f"\nwarning: {result['warning']}"
    return text


def run(args: argparse.Namespace, resume: bool = False) -> int:
    resume = resume or bool(getattr(args, "resume", False))
    client = ApiClient.from_args(args)
    body = None if args.sysid is None else {"sysid": args.sysid}
    out = client.request("POST", "/resume" if resume else "/hold", body)
    if args.no_wait:
        print(
            json.dumps(out, indent=2)
            if args.json
            else f"accepted as event {out['event']} ({out['status_url']})"
        )
        return 0
    ev = follow(client, out, args.wait)
    result = dict(ev.get("result") or {})
    print(json.dumps(ev, indent=2) if args.json else render(result, resume))
    return 1 if ev["state"] == "failed" else 0
