"""``gcs-planner resume [--sysid N]``: the team, or one vehicle, resumes its mission (AUTO); the
same as ``gcs-planner hold --resume`` (see ``commands/hold.py``)."""

from __future__ import annotations

import argparse

from gcs_planner.commands import hold

HELP = "tell a running daemon to resume the team or one vehicle"


def add_arguments(p: argparse.ArgumentParser) -> None:
    hold.add_arguments(p, resume=True)


def run(args: argparse.Namespace) -> int:
    return hold.run(args, resume=True)
