"""``gcs-planner hold`` / ``hold --resume``: every vehicle holds position (BRAKE), or resumes (AUTO)."""

from __future__ import annotations

import argparse
import json

from gcs_planner.daemon.client import ApiClient, add_client_arguments

HELP = "tell a running daemon to hold or resume the team"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_client_arguments(p)
    p.add_argument("--resume", action="store_true", help="resume the missions instead")


def run(args: argparse.Namespace) -> int:
    out = ApiClient.from_args(args).request("POST", "/resume" if args.resume else "/hold")
    print(json.dumps(out, indent=2))
    return 0 if not out.get("failed") else 1
