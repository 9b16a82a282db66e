"""``gcs-planner nofly add|list|remove``: manage the no-fly zones of a running daemon.

``nofly add --polygon LAT,LON LAT,LON LAT,LON ... | --circle LAT,LON,R [--floor M] [--ceiling M]
[--name N] [--enu] [--no-wait]`` (with ``--enu`` the coordinates are east,north metres about the
mission origin). The body is the mission file's zone vocabulary. ``add`` follows the daemon's replan
(``GET /events/ID``) and exits 1 when it failed; with ``--no-wait`` it returns once accepted.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

from gcs_planner.console import table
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
    a = sub.add_parser(
        "add",
        help="add a zone (the daemon replans the vehicles it affects)",
        formatter_class=p.formatter_class,
    )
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
    a.add_argument(
        "--no-wait", action="store_true", help="return once accepted; do not follow the replan"
    )
    a.add_argument(
        "--wait",
        type=float,
        default=120.0,
        metavar="S",
        help="follow the replan this long at most",
    )
    ls = sub.add_parser("list", help="list the zones", formatter_class=p.formatter_class)
    rm = sub.add_parser("remove", help="remove a zone by name", formatter_class=p.formatter_class)
    rm.add_argument("name")
    for sp in (a, ls, rm):
        add_client_arguments(sp)
        sp.add_argument(
            "--json", action="store_true", help="print the daemon's JSON answer instead"
        )


def zone_body(args: argparse.Namespace) -> dict[str, object]:
    """The request body: a zone in the mission file's vocabulary (the daemon validates it)."""
    body: dict[str, object] = {"floor_m": args.floor}
    if args.ceiling is not None:
        body["ceiling_m"] = args.ceiling
    if args.name:
        body["name"] = args.name
    if args.polygon is not None:
        if len(args.polygon) < 3:
            raise ApiError("a polygon needs at least 3 vertices")
        body["polygon_m" if args.enu else "polygon_lla"] = args.polygon
    else:
        a, b, r = args.circle
        body["circle"] = {"center_m" if args.enu else "center_lla": [a, b], "radius_m": r}
    return body


def _shape(z: dict[str, Any]) -> str:
    c = z.get("circle")
    if c is not None:
        e, n = c["center_m"]
        return f"circle r {c['radius_m']:g} m at E {e:.0f} N {n:.0f}"
    return f"polygon of {len(z['polygon_m'])} vertices"


def _height(x: object, none: str) -> str:
    return none if x is None else f"{x:g}"


def zones_table(zones: list[dict[str, Any]]) -> str:
    """The zones as a table (ENU metres about the mission origin); no ceiling reads ``unlimited``."""
    if not zones:
        return "no zones"
    since = any(z.get("since_s") is not None for z in zones)
    rows = [
        [
            z["name"],
            _shape(z),
            _height(z.get("floor_m"), "0"),
            _height(z.get("ceiling_m"), "unlimited"),
        ]
        + ([_height(z.get("since_s"), "-")] if since else [])
        for z in zones
    ]
    header = ["zone", "shape (m about the origin)", "floor m", "ceiling m"]
    header += ["since s"] if since else []
    return table(header, rows, right={"floor m", "ceiling m", "since s"})


def added_text(out: dict[str, Any]) -> tuple[str, bool]:
    """What ``nofly add`` tells a person, and whether the daemon reported a failure."""
    lines = [zones_table([out["zone"]])] if "zone" in out else []
    result = out.get("result", out)
    if result.get("queued"):
        lines.append("the daemon is still replanning; see gcs-planner status")
    elif result.get("error"):
        lines.append(f"replanning FAILED: {result['error']} (the affected vehicles hold)")
    elif result.get("affected"):
        took = result.get("replan_latency_s")
        lines.append(
            f"replanned sysid {', '.join(str(s) for s in result['affected'])}"
            + (f" in {took:.2f} s" if isinstance(took, (int, float)) else "")
        )
    elif "affected" in result:
        lines.append("the zone crosses no remaining path: fences updated, nothing replanned")
    elif result.get("ignored"):
        lines.append(f"ignored: {result['ignored']}")
    return "\n".join(lines), bool(result.get("error"))


def follow(client: ApiClient, accepted: dict[str, object], wait_s: float) -> dict[str, object]:
    """Poll the accepted operation's event until it is done or failed (ApiError on timeout)."""
    url = str(accepted["status_url"])
    end = time.monotonic() + wait_s
    delay_s = 0.1
    while True:
        ev = client.request("GET", url)
        if ev["state"] in ("done", "failed"):
            return dict(ev)
        if time.monotonic() >= end:
            raise ApiError(f"event {accepted['event']} still {ev['state']} after {wait_s:.0f} s")
        time.sleep(delay_s)  # polling a remote daemon: nothing local to await
        delay_s = min(delay_s * 1.5, 1.0)


def run(args: argparse.Namespace) -> int:
    client = ApiClient.from_args(args)
    if args.action == "add":
        out = client.request("POST", "/nofly", zone_body(args))
        if not args.no_wait:  # follow the replan; a failed one is exit 1
            ev = follow(client, out, args.wait)
            out = {**out, "state": ev["state"], "result": ev.get("result") or {}}
        text, failed = added_text(out)
        if args.no_wait and not args.json:
            text += f"\naccepted as event {out['event']} ({out['status_url']})"
        print(json.dumps(out, indent=2) if args.json else text)
        return 1 if failed else 0
    if args.action == "remove":
        out = client.request("DELETE", f"/nofly/{args.name}")
        print(json.dumps(out, indent=2) if args.json else f"removed zone {out['removed']}")
        return 0
    zones = client.request("GET", "/nofly")["zones"]
    print(json.dumps({"zones": zones}, indent=2) if args.json else zones_table(zones))
    return 0
