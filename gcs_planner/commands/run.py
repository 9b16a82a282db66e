"""``gcs-planner run MISSION.yaml``: the daemon against real links (autopilots, SITL, simulators).

Links come from ``--link`` (repeatable) or the mission's vehicles' ``link`` fields, else the ground
station default ``udpin:127.0.0.1:14550`` (loopback; ``--link udpin:0.0.0.0:14550`` opens it).
SIGINT/SIGTERM stop it within a moment in any phase (the journal is saved, the planner worker
ended; a restart with the same ``--state-dir`` resumes the flight).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import signal
from pathlib import Path

from gcs_planner.daemon.api import DEFAULT_API_PORT
from gcs_planner.daemon.journal import default_state_dir
from gcs_planner.daemon.link import DEFAULT_UDP_LISTEN
from gcs_planner.daemon.orchestrator import DaemonConfig, Orchestrator

HELP = "the daemon: plan, upload, watch, replan on geofence events"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", help="mission file (YAML)")
    p.add_argument(
        "--link",
        action="append",
        metavar="URL",
        help=f"udpin:HOST:PORT | udpout:HOST:PORT | tcp:HOST:PORT (repeatable; default: the "
        f"mission's links, else {DEFAULT_UDP_LISTEN})",
    )
    p.add_argument(
        "--launch", action="store_true", help="arm, take off and start the missions together"
    )
    p.add_argument(
        "--api-port",
        type=int,
        default=DEFAULT_API_PORT,
        metavar="N",
        help=f"control API port on 127.0.0.1 (default {DEFAULT_API_PORT}; 0: any free port)",
    )
    p.add_argument("--no-api", action="store_true", help="no control API")
    p.add_argument(
        "--keep-vehicle-rates",
        action="store_true",
        help="do not set each vehicle's climb/descent limits in missions (ArduPilot "
        "WPNAV_SPEED_UP/DN) to the mission's rates before launch; read and plan with its own",
    )
    p.add_argument(
        "--state-dir",
        type=Path,
        default=None,
        metavar="D",
        help=f"journal, token and API address (default {default_state_dir()})",
    )
    p.add_argument(
        "--token-file",
        type=Path,
        default=None,
        metavar="F",
        help="API bearer token file (default STATE_DIR/api-token, generated, mode 0600)",
    )
    p.add_argument("--token", default=None, help="use this API token (written to the token file)")
    p.add_argument("--fresh", action="store_true", help="ignore the journal: plan and upload anew")
    p.add_argument(
        "--wait",
        type=float,
        default=60.0,
        metavar="S",
        help="wait this long for every vehicle's heartbeat (an error naming the missing ones "
        "after it, with or without --launch) and, with --launch, for each to be ready to arm",
    )
    p.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        metavar="X",
        help="mission seconds per wall second when no vehicle clock is heard (simulators)",
    )
    p.add_argument(
        "--exit-when-done",
        action="store_true",
        help="exit once every vehicle arrived, or holds after a replan that kept failing "
        "(then with exit code 1, the report's not_finished saying which and why); exit code 1 "
        "too when the flight was unsafe (the report's flown_safety: buildings, separation, and "
        "every no-fly zone from the time it took effect, pop-up and operator zones included)",
    )
    p.add_argument(
        "--planner-thread", action="store_true", help="plan in a thread, not a worker process"
    )
    p.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="send the planning jobs (initial plan, replans) to a Ray cluster: 'local' (a Ray "
        "instance here), HOST:PORT, ray://HOST:PORT or auto (needs the 'scale' extra); when it "
        "cannot be reached or a job fails there, the local planner worker runs it (logged)",
    )
    p.add_argument(
        "--ray-connect-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="how long after the start a planning job waits for the Ray cluster before it runs "
        "on the local worker (default 30)",
    )
    p.add_argument(
        "--report", type=Path, default=None, metavar="F", help="write the final report (JSON)"
    )
    p.add_argument(
        "--forward",
        action="append",
        default=[],
        metavar="udpout:HOST:PORT",
        help="also send every vehicle frame to this watcher (QGC, MAVProxy); what it sends back "
        "is refused and counted (read-only, see daemon/forward.py); repeatable",
    )
    p.add_argument(
        "--signing-key-file",
        type=Path,
        default=None,
        metavar="F",
        help="MAVLink 2 signing key of the team (64 hex digits or a passphrase; default: the "
        "mission's signing_key_file; vehicles may have their own): sign everything sent, drop "
        "unsigned, badly signed and replayed frames",
    )
    p.add_argument(
        "--signing-allow-unsigned",
        action="store_true",
        help="with --signing-key-file, still accept unsigned frames (counted in the link stats)",
    )
    p.add_argument(
        "--signing-provision",
        action="store_true",
        help="with --signing-key-file, send the key (SETUP_SIGNING) to vehicles heard unsigned on "
        "tcp: links (a wire to SITL or a companion; never over a radio, the key goes in clear)",
    )
    p.add_argument(
        "--hold-mode",
        default=None,
        metavar="MODE",
        help="the mode vehicles hold in (default: the autopilot's own, BRAKE on ArduCopter, "
        "LOITER on PX4)",
    )
    p.add_argument(
        "--replan-fly-on",
        action="store_true",
        help="affected vehicles keep flying while they are replanned (the planner is given where "
        "they will be), instead of holding (BRAKE) until their new paths are on board",
    )


def links_for(mission, given: list[str] | None) -> list[str]:  # noqa: ANN001
    if given:
        return list(dict.fromkeys(given))
    from_mission = [v.link for v in mission.vehicles if v.link]
    return list(dict.fromkeys(from_mission)) or [DEFAULT_UDP_LISTEN]


async def serve(orch: Orchestrator) -> dict:
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, orch.stop)
    try:
        return await orch.run()
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.remove_signal_handler(sig)


def run(args: argparse.Namespace) -> int:
    from gcs_planner.mavlink.signing import load_key_file
    from gcs_planner.mission import load

    mission = load(args.mission)
    team_file = args.signing_key_file or mission.signing_key_file
    key = None if team_file is None else load_key_file(team_file)
    vehicle_keys = {
        v.sysid: load_key_file(v.signing_key_file) for v in mission.vehicles if v.signing_key_file
    }
    cfg = DaemonConfig(
        links=links_for(mission, args.link),
        launch=args.launch,
        api_port=None if args.no_api else args.api_port,
        state_dir=args.state_dir or default_state_dir(),
        token=args.token,
        token_file=args.token_file,
        wait_vehicles_s=args.wait,
        time_scale=args.time_scale,
        planner="thread" if args.planner_thread else "process",
        ray=args.ray,
        ray_connect_timeout_s=args.ray_connect_timeout,
        exit_when_done=args.exit_when_done,
        fresh=args.fresh,
        replan_hold=not args.replan_fly_on,
        signing_key=key,
        signing_keys=vehicle_keys,
        signing_require=not args.signing_allow_unsigned,
        signing_provision=args.signing_provision,
        forward=list(args.forward),
        hold_mode=args.hold_mode,
        set_vertical_rates=not args.keep_vehicle_rates,
    )
    orch = Orchestrator(mission, cfg)
    report = asyncio.run(serve(orch))
    safe = True
    if args.exit_when_done:
        # flown safety from telemetry (daemon.verdict: exact, against every zone in force, each
        # from when it took effect): an unsafe flight is an error, never exit 0
        from gcs_planner.daemon.verdict import flown_verdict

        fs = flown_verdict(orch)
        report["flown_safety"] = fs.as_dict()
        for msg in fs.violations:
            logging.getLogger(__name__).error("unsafe flight: %s", msg)
        safe = fs.ok
        # a vehicle left holding after its replan kept failing did not finish: never exit 0
        for v in report.get("not_finished", []):
            logging.getLogger(__name__).error(
                "vehicle %s did not finish: %s", v["name"], v["reason"]
            )
            safe = False
    if args.report:
        args.report.write_text(json.dumps(report, indent=1, default=str))
    return 0 if safe else 1
