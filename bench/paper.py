"""The benchmark suite: ECM-PIO against its baselines and against the reference optimum.

    python bench/paper.py                      # full run (see RESULTS.md for the exact command)
    python bench/paper.py --quick              # < 2 minutes: small world, 3 seeds, short budgets
    python bench/paper.py --only reference,optimisers --scenarios small,city-base --seeds 20
    python bench/paper.py --out DIR            # plots and per-suite Markdown (default bench/out/)

Sub-benchmarks (``--only``):

- ``reference``: the certified bracket [lower, upper] on each benchmarked vehicle's shortest
  flyable path (``planning.reference``), cached in ``OUT/reference.json``.
- ``optimisers``: per scenario and method over seeds, each vehicle planned alone by
  ``planner.plan_vehicle`` with the method as optimiser at ECM-PIO's evaluation budget
  (``baselines.py``): feasibility, best / mean / std / worst cost, flown length and its ratio to
  both bounds, minimum clearance, maximum curvature x R_min of the smoothed path, evaluations,
  wall time; Wilcoxon signed-rank test of ECM-PIO against each baseline on the paired runs; plots
  of cost against evaluations and of length / upper bound.
- ``team``: the whole cooperative plan (``planner.plan``) of the paper's three UAVs with ECM-PIO
  and classic PIO over seeds: lengths, their spread, arrival time, speeds, separation (Table 3).
- ``ompl``: OMPL's RRT*, Informed RRT*, BIT* on the same worlds for a wall-clock budget.
- ``popup``: the mission's pop-up no-fly zone while the team flies: ``emergency.replan``.

Every table is printed as Markdown and written to ``OUT/<suite>.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, is_dataclass
from dataclasses import replace as dc_replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import baselines as bl  # noqa: E402
import scenarios as sc  # noqa: E402

from gcs_planner.console import HelpFormatter, TaskProgress  # noqa: E402
from gcs_planner.planning.config import PlannerConfig  # noqa: E402
from gcs_planner.planning.planner import geometry_for, is_acceptable  # noqa: E402
from gcs_planner.planning.reference import reference_bounds  # noqa: E402
from gcs_planner.sweep.summary import table, wilcoxon_row  # noqa: E402
from gcs_planner.world.query import PrismSet  # noqa: E402

SUITES = ("reference", "optimisers", "team", "ompl", "popup")
PAPER_TABLE3 = {"ecm-pio": (8.39, 8.27, 8.32), "other (EPIO)": (8.40, 8.15, 8.11)}

# ---- per-process caches (workers rebuild them once per scenario) -----------------------------
_SCN: dict[str, sc.Scenario] = {}
_GEO: dict[str, object] = {}
_SOLID: dict[str, PrismSet] = {}


def _scn(name: str) -> sc.Scenario:
    if name not in _SCN:
        _SCN[name] = sc.scenario(name)
    return _SCN[name]


def _geo(name: str) -> object:
    if name not in _GEO:
        s = _scn(name)
        _GEO[name] = geometry_for(s.mission, PlannerConfig(settings=s.mission.planner))
    return _GEO[name]


def _solid(name: str) -> PrismSet:
    if name not in _SOLID:
        _SOLID[name] = PrismSet.from_buildings(_scn(name).mission.world.buildings)
    return _SOLID[name]


# ---- reference ---------------------------------------------------------------------------------


def _reference_task(name: str, vi: int, levels: int) -> dict[str, object]:
    m = _scn(name).mission
    v = m.vehicles[vi]
    s = m.planner
    t = time.perf_counter()
    r = reference_bounds(
        m.world,
        v.start_m,
        v.goal_m,
        safety_m=s.building_safety_m,
        altitude_min_m=s.altitude_min_m,
        altitude_max_m=min(s.altitude_max_m, float(m.world.bounds_max_m[2])),
        no_fly_margin_m=s.no_fly_margin_m,
        takeoff_altitude_m=v.takeoff_altitude_m,
        wind_zones_hard=PlannerConfig().wind_inside_infeasible,
        levels=levels,
    )
    return {
        "key": f"{name}/{v.name}",
        "straight_m": r.straight_m,
        "lower_m": r.lower_m,
        "upper_m": r.upper_m,
        "gap": r.gap,
        "exact": r.lower_exact,
        "time_s": time.perf_counter() - t,
        "levels": levels,
    }


def references(names: list[str], out: Path, pool: ProcessPoolExecutor, levels: int) -> dict:
    path = out / "reference.json"
    cache = json.loads(path.read_text()) if path.exists() else {}
    todo = []
    for n in names:
        m = _scn(n).mission
        for vi in _scn(n).vehicles:
            if f"{n}/{m.vehicles[vi].name}" not in cache:
                todo.append((n, vi))
    futs = [pool.submit(_reference_task, n, vi, levels) for n, vi in todo]
    bar = TaskProgress("reference bounds", len(futs), unit="vehicle", interval_s=30.0)
    for f in as_completed(futs):
        r = f.result()
        cache[str(r["key"])] = r
        path.write_text(json.dumps(cache, indent=1))
        bar.advance(1, str(r["key"]))
    bar.close()
    return cache


def reference_md(names: list[str], refs: dict) -> str:
    rows = []
    for n in names:
        m = _scn(n).mission
        for vi in _scn(n).vehicles:
            r = refs[f"{n}/{m.vehicles[vi].name}"]
            rows.append(
                (
                    n,
                    m.vehicles[vi].name,
                    f"{r['straight_m']:.0f}",
                    f"{r['lower_m']:.1f}",
                    f"{r['upper_m']:.1f}",
                    f"{100 * r['gap']:.2f}",
                    "yes" if r["exact"] else "no",
                    f"{r['time_s']:.1f}",
                )
            )
    head = ("scenario", "vehicle", "straight m", "lower m", "upper m", "gap %", "lower exact", "s")
    return "### Reference optimum (certified bracket on the shortest flyable path)\n\n" + table(
        rows, head
    )


# ---- optimisers --------------------------------------------------------------------------------


@dataclass
class Run:
    scenario: str
    method: str
    vehicle: str
    seed: int
    cost: float
    feasible: bool
    length_m: float
    clearance_m: float
    curvature: float  # max curvature x R_min of the smoothed path (<= 1: within the turn limit)
    evaluations: int
    wall_s: float
    hist: list[float]
    hist_e: list[float]


def _max_curvature(p: np.ndarray) -> float:
    """Largest horizontal Menger curvature (1/m) of a sampled path (vertical columns dropped)."""
    xy = p[:, :2]
    keep = np.r_[True, np.hypot(*np.diff(xy, axis=0).T) > 1e-3]
    xy = xy[keep]
    if len(xy) < 3:
        return 0.0
    a, b, c = xy[:-2], xy[1:-1], xy[2:]
    ab, bc, ac = b - a, c - b, c - a
    cross = np.abs(ab[:, 0] * bc[:, 1] - ab[:, 1] * bc[:, 0])
    den = np.linalg.norm(ab, axis=1) * np.linalg.norm(bc, axis=1) * np.linalg.norm(ac, axis=1)
    return float(np.max(2 * cross / np.maximum(den, 1e-12)))


def _opt_task(name: str, method: str, vi: int, seed: int) -> Run:
    s = _scn(name)
    m = s.mission
    v = m.vehicles[vi]
    cfg = PlannerConfig(settings=m.planner)
    t = time.perf_counter()
    res = bl.plan_with(method, v, _geo(name), cfg, np.random.default_rng(seed))
    wall = time.perf_counter() - t
    w = res.waypoints_m
    clear = float(_solid(name).segment_clearance(w[:-1], w[1:], 1e3).min())
    return Run(
        name,
        method,
        v.name,
        seed,
        float(res.cost),
        bool(res.feasible and is_acceptable(res, cfg)),
        float(res.length_m),
        clear,
        _max_curvature(res.smoothed_m) * v.turn_radius_m,
        int(res.evaluations),
        wall,
        [float(x) for x in res.convergence],
        [float(x) for x in res.convergence_evaluations],
    )


def optimisers_md(
    names: list[str], methods: list[str], runs: list[Run], refs: dict, out: Path
) -> str:
    parts = [
        "### Optimisers at equal evaluation budgets\n\n"
        + bl.with_budget_note(PlannerConfig(settings=_scn(names[0]).mission.planner))
        + ". Costs: eq. 12 plus penalties (lower is better); lengths: flown legs of feasible "
        "plans; length / bound: mean over feasible runs of the flown length over the vehicle's "
        "reference bound; clearance: smallest 3D distance of the flown legs to a building over the "
        "feasible runs (the planner's flown legs keep the safety distance exactly: flown_tolerance_m "
        "= 0); "
        "curvature: largest horizontal curvature of the smoothed path times R_min over all runs "
        "(> 1 means tighter than the turn radius: in the route frame the planner does not check "
        "the spline's curvature, the autopilot turns at the route's corner waypoints)."
    ]
    rows, tests = [], []
    for n in names:
        for meth in methods:
            rs = [r for r in runs if r.scenario == n and r.method == meth]
            if not rs:
                continue
            c = np.array([r.cost for r in rs])
            ok = [r for r in rs if r.feasible]
            lengths = np.array([r.length_m for r in ok])
            up = np.array([r.length_m / refs[f"{n}/{r.vehicle}"]["upper_m"] for r in ok])
            lo = np.array([r.length_m / refs[f"{n}/{r.vehicle}"]["lower_m"] for r in ok])
            rows.append(
                (
                    n,
                    meth,
                    f"{100 * len(ok) / len(rs):.0f} %",
                    f"{c.min():.4f}",
                    f"{c.mean():.4f}",
                    f"{c.std():.4f}",
                    f"{c.max():.4f}",
                    f"{lengths.mean():.0f}" if ok else "-",
                    f"{up.mean():.4f}" if ok else "-",
                    f"{lo.mean():.4f}" if ok else "-",
                    f"{lo.min():.4f}" if ok else "-",
                    f"{min(r.clearance_m for r in ok):.2f}" if ok else "-",
                    f"{max(r.curvature for r in rs):.2f}",
                    f"{np.mean([r.evaluations for r in rs]):.0f}",
                    f"{np.mean([r.wall_s for r in rs]):.2f}",
                    len(rs),
                )
            )
        base = {
            (r.vehicle, r.seed): r.cost for r in runs if r.scenario == n and r.method == "ecm-pio"
        }
        for meth in methods:
            if meth == "ecm-pio":
                continue
            pairs = [
                (base[(r.vehicle, r.seed)], r.cost)
                for r in runs
                if r.scenario == n and r.method == meth and (r.vehicle, r.seed) in base
            ]
            if len(pairs) < 2:
                continue
            a, b = np.array(pairs).T
            tests.append((n, meth, *wilcoxon_row(a, b, "ECM-PIO better", "baseline better")))
    head = (
        "scenario",
        "method",
        "feasible",
        "best",
        "mean",
        "std",
        "worst",
        "length m",
        "len/upper",
        "len/lower",
        "min clear m",
        "max curv x Rmin",
        "evals",
        "wall s",
        "runs",
    )
    parts.append(table(rows, head))
    parts.append(
        "Wilcoxon signed-rank test, ECM-PIO against each baseline on the paired runs (same "
        "vehicle, same seed); d = cost(ECM-PIO) - cost(baseline):\n\n"
        + table(
            tests, ("scenario", "baseline", "pairs", "ECM-PIO lower", "median d", "p", "verdict")
        )
    )
    _plot_convergence(names, methods, runs, out)
    _plot_ratio(names, methods, runs, refs, out)
    parts.append(f"Plots: `{out}/convergence_<scenario>.png`, `{out}/length_ratio.png`.")
    return "\n\n".join(parts)


def _plot_convergence(names: list[str], methods: list[str], runs: list[Run], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for n in names:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        finals = []
        for meth in methods:
            rs = [r for r in runs if r.scenario == n and r.method == meth and r.hist]
            if not rs:
                continue
            top = max(r.hist_e[-1] for r in rs)
            grid = np.linspace(0, top, 300)
            curves = []
            for r in rs:
                e, h = np.array(r.hist_e), np.array(r.hist)
                idx = np.clip(np.searchsorted(e, grid, side="right") - 1, 0, len(h) - 1)
                curves.append(h[idx])
            med = np.median(np.array(curves), axis=0)
            finals.append(float(med[-1]))
            ax.plot(grid, med, label=meth)
        if finals:
            # infeasible starts (penalty costs) go off the top: the feasible end is what differs
            span = max(finals) - min(finals)
            ax.set_ylim(min(finals) - 0.5 * span - 1e-3, max(finals) + 3 * span + 1e-3)
        ax.set_xlabel("cost evaluations")
        ax.set_ylabel("best cost so far (median over runs)")
        ax.set_title(f"{n}: best cost against evaluations (same budget)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / f"convergence_{n}.png", dpi=110)
        plt.close(fig)


def _plot_ratio(names, methods, runs, refs, out: Path) -> None:  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 4), squeeze=False)
    for ax, n in zip(axes[0], names, strict=True):
        data = []
        for meth in methods:
            data.append(
                [
                    r.length_m / refs[f"{n}/{r.vehicle}"]["upper_m"]
                    for r in runs
                    if r.scenario == n and r.method == meth and r.feasible
                ]
                or [np.nan]
            )
        ax.boxplot(data, tick_labels=methods)
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_title(n)
        ax.tick_params(axis="x", rotation=60)
    axes[0][0].set_ylabel("flown length / upper reference bound")
    fig.tight_layout()
    fig.savefig(out / "length_ratio.png", dpi=110)
    plt.close(fig)


# ---- team (Table 3) ----------------------------------------------------------------------------


def _team_task(name: str, method: str, seed: int) -> dict[str, object]:
    from gcs_planner.planning.planner import plan

    m = _scn(name).mission
    base, _, pick = method.partition("+")  # "ecm-pio+shortest": separation_pick = "shortest"
    cfg = bl.config_for(base, PlannerConfig(settings=m.planner))
    if pick:
        cfg = dc_replace(cfg, separation_pick=pick)
    t = time.perf_counter()
    p = plan(m, np.random.default_rng(seed), config=cfg)
    wall = time.perf_counter() - t
    lengths = [vp.length_m for vp in p.vehicles]
    speeds_ok = all(
        v.speed_min_mps - 1e-6 <= vp.cruise_speed_mps <= v.speed_max_mps + 1e-6
        for v, vp in zip(m.vehicles, p.vehicles, strict=True)
    )
    arrivals = [vp.length_m / vp.cruise_speed_mps for vp in p.vehicles]
    return {
        "method": method,
        "seed": seed,
        "lengths": lengths,
        "feasible": all(vp.feasible for vp in p.vehicles),
        "arrival_s": p.arrival_time_s,
        "arrival_spread_s": max(arrivals) - min(arrivals),
        "speeds_ok": speeds_ok,
        "min_sep_m": p.min_separation_m,
        "min_4d_m": p.min_approach_4d_m,
        "wall_s": wall,
    }


def team_md(name: str, rows_in: list[dict], refs: dict) -> str:
    m = _scn(name).mission
    rows = []
    for meth in sorted({r["method"] for r in rows_in}, key=lambda x: x != "ecm-pio"):
        rs = [r for r in rows_in if r["method"] == meth]
        L = np.array([r["lengths"] for r in rs]) / 1000.0
        spread = L.max(axis=1) - L.min(axis=1)
        rows.append(
            (
                meth,
                len(rs),
                f"{100 * np.mean([r['feasible'] for r in rs]):.0f} %",
                " / ".join(f"{x:.2f}" for x in L.mean(axis=0)),
                f"{spread.mean():.3f} (std {spread.std():.3f})",
                f"{np.mean([r['arrival_s'] for r in rs]):.0f}",
                f"{max(r['arrival_spread_s'] for r in rs):.2g}",
                "yes" if all(r["speeds_ok"] for r in rs) else "NO",
                f"{min(r['min_sep_m'] for r in rs):.1f}",
                f"{min(r['min_4d_m'] for r in rs):.1f}",
                f"{np.mean([r['wall_s'] for r in rs]):.1f}",
            )
        )
    for label, vals in PAPER_TABLE3.items():
        rows.append(
            (
                f"paper: {label}",
                "-",
                "-",
                " / ".join(f"{x:.2f}" for x in vals),
                f"{max(vals) - min(vals):.3f}",
                "-",
                "-",
                "-",
                "-",
                "-",
                "-",
            )
        )
    up = [refs.get(f"{name}/{v.name}", {}).get("upper_m", math.nan) / 1000 for v in m.vehicles]
    lo = [refs.get(f"{name}/{v.name}", {}).get("lower_m", math.nan) / 1000 for v in m.vehicles]
    rows.append(
        (
            "reference lower / upper",
            "-",
            "-",
            " / ".join(f"{a:.2f}-{b:.2f}" for a, b in zip(lo, up, strict=True)),
            "-",
            "-",
            "-",
            "-",
            "-",
            "-",
            "-",
        )
    )
    head = (
        "method",
        "seeds",
        "feasible",
        "mean lengths km (UAV1/2/3)",
        "length spread km",
        "arrival s",
        "max arrival spread s",
        "speeds in limits",
        "min sep m",
        "min 4D m",
        "wall s",
    )
    return f"### Three-vehicle cooperative plan of {name} (cf. the paper's Table 3)\n\n" + table(
        rows, head
    )


# ---- OMPL --------------------------------------------------------------------------------------


def _ompl_task(name: str, planner: str, vi: int, seed: int, time_s: float) -> dict[str, object]:
    m = _scn(name).mission
    r = bl.ompl_plan(planner, m, m.vehicles[vi], time_s, seed)
    d = asdict(r)
    d.pop("path_m")
    d.update(scenario=name, vehicle=m.vehicles[vi].name, seed=seed, time_s=time_s)
    return d


def ompl_md(names: list[str], runs: list[dict], refs: dict, opt_runs: list[Run]) -> str:
    rows = []
    for n in names:
        for p in sorted({r["planner"] for r in runs if r["scenario"] == n}):
            rs = [r for r in runs if r["scenario"] == n and r["planner"] == p]
            ok = [r for r in rs if r["feasible"]]
            ratio = [r["length_m"] / refs[f"{n}/{r['vehicle']}"]["upper_m"] for r in ok]
            rows.append(
                (
                    n,
                    p,
                    f"{rs[0]['time_s']:g}",
                    len(rs),
                    f"{100 * len(ok) / len(rs):.0f} %",
                    f"{np.mean([r['length_m'] for r in ok]):.0f}" if ok else "-",
                    f"{np.mean(ratio):.4f}" if ok else "-",
                    f"{min(r['min_clearance_m'] for r in ok):.2f}" if ok else "-",
                    f"{np.mean([r['wall_s'] for r in rs]):.1f}",
                )
            )
        veh = {r["vehicle"] for r in runs if r["scenario"] == n}
        eco = [
            r
            for r in opt_runs
            if r.scenario == n and r.method == "ecm-pio" and r.feasible and r.vehicle in veh
        ]
        if eco:
            ratio = [r.length_m / refs[f"{n}/{r.vehicle}"]["upper_m"] for r in eco]
            rows.append(
                (
                    n,
                    "ECM-PIO (optimisers suite)",
                    "-",
                    len(eco),
                    "-",
                    f"{np.mean([r.length_m for r in eco]):.0f}",
                    f"{np.mean(ratio):.4f}",
                    f"{min(r.clearance_m for r in eco):.2f}",
                    f"{np.mean([r.wall_s for r in eco]):.1f}",
                )
            )
    head = (
        "scenario",
        "planner",
        "time budget s",
        "runs",
        "feasible",
        "length m",
        "len/upper",
        "min clear m",
        "wall s",
    )
    return (
        "### OMPL sampling planners on the same worlds (length at a time budget)\n\n"
        "R^3 in the world bounds and the altitude band, validity = signed distance to the "
        "inflated buildings and zones, motions checked exactly (`PrismSet.segment_clearance`), "
        "path length objective; raw planner output (no simplification), takeoff/landing columns "
        "added. No curvature or climb limits (ECM-PIO's paths respect both).\n\n"
        + table(rows, head)
    )


# ---- pop-up replanning -------------------------------------------------------------------------


def _popup_task(name: str, method: str, seed: int, where: str = "event") -> dict[str, object]:
    """``where = "event"``: the mission's scheduled zone; ``"on-path"``: a zone of the same
    radius dropped on UAV1's remaining path, 30 % of the way from where it is at that time."""
    from gcs_planner.errors import InfeasibleMissionError
    from gcs_planner.planning.emergency import replan
    from gcs_planner.planning.planner import plan

    m = _scn(name).mission
    cfg = bl.config_for(method, PlannerConfig(settings=m.planner))
    zone, at_s = sc.popup_zone(m)
    rng = np.random.default_rng(seed)
    p0 = plan(m, rng, config=cfg)
    states = sc.popup_states(p0, at_s)
    if where == "on-path":
        zone = sc.zone_on_path(p0, states, 0, 0.3, zone)
    t = time.perf_counter()
    try:
        rr = replan(m, p0, states, zone, rng, config=cfg)
    except InfeasibleMissionError as exc:
        return {
            "method": method,
            "seed": seed,
            "ok": False,
            "reason": str(exc),
            "wall_s": time.perf_counter() - t,
        }
    wall = time.perf_counter() - t
    zs = PrismSet.from_no_fly_zones([zone])
    clear = min(
        float(zs.segment_clearance(vp.waypoints_m[:-1], vp.waypoints_m[1:], 1e4).min())
        for vp in rr.plan.vehicles
        if len(vp.waypoints_m) > 1
    )
    return {
        "scenario": name,
        "where": where,
        "method": method,
        "seed": seed,
        "ok": all(vp.feasible for vp in rr.plan.vehicles)
        and clear >= m.planner.no_fly_margin_m - 0.3,
        "affected": len(rr.affected),
        "zone_clear_m": clear,
        "remaining_km": [vp.length_m / 1000 for vp in rr.plan.vehicles],
        "arrival_s": rr.plan.arrival_time_s,
        "min_sep_m": rr.plan.min_separation_m,
        "wall_s": wall,
    }


