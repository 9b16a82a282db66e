"""``gcs-planner hold`` / ``hold --resume``: every vehicle holds position (BRAKE), or resumes (AUTO)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from gcs_planner.console import table
from gcs_planner.daemon.client import ApiClient, add_client_arguments

HELP = "tell a running daemon to hold or resume the team"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_client_arguments(p)
    p.add_argument("--resume", action="store_true", help="resume the missions instead of holding")
    p.add_argument("--json", action="store_true", help="print the daemon's JSON answer instead")


def render(out: dict[str, Any], resume: bool) -> str:
    """The hold/resume answer as a table of the vehicles it reached."""
    done_key, verb = ("resumed", "resuming") if resume else ("held", "holding")
    rows = [[s, verb] for s in out.get(done_key, [])]
    rows += [[s, "FAILED (no confirmation)"] for s in out.get("failed", [])]
    if not rows:
        return (
            "no vehicle to resume (none is held with a mission)"
            if resume
            else "no vehicle to hold (none is connected and still flying)"
        )
    return table(["sysid", "result"], sorted(rows), right={"sysid"})


def run(args: argparse.Namespace) -> int:
    out = ApiClient.from_args(args).request("POST", "/resume" if args.resume else "/hold")
    print(json.dumps(out, indent=2) if args.json else render(out, args.resume))
    return 0 if not out.get("failed") else 1
