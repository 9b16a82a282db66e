"""Scaling benchmarks: a 200-cell sweep on Ray local vs one process, and a 50-vehicle fleet plan.

    python bench/sweep.py                 # both parts
    python bench/sweep.py --part sweep    # 200 cells: throughput, overhead per cell, identity
    python bench/sweep.py --part sweep --budget paper   # the same cells at the paper's budget
    python bench/sweep.py --part fleet    # 50 vehicles, 5 km city: one process vs Ray local
    python bench/sweep.py --part rounds   # separation rounds as parallel tasks: 8 crossing pairs

``sweep``: the sweep below (small.yaml, two vehicles, 50 seeds, ECM-PIO and PIO at a short budget, or the
paper's with ``--budget paper``)
through ``gcs-planner sweep`` three times, ``--workers 1``, ``--ray local`` and a plain process pool
(``--ray off --workers NCPU``, to tell Ray's overhead from the machine's), into fresh directories;
reports wall time, throughput, the mean cell time inside the worker, the overhead per cell
(wall x slots / cells - mean cell time) and whether the two ``results.csv`` are byte-identical.

``fleet``: ``city_mission("base", size_m=5000, vehicles=50)`` (50 parallel lanes across a 5 km
city, 6233 buildings) planned by ``planner.plan`` in this process and with ``cluster.RayMap``
(initial plans as Ray tasks, geometry ``ray.put`` once); checks the plans are identical and
projects the time on N nodes of c cores from the measured per-task times (model printed).

``rounds``: the separation rounds as parallel tasks (``separation_batch``): 8 pairs of vehicles
whose straight paths cross (``crossing_pairs``), planned with a timed builtin ``map`` in this
process and with ``cluster.RayMap``; prints the rounds' time, the replans per round and whether
the plans are identical.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SWEEP_YAML = """\
name: bench-200
description: 200 cells for the scaling benchmark (bench/sweep.py)
scenarios:
  - {mission: small, vehicles: [0, 1]}
seeds: {first: 1, count: 50}
methods: [ecm-pio, pio]
settings:
  pigeons: [PIGEONS]
  iterations_geomagnetic: [NC1]
  iterations_landmark: [NC2]
