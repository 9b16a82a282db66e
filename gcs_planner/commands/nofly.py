"""``gcs-planner nofly add|list|remove``: manage the no-fly zones of a running daemon.

``nofly add --polygon LAT,LON LAT,LON LAT,LON ... | --circle LAT,LON,R [--floor M] [--ceiling M]
[--name N] [--enu]`` (with ``--enu`` the coordinates are east,north metres about the mission origin).
"""

from __future__ import annotations

import argparse
import json

from gcs_planner.daemon.client import ApiClient, add_client_arguments
from gcs_planner.errors import ApiError

HELP = "add / list / remove no-fly zones on a running daemon"


def _pair(text: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"'{text}' is not NUMBER,NUMBER") from exc
    if len(vals) != 2:
        raise argparse.ArgumentTypeError(f"'{text}' is not NUMBER,NUMBER")
    return vals


def _triple(text: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"'{text}' is not LAT,LON,RADIUS") from exc
    if len(vals) != 3:
        raise argparse.ArgumentTypeError(f"'{text}' is not LAT,LON,RADIUS")
    return vals


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    a = sub.add_parser("add", help="add a zone (the daemon replans the vehicles it affects)")
    shape = a.add_mutually_exclusive_group(required=True)
    shape.add_argument(
        "--polygon", nargs="+", type=_pair, metavar="LAT,LON", help="three or more vertices"
    )
    shape.add_argument(
        "--circle", type=_triple, metavar="LAT,LON,R", help="centre and radius in metres"
    )
    a.add_argument(
        "--floor", type=float, default=0.0, metavar="M", help="floor above home, m (default 0)"
    )
    a.add_argument(
        "--ceiling",
        type=float,
        default=None,
        metavar="M",
        help="ceiling above home, m (default none)",
    )
    a.add_argument("--name", help="zone name (default zone-N)")
    a.add_argument(
        "--enu", action="store_true", help="coordinates are east,north metres about the origin"
    )
    add_client_arguments(a)
    ls = sub.add_parser("list", help="list the zones")
    add_client_arguments(ls)
    rm = sub.add_parser("remove", help="remove a zone by name")
    rm.add_argument("name")
    add_client_arguments(rm)


def zone_body(args: argparse.Namespace) -> dict[str, object]:
    body: dict[str, object] = {"floor_m": args.floor, "ceiling_m": args.ceiling}
    if args.name:
        body["name"] = args.name
    if args.polygon is not None:
        if len(args.polygon) < 3:
            raise ApiError("a polygon needs at least 3 vertices")
        body["polygon_enu_m" if args.enu else "polygon"] = args.polygon
    else:
        a, b, r = args.circle
        body["circle_enu_m" if args.enu else "circle"] = (
            {"center_m": [a, b], "radius_m": r}
            if args.enu
            else {"lat_deg": a, "lon_deg": b, "radius_m": r}
        )
    return body


def run(args: argparse.Namespace) -> int:
    client = ApiClient.from_args(args)
    if args.action == "add":
        out = client.request("POST", "/nofly", zone_body(args))
        print(json.dumps(out, indent=2))
    elif args.action == "remove":
        out = client.request("DELETE", f"/nofly/{args.name}")
        print(f"removed {out['removed']}")
    else:
        zones = client.request("GET", "/nofly")["zones"]
        if not zones:
            print("no zones")
        for z in zones:
            shape = (
                f"circle r={z['radius_m']} m at {z['center_m']}"
                if z.get("center_m") is not None
                else f"polygon of {len(z['polygon_m'])} vertices"
            )
            print(f"{z['name']:12} {shape}  floor {z['floor_m']} m  ceiling {z.get('ceiling_m')} m")
    return 0