def popup_md(rows_by: dict[str, list[dict]]) -> str:
    rows = []
    for n, rs_n in rows_by.items():
        zone, at = sc.popup_zone(_scn(n).mission)
        for where in ("event", "on-path"):
            rs_all = [r for r in rs_n if r.get("where", "event") == where]
            label = (
                f"{zone.name} (r {zone.radius_m:g} m) at {at:g} s"
                if where == "event"
                else f"r {zone.radius_m:g} m on UAV1's path at {at:g} s"
            )
            for meth in sorted({r["method"] for r in rs_all}, key=lambda x: x != "ecm-pio"):
                rs = [r for r in rs_all if r["method"] == meth]
                ok = [r for r in rs if r["ok"]]
                rows.append(
                    (
                        n,
                        label,
                        meth,
                        len(rs),
                        f"{100 * len(ok) / len(rs):.0f} %",
                        f"{np.mean([r['affected'] for r in ok]):.1f}" if ok else "-",
                        f"{min(r['zone_clear_m'] for r in ok):.1f}" if ok else "-",
                        f"{min(r['min_sep_m'] for r in ok):.1f}" if ok else "-",
                        f"{np.mean([r['wall_s'] for r in rs]):.1f}",
                    )
                )
    head = (
        "scenario",
        "event",
        "method",
        "seeds",
        "replanned OK",
        "vehicles affected",
        "min zone clearance m",
        "min sep m",
        "replan wall s",
    )
    return "### Pop-up no-fly zone while flying (emergency.replan)\n\n" + table(rows, head)