"""

# the planner budget of each cell: ``short`` (20 pigeons, 30 + 15 iterations: tens of ms a cell,
# where Ray's fixed cost per task shows) or the paper's own (M = 50, Nc1 = 100, Nc2 = 50)
BUDGETS = {"short": (20, 30, 15), "paper": (50, 100, 50)}


def _load() -> str:
    a, b, c = os.getloadavg()
    return f"load average {a:.2f} / {b:.2f} / {c:.2f} (1/5/15 min) on {os.cpu_count()} cores"


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).parent,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


def _sweep_run(sweep: Path, out: Path, extra: list[str]) -> tuple[float, list[float]]:
    t = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "gcs_planner.cli", "sweep", str(sweep), "--out", str(out), "--quiet"]
        + extra,
        check=True,
    )
    wall = time.perf_counter() - t
    with (out / "timings.csv").open() as fh:
        cells = [float(r["wall_s"]) for r in csv.DictReader(fh)]
    return wall, cells


def _dir(label: str) -> str:
    return label.replace("--", "").replace(" ", "-")


def part_sweep(budget: str) -> None:
    pigeons, nc1, nc2 = BUDGETS[budget]
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as d:
        root = Path(d)
        sweep = root / "bench-200.yaml"
        sweep.write_text(
            SWEEP_YAML.replace("PIGEONS", str(pigeons))
            .replace("NC1", str(nc1))
            .replace("NC2", str(nc2))
        )
        print(f"budget {budget}: {pigeons} pigeons, {nc1} + {nc2} iterations", flush=True)
        print(f"before: {_load()}", flush=True)
        rows = []
        cpus = os.cpu_count() or 1
        for label, extra, slots in (
            ("--workers 1", ["--workers", "1"], 1),
            ("--ray local", ["--ray", "local"], cpus),
            (f"--ray off --workers {cpus}", ["--ray", "off", "--workers", str(cpus)], cpus),
        ):
            wall, cells = _sweep_run(sweep, root / _dir(label), extra)
            summary = (root / _dir(label) / "summary.md").read_text()
            inner = summary.split("### Timing\n\n", 1)[1].strip()
            mean = float(np.mean(cells))
            rows.append((label, wall, len(cells), mean, slots, inner))
            print(f"{label}: {inner}\n  (command wall incl. start-up {wall:.1f} s)", flush=True)
        tables = [(root / _dir(r[0]) / "results.csv").read_bytes() for r in rows]
        a = tables[0]
        same = "byte-identical" if all(t == a for t in tables) else "DIFFERENT"
        print(f"results.csv of the {len(rows)} runs: {same} ({len(a)} bytes); after: {_load()}")
        for r in rows[1:]:
            print(f"command wall time ratio {rows[0][0]} / {r[0]}: {rows[0][1] / r[1]:.2f}x")


def part_fleet() -> None:
    from gcs_planner.cluster import RayMap, cluster_cpus, connect
    from gcs_planner.planning.planner import plan
    from gcs_planner.sweep.families import city_mission

    m = city_mission("base", size_m=5000, vehicles=50)
    print(f"fleet: {len(m.vehicles)} vehicles, {len(m.world.buildings)} buildings; {_load()}")
    t = time.perf_counter()
    p1 = plan(m, np.random.default_rng(1))
    serial_s = time.perf_counter() - t
    print(f"one process: {serial_s:.1f} s; {_load()}", flush=True)
    t = time.perf_counter()
    ray = connect("local")
    start_s = time.perf_counter() - t
    rm = RayMap("local")
    t = time.perf_counter()
    p2 = plan(m, np.random.default_rng(1), map_fn=rm)
    ray_s = time.perf_counter() - t
    same = all(
        np.array_equal(a.waypoints_m, b.waypoints_m) and a.cruise_speed_mps == b.cruise_speed_mps
        for a, b in zip(p1.vehicles, p2.vehicles, strict=True)
    ) and (p1.arrival_time_s == p2.arrival_time_s)
    tasks = sorted(rm.task_s, reverse=True)
    other = ray_s - rm.call_s
    cpus = cluster_cpus(ray)
    print(
        f"Ray local ({cpus} CPUs): {ray_s:.1f} s (start-up {start_s:.1f} s before it); initial "
        f"plans phase {rm.call_s:.1f} s for {len(tasks)} tasks of {np.mean(tasks):.2f} s mean "
        f"(max {tasks[0]:.2f} s, sum {sum(tasks):.1f} s), geometry fetch per worker "
        f"{max(rm.fetch_s):.2f} s max, {rm.puts} object put; the rest (geometry build, "
        f"coordination, separation rounds, on the driver) {other:.1f} s; plans identical: "
        f"{same}; {_load()}",
        flush=True,
    )
    print(
        "projection, N nodes x c cores: T = rest + fetch + LPT makespan of the measured task "
        "times over N*c slots (tasks measured on this loaded machine; rest stays serial)"
    )
    fetch = max(rm.fetch_s)
    for c in (2, 16):
        cells = []
        for n in (1, 2, 4, 8, 16):
            slots = [0.0] * (n * c)
            for d in tasks:  # longest processing time first onto the least loaded slot
                i = int(np.argmin(slots))
                slots[i] += d
            cells.append(f"N={n}: {other + fetch + max(slots):.1f} s")
        print(f"  c={c}: " + ", ".join(cells))
    print(f"commit {_commit()}")
    ray.shutdown()


def crossing_pairs(pairs: int):  # type: ignore[no-untyped-def]
    """``pairs`` pairs of vehicles swapping corners of 300 m squares 600 m apart in an empty
    world: each pair's straight paths cross, so every pair conflicts and no two pairs do."""
    from gcs_planner.mission.model import Mission, PlannerSettings, Vehicle
    from gcs_planner.world.geodesy import Origin
    from gcs_planner.world.model import World

    vs = []
    for k in range(pairs):
        x0 = 600.0 * k
        for j, (a, b) in enumerate((([x0, 0], [x0 + 300, 300]), ([x0 + 300, 0], [x0, 300]))):
            i = 2 * k + j + 1
            vs.append(
                Vehicle(
                    f"uav{i}",
                    i,
                    np.array([*a, 45.0]),
                    np.array([*b, 45.0]),
                    4.0,
                    12.0,
                    3000.0,
                    10.0,
                )
            )
    s = PlannerSettings(
        pigeons=30,
        iterations_geomagnetic=40,
        iterations_landmark=20,
        waypoints=5,
        separation_m=20.0,
        altitude_min_m=40.0,
        altitude_max_m=90.0,
        seed=1,
    )
    world = World((), np.array([-100.0, -100, 0]), np.array([600.0 * pairs + 100, 400, 100]))
    return Mission("crossings", Origin(47.0, 8.0, 400.0), world, tuple(vs), s)


