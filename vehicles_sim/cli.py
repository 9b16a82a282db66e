"""The ``vehicles-sim`` command: simulated vehicles on UDP, from a mission file or a count.

    vehicles-sim MISSION.yaml [flags]            one vehicle per mission vehicle, at its start
    vehicles-sim --vehicles N --origin LAT,LON[,ALT] [flags]

Ports: vehicle i (0-based, in file order) binds 127.0.0.1:(base-port + i); ``--base-port 0``
takes ephemeral ports. ``--ports-file FILE`` writes ``{"sysid": port, ...}`` as JSON once every
socket is bound (written atomically: scripts can poll for it). Every vehicle sends to the ground
station at ``--gcs`` (default 127.0.0.1:14550) and answers whoever talks to it.
``--track-file FILE`` appends where every vehicle truly is, every ``--track-period`` simulated
seconds, one JSON line each (``{"t_s": sim time, "wall_s": epoch, "enu_m": {"sysid": [e, n, u]}}``,
flushed per line): the ground truth a test compares the ground station's telemetry with.
Exit: SIGINT or SIGTERM stop cleanly with status 0; a bad mission file or flag exits 2.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import os
import signal
import sys
import time
from pathlib import Path

import yaml

from .codec import signing_key
from .geo import GeoOrigin, lla_to_enu
from .params import FENCE_ACTIONS
from .runner import SimConfig, Simulation, SimVehicleSpec

log = logging.getLogger("vehicles_sim")


class UsageError(Exception):
    """A problem the user can fix (bad file, bad flag): one line, exit status 2."""


class _HelpFormatter(argparse.HelpFormatter):
    """``--help`` with each option's default (unless its help says it, or it has none to show)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if (
            action.option_strings
            and d is not None
            and d is not False
            and d != argparse.SUPPRESS
            and not (isinstance(action, argparse._CountAction) and d == 0)
            and "default" not in text
        ):
            text += " (default: %(default)s)"
        return text


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="vehicles-sim",
        formatter_class=_HelpFormatter,
        description="SITL-style kinematic copters, each a MAVLink 2 endpoint on UDP (ArduCopter semantics).",
    )
    p.add_argument(
        "mission", nargs="?", help="mission YAML (origin + vehicles with sysid and start)"
    )
    p.add_argument("--vehicles", type=int, help="number of vehicles when no mission file is given")
    p.add_argument("--origin", help="LAT,LON[,ALT] for --vehicles (degrees, metres AMSL)")
    p.add_argument(
        "--spacing-m", type=float, default=10.0, help="east spacing of --vehicles starts"
    )
    p.add_argument(
        "--gcs", default="127.0.0.1:14550", help="ground station HOST:PORT ('none': peers only)"
    )
    p.add_argument(
        "--base-port", type=int, default=14560, help="vehicle i binds base+i; 0 = ephemeral"
    )
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument(
        "--telemetry-hz", type=float, default=10.0, help="position/attitude stream rate (wall)"
    )
    p.add_argument(
        "--loss", type=float, default=0.0, help="packet loss probability, each direction"
    )
    p.add_argument("--latency-ms", type=float, default=0.0, help="added one-way latency")
    p.add_argument("--duplicate", type=float, default=0.0, help="packet duplication probability")
    p.add_argument(
        "--reorder", type=float, default=0.0, help="probability of an extra random delay"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of impairment and gusts")
    p.add_argument(
        "--fence-action",
        choices=sorted(FENCE_ACTIONS),
        default="report",
        help="what a vehicle does on a fence breach",
    )
    p.add_argument(
        "--legacy-requests", action="store_true", help="ask with MISSION_REQUEST (ArduCopter 4.7)"
    )
    p.add_argument(
        "--no-home-placeholder", action="store_true", help="PX4-style: seq 0 is a real item"
    )
    p.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="what the vehicles say they are: HEARTBEAT.autopilot and custom-mode numbers "
        "(px4 also means no home placeholder)",
    )
    p.add_argument(
        "--ardupilot-frames",
        action="store_true",
        help="downloads return non-INT frames (ArduCopter 4.7)",
    )
    p.add_argument("--wind", help="steady wind E,N in m/s")
    p.add_argument("--gusts", type=float, default=0.0, help="gust standard deviation, m/s")
    p.add_argument(
        "--signing-key",
        metavar="KEY",
        help="MAVLink 2 signing: 64 hex digits or a passphrase (its SHA-256), or @FILE holding "
        "either; every frame is signed, unsigned/badly signed/replayed frames are dropped",
    )
    p.add_argument(
        "--signing-allow-unsigned",
        action="store_true",
        help="with --signing-key, still accept unsigned frames (counted)",
    )
    p.add_argument("--ports-file", help="write {sysid: port} JSON here once bound")
    p.add_argument("--track-file", help="append every vehicle's true position here (JSON lines)")
    p.add_argument(
        "--track-period", type=float, default=0.5, help="simulated seconds between track lines"
    )
    p.add_argument("-v", "--verbose", action="count", default=0, help="also log every command")
    return p


