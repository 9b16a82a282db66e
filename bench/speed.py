"""Planning speed (issue 13's targets), in one process: medians of repeated runs, with the load.

    python bench/speed.py [--repeats 5] [--only paper,city10,city10-pool,replan|replan-paper|replan-small] [--json out.json] [--quality]

- ``paper``: ``plan(paper.yaml)`` with the paper's M = 50, Nc1 = 100, Nc2 = 50 (what
  ``gcs-planner plan paper --workers 1`` reports as its wall time; target < 0.5 s);
- ``city10``: 10 vehicles on a 2 km city (``sweep.families.city_mission``; target < 3 s);
  ``city10-pool`` (not in the default set): the same with the initial plans in 2 forked
  workers, as ``gcs-planner plan`` runs them;
- ``replan``: ``emergency.replan`` of the team after a zone is dropped on UAV1's remaining path,
  on paper.yaml and small.yaml (the daemon's in-flight replanning path; target < 0.2 s), in a
  warm process (a planner worker that has planned or replanned this world before: the world's
  zone-independent geometry is reused) and cold (that geometry built in every replan, as in a
  worker's first job).

Each case is run once to warm up (the compiled kernels load from their cache, the first run on a
machine compiles them), then ``--repeats`` times; wall and CPU time are reported as medians with
the 1-minute load average before and after (the machine is shared: read the load with the
times). Plans are checked to be identical across the repeats (the same seed).

``--quality`` adds the plans' quality: the team's length over the sum of the vehicles' upper
bounds (``gcs-planner reference``, the same clearance, band and takeoff column; 4 levels),
flown to the goal (the landing column excluded: the reference has none); for a replan the
remaining flights from each vehicle's position at the event (``replan ratio``: the replanned
vehicles alone), in the world with the zone. Bounds are cached in ``bench/out/speed_refs.json``
(git-ignored; paper.yaml takes minutes per vehicle), keyed by the world, the end points and the
settings. The plans' exact whole-flight violations are counted by ``analysis.validate``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from statistics import median
from typing import Any

import numpy as np

from gcs_planner.mission.loader import load_mission
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.planner import plan
from gcs_planner.sweep.families import city_mission

sys.path.insert(0, str(Path(__file__).resolve().parent))
import scenarios  # noqa: E402  (bench/ is not a package)


def _commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).resolve().parent,
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


def _cpu_s() -> float:
    """CPU time of this process and of its waited-for children (a plan's pool workers)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def timed(fn: Callable[[], tuple[Any, Any]], repeats: int) -> dict[str, Any]:
    """Runs of ``fn`` (it returns a key of its plan and the plan's objects for ``--quality``)."""
    fn()  # warm-up
    load0 = os.getloadavg()[0]
    walls, cpus, keys = [], [], set()
    last: Any = None
    for _ in range(repeats):
        t, c = time.perf_counter(), _cpu_s()
        out, last = fn()
        walls.append(time.perf_counter() - t)
        cpus.append(_cpu_s() - c)
        keys.add(out)
    return {
        "wall_s": median(walls),
        "wall_min_s": min(walls),
        "cpu_s": median(cpus),
        "load": (load0, os.getloadavg()[0]),
        "identical": len(keys) == 1,
        "result": next(iter(keys)),
        "objects": last,
    }


REFS = Path(__file__).resolve().parent / "out" / "speed_refs.json"


def _to_goal_m(w: np.ndarray, goal: np.ndarray) -> float:
    """Length of a flight up to its (last) arrival at the goal: the landing column excluded."""
    d = np.linalg.norm(w - goal, axis=1)
    k = int(np.flatnonzero(d < 1e-6)[-1]) if (d < 1e-6).any() else len(w) - 1
    return float(np.linalg.norm(np.diff(w[: k + 1], axis=0), axis=1).sum())


def _upper_m(mission: Any, start: np.ndarray, goal: np.ndarray, vehicle: Any) -> float:
    """The reference's upper bound from ``start`` (cached, see the module docstring)."""
    import hashlib

    from gcs_planner.planning.geometry import static_key
    from gcs_planner.planning.reference import reference_bounds

    s, w = mission.planner, mission.world
    h = hashlib.blake2b(static_key(w, s.building_safety_m), digest_size=16)
    for z in w.no_fly_zones:
        h.update(np.asarray([*z.center_m, z.radius_m, z.floor_m, z.ceiling_m], float).tobytes())
    h.update(np.round(np.r_[start, goal], 3).tobytes())
    lo = max(s.altitude_min_m, float(w.bounds_min_m[2]))
    hi = min(s.altitude_max_m, float(w.bounds_max_m[2]))
    h.update(np.asarray([s.building_safety_m, lo, hi, s.no_fly_margin_m], float).tobytes())
    h.update(np.asarray([vehicle.takeoff_altitude_m], float).tobytes())
    key = h.hexdigest()
    cache = json.loads(REFS.read_text()) if REFS.exists() else {}
    if key not in cache:
        ref = reference_bounds(
            w,
            start,
            goal,
            safety_m=s.building_safety_m,
            altitude_min_m=lo,
            altitude_max_m=hi,
            no_fly_margin_m=s.no_fly_margin_m,
            takeoff_altitude_m=vehicle.takeoff_altitude_m,
            wind_zones_hard=True,
            levels=4,
        )
        cache = json.loads(REFS.read_text()) if REFS.exists() else {}
        cache[key] = ref.upper_m
        REFS.parent.mkdir(exist_ok=True)
        REFS.write_text(json.dumps(cache, indent=1))
    return float(cache[key])


def _violations(mission: Any, p: Any) -> int:
    """Exact whole-flight violations of a plan (``analysis.validate`` on its mission items)."""
    from gcs_planner.analysis.validate import validate
    from gcs_planner.mavlink.items import mission_items

    items = {
        vp.sysid: mission_items(vp, mission.vehicle(vp.sysid), mission.origin) for vp in p.vehicles
    }
    return len(validate(mission, items, planned_arrival_s=p.arrival_time_s).violations)


def _leg_violations(mission: Any, w: np.ndarray) -> int:
    """Legs of a remaining path closer than the safety distance to a building or closer than
    the margin to a no-fly zone, exact (``analysis.exact``; a replan's path starts in the air,
    which ``analysis.validate``'s whole flight from home does not describe)."""
    from gcs_planner.analysis import exact

    s, bad = mission.planner, 0
    for a, b in zip(w[:-1], w[1:], strict=True):
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        for bld in mission.world.buildings:
            fp = np.asarray(bld.footprint_m, dtype=float)
            gap = np.maximum(
                0.0, np.maximum(np.r_[fp.min(0), 0.0] - hi, lo - np.r_[fp.max(0), bld.height_m])
            )
            if float(np.linalg.norm(gap)) > s.building_safety_m + 1.0:
                continue
            if (
                exact.segment_prism_m(a, b, fp, 0.0, float(bld.height_m))
                < s.building_safety_m - 0.01
            ):
                bad += 1
        for z in mission.world.no_fly_zones:
            if z.is_circle:
                d = exact.segment_cylinder_m(a, b, z.center_m, z.radius_m, z.floor_m, z.ceiling_m)
            else:
                d = exact.segment_prism_m(a, b, z.outline_m(), z.floor_m, z.ceiling_m)
            if d < s.no_fly_margin_m - 0.01:
                bad += 1
    return bad


def plan_quality(mission: Any, p: Any) -> dict[str, Any]:
    """Team length over the sum of the upper bounds, per vehicle, and the exact violations."""
    lengths, uppers = [], []
    for vp in p.vehicles:
        v = mission.vehicle(vp.sysid)
        lengths.append(_to_goal_m(np.asarray(vp.waypoints_m), v.goal_m))
        uppers.append(_upper_m(mission, v.start_m, v.goal_m, v))
    return {
        "team_ratio": sum(lengths) / sum(uppers),
        "ratios": [a / b for a, b in zip(lengths, uppers, strict=True)],
        "violations": _violations(mission, p),
    }


def replan_quality(mission: Any, rr: Any, states: Any) -> dict[str, Any]:
    """The remaining flights' length over the upper bounds from each vehicle's position at the
    event, in the world with the zone (all airborne vehicles; and the replanned ones alone)."""
    lengths, uppers, mine = [], [], []
    bad = 0
    for vp, st in zip(rr.plan.vehicles, states, strict=True):
        if st.arrived:
            continue
        v = mission.vehicle(vp.sysid)
        w = np.asarray(vp.waypoints_m, dtype=float)
        lengths.append(_to_goal_m(w, v.goal_m))
        uppers.append(_upper_m(mission, np.asarray(st.position_m), v.goal_m, v))
        mine.append(vp.sysid in rr.replanned)
        bad += _leg_violations(mission, w)
    sel = [k for k, m in enumerate(mine) if m]
    sep = mission.planner.separation_m
    return {
        "team_ratio": sum(lengths) / sum(uppers),
        "replanned_ratio": sum(lengths[k] for k in sel) / sum(uppers[k] for k in sel),
        "ratios": [a / b for a, b in zip(lengths, uppers, strict=True)],
        "violations": bad + int(rr.plan.min_approach_4d_m < sep),
    }


def _plan_key(p: Any) -> tuple[Any, ...]:
    return tuple(round(float(v.length_m), 6) for v in p.vehicles) + (p.evaluations,)


def case_plan(name: str, repeats: int, quality: bool = False, workers: int = 1) -> dict[str, Any]:
    """``workers`` > 1: the initial per-vehicle plans in a forked pool (``gcs-planner plan``'s
    ``ForkMap``, what the CLI runs by default); its CPU time then includes the workers'."""
    from gcs_planner.commands.plan import ForkMap

    m = load_mission(name) if name == "paper" else city_mission("base", vehicles=10)
    cfg = PlannerConfig(settings=m.planner)
    map_fn = ForkMap(workers) if workers > 1 else None

    def once() -> tuple[Any, Any]:
        p = plan(m, np.random.default_rng(m.planner.seed), config=cfg, map_fn=map_fn)
        return _plan_key(p), p

    r = timed(once, repeats)
    r["evaluations"] = r["objects"].evaluations
    if quality:
        r["quality"] = plan_quality(m, r["objects"])
    return r


def case_replan(
    name: str, repeats: int, *, cold: bool = False, quality: bool = False
) -> dict[str, Any]:
    from gcs_planner.planning import geometry
    from gcs_planner.planning.emergency import replan

    m = load_mission(name)
    cfg = PlannerConfig(settings=m.planner)
    zone, at_s = scenarios.popup_zone(m)
    p0 = plan(m, np.random.default_rng(1), config=cfg)
    states = scenarios.popup_states(p0, at_s)
    zone = scenarios.zone_on_path(p0, states, 0, 0.3, zone)

    def once() -> tuple[Any, Any]:
        if cold:
            geometry._STATIC.clear()
        rr = replan(m, p0, states, zone, np.random.default_rng(2), config=cfg)
        return (*_plan_key(rr.plan), tuple(rr.affected), tuple(rr.replanned)), rr

    r = timed(once, repeats)
    r["evaluations"] = r["objects"].plan.evaluations
    if quality:
        zm = m.with_world(m.world.with_no_fly_zone(zone))
        r["quality"] = replan_quality(zm, r["objects"], states)
    return r


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--only", default="paper,city10,replan")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--quality", action="store_true", help="length ratios and violations")
    args = ap.parse_args(argv)
    only = set(args.only.split(","))
    rows = []
    cases: list[tuple[str, Callable[[], dict[str, Any]]]] = []
    if "paper" in only:
        cases.append(("plan paper", lambda: case_plan("paper", args.repeats, args.quality)))
    if "city10" in only:
        cases.append(
            ("plan city 2 km, 10 vehicles", lambda: case_plan("city10", args.repeats, args.quality))
        )
    if "city10-pool" in only:
        cases.append(
            (
                "plan city 2 km, 10 vehicles, 2 workers",
                lambda: case_plan("city10", args.repeats, workers=2),
            )
        )
    if only & {"replan", "replan-paper", "replan-small"}:
        for name in ("paper", "small"):
            if f"replan-{name}" not in only and "replan" not in only:
                continue
            cases.append(
                (
                    f"replan {name}",
                    lambda n=name: case_replan(n, args.repeats, quality=args.quality),
                )
            )
            cases.append(
                (f"replan {name}, cold", lambda n=name: case_replan(n, args.repeats, cold=True))
            )
    commit = _commit()
    print(
        "| case | commit | wall s (median) | wall s (min) | cpu s (median) | load 1 min | same plan |"
    )
    print("|---|---|---:|---:|---:|---|---|")
    for label, fn in cases:
        r = fn()
        r.pop("objects")
        rows.append({"case": label, "commit": commit, **r})
        print(
            f"| {label} | {commit} | {r['wall_s']:.3f} | {r['wall_min_s']:.3f} | {r['cpu_s']:.3f} "
            f"| {r['load'][0]:.1f}-{r['load'][1]:.1f} | {'yes' if r['identical'] else 'NO'} |",
            flush=True,
        )
    for row in rows:
        q = row.get("quality")
        if q:
            extra = f", replanned {q['replanned_ratio']:.4f}" if "replanned_ratio" in q else ""
            each = " / ".join(f"{x:.4f}" for x in q["ratios"])
            print(
                f"{row['case']}: evaluations {row['evaluations']}, team length / "
                f"upper bounds {q['team_ratio']:.4f}{extra} (per vehicle {each}), exact "
                f"violations {q['violations']}",
                flush=True,
            )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