def part_rounds(pairs: int = 8) -> None:
    """Separation rounds as parallel tasks (``separation_batch``): one process vs Ray local."""
    from gcs_planner.cluster import RayMap, connect
    from gcs_planner.planning.config import PlannerConfig
    from gcs_planner.planning.planner import plan

    m = crossing_pairs(pairs)
    cfg = PlannerConfig(settings=m.planner, separation_batch=True)
    print(f"rounds: {pairs} crossing pairs ({2 * pairs} vehicles), separation_batch; {_load()}")
    calls: list[tuple[int, float]] = []

    def timed_map(fn, tasks):  # type: ignore[no-untyped-def]
        t = time.perf_counter()
        out = list(map(fn, tasks))
        calls.append((len(out), time.perf_counter() - t))
        return out

    t = time.perf_counter()
    p1 = plan(m, np.random.default_rng(1), config=cfg, map_fn=timed_map)
    one_s = time.perf_counter() - t
    rounds_one = sum(d for _, d in calls[1:])
    print(
        f"one process: {one_s:.1f} s, of it separation rounds {rounds_one:.1f} s "
        f"(replans per round {[n for n, _ in calls[1:]]}); {_load()}",
        flush=True,
    )
    ray = connect("local")
    rm = RayMap("local")
    t = time.perf_counter()
    p2 = plan(m, np.random.default_rng(1), config=cfg, map_fn=rm)
    ray_s = time.perf_counter() - t
    same = all(
        np.array_equal(a.waypoints_m, b.waypoints_m) and a.cruise_speed_mps == b.cruise_speed_mps
        for a, b in zip(p1.vehicles, p2.vehicles, strict=True)
    ) and (p1.notes == p2.notes)
    print(
        f"Ray local: {ray_s:.1f} s, of it separation rounds {sum(rm.calls_s[1:]):.1f} s "
        f"(replans per round {rm.calls[1:]}); {rm.puts} geometry put; plans identical: {same}; "
        f"{_load()}",
        flush=True,
    )
    print(f"commit {_commit()}")
    ray.shutdown()


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--part", choices=["sweep", "fleet", "rounds", "all"], default="all")
    ap.add_argument(
        "--budget",
        choices=sorted(BUDGETS),
        default="short",
        help="the sweep part's planner budget per cell (default: %(default)s)",
    )
    args = ap.parse_args()
    print(f"commit {_commit()}, {os.cpu_count()} cores, Python {sys.version.split()[0]}")
    if args.part in ("sweep", "all"):
        part_sweep(args.budget)
    if args.part in ("fleet", "all"):
        part_fleet()
    if args.part in ("rounds", "all"):
        part_rounds()


if __name__ == "__main__":
    main()
