"""Benchmark: ECM-PIO vs classic PIO on the same cost, the same seeds and the same evaluation budget.

For each scenario (paper.yaml, small.yaml and seeded procedural cities) and each seed, every
vehicle's path is planned alone (``planner.plan_vehicle``: corridor search, frame choice, optimiser,
polish, flown legs) by each algorithm; classic PIO gets enough map-and-compass iterations to spend
the same number of cost evaluations as ECM-PIO. Prints Markdown tables: best / mean / std / worst
cost, feasibility rate, flown length, evaluations and wall time per plan, plus a Wilcoxon
signed-rank test of the paired costs. ``--full-plan`` also times the whole cooperative plan().

    python bench/planning.py                 # 20 seeds, all scenarios
    python bench/planning.py --quick         # 5 seeds, small scenarios only
    python bench/planning.py --seeds 30 --scenarios paper
    python bench/planning.py --ablation      # adds both optimisers with the paper's uniform
                                             # initialisation in the straight-line frame
    python bench/planning.py --team          # team length over the sum of the vehicles'
                                             # single-vehicle upper bounds (crossing families)

``--team``: generated crossing families (``analysis.family``: crossings, swaps, head-on pairs,
converging goals; 3, 5 and 10 vehicles on a ~1 km and a ~2 km city) and ``paper``, each planned
as a team; per mission the team's length to arrival (landing columns excluded: the reference has
none) over the sum of the vehicles' ``reference_bounds`` upper bounds, and each vehicle planned
alone over its own bound. The bounds are cached in ``bench/out/team_refs.json`` (they depend on
the world only); paper's are the ones in bench/RESULTS.md's reference table (131-144 s each).
Runs against whatever ``gcs_planner`` is on the path (PYTHONPATH=/work/main gives "before").
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.stats import wilcoxon

from gcs_planner.console import HelpFormatter, TaskProgress
from gcs_planner.mission.loader import load_mission
from gcs_planner.mission.model import Mission, Vehicle
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.planner import geometry_for, is_acceptable, plan, plan_vehicle
from gcs_planner.sweep.summary import table

sys.path.insert(0, str(Path(__file__).resolve().parent))
import scenarios  # noqa: E402  (bench/ is not a package)


def city_mission(seed: int, size_m: float = 2000.0) -> Mission:
    """A seeded 2 km city with towers above the ceiling and three corner-to-corner vehicles
    (the base city of bench/scenarios.py, with this city seed)."""
    m = scenarios.city_mission("base", size_m=size_m, city_seed=seed)
    return replace(m, name=f"city-{seed}")


@dataclass
class Run:
    cost: float
    feasible: bool
    length_m: float
    evaluations: int
    wall_s: float


def ecm_budget(cfg: PlannerConfig) -> int:
    s = cfg.settings
    return s.pigeons * (1 + 2 * s.iterations_geomagnetic + s.iterations_landmark)


def config_for(mission: Mission, algorithm: str, variant: str) -> PlannerConfig:
    cfg = PlannerConfig(settings=replace(mission.planner, algorithm=algorithm))
    if variant == "paper-literal":
        cfg = replace(cfg, init="random", frame="line")
    if algorithm == "pio":
        # equal budget: ECM-PIO spends 2 M per geomagnetic iteration, PIO M; its landmark stage
        # halves the swarm, so it gets the difference as extra map-and-compass iterations
        s = cfg.settings
        budget = ecm_budget(cfg)
        land = sum(
            max(s.pigeons // 2**k, cfg.pio_min_pigeons) for k in range(1, s.iterations_landmark + 1)
        )
        nc1 = max((budget - s.pigeons - land) // s.pigeons, 1)
        cfg = cfg.with_settings(iterations_geomagnetic=int(nc1))
    return cfg


def run_one(mission: Mission, vehicle: Vehicle, cfg: PlannerConfig, seed: int, geo) -> Run:  # type: ignore[no-untyped-def]
    t = time.perf_counter()
    res = plan_vehicle(vehicle, vehicle.start_m, geo, cfg, np.random.default_rng(seed))
    wall = time.perf_counter() - t
    ok = bool(res.feasible and is_acceptable(res, cfg))
    return Run(res.cost, ok, res.length_m, res.evaluations, wall)


PAPER_UPPER_M = {"uav1": 7158.6, "uav2": 6554.2, "uav3": 6466.6}  # bench/RESULTS.md, reference


def _family():  # type: ignore[no-untyped-def]
    """analysis.family from this tree (also when PYTHONPATH is another checkout)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "family", Path(__file__).resolve().parents[1] / "gcs_planner" / "analysis" / "family.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.generated_mission


