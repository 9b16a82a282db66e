"""In-flight pop-up replans (``emergency.replan``) with and without ``replan_clear_of_others``.

    python bench/replans.py [--missions small paper] [--seeds 2 3 4] [--delays 0 15]
        [--against FIELD=VALUE ...]

Each mission is planned once (seed 1); then its pop-up is replanned in 12 cases by default:
the mission's own zone and a zone of the same size on uav1's remaining path (30 % along it,
``scenarios.zone_on_path``), raised ``--delays`` seconds after the scheduled time, on each of
``--seeds``. Every case runs with the option off (the affected vehicles planned alone, then the
separation rounds part them from the others) and on (planned clear of the others' remaining
paths in 3D from the start). The table gives per mission and setting the single-vehicle plans
run (the zone replans and the rounds' replans), the wall time (total, median, max), the team's
total length over the cases, the separation rounds run and the failures, then the change.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.mission.loader import load_mission
from gcs_planner.planning import deconflict, emergency
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.planner import plan

sys.path.insert(0, str(Path(__file__).resolve().parent))
import scenarios  # noqa: E402  (bench/ is not a package)

PLANS = [0]


def _counting(fn):  # type: ignore[no-untyped-def]
    def wrapped(*a, **k):  # type: ignore[no-untyped-def]
        PLANS[0] += 1
        return fn(*a, **k)

    return wrapped


emergency.plan_vehicle = _counting(emergency.plan_vehicle)  # type: ignore[assignment]
deconflict.plan_vehicle = _counting(deconflict.plan_vehicle)  # type: ignore[assignment]


def _team_m(p) -> float:  # type: ignore[no-untyped-def]
    return sum(
        float(np.linalg.norm(np.diff(v.waypoints_m, axis=0), axis=1).sum()) for v in p.vehicles
    )


def _parse(items: list[str]) -> dict[str, object]:
    out: dict[str, object] = {}
    for it in items:
        key, _, value = it.partition("=")
        if key not in PlannerConfig.__dataclass_fields__:
            raise SystemExit(f"--against: PlannerConfig has no field {key!r}")
        out[key] = None if value == "None" else type(getattr(PlannerConfig(), key) or 0.0)(value)
    return out


def run(
    name: str, seeds: list[int], delays: list[float], against: dict[str, object]
) -> list[dict[str, float | str]]:
    m = load_mission(name)
    base = PlannerConfig(settings=m.planner)
    own, at_s = scenarios.popup_zone(m)
    p0 = plan(m, np.random.default_rng(1), config=base)
    cases = []
    for dt in delays:
        states = scenarios.popup_states(p0, at_s + dt)
        for zone in (own, scenarios.zone_on_path(p0, states, 0, 0.3, own)):
            cases += [(states, zone, seed) for seed in seeds]
    rows = []
    label = ", ".join(f"{k}={v}" for k, v in against.items())
    settings = (
        [("default", base), (label, replace(base, **against))]  # type: ignore[arg-type]
        if against
        else [
            ("alone, then rounds", replace(base, replan_clear_of_others=False)),
            ("clear of the others", replace(base, replan_clear_of_others=True)),
        ]
    )
    for setting, cfg in settings:
        walls, plans, length, rounds, failed = [], 0, 0.0, 0, 0
        for states, zone, seed in cases:
            PLANS[0] = 0
            t = time.perf_counter()
            try:
                r = emergency.replan(m, p0, states, zone, np.random.default_rng(seed), config=cfg)
                length += _team_m(r.plan)
                rounds += sum("separation round" in n for n in r.notes)
            except InfeasibleMissionError:
                failed += 1
            walls.append(time.perf_counter() - t)
            plans += PLANS[0]
        rows.append(
            {
                "mission": name,
                "setting": setting,
                "cases": len(cases),
                "plans": plans,
                "rounds": rounds,
                "wall_s": sum(walls),
                "median_s": statistics.median(walls),
                "max_s": max(walls),
                "team_m": length,
                "failed": failed,
            }
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--missions", nargs="+", default=["small", "paper"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[2, 3, 4])
    ap.add_argument("--delays", nargs="+", type=float, default=[0.0, 15.0])
    ap.add_argument("--against", nargs="+", default=[], metavar="FIELD=VALUE")
    args = ap.parse_args()
    against = _parse(args.against)
    print(
        "| mission | replan | cases | plans | separation rounds | wall s (median, max) | "
        "team length m | failed |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    changes = []
    for name in args.missions:
        off, on = run(name, args.seeds, args.delays, against)
        for r in (off, on):
            print(
                f"| {r['mission']} | {r['setting']} | {r['cases']} | {r['plans']} | "
                f"{r['rounds']} | {r['wall_s']:.2f} ({r['median_s']:.3f}, {r['max_s']:.2f}) | "
                f"{r['team_m']:,.0f} | {r['failed']} |"
            )
        changes.append(
            f"{name}: plans {on['plans']} / {off['plans']}, wall "
            f"{float(on['wall_s']) / float(off['wall_s']):.2f}x, team length "
            f"{100 * (float(on['team_m']) / float(off['team_m']) - 1):+.2f} %"
        )
    print()
    for c in changes:
        print("- " + c)


if __name__ == "__main__":
    main()
