"""Planning speed (issue 13's targets), in one process: medians of repeated runs, with the load.

    python bench/speed.py [--repeats 5] [--only paper,city10,replan] [--json out.json]

- ``paper``: ``plan(paper.yaml)`` with the paper's M = 50, Nc1 = 100, Nc2 = 50 (what
  ``gcs-planner plan paper --workers 1`` reports as its wall time; target < 0.5 s);
- ``city10``: 10 vehicles on a 2 km city (``sweep.families.city_mission``; target < 3 s);
- ``replan``: ``emergency.replan`` of the team after a zone is dropped on UAV1's remaining path,
  on paper.yaml and small.yaml (the daemon's in-flight replanning path; target < 0.2 s), in a
  warm process (a planner worker that has planned or replanned this world before: the world's
  zone-independent geometry is reused) and cold (that geometry built in every replan, as in a
  worker's first job).

Each case is run once to warm up (the compiled kernels load from their cache, the first run on a
machine compiles them), then ``--repeats`` times; wall and CPU time are reported as medians with
the 1-minute load average before and after (the machine is shared: read the load with the
times). Plans are checked to be identical across the repeats (the same seed).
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


def timed(fn: Callable[[], Any], repeats: int) -> dict[str, Any]:
    fn()  # warm-up
    load0 = os.getloadavg()[0]
    walls, cpus, keys = [], [], set()
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
        keys.add(out)
    return {
        "wall_s": median(walls),
        "wall_min_s": min(walls),
        "cpu_s": median(cpus),
        "load": (load0, os.getloadavg()[0]),
        "identical": len(keys) == 1,
        "result": next(iter(keys)),
    }


def _plan_key(p: Any) -> tuple[Any, ...]:
    return tuple(round(float(v.length_m), 6) for v in p.vehicles) + (p.evaluations,)


def case_plan(name: str, repeats: int) -> dict[str, Any]:
    m = load_mission(name) if name == "paper" else city_mission("base", vehicles=10)
    cfg = PlannerConfig(settings=m.planner)
    return timed(
        lambda: _plan_key(plan(m, np.random.default_rng(m.planner.seed), config=cfg)), repeats
    )


def case_replan(name: str, repeats: int, *, cold: bool = False) -> dict[str, Any]:
    from gcs_planner.planning import geometry
    from gcs_planner.planning.emergency import replan

    m = load_mission(name)
    cfg = PlannerConfig(settings=m.planner)
    zone, at_s = scenarios.popup_zone(m)
    p0 = plan(m, np.random.default_rng(1), config=cfg)
    states = scenarios.popup_states(p0, at_s)
    zone = scenarios.zone_on_path(p0, states, 0, 0.3, zone)

    def once() -> tuple[Any, ...]:
        if cold:
            geometry._STATIC.clear()
        rr = replan(m, p0, states, zone, np.random.default_rng(2), config=cfg)
        return (*_plan_key(rr.plan), tuple(rr.affected), tuple(rr.replanned))

    return timed(once, repeats)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--only", default="paper,city10,replan")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    only = set(args.only.split(","))
    rows = []
    cases: list[tuple[str, Callable[[], dict[str, Any]]]] = []
    if "paper" in only:
        cases.append(("plan paper", lambda: case_plan("paper", args.repeats)))
    if "city10" in only:
        cases.append(("plan city 2 km, 10 vehicles", lambda: case_plan("city10", args.repeats)))
    if "replan" in only:
        for name in ("paper", "small"):
            cases.append((f"replan {name}", lambda n=name: case_replan(n, args.repeats)))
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
        rows.append({"case": label, "commit": commit, **r})
        print(
            f"| {label} | {commit} | {r['wall_s']:.3f} | {r['wall_min_s']:.3f} | {r['cpu_s']:.3f} "
            f"| {r['load'][0]:.1f}-{r['load'][1]:.1f} | {'yes' if r['identical'] else 'NO'} |",
            flush=True,
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
