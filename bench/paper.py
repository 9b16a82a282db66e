"""The paper benchmarks: the sweep files run through the sweep engine, plus OMPL and pop-ups.

    python bench/paper.py                      # full run (see RESULTS.md for the exact command)
    python bench/paper.py --quick              # a few minutes: small world, 3 seeds
    python bench/paper.py --only reference,optimisers --scenarios small,city-base --seeds 20
    python bench/paper.py --out DIR            # per-suite Markdown and the sweeps' tables

The ``reference``, ``optimisers`` and ``team`` suites are ``sweeps/paper.yaml`` and
``sweeps/paper-team.yaml`` run by ``gcs-planner sweep`` (one code path: the same cells, tables,
Wilcoxon tests and bounds ratios, resumable, on Ray local by default, ``--ray ADDRESS`` for a
cluster, ``--jobs 1`` in this process); this script only narrows them (``--seeds``,
``--scenarios``, ``--methods``, ``--quick``) into ``OUT/sweep-*.yaml`` and runs them into
``OUT/sweep-*/`` (see ``summary.md`` there). Two suites are not sweep cells (yet) and run here:

- ``ompl``: OMPL's RRT*, Informed RRT*, BIT* on the same worlds for a wall-clock budget (not
  deterministic: a time budget), against the optimisers sweep's ECM-PIO rows and bounds.
- ``popup``: the mission's pop-up no-fly zone while the team flies: ``emergency.replan``.

Every table is printed as Markdown and written to ``OUT/<suite>.md``.
"""

from __future__ import annotations

import argparse
import csv
import json
import multiprocessing
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, is_dataclass
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))

import baselines as bl  # noqa: E402
import scenarios as sc  # noqa: E402

from gcs_planner.console import HelpFormatter, TaskProgress  # noqa: E402
from gcs_planner.planning.config import PlannerConfig  # noqa: E402
from gcs_planner.sweep.summary import table  # noqa: E402
from gcs_planner.world.query import PrismSet  # noqa: E402

SUITES = ("reference", "optimisers", "team", "ompl", "popup")
SWEEPS = Path(__file__).resolve().parents[1] / "sweeps"

_SCN: dict[str, sc.Scenario] = {}


def _scn(name: str) -> sc.Scenario:
    if name not in _SCN:
        _SCN[name] = sc.scenario(name)
    return _SCN[name]


# ---- the sweep suites ----------------------------------------------------------------------------


def _scenario_name(s: dict) -> str:
    return str(s.get("name") or Path(str(s["mission"])).stem)


def narrowed_sweep(
    src: Path,
    out: Path,
    *,
    seeds: int,
    scenarios: list[str] | None = None,
    methods: list[str] | None = None,
    levels: int | None = None,
    team_mission: str | None = None,
) -> Path:
    """``src`` with fewer seeds / scenarios / methods, written to ``out/sweep-NAME.yaml``
    (``methods_from`` made absolute, so the copy finds bench/baselines.py)."""
    doc = yaml.safe_load(src.read_text())
    first = doc["seeds"]["first"] if isinstance(doc["seeds"], dict) else doc["seeds"][0]
    doc["seeds"] = {"first": first, "count": seeds}
    if scenarios is not None:
        known = {_scenario_name(s): s for s in doc["scenarios"]}
        missing = [n for n in scenarios if n not in known]
        if missing:
            raise SystemExit(f"{src.name} has no scenario {missing[0]!r} (it has {list(known)})")
        doc["scenarios"] = [known[n] for n in scenarios]
    if team_mission is not None:
        doc["scenarios"] = [{"mission": team_mission}]
    if methods is not None:
        doc["methods"] = [m for m in doc["methods"] if m.partition("+")[0] in methods]
    if levels is not None and "reference" in doc:
        doc["reference"] = {"levels": levels}
    if "methods_from" in doc:
        doc["methods_from"] = str((src.parent / doc["methods_from"]).resolve())
    path = out / f"sweep-{doc['name']}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def run_sweep(path: Path, out: Path, executor: list[str]) -> Path:
    from gcs_planner.cli import main as cli

    where = out / path.stem
    rc = cli(["sweep", str(path), "--out", str(where), *executor])
    if rc != 0:
        raise SystemExit(f"gcs-planner sweep {path} failed (exit {rc})")
    return where


