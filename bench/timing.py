"""Planned paths flown by ArduCopter SITL and vehicles_sim, against the flight-time model.

    python bench/timing.py [--family SEED | --mission PATH] [--vehicles v1,v2] [--speedup 5]
        [--no-sitl]

Plans the mission (a generated family mission by default, seed 0), then flies each vehicle's
path alone, shifted to start at the origin, ending at its arrival waypoint (no landing), with
the climb and descent rates the daemon uploads (WPNAV_SPEED_UP/DN): once in SITL
(``../shared/ardupilot-sitl``, one instance per vehicle, its track from GLOBAL_POSITION_INT at
20 Hz) and once in vehicles_sim's pure autopilot and model (0.1 s steps). Per vehicle it prints
the time from the top of the takeoff column to arrival (first within 1 m of each vertex) as SITL
flew it and how far the model (``planning.flight.waypoint_times_s``) and vehicles_sim are from
it, then the takeoff to within 1 m of its top. The model's arrival differences between vehicles
are what the daemon's trim has to absorb in flight.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from corners import fly_sitl, fly_vehicles_sim, reach_times_s  # noqa: E402

from gcs_planner.console import HelpFormatter  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    ap.add_argument("--family", type=int, default=0, help="generated mission seed")
    ap.add_argument("--mission", type=Path, default=None, help="a mission file instead")
    ap.add_argument("--vehicles", default=None, help="comma-separated names (default: all)")
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--no-sitl", action="store_true", help="vehicles_sim and the model only")
    a = ap.parse_args()

    from gcs_planner.analysis.family import generated_mission
    from gcs_planner.mavlink.items import mission_items_from_waypoints
    from gcs_planner.mission import load
    from gcs_planner.planning import flight
    from gcs_planner.planning.config import PlannerConfig
    from gcs_planner.planning.planner import plan
    from vehicles_sim import items as it
    from vehicles_sim.geo import GeoOrigin

    m = load(a.mission) if a.mission else generated_mission(a.family, None)
    p = plan(m, np.random.default_rng(m.planner.seed), config=PlannerConfig(settings=m.planner))
    o = m.origin
    origin = GeoOrigin(o.lat_deg, o.lon_deg, o.alt_m)
    binary = None
    if not a.no_sitl:
        sys.path.insert(0, str(ROOT / "tests" / "integration"))
        from sitl_rig import find_sitl

        binary, why = find_sitl()
        if binary is None:
            print(f"no SITL ({why}): vehicles_sim and the model only")
    wanted = set(a.vehicles.split(",")) if a.vehicles else None
    print(f"{m.name}: {len(m.vehicles)} vehicles, planned arrival {p.arrival_time_s:.1f} s\n")
    print(
        "| vehicle | cruise m/s | stretches | SITL takeoff top -> arrival s | model - SITL s | "
        "vehicles_sim - SITL s | takeoff to 1 m of the top: SITL / vehicles_sim / model s |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for v, vp in zip(m.vehicles, p.vehicles, strict=True):
        if wanted and v.name not in wanted:
            continue
        w = np.asarray(vp.waypoints_m, dtype=float).copy()
        w[:, :2] -= w[0, :2]
        w = w[: flight.arrival_index(w) + 1]
        items = mission_items_from_waypoints(
            w,
            vp.cruise_speed_mps,
            dataclasses.replace(v, final_action="none"),
            o,
            takeoff=True,
            start_hold_s=vp.start_hold_s,
        )
        si = [
            it.MissionItem(i.seq, i.frame, i.command, 0, 1, i.param1, i.param2, i.param3,
                           i.param4, i.x, i.y, i.z)
            for i in items
        ]  # fmt: skip
        climb, descent = v.climb_rate_mps, v.descent_rate_mps
        tracks = {
            "sim": fly_vehicles_sim(
                si,
                origin,
                vp.cruise_speed_mps,
                climb_mps=climb,
                descent_mps=descent,
                speed_max_mps=v.speed_max_mps,
            )
        }
        if binary is not None:
            rates = {"WPNAV_SPEED_UP": climb * 100.0, "WPNAV_SPEED_DN": descent * 100.0}
            tracks["sitl"] = fly_sitl(binary, si, origin, a.speedup, timeout_s=900, params=rates)
        model_t = flight.waypoint_times_s(
            w, vp.cruise_speed_mps, climb, descent, stop_speed_mps=v.speed_max_mps,
            start_hold_s=vp.start_hold_s,
        )  # fmt: skip
        reach = {k: reach_times_s(t, w) for k, t in tracks.items()}
        # the model's time to within 1 m of the takeoff's top: its rest there less the last
        # metre of easing in (sqrt(2 d / b) at TAKEOFF_DECEL_MPS2)
        top_model = model_t[1] - np.sqrt(2.0 / flight.TAKEOFF_DECEL_MPS2)

        def after(r: np.ndarray) -> float:
            return float(r[-1] - r[1])

        ref = reach.get("sitl")
        cruise = after(model_t)
        sim = after(reach["sim"])
        cells = [
            f"{after(ref):.1f}" if ref is not None else "-",
            f"{cruise - after(ref):+.2f}" if ref is not None else f"(model {cruise:.1f})",
            f"{sim - after(ref):+.2f}" if ref is not None else f"(sim {sim:.1f})",
            " / ".join(
                [
                    f"{ref[1] - ref[0]:.1f}" if ref is not None else "-",
                    f"{reach['sim'][1] - reach['sim'][0]:.1f}",
                    f"{top_model:.1f}",
                ]
            ),
        ]
        print(
            f"| {v.name} | {vp.cruise_speed_mps:.2f} | {len(w) - 2} | " + " | ".join(cells) + " |",
            flush=True,
        )


if __name__ == "__main__":
    main()