def family_seed(size_class: str, first: int = 1) -> int:
    """The first family seed whose city is ~1 km (< 1250 m) or ~2 km (> 1750 m) wide (the
    family draws its size first)."""
    k = first
    while True:
        size = float(np.random.default_rng(k).uniform(1000.0, 2000.0))
        if (size < 1250.0) if size_class == "1km" else (size > 1750.0):
            return k
        k += 1


def _to_arrival_m(w: np.ndarray, goal: np.ndarray) -> float:
    w = np.asarray(w, dtype=float)
    d = np.linalg.norm(w - goal, axis=1)
    k = int(np.flatnonzero(d < 1e-6)[-1]) if (d < 1e-6).any() else len(w) - 1
    return float(np.linalg.norm(np.diff(w[: k + 1], axis=0), axis=1).sum())


def team_bench(counts: list[int], sizes: list[str], with_paper: bool, seeds: int) -> None:
    import json

    from gcs_planner.errors import InfeasibleMissionError
    from gcs_planner.planning.reference import reference_bounds

    generated_mission = _family()
    cache_path = Path(__file__).resolve().parent / "out" / "team_refs.json"
    cache_path.parent.mkdir(exist_ok=True)
    cache = json.loads(cache_path.read_text()) if cache_path.exists() else {}
    missions = []
    for size in sizes:
        for n in counts:
            k = family_seed(size, 1 + 7 * n)
            missions.append((f"family-{size}-{n}v (seed {k})", generated_mission(k, n), k))
    if with_paper:
        missions.append(("paper", load_mission("paper"), None))
    rows = []
    for label, m, k in missions:
        s = m.planner
        uppers = {}
        for v in m.vehicles:
            key = f"{k}:{len(m.vehicles)}:{v.name}"
            if k is None:
                uppers[v.name] = PAPER_UPPER_M[v.name]
                continue
            if key not in cache:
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
                cache[key] = ref.upper_m
                cache_path.write_text(json.dumps(cache, indent=1))
            uppers[v.name] = float(cache[key])
        bound = sum(uppers.values())
        for seed in range(seeds):
            t0 = time.perf_counter()
            try:
                p = plan(m, np.random.default_rng(1000 + seed))
            except InfeasibleMissionError as exc:
                rows.append((label, str(seed), "INFEASIBLE", "-", "-", "-", str(exc)[:60]))
                print(label, seed, "INFEASIBLE", exc, flush=True)
                continue
            wall = time.perf_counter() - t0
            team = sum(
                _to_arrival_m(vp.waypoints_m, m.vehicle(vp.sysid).goal_m) for vp in p.vehicles
            )
            cfg = PlannerConfig(settings=m.planner)
            geo = geometry_for(m, cfg)
            singles = []
            for v, r in zip(
                m.vehicles, np.random.default_rng(1000 + seed).spawn(len(m.vehicles)), strict=True
            ):
                res = plan_vehicle(v, v.start_m, geo, cfg, r)
                singles.append(_to_arrival_m(res.waypoints_m, v.goal_m) / uppers[v.name])
            replanned = sum(1 for n in p.notes if ": replanned" in n)
            rows.append(
                (
                    label,
                    str(seed),
                    f"{team / bound:.4f}",
                    f"{team:.0f} / {bound:.0f}",
                    f"{np.median(singles):.4f} / {max(singles):.4f}",
                    f"{replanned}",
                    f"{wall:.1f}",
                )
            )
            print(" | ".join(rows[-1]), flush=True)
    print()
    print(
        table(
            rows,
            (
                "mission",
                "seed",
                "team / sum of upper bounds",
                "team m / bounds m",
                "alone / own bound (median / max)",
                "replans",
                "plan s",
            ),
        )
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--quick", action="store_true", help="5 seeds, small scenarios only")
    ap.add_argument(
        "--scenarios",
        default="paper,small,city-11,city-12",
        help="comma-separated: paper, small, downtown, city-N (seeded 2 km city)",
    )
    ap.add_argument("--ablation", action="store_true")
    ap.add_argument("--full-plan", action="store_true", help="also time the whole plan() once")
    ap.add_argument("--team", action="store_true", help="team length against the bounds")
    ap.add_argument("--team-counts", default="3,5,10")
    ap.add_argument("--team-sizes", default="1km,2km")
    ap.add_argument("--no-paper", action="store_true", help="--team without paper.yaml")
    args = ap.parse_args()
    if args.team:
        team_bench(
            [int(c) for c in args.team_counts.split(",")],
            args.team_sizes.split(","),
            not args.no_paper,
            1 if args.seeds == 20 else args.seeds,
        )
        return
    seeds = 5 if args.quick else args.seeds
    names = ["small", "city-11"] if args.quick else args.scenarios.split(",")
    variants = [("ecm-pio", "default"), ("pio", "default")]
    if args.ablation:
        variants += [("ecm-pio", "paper-literal"), ("pio", "paper-literal")]
    rows = []
    tests = []
    for name in names:
        mission = (
            city_mission(int(name.split("-")[1]))
            if name.startswith("city-")
            else load_mission(name)
        )
        results: dict[tuple[str, str], list[list[Run]]] = {}
        bar = TaskProgress(name, len(variants) * len(mission.vehicles) * seeds, unit="run")
        for algo, variant in variants:
            cfg = config_for(mission, algo, variant)
            geo = geometry_for(mission, cfg)
            per_vehicle = []
            for v in mission.vehicles:
                per_vehicle.append([])
                for k in range(seeds):
                    per_vehicle[-1].append(run_one(mission, v, cfg, 1000 + k, geo))
                    bar.advance(1, f"{algo} {variant} {v.name} seed {1000 + k}")
            results[(algo, variant)] = per_vehicle
            runs = [r for pv in per_vehicle for r in pv]
            c = np.array([r.cost for r in runs])
            lengths = np.array([r.length_m for r in runs if r.feasible])
            rows.append(
                (
                    name,
                    algo + ("" if variant == "default" else f" ({variant})"),
                    f"{100 * np.mean([r.feasible for r in runs]):.0f} %",
                    f"{c.min():.4f}",
                    f"{c.mean():.4f}",
                    f"{c.std():.4f}",
                    f"{c.max():.4f}",
                    f"{lengths.mean() / 1000:.3f}" if lengths.size else "-",
                    f"{np.mean([r.evaluations for r in runs]):.0f}",
                    f"{np.mean([r.wall_s for r in runs]):.2f}",
                )
            )
        bar.close()
        for variant in sorted({vv for _, vv in variants}):
            a = np.array([r.cost for pv in results[("ecm-pio", variant)] for r in pv])
            b = np.array([r.cost for pv in results[("pio", variant)] for r in pv])
            diff = a - b
            label = name if variant == "default" else f"{name} ({variant})"
            if np.any(diff != 0):
                stat = wilcoxon(a, b)
                tests.append(
                    (
                        label,
                        f"{np.mean(diff < 0) * 100:.0f} %",
                        f"{np.median(diff):.4g}",
                        f"{stat.pvalue:.3g}",
                    )
                )
            else:
                tests.append((label, "-", "0", "-"))
        print(f"done {name}", flush=True)
    print()
    print(
        f"Per-vehicle path planning, {seeds} seeds per vehicle, equal evaluation budgets "
        f"(cost = eq. 12 + penalties; lengths of feasible flown paths):\n"
    )
    print(
        table(
            rows,
            (
                "scenario",
                "algorithm",
                "feasible",
                "best",
                "mean",
                "std",
                "worst",
                "length km",
                "evaluations",
                "wall s / path",
            ),
        )
    )
    print()
    print(table(tests, ("scenario", "ECM-PIO better", "median cost diff", "Wilcoxon p")))
    if args.full_plan:
        print()
        frows = []
        for name in names:
            mission = (
                city_mission(int(name.split("-")[1]))
                if name.startswith("city-")
                else load_mission(name)
            )
            t = time.perf_counter()
            c0 = time.process_time()
            p = plan(mission, np.random.default_rng(mission.planner.seed))
            frows.append(
                (
                    name,
                    f"{time.perf_counter() - t:.2f}",
                    f"{time.process_time() - c0:.2f}",
                    str(p.evaluations),
                    " / ".join(f"{v.length_m / 1000:.2f}" for v in p.vehicles),
                    f"{p.min_separation_m:.1f}",
                    f"{p.arrival_time_s:.0f}",
                )
            )
        print(
            table(
                frows,
                (
                    "scenario",
                    "plan() wall s",
                    "cpu s",
                    "evaluations",
                    "lengths km",
                    "min sep m",
                    "arrival s",
                ),
            )
        )


if __name__ == "__main__":
    main()