# ---- driver ------------------------------------------------------------------------------------


def _run_cached(pool, fn, tasks, path: Path, report_only: bool) -> list:  # type: ignore[no-untyped-def]
    """Results of ``fn(*task)`` for each task, in task order; finished ones are appended to the
    JSON-lines file ``path`` as they complete and reused on the next run (resume)."""
    done: dict[str, object] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                rec = json.loads(line)
                done[rec["task"]] = rec["result"]
    todo = [t for t in tasks if json.dumps(t) not in done]
    if todo and not report_only:
        futs = {pool.submit(fn, *t): json.dumps(t) for t in todo}
        bar = TaskProgress(path.stem, len(todo), unit="run", interval_s=30.0)
        with path.open("a") as fh:
            for f in as_completed(futs):
                res = f.result()
                rec = asdict(res) if is_dataclass(res) else res
                done[futs[f]] = rec
                fh.write(json.dumps({"task": futs[f], "result": rec}) + "\n")
                fh.flush()
                bar.advance(1)
        bar.close()
    return [done[json.dumps(t)] for t in tasks if json.dumps(t) in done]


def machine() -> str:
    cpu = "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{os.cpu_count()} cores ({cpu}), Python {platform.python_version()}, numpy "
        f"{np.__version__}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smoke run, under two minutes")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--only", default=",".join(SUITES), help=f"comma-separated of {SUITES}")
    ap.add_argument(
        "--scenarios",
        default="paper-uav1,small,downtown,city-base,city-dense,city-sparse,city-towers,city-narrow,city-wide",
    )
    ap.add_argument("--methods", default=",".join(bl.METHODS))
    ap.add_argument("--team-seeds", type=int, default=10)
    ap.add_argument("--popup-seeds", type=int, default=5)
    ap.add_argument("--ompl-seeds", type=int, default=5)
    ap.add_argument("--ompl-time", type=float, default=10.0)
    ap.add_argument("--ompl-scenarios", default="paper-uav1,city-base,small")
    ap.add_argument("--levels", type=int, default=4, help="reference altitude levels")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument(
        "--report-only", action="store_true", help="tables from the cached results, run nothing"
    )
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "out"))
    args = ap.parse_args()
    if args.quick:
        args.seeds, args.team_seeds, args.popup_seeds, args.ompl_seeds = 3, 1, 1, 1
        args.scenarios, args.ompl_scenarios, args.ompl_time = "small", "small", 1.0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    only = [s for s in args.only.split(",") if s]
    names = [s for s in args.scenarios.split(",") if s]
    methods = [m for m in args.methods.split(",") if m]
    for meth, pkg in bl.unavailable_methods(methods).items():
        print(f"{meth} skipped: package {pkg!r} is not installed (pip install -e '.[baselines]')")
        methods.remove(meth)
    if bl.ompl_available() is not None and "ompl" in only:
        print(f"OMPL unavailable: {bl.ompl_available()}", flush=True)
        only.remove("ompl")
    t0 = time.perf_counter()
    print(
        f"machine: {machine()}\ncommand: python bench/paper.py {' '.join(sys.argv[1:])}\n",
        flush=True,
    )
    sections = []
    with ProcessPoolExecutor(max_workers=max(args.jobs, 1)) as pool:
        ref_names = sorted(
            set(names)
            | ({"paper"} if "team" in only and not args.quick else set())
            | (set(args.ompl_scenarios.split(",")) if "ompl" in only else set())
        )
        refs = (
            references(ref_names, out, pool, args.levels)
            if {"reference", "optimisers", "ompl", "team"} & set(only)
            else {}
        )
        if "reference" in only:
            sections.append(("reference", reference_md(ref_names, refs)))
            print(sections[-1][1] + "\n", flush=True)
        runs: list[Run] = []
        if "optimisers" in only or "ompl" in only:
            # seeds outermost: a partial run still has every method on the same seeds
            tasks = [
                (n, meth, vi, 1000 + k)
                for n in names
                for k in range(args.seeds)
                for meth in methods
                for vi in _scn(n).vehicles
            ]
            todo = tasks if "optimisers" in only else []
            got = _run_cached(pool, _opt_task, todo, out / "runs.jsonl", args.report_only)
            runs = [Run(**d) for d in got]
        if "optimisers" in only:
            sections.append(("optimisers", optimisers_md(names, methods, runs, refs, out)))
            print(sections[-1][1] + "\n", flush=True)
        if "team" in only:
            team_name = "small" if args.quick else "paper"
            tasks = [
                (team_name, meth, 1 + k)
                for k in range(args.team_seeds)
                for meth in ("ecm-pio", "pio", "ecm-pio+shortest")
            ]
            team_rows = _run_cached(pool, _team_task, tasks, out / "team.jsonl", args.report_only)
            if team_rows:
                sections.append(("team", team_md(team_name, team_rows, refs)))
                print(sections[-1][1] + "\n", flush=True)
        if "ompl" in only:
            onames = [s for s in args.ompl_scenarios.split(",") if s]
            tasks = [
                (n, p, _scn(n).vehicles[0], 1 + k, args.ompl_time)
                for n in onames
                for k in range(args.ompl_seeds)
                for p in bl.OMPL_PLANNERS
            ]
            orows = _run_cached(pool, _ompl_task, tasks, out / "ompl.jsonl", args.report_only)
            if orows:
                sections.append(("ompl", ompl_md(onames, orows, refs, runs)))
                print(sections[-1][1] + "\n", flush=True)
        if "popup" in only:
            pnames = ["small"] if args.quick else ["small", "paper"]
            tasks = [
                (n, meth, 1 + k) if where == "event" else (n, meth, 1 + k, where)
                for where in ("event", "on-path")
                for n in pnames
                for k in range(args.popup_seeds)
                for meth in ("ecm-pio", "pio")
            ]
            got = _run_cached(pool, _popup_task, tasks, out / "popup.jsonl", args.report_only)
            prow = {n: [r for r in got if r.get("scenario") == n] for n in pnames}
            prow = {n: rs for n, rs in prow.items() if rs}
            if prow:
                sections.append(("popup", popup_md(prow)))
                print(sections[-1][1] + "\n", flush=True)
    for name, md in sections:
        (out / f"{name}.md").write_text(md + "\n")
    print(f"total wall time {time.perf_counter() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
