"""The ``gcs-planner`` command: argument parsing and dispatch to ``gcs_planner.commands.*``.

Each subcommand lives in its own module exposing ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``; modules are imported only when their command runs, so ``--help`` is instant.
A GcsPlannerError becomes one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from gcs_planner import __version__
from gcs_planner.console import HelpFormatter
from gcs_planner.errors import GcsPlannerError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": (
        "gcs_planner.commands.demo",
        "simulated team in-process: plan, fly, pop-up no-fly zone, replan",
    ),
    "plan": (
        "gcs_planner.commands.plan",
        "plan a mission offline and write .plan, .waypoints, report, plot",
    ),
    "sweep": (
        "gcs_planner.commands.sweep",
        "run a sweep of planning experiments (Ray or local), resumable, with a summary",
    ),
    "run": (
        "gcs_planner.commands.run",
        "the daemon: plan, upload, watch, replan on geofence events",
    ),
    "check": ("gcs_planner.commands.check", "validate a mission file and summarise it"),
    "world": ("gcs_planner.commands.world", "export a mission's world as GeoJSON"),
    "reference": (
        "gcs_planner.commands.reference",
        "reference optimum bounds for each vehicle's path",
    ),
    "status": ("gcs_planner.commands.status", "status of a running daemon (control API)"),
    "nofly": ("gcs_planner.commands.nofly", "add / list / remove no-fly zones on a running daemon"),
    "hold": (
        "gcs_planner.commands.hold",
        "tell a running daemon to hold the team or one vehicle (or resume it)",
    ),
    "resume": (
        "gcs_planner.commands.resume",
        "tell a running daemon to resume the team or one vehicle",
    ),
    "view": (
        "gcs_planner.commands.view",
        "the live page over a plan's report.json (planning without flying)",
    ),
}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="gcs-planner",
        description="Cooperative ECM-PIO path planning and MAVLink ground control for UAV teams.",
        formatter_class=HelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"gcs-planner {__version__}")
    p.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)"
    )
    p.add_argument("--log-json", action="store_true", help="structured JSON log lines on stderr")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        sp = sub.add_parser(
            name, help=help_text, description=help_text, formatter_class=HelpFormatter
        )
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            sp.set_defaults(_missing=module)
            continue
        mod.add_arguments(sp)
        sp.set_defaults(_run=mod.run)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 0
    from gcs_planner.logs import setup_logging

    # a long-running daemon shows what it does by default; one-shot commands stay quiet
    verbosity = max(args.verbose, 1) if args.command == "run" else args.verbose
    setup_logging(verbosity=verbosity, json_lines=args.log_json)
    if getattr(args, "_missing", None):
        print(
            f"gcs-planner: command '{args.command}' is not available in this build", file=sys.stderr
        )
        return 2
    try:
        return int(args._run(args) or 0)
    except GcsPlannerError as exc:
        print(f"gcs-planner: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gcs-planner: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    logging.basicConfig()
    sys.exit(main())
