"""``gcs-planner world MISSION --geojson FILE``: export the world for any GIS tool."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from gcs_planner.mission.loader import load_mission

HELP = "export a mission's world as GeoJSON"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", help="mission YAML file or embedded mission name")
    p.add_argument(
        "--geojson",
        required=True,
        metavar="FILE",
        help="write buildings (lon/lat, height m), wind and no-fly zones as GeoJSON",
    )


def run(args: argparse.Namespace) -> int:
    from gcs_planner.world.geojson import world_to_geojson

    m = load_mission(args.mission)
    data = world_to_geojson(m.world, m.origin)
    out = Path(args.geojson)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data))
    print(f"wrote {out}: {len(data.get('features', []))} features")
    return 0
