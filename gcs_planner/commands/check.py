"""``gcs-planner check MISSION``: validate a mission file and print a summary a person can scan."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from gcs_planner.errors import MissionFileError
from gcs_planner.mission.loader import load_mission
from gcs_planner.mission.model import Mission

HELP = "validate a mission file and summarise it"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "mission", help="mission YAML file, or the name of an embedded mission (small, paper, ...)"
    )
    p.add_argument(
        "-v",
        "--all-errors",
        action="store_true",
        help="print every error found, one per line, not only the first (as does gcs-planner -v)",
    )


def _warnings(m: Mission) -> list[str]:
    """Obvious difficulties that are not errors: the planner may still find a way."""
    out = []
    s = m.planner
    lengths = {v.name: float(np.linalg.norm(v.goal_m - v.start_m)) for v in m.vehicles}
    # time window of eqs. 13-14 on straight lines: empty means speeds alone cannot synchronise arrival
    lo = max(lengths[v.name] / v.speed_max_mps for v in m.vehicles)
    hi = min(lengths[v.name] / v.speed_min_mps for v in m.vehicles)
    if lo > hi:
        out.append(
            f"straight-line arrival window is empty ({lo:.0f} s > {hi:.0f} s): short paths will "
            "need lengthening to arrive together"
        )
    tall = [b for b in m.world.buildings if b.height_m + s.building_safety_m > s.altitude_max_m]
    if m.world.buildings:
        out.append(
            f"{len(tall)} of {len(m.world.buildings)} buildings cannot be overflown under the "
            f"{s.altitude_max_m:.0f} m ceiling with {s.building_safety_m:.0f} m clearance"
        )
    for v in m.vehicles:
        if v.range_m < 1.2 * lengths[v.name]:
            out.append(
                f"{v.name}: range {v.range_m:.0f} m leaves under 20 % margin over the straight line"
            )
    return out


def summary(m: Mission) -> str:
    w = m.world
    lines = [
        f"mission   {m.name}  ({m.source})",
        f"origin    {m.origin.lat_deg:.6f}, {m.origin.lon_deg:.6f}, {m.origin.alt_m:.1f} m",
        f"bounds    E [{w.bounds_min_m[0]:.0f}, {w.bounds_max_m[0]:.0f}]  N [{w.bounds_min_m[1]:.0f}, "
        f"{w.bounds_max_m[1]:.0f}]  U [{w.bounds_min_m[2]:.0f}, {w.bounds_max_m[2]:.0f}] m",
    ]
    if w.buildings:
        h = np.array([b.height_m for b in w.buildings])
        lines.append(
            f"buildings {len(w.buildings)}  height {h.min():.0f}-{h.max():.0f} m (median {np.median(h):.0f} m)"
        )
    else:
        lines.append("buildings 0")
    lines.append(
        f"wind      {len(w.wind_zones)} zone(s)    no-fly {len(w.no_fly_zones)} zone(s)    "
        f"scheduled events {len(m.events)}"
    )
    s = m.planner
    lines.append(
        f"planner   {s.algorithm}  M={s.pigeons} Nc1={s.iterations_geomagnetic} "
        f"Nc2={s.iterations_landmark} D={s.waypoints} seed={s.seed}  band {s.altitude_min_m:.0f}-"
        f"{s.altitude_max_m:.0f} m  separation {s.separation_m:.0f} m"
    )
    lines.append("")
    lines.append(
        f"{'vehicle':<10} {'sysid':>5} {'straight m':>10} {'speed m/s':>10} {'range m':>8} {'R_min m':>8}  link"
    )
    for v in m.vehicles:
        d = float(np.linalg.norm(v.goal_m - v.start_m))
        lines.append(
            f"{v.name:<10} {v.sysid:>5} {d:>10.0f} {v.speed_min_mps:>4.1f}-{v.speed_max_mps:<5.1f} "
            f"{v.range_m:>8.0f} {v.turn_radius_m:>8.1f}  {v.link or '-'}"
        )
    for e in m.events:
        lines.append(f"event     at {e.at_s:.0f} s: {e.kind} '{e.zone.name}'")
    warnings = _warnings(m)
    if warnings:
        lines.append("")
        lines.extend(f"note: {w}" for w in warnings)
    return "\n".join(lines)


def feasibility(m: Mission) -> None:
    """The planner's own up-front tests (``planning.vehicle_path.check_endpoints``): what
    ``plan`` would reject before optimising is rejected here, with the same message."""
    from gcs_planner.planning.config import PlannerConfig
    from gcs_planner.planning.vehicle_path import check_endpoints, geometry_for

    geo = geometry_for(m, PlannerConfig(settings=m.planner))
    for v in m.vehicles:
        check_endpoints(v, v.start_m, geo)


def run(args: argparse.Namespace) -> int:
    try:
        m = load_mission(args.mission)
    except MissionFileError as exc:
        if not (args.all_errors or getattr(args, "verbose", 0)) or len(exc.all_errors()) < 2:
            raise
        for e in exc.all_errors():
            print(f"gcs-planner: {e}", file=sys.stderr)
        print(f"gcs-planner: {len(exc.all_errors())} errors", file=sys.stderr)
        return 2
    feasibility(m)
    print(summary(m))
    print("\nok")
    return 0
