"""``gcs-planner reference MISSION``: the certified bracket on each vehicle's shortest flyable path.

Prints, per vehicle, the straight-line distance, the lower and upper bounds of
``planning.reference.reference_bounds`` (same safety distance, band, no-fly margin and takeoff
altitude the planner uses), their gap and the compute time; ``--json`` also writes them (with the
upper-bound path) for benchmarks and plots.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from gcs_planner.console import TaskProgress
from gcs_planner.errors import InfeasibleMissionError, MissionFileError
from gcs_planner.mission.loader import load_mission
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.reference import reference_bounds

HELP = "reference optimum bounds for each vehicle's path"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", help="mission YAML file, or an embedded mission name (small, paper)")
    p.add_argument("--vehicle", action="append", help="only this vehicle (name; repeatable)")
    p.add_argument(
        "--levels",
        type=int,
        default=6,
        help="altitude levels splitting the band (default 6; more: a tighter lower bound when "
        "paths climb over roofs, slower; paper.yaml takes about 2 min per vehicle at 4)",
    )
    p.add_argument(
        "--quad-segs",
        type=int,
        default=2,
        help="segments per quarter circle of the round safety buffers (default 2; 4-8 tighter)",
    )
    p.add_argument(
        "--effort",
        type=int,
        default=30,
        help="search rounds per secondary level (more: tighter, slower; default 30)",
    )
    p.add_argument(
        "--soft-wind",
        action="store_true",
        help="treat wind zones as soft (cost only); default: keep out of their cylinders, like "
        "the planner",
    )
    p.add_argument("--json", metavar="FILE", help="also write the bounds and upper paths as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
    if any(b.solid is not None for b in mission.world.buildings):
        # the bounds are computed on prisms; a mesh's enclosing prisms would give a valid upper
        # bound but no valid lower bound (the true shapes leave room the prisms fill)
        raise MissionFileError(
            "the reference bounds are computed on prism buildings, not on a mesh's true shapes",
            file=str(args.mission),
            field="world.mesh",
        )
    s = mission.planner
    vehicles = [v for v in mission.vehicles if not args.vehicle or v.name in args.vehicle]
    if not vehicles:
        raise InfeasibleMissionError(f"no vehicle named {', '.join(args.vehicle)}")
    print(
        f"reference optimum for {mission.name}: safety {s.building_safety_m:g} m, band "
        f"{s.altitude_min_m:g}-{s.altitude_max_m:g} m, no-fly margin {s.no_fly_margin_m:g} m\n"
    )
    head = "| vehicle | straight m | lower m | upper m | gap % | lower exact | time s |"
    print(head)
    print("|---|---:|---:|---:|---:|---|---:|")
    out = []
    for v in vehicles:
        t0 = time.perf_counter()
        bar = TaskProgress(v.name, None, enabled=not args.quiet, unit="level")

        def levels_done(done: int, total: int, bound: str, bar: TaskProgress = bar) -> None:
            bar.total = total
            bar.advance(done - bar.n, f"{bound} bound")

        try:
            r = reference_bounds(
                mission.world,
                v.start_m,
                v.goal_m,
                safety_m=s.building_safety_m,
                # the planner's band: the mission's, clipped to the world's vertical bounds
                altitude_min_m=max(s.altitude_min_m, float(mission.world.bounds_min_m[2])),
                altitude_max_m=min(s.altitude_max_m, float(mission.world.bounds_max_m[2])),
                no_fly_margin_m=s.no_fly_margin_m,
                takeoff_altitude_m=v.takeoff_altitude_m,
                wind_zones_hard=not args.soft_wind and PlannerConfig().wind_inside_infeasible,
                levels=args.levels,
                quad_segs=args.quad_segs,
                effort=args.effort,
                progress=levels_done,
            )
        except InfeasibleMissionError as exc:
            raise InfeasibleMissionError(exc.reason, vehicle=v.name) from exc
        finally:
            bar.close()
        dt = time.perf_counter() - t0
        print(
            f"| {v.name} | {r.straight_m:.1f} | {r.lower_m:.1f} | {r.upper_m:.1f} | "
            f"{100 * r.gap:.2f} | {'yes' if r.lower_exact else 'no'} | {dt:.1f} |",
            flush=True,
        )
        out.append(
            {
                "name": v.name,
                "sysid": v.sysid,
                "straight_m": r.straight_m,
                "lower_m": r.lower_m,
                "upper_m": r.upper_m,
                "gap": r.gap,
                "lower_exact": r.lower_exact,
                "lower_level_m": list(r.lower_level_m),
                "upper_level_m": r.upper_level_m,
                "vertical_m": r.vertical_m,
                "time_s": dt,
                "upper_path_m": r.upper_path_m.round(3).tolist(),
                "notes": list(r.notes),
            }
        )
    print(
        "\nlower: no flyable path can be shorter; upper: a flyable path of that length exists "
        "(geometric: clearance, band, zones; no turn or climb limits)"
    )
    if args.json:
        Path(args.json).write_text(json.dumps({"mission": mission.name, "vehicles": out}, indent=1))
    return 0
