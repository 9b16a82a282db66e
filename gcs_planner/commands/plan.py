"""``gcs-planner plan MISSION --out DIR``: plan offline and write what a ground station loads.

Writes, per vehicle, a QGroundControl ``NAME.plan`` (mission + the no-fly zones as geoFence
exclusions) and a ``NAME.waypoints`` (QGC WPL 110), plus ``report.json`` and ``plan.png``. Progress per
vehicle on stderr (a bar on a terminal, plain lines in a log) shows the stage, iteration and best cost.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.console import TaskProgress
from gcs_planner.planning.progress import ProgressEvent

HELP = "plan a mission offline and write .plan, .waypoints, report.json and plan.png"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", help="mission YAML file, or the name of an embedded mission")
    p.add_argument("--out", required=True, help="output directory (created if missing)")
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the mission's)")
    p.add_argument(
        "--algorithm",
        choices=["ecm-pio", "pio"],
        default=None,
        help="optimiser (default: the mission's)",
    )
    p.add_argument(
        "--separation-rule",
        choices=["3d", "4d"],
        default=None,
        help="default: the mission's (planner.separation_rule, 4d unless it says otherwise). "
        "3d: the whole paths keep separation_m apart (crossing only above or below); 4d: the "
        "vehicles do at their assigned speeds even when either runs up to --separation-buffer "
        "seconds late (paths may cross at different times)",
    )
    p.add_argument(
        "--separation-buffer",
        type=float,
        default=None,
        metavar="S",
        help="the 4d rule's timing margin in seconds (default: the mission's "
        "planner.separation_buffer_s, 30)",
    )
    p.add_argument(
        "--deconfliction",
        choices=["layers", "between"],
        default="layers",
        help="how a conflicting path is moved: layers (default): replanned in 3D, so it may "
        "pass above or below the others; between: the paper's rule, first between the other "
        "paths in plan view (no crossing), then in 3D",
    )
    p.add_argument(
        "--separation-pick",
        choices=["fitness", "shortest"],
        default="fitness",
        help="which vehicle of a conflicting pair is replanned: fitness (default, the paper): the "
        "worse one; shortest: both are, the shorter team is kept (slower to plan)",
    )
    p.add_argument(
        "--mutation",
        choices=["paper", "adaptive"],
        default="adaptive",
        help="ECM-PIO's mutation: adaptive (default): pigeons that have gathered on the best are "
        "mutated around it at an adaptive scale (lower costs at the same evaluations; "
        "bench/RESULTS.md); paper: eq. 5 alone",
    )
    p.add_argument("--no-plot", action="store_true", help="skip plan.png")
    p.add_argument(
        "--workers",
        type=int,
        default=0,
        help="processes for the independent initial per-vehicle plans (default 0: one per "
        "vehicle, at most twice the CPU count; 1: in this process, with per-vehicle progress "
        "bars; the plan is the same either way)",
    )
    p.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="plan the vehicles' initial paths as Ray tasks: 'local' (a Ray instance here) or a "
        "cluster's ADDRESS; the world geometry is shared through the object store (needs the "
        "'scale' extra; the plan is the same)",
    )
    p.add_argument(
        "--separation-batch",
        action="store_true",
        help="each separation round replans one vehicle of every disjoint conflicting pair at "
        "once, as parallel tasks (with --workers or --ray); the default replans the closest pair "
        "per round (the paper)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


_SHARED: list[Any] = []  # the running fork map's tasks, inherited by its forked workers


def _run_shared(fn: Callable[[Any], Any], i: int) -> Any:
    return fn(_SHARED[i])


class ForkMap:
    """A ``map_fn`` for ``planner.plan``: a pool of ``workers`` processes forked once the tasks
    exist, so each worker inherits them (the world geometry with its caches, megabytes) from
    the parent's memory instead of unpickling a copy; only the results travel back pickled.
    Where ``fork`` is not available, an ordinary process pool (tasks pickled)."""

    def __init__(self, workers: int) -> None:
        self.workers = max(int(workers), 1)

    def __call__(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> list[Any]:
        items = list(tasks)
        n = min(self.workers, max(len(items), 1))
        if "fork" not in multiprocessing.get_all_start_methods():
            with ProcessPoolExecutor(max_workers=n) as pool:
                return list(pool.map(fn, items))
        _SHARED[:] = items
        try:
            ctx = multiprocessing.get_context("fork")
            with ProcessPoolExecutor(max_workers=n, mp_context=ctx) as pool:
                return list(pool.map(_run_shared, [fn] * len(items), range(len(items))))
        finally:
            _SHARED.clear()


def default_workers(n_plans: int) -> int:
    """One process per initial plan, at most twice the CPU count: with 3 plans on 2 cores, three
    time-shared processes finish together after ~1.5 plan-times, two after 2 (one of them runs
    two plans while the other core idles); paper.yaml on a quiet 2-core machine: 1.68 vs 1.83 s
    median planning wall (on a machine already loaded by other jobs: about even)."""
    return max(1, min(n_plans, 2 * (os.cpu_count() or 1)))


class _Bars:
    """One progress display per vehicle (a tqdm bar on a terminal, plain lines otherwise), fed by
    the planner's ProgressEvents."""

    def __init__(self, iterations: int, enabled: bool) -> None:
        self.iterations = iterations
        self.replan_iterations = iterations  # a separation round's (the replan budget's)
        self.enabled = enabled
        self.bars: dict[str, TaskProgress] = {}

    def __call__(self, ev: ProgressEvent) -> None:
        if not self.enabled:
            return
        name = ev.vehicle or "team"
        bar = self.bars.get(name)
        if bar is None:
            bar = self.bars[name] = TaskProgress(name, self.iterations, unit="it")
        elif ev.stage == "geomagnetic" and ev.iteration == 1 and bar.n > 0:
            bar.total = self.replan_iterations
            bar.restart()  # this vehicle is planned again (a separation round)
        if ev.stage in ("geomagnetic", "landmark", "polish"):
            bar.advance(1, f"{ev.stage} {ev.iteration}/{ev.iterations} best {ev.best_cost:.4g}")
        elif ev.stage in ("separation", "flown"):
            bar.note(ev.message or ev.stage)

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from gcs_planner.export.qgc_plan import write_qgc_plan
    from gcs_planner.export.report import write_report
    from gcs_planner.export.wpl import write_wpl
    from gcs_planner.mavlink.items import mission_items
    from gcs_planner.mission.loader import load_mission
    from gcs_planner.planning.config import PlannerConfig
    from gcs_planner.planning.planner import plan
    from gcs_planner.world.geodesy import enu_to_lla

    mission = load_mission(args.mission)
    s = mission.planner
    if args.seed is not None:
        s = replace(s, seed=int(args.seed))
    if args.algorithm:
        s = replace(s, algorithm=args.algorithm)
    # the rule is the mission's: written into its settings, so what checks the plan agrees
    if args.separation_rule:
        s = replace(s, separation_rule=args.separation_rule)
    if args.separation_buffer is not None:
        s = replace(s, separation_buffer_s=float(args.separation_buffer))
    mission = replace(mission, planner=s)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bars = _Bars(s.iterations_geomagnetic + s.iterations_landmark + 1, not args.quiet)
    t0 = time.perf_counter()
    workers = default_workers(len(mission.vehicles)) if args.workers <= 0 else int(args.workers)
    workers = min(workers, len(mission.vehicles))
    config = PlannerConfig(
        settings=s,
        deconfliction=args.deconfliction,
        separation_pick=args.separation_pick,
        ecm_pio_mutation=args.mutation,
        separation_batch=args.separation_batch,
    )
    if config.separation_replan_budget:
        r = config.for_replans().settings
        bars.replan_iterations = r.iterations_geomagnetic + r.iterations_landmark + 1
    rng = np.random.default_rng(s.seed)
    try:
        if args.ray:
            from gcs_planner.cluster import RayMap

            p = plan(mission, rng, progress=bars, config=config, map_fn=RayMap(args.ray))
        elif workers > 1:
            p = plan(mission, rng, progress=bars, config=config, map_fn=ForkMap(workers))
        else:
            p = plan(mission, rng, progress=bars, config=config)
    finally:
        bars.close()
    wall = time.perf_counter() - t0
    write_report(out / "report.json", mission, p, wall_time_s=wall)
    for vp in p.vehicles:
        v = mission.vehicle(vp.sysid)
        items = mission_items(vp, v, mission.origin)
        start = np.asarray(vp.waypoints_m[0], dtype=float)
        home = enu_to_lla(np.array([start[0], start[1], 0.0]), mission.origin)
        home[2] = mission.origin.alt_m + start[2]  # the datum, not the curved tangent plane's up
        write_qgc_plan(
            out / f"{vp.name}.plan",
            items,
            mission.world.no_fly_zones,
            mission.origin,
            cruise_speed_mps=vp.cruise_speed_mps,
            home_lla=tuple(float(x) for x in home),
            firmware="px4" if v.autopilot == "px4" else "ardupilot",
        )
        write_wpl(out / f"{vp.name}.waypoints", items, home_lla=tuple(float(x) for x in home))
    if not args.no_plot:
        from gcs_planner.export.plots import write_plan_png

        write_plan_png(out / "plan.png", mission, p)
    for vp in p.vehicles:
        print(
            f"{vp.name:>8}  {vp.length_m / 1000:7.3f} km  {vp.cruise_speed_mps:5.2f} m/s  "
            f"{len(vp.waypoints_m):3d} waypoints  clearance {vp.min_clearance_m:6.1f} m  "
            f"cost {vp.cost:.4f}"
        )
    print(
        f"arrival {p.arrival_time_s:.1f} s  min separation {p.min_separation_m:.1f} m  "
        f"(4D {p.min_approach_4d_m:.1f} m)  {p.evaluations} evaluations  {wall:.2f} s  -> {out}"
    )
    for note in p.notes:
        print(f"note: {note}")
    return 0
