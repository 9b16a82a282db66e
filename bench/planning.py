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
    args = ap.parse_args()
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
