"""Flight safety benchmark: exact validation over the generated family, flown safety, arrivals.

    python bench/flight_safety.py offline --missions 50 --seeds 3 [--vehicles N]
    python bench/flight_safety.py flown --loss 0 0.1 0.2 0.3 [--runs 1]
    python bench/flight_safety.py ratio --missions 10

``offline``: each generated mission (``analysis.family``) x planner seed is planned; the uploaded
items are checked by the exact validator (``analysis.validate``, whole flight). Prints the plan
rate, the violation count, the offline arrival spread (flight-time model re-derived from the
items) and timings. ``flown``: ``gcs-planner demo`` on ``small`` in vehicles_sim at each loss;
prints each run's flown clearance / separation (telemetry, exact) and the flown arrival spread.
``ratio``: the whole-flight length over ``gcs-planner reference``'s bound per vehicle.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _family():  # type: ignore[no-untyped-def]
    """analysis.family from this tree, also when PYTHONPATH points at another checkout (the
    "before" column of ``ratio`` plans with that checkout's planner)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "family", ROOT / "gcs_planner" / "analysis" / "family.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.generated_mission


def offline(missions: int, seeds: int, vehicles: int | None, first: int) -> None:
    from gcs_planner.analysis.validate import validate
    from gcs_planner.errors import InfeasibleMissionError
    from gcs_planner.mavlink.items import mission_items
    from gcs_planner.planning.planner import plan

    generated_mission = _family()
    rows = []
    planned = failed = violations = 0
    spreads: list[float] = []
    t_plan: list[float] = []
    for k in range(first, first + missions):
        for s in range(seeds):
            m = generated_mission(k, vehicles)
            m = replace(m, planner=replace(m.planner, seed=1000 * k + s))
            t0 = time.perf_counter()
            try:
                p = plan(m, np.random.default_rng(1000 * k + s))
            except InfeasibleMissionError as exc:
                failed += 1
                rows.append(f"mission {k} seed {s}: {len(m.vehicles)} vehicles INFEASIBLE {exc}")
                continue
            t_plan.append(time.perf_counter() - t0)
            planned += 1
            items = {
                vp.sysid: mission_items(vp, m.vehicle(vp.sysid), m.origin) for vp in p.vehicles
            }
            r = validate(m, items, planned_arrival_s=p.arrival_time_s)
            violations += len(r.violations)
            arr = list(r.arrival_s.values())
            spreads.append(max(arr) - min(arr))
            if r.violations:
                rows.append(f"mission {k} seed {s}: {r.violations}")
            print(
                f"mission {k:3d} seed {s}: {len(m.vehicles):2d} vehicles  plan {t_plan[-1]:5.1f} s  "
                f"clear {r.min_clearance_m:5.2f} m  sep {r.min_separation_m:6.2f} m  "
                f"4D {r.min_approach_4d_m:6.1f} m  buffered {r.min_buffered_m:6.1f} m  spread {spreads[-1]:.3f} s  "
                f"violations {len(r.violations)}",
                flush=True,
            )
    print()
    for row in rows:
        print(row)
    n = planned + failed
    print(
        f"\nplanned {planned}/{n} ({100.0 * planned / max(n, 1):.0f} %), exact-test violations "
        f"{violations}, offline arrival spread max {max(spreads, default=0):.3f} s "
        f"(median {statistics.median(spreads) if spreads else 0:.3f} s), plan time median "
        f"{statistics.median(t_plan) if t_plan else 0:.1f} s"
    )


def flown(losses: list[float], runs: int, speedup: float) -> None:
    from gcs_planner.commands.demo import run_demo
    from gcs_planner.mission import load

    for loss in losses:
        for r in range(runs):
            m = load("small")
            with tempfile.TemporaryDirectory() as out:
                rep = asyncio.run(
                    run_demo(
                        m, out=Path(out), speedup=speedup, loss=loss, quiet=True, timeout_s=400
                    )
                )
            fs = rep["flown_safety"]
            arr = [v["arrival_time_s"] for v in rep["vehicles"] if v["arrival_time_s"] is not None]
            clr = min(x for x in fs["min_clearance_m"].values() if x is not None)
            sep = min(x for x in fs["min_separation_m"].values() if x is not None)
            print(
                f"small loss {loss:.0%} run {r}: flown clearance {clr:.2f} m (>= "
                f"{m.planner.building_safety_m - 1.0}), separation {sep:.2f} m (>= "
                f"{m.planner.separation_m - 1.0}), arrivals spread {max(arr) - min(arr):.1f} s, "
                f"ok {fs['ok']}, sample gap {fs['max_sample_gap_s']} s {fs['violations']}",
                flush=True,
            )


def ratio(missions: int, first: int) -> None:
    """Planned length to the goal (the landing column excluded: the reference has none) over the
    reference's upper bound, per vehicle of ``small`` and ``missions`` family members (``paper``'s
    5 km reference bounds take longer than this benchmark should)."""
    from gcs_planner.mission import load
    from gcs_planner.planning.planner import plan
    from gcs_planner.planning.reference import reference_bounds

    generated_mission = _family()
    ms = [load("small")] + [generated_mission(k, 3) for k in range(first, first + missions)]
    out = []
    for m in ms:
        p = plan(m, np.random.default_rng(m.planner.seed))
        s = m.planner
        for vp in p.vehicles:
            v = m.vehicle(vp.sysid)
            w = np.asarray(vp.waypoints_m, dtype=float)
            d = np.linalg.norm(w - v.goal_m, axis=1)
            k = int(np.flatnonzero(d < 1e-6)[-1]) if (d < 1e-6).any() else len(w) - 1
            length = float(np.linalg.norm(np.diff(w[: k + 1], axis=0), axis=1).sum())
            ref = reference_bounds(
                m.world,
                v.start_m,
                v.goal_m,
                safety_m=s.building_safety_m,
                altitude_min_m=max(s.altitude_min_m, float(m.world.bounds_min_m[2])),
                altitude_max_m=min(s.altitude_max_m, float(m.world.bounds_max_m[2])),
                no_fly_margin_m=s.no_fly_margin_m,
                takeoff_altitude_m=v.takeoff_altitude_m,
                wind_zones_hard=True,
            )
            out.append(length / ref.upper_m)
            print(f"{m.name} {v.name}: {length:.0f} m / {ref.upper_m:.0f} m = {out[-1]:.3f}")
    print(
        f"length / reference upper bound: median {statistics.median(out):.3f}, max {max(out):.3f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    sub = ap.add_subparsers(dest="what", required=True)
    o = sub.add_parser("offline")
    o.add_argument("--missions", type=int, default=50)
    o.add_argument("--seeds", type=int, default=3)
    o.add_argument("--vehicles", type=int, default=None)
    o.add_argument("--first", type=int, default=0)
    f = sub.add_parser("flown")
    f.add_argument("--loss", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3])
    f.add_argument("--runs", type=int, default=1)
    f.add_argument("--speedup", type=float, default=15.0)
    r = sub.add_parser("ratio")
    r.add_argument("--missions", type=int, default=10)
    r.add_argument("--first", type=int, default=0)
    a = ap.parse_args()
    if a.what == "offline":
        offline(a.missions, a.seeds, a.vehicles, a.first)
    elif a.what == "flown":
        flown(a.loss, a.runs, a.speedup)
    else:
        ratio(a.missions, a.first)


if __name__ == "__main__":
    main()
