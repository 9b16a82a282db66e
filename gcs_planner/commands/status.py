"""``gcs-planner status``: each vehicle and the plan, from a running daemon's control API."""

from __future__ import annotations

import argparse
import json

from gcs_planner.daemon.client import ApiClient, add_client_arguments

HELP = "status of a running daemon (control API)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_client_arguments(p)
    p.add_argument("--json", action="store_true", help="print the raw JSON")


def _fmt(x: object, nd: int = 1) -> str:
    return "-" if x is None else f"{x:.{nd}f}" if isinstance(x, float) else str(x)


def run(args: argparse.Namespace) -> int:
    st = ApiClient.from_args(args).request("GET", "/status")
    if args.json:
        print(json.dumps(st, indent=2))
        return 0
    print(
        f"mission {st.get('mission')}  phase {st.get('phase')}  plan revision {st.get('plan_revision')}  "
        f"mission time {_fmt(st.get('mission_time_s'))} s  zones {len(st.get('zones', []))}"
    )
    head = f"{'vehicle':8} {'sysid':>5} {'link':5} {'mode':9} {'armed':5} {'seq':>4} {'east':>7} {'north':>7} {'up':>6} {'uploads':>7} {'replans':>7}  state"
    print(head)
    for v in st.get("vehicles", []):
        pos = v.get("position_enu_m") or [None, None, None]
        print(
            f"{v['name']:8} {v['sysid']:>5} {'up' if v.get('connected') else 'LOST':5} {v.get('mode', '-'):9} "
            f"{'yes' if v.get('armed') else 'no':5} {v.get('current_seq', -1):>4} {_fmt(pos[0]):>7} {_fmt(pos[1]):>7} "
            f"{_fmt(pos[2]):>6} {v.get('uploads', 0):>7} {v.get('replans', 0):>7}  {v.get('state', '')}"
        )
    return 0