def _floats(text: str, n_min: int, n_max: int, what: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise UsageError(
            f"{what}: expected {n_min}-{n_max} comma-separated numbers, got {text!r}"
        ) from None
    if not n_min <= len(values) <= n_max:
        raise UsageError(f"{what}: expected {n_min}-{n_max} comma-separated numbers, got {text!r}")
    return values


def vehicles_from_file(path: str) -> tuple[GeoOrigin, list[SimVehicleSpec]]:
    """Origin and vehicles of a gcs-planner mission file (only the keys the simulator needs)."""
    try:
        doc = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise UsageError(f"{path}: cannot read ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise UsageError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict):
        raise UsageError(f"{path}: expected a mapping at the top level")
    try:
        o = doc["origin"]
        origin = GeoOrigin(float(o["lat_deg"]), float(o["lon_deg"]), float(o.get("alt_m", 0.0)))
    except (KeyError, TypeError, ValueError):
        raise UsageError(f"{path}: 'origin' needs lat_deg, lon_deg (and alt_m)") from None
    specs = []
    for k, v in enumerate(doc.get("vehicles") or []):
        where = f"{path}: vehicles[{k}]"
        try:
            sysid = int(v.get("sysid", k + 1))
            if "start_m" in v:
                start = tuple(float(x) for x in v["start_m"])
            elif "start_lla" in v:
                start = tuple(
                    float(x) for x in lla_to_enu([float(x) for x in v["start_lla"]], origin)
                )
            else:
                raise UsageError(f"{where}: needs start_m [e, n, u] or start_lla [lat, lon, alt]")
            if len(start) != 3:
                raise UsageError(f"{where}: start needs three numbers")
            speed = v.get("speed_mps", {})
            speed_max = float(speed.get("max", 15.0)) if isinstance(speed, dict) else float(speed)
            specs.append(
                SimVehicleSpec(
                    sysid=sysid,
                    start_enu_m=start,  # type: ignore[arg-type]
                    name=str(v.get("name", f"vehicle{sysid}")),
                    speed_max_mps=speed_max,
                    turn_radius_m=float(v.get("turn_radius_m", 15.0)),
                    climb_rate_mps=float(v.get("climb_rate_mps", 5.0)),
                    descent_rate_mps=float(v.get("descent_rate_mps", 3.0)),
                )
            )
        except (TypeError, ValueError, AttributeError) as exc:
            raise UsageError(f"{where}: {exc}") from None
    if not specs:
        raise UsageError(f"{path}: no vehicles")
    return origin, specs


def config_from_args(args: argparse.Namespace) -> SimConfig:
    if args.mission:
        origin, specs = vehicles_from_file(args.mission)
    else:
        if not args.vehicles or not args.origin:
            raise UsageError("give a MISSION.yaml, or --vehicles N with --origin LAT,LON[,ALT]")
        lla = _floats(args.origin, 2, 3, "--origin")
        origin = GeoOrigin(lla[0], lla[1], lla[2] if len(lla) > 2 else 0.0)
        specs = [
            SimVehicleSpec(i + 1, (i * args.spacing_m, 0.0, 0.0), f"vehicle{i + 1}")
            for i in range(args.vehicles)
        ]
    if args.gcs.lower() == "none":
        gcs_host, gcs_port = "127.0.0.1", 0
    else:
        host, _, port = args.gcs.rpartition(":")
        if not host or not port.isdigit():
            raise UsageError(f"--gcs: expected HOST:PORT, got {args.gcs!r}")
        gcs_host, gcs_port = host, int(port)
    wind = tuple(_floats(args.wind, 2, 2, "--wind")) if args.wind else (0.0, 0.0)
    if args.speedup <= 0:
        raise UsageError("--speedup must be positive")
    key = None
    if args.signing_key:
        text = args.signing_key
        if text.startswith("@"):
            try:
                text = Path(text[1:]).read_text()
            except OSError as exc:
                raise UsageError(
                    f"--signing-key: cannot read {text[1:]} ({exc.strerror})"
                ) from None
        try:
            key = signing_key(text)
        except ValueError as exc:
            raise UsageError(f"--signing-key: {exc}") from None
    return SimConfig(
        origin.lat_deg, origin.lon_deg, origin.alt_m, specs,
        gcs_host=gcs_host, gcs_port=gcs_port, base_port=args.base_port, speedup=args.speedup,
        telemetry_hz=args.telemetry_hz, loss=args.loss, latency_s=args.latency_ms / 1000.0,
        duplicate=args.duplicate, reorder=args.reorder, seed=args.seed,
        fence_action=args.fence_action, home_placeholder=not args.no_home_placeholder,
        autopilot=args.autopilot,
        legacy_requests=args.legacy_requests, ardupilot_frames=args.ardupilot_frames, wind_mps=wind, gust_sigma_mps=args.gusts,  # type: ignore[arg-type]
        signing_key=key, signing_require=not args.signing_allow_unsigned,
    )  # fmt: skip


def _write_ports(path: str, ports: dict[int, int]) -> None:
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as fh:
        json.dump({str(k): v for k, v in ports.items()}, fh)
    os.replace(tmp, path)


async def _write_track(sim: Simulation, path: str, period_s: float) -> None:
    """Every ``period_s`` simulated seconds, one line of true positions (module docstring)."""
    with open(path, "a", buffering=1) as fh:  # line-buffered: a killed simulator loses no line
        while True:
            pos = {
                str(s): [round(float(x), 3) for x in sim.fleet.pos_m[v.index]]
                for s, v in sim.vehicles.items()
            }
            line = {"t_s": round(sim.sim_time_s, 3), "wall_s": time.time(), "enu_m": pos}
            fh.write(json.dumps(line) + "\n")
            await asyncio.sleep(period_s / sim.cfg.speedup)


async def run(
    cfg: SimConfig,
    ports_file: str | None,
    track_file: str | None = None,
    track_period_s: float = 0.5,
) -> int:
    sim = Simulation(cfg)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        await sim.start()
    except OSError as exc:
        await sim.stop()
        raise UsageError(f"cannot bind vehicle ports: {exc.strerror or exc}") from None
    try:
        if ports_file:
            _write_ports(ports_file, sim.ports)
        gcs = f"{cfg.gcs_host}:{cfg.gcs_port}" if cfg.gcs_port else "peers only"
        log.info(
            "%d vehicles up, speedup %gx, ground station %s", len(sim.vehicles), cfg.speedup, gcs
        )
        track = (
            asyncio.create_task(_write_track(sim, track_file, track_period_s))
            if track_file
            else None
        )
        await stop.wait()
        if track is not None:
            track.cancel()
        log.info("stopping at simulated t=%.1f s", sim.sim_time_s)
    finally:
        await sim.stop()
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    level = logging.DEBUG if args.verbose else logging.INFO
    logging.basicConfig(
        level=level, format="%(asctime)s %(levelname).1s %(message)s", stream=sys.stderr
    )
    try:
        cfg = config_from_args(args)
        if args.track_period <= 0:
            raise UsageError("--track-period must be positive")
        return asyncio.run(run(cfg, args.ports_file, args.track_file, args.track_period))
    except UsageError as exc:
        print(f"vehicles-sim: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"vehicles-sim: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