def _typed(path: Path) -> list[dict]:
    def conv(v: str) -> object:
        if v in ("True", "False"):
            return v == "True"
        try:
            return float(v)
        except ValueError:
            return v

    if not path.exists():
        return []
    with path.open() as fh:
        return [{k: conv(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def sweep_rows(where: Path) -> tuple[dict, list[dict]]:
    """(reference bounds by "scenario/vehicle", the result rows with each cell's wall time)."""
    refs = {f"{r['scenario']}/{r['vehicle']}": r for r in _typed(where / "reference.csv")}
    wall = {r["cell"]: r["wall_s"] for r in _typed(where / "timings.csv")}
    rows = [
        {**r, "wall_s": wall.get(r["cell"], float("nan"))} for r in _typed(where / "results.csv")
    ]
    return refs, rows


def _section(where: Path, title: str) -> str:
    """The sweep's summary.md under a suite heading (its own heading dropped)."""
    md = (where / "summary.md").read_text().split("\n", 1)[1].strip()
    return f"### {title} (`gcs-planner sweep`, {where})\n\n{md}"


# ---- OMPL ----------------------------------------------------------------------------------------


def _ompl_task(name: str, planner: str, vi: int, seed: int, time_s: float) -> dict[str, object]:
    m = _scn(name).mission
    r = bl.ompl_plan(planner, m, m.vehicles[vi], time_s, seed)
    d = asdict(r)
    d.pop("path_m")
    d.update(scenario=name, vehicle=m.vehicles[vi].name, seed=seed, time_s=time_s)
    return d


def ompl_md(names: list[str], runs: list[dict], refs: dict, opt_runs: list[dict]) -> str:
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
            if r["scenario"] == n
            and r["method"] == "ecm-pio"
            and r["feasible"]
            and r["vehicle"] in veh
        ]
        if eco:
            ratio = [r["length_m"] / refs[f"{n}/{r['vehicle']}"]["upper_m"] for r in eco]
            rows.append(
                (
                    n,
                    "ECM-PIO (optimisers suite)",
                    "-",
                    len(eco),
                    "-",
                    f"{np.mean([r['length_m'] for r in eco]):.0f}",
                    f"{np.mean(ratio):.4f}",
                    f"{min(r['min_clearance_m'] for r in eco):.2f}",
                    f"{np.mean([r['wall_s'] for r in eco]):.1f}",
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
        return {  # a failed replan is a row of the table (it used to be dropped: no scenario)
            "scenario": name,
            "where": where,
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
    ap.add_argument("--quick", action="store_true", help="smoke run, a few minutes")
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
    ap.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        help="OMPL / pop-up processes; 1: the sweeps in this process too (--workers 1)",
    )
    ap.add_argument("--ray", default=None, help="the sweeps on this Ray cluster (default local)")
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
    executor = ["--workers", "1"] if args.jobs == 1 else (["--ray", args.ray] if args.ray else [])
    if args.report_only:
        executor.append("--dry-run")
    t0 = time.perf_counter()
    print(
        f"machine: {machine()}\ncommand: python bench/paper.py {' '.join(sys.argv[1:])}\n",
        flush=True,
    )
    sections = []
    refs: dict = {}
    opt_rows: list[dict] = []
    if {"reference", "optimisers", "ompl"} & set(only):
        onames = [s for s in args.ompl_scenarios.split(",") if s] if "ompl" in only else []
        scen = list(dict.fromkeys(names + onames))
        path = narrowed_sweep(
            SWEEPS / "paper.yaml",
            out,
            seeds=args.seeds if "optimisers" in only else 1,
            scenarios=scen,
            methods=methods if "optimisers" in only else ["ecm-pio"],
            levels=args.levels,
        )
        where = run_sweep(path, out, executor)
        refs, opt_rows = sweep_rows(where)
        if {"reference", "optimisers"} & set(only) and (where / "summary.md").exists():
            sections.append(("optimisers", _section(where, "Reference bounds and optimisers")))
            print(sections[-1][1] + "\n", flush=True)
    if "team" in only:
        path = narrowed_sweep(
            SWEEPS / "paper-team.yaml",
            out,
            seeds=args.team_seeds,
            team_mission="small" if args.quick else None,
        )
        where = run_sweep(path, out, executor)
        if (where / "summary.md").exists():
            sections.append(("team", _section(where, "The whole team")))
            print(sections[-1][1] + "\n", flush=True)
    # spawned, not forked: this process may hold a Ray driver's threads by now
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=max(args.jobs, 1), mp_context=ctx) as pool:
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
                sections.append(("ompl", ompl_md(onames, orows, refs, opt_rows)))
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
