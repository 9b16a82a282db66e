"""``gcs-planner demo``: the whole story with simulated vehicles, in one process, in about a minute.

Plans the example mission, starts one simulated vehicle per mission vehicle on loopback (ephemeral
ports), runs the daemon against them (upload, verify, launch), lets the mission's scheduled pop-up
no-fly zone appear mid-flight, replans and re-uploads, flies to the end, then prints a table per
vehicle and writes ``report.json`` and ``replan.png`` into ``--out``. Scheduled times are mission
(simulated) seconds: with a speed-up of 4, ``at_s: 40`` happens 10 s of wall time after launch.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.errors import GcsPlannerError
from gcs_planner.mission.loader import missions_dir

HELP = "simulated team in-process: plan, fly, pop-up no-fly zone, replan"
log = logging.getLogger(__name__)
TARGET_FLIGHT_WALL_S = 45.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--mission", type=Path, default=None, help="mission file (default: the embedded small.yaml)"
    )
    p.add_argument(
        "--speedup",
        type=float,
        default=None,
        metavar="X",
        help=f"simulation speed-up (default: so the flight takes ~{TARGET_FLIGHT_WALL_S:.0f} s)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("gcs-planner-demo"),
        metavar="DIR",
        help="where report.json and replan.png go (default ./gcs-planner-demo)",
    )
    p.add_argument(
        "--loss", type=float, default=0.0, metavar="P", help="simulated packet loss, 0..1"
    )
    p.add_argument(
        "--replan-fly-on",
        action="store_true",
        help="affected vehicles keep flying while replanned (paper style) instead of holding",
    )
    p.add_argument("--seed", type=int, default=None, help="planner seed (default: the mission's)")
    p.add_argument(
        "--timeout", type=float, default=300.0, metavar="S", help="give up after S wall seconds"
    )
    p.add_argument(
        "--open", action="store_true", help="open the live view in a browser (its URL is printed)"
    )


def _embedded_mission() -> Path:
    return Path(str(missions_dir() / "small.yaml"))


def _auto_speedup(arrival_s: float) -> float:
    return float(np.clip(round((arrival_s + 15.0) / TARGET_FLIGHT_WALL_S, 1), 1.0, 20.0))


def _table(report: dict[str, Any]) -> str:
    head = (
        f"{'vehicle':8} {'path m':>7} {'flown m':>8} {'cruise m/s':>10} {'plan arr s':>10} "
        f"{'actual s':>9} {'clear m':>8} {'flown clr':>9} {'replans':>7} {'uploads':>7} "
        f"{'in zone':>7}"
    )
    rows = [head, "-" * len(head)]

    def f(x: Any, nd: int = 1) -> str:
        return "-" if x is None else f"{x:.{nd}f}"

    for v in report["vehicles"]:
        rows.append(
            f"{v['name']:8} {f(v['path_length_m']):>7} {f(v['flown_length_m']):>8} "
            f"{f(v['cruise_speed_mps'], 2):>10} {f(v['planned_arrival_time_s']):>10} "
            f"{f(v['arrival_time_s']):>9} {f(v['min_clearance_m']):>8} "
            f"{f(v.get('flown_min_clearance_m')):>9} {v['replans']:>7} "
            f"{v['uploads']:>7} {'YES' if v['entered_no_fly_zone'] else 'no':>7}"
        )
    return "\n".join(rows)


async def run_demo(
    mission: Any,
    *,
    out: Path,
    speedup: float | None,
    loss: float = 0.0,
    timeout_s: float = 300.0,
    quiet: bool = False,
    replan_hold: bool = True,
    open_page: bool = False,
) -> dict[str, Any]:
    """Plan, simulate, fly, replan; returns the report (also written to ``out``)."""
    from gcs_planner.daemon.orchestrator import DaemonConfig, Orchestrator
    from gcs_planner.daemon.planner_pool import PlannerPool
    from gcs_planner.sim_team import team_sim_config
    from vehicles_sim.runner import Simulation  # the demo edge only

    def say(msg: str) -> None:
        if not quiet:
            print(msg, flush=True)

    pool = PlannerPool("process")
    pool.start()
    t0 = time.monotonic()
    say(
        f"planning {len(mission.vehicles)} vehicles ({mission.planner.algorithm}, "
        f"{mission.planner.pigeons} pigeons) ..."
    )
    try:
        plan = await pool.plan(mission, mission.planner.seed)
    finally:
        pool.close()
    bad = [v for v in plan.vehicles if not v.feasible]
    if bad:
        from gcs_planner.errors import InfeasibleMissionError

        raise InfeasibleMissionError(
            bad[0].infeasible_reason or "no feasible path", vehicle=bad[0].name
        )
    plan_wall_s = time.monotonic() - t0
    mission = _zones_across_paths(mission, plan, say)
    speedup = speedup or _auto_speedup(plan.arrival_time_s)
    say(
        f"planned in {plan_wall_s:.1f} s: common arrival {plan.arrival_time_s:.1f} s, "
        f"min separation {plan.min_separation_m:.1f} m; flying at {speedup:g}x"
    )

    with tempfile.TemporaryDirectory(prefix="gcs-planner-demo-") as state_dir:
        cfg = DaemonConfig(
            links=["udpin:127.0.0.1:0"],
            launch=True,
            api_port=0,
            state_dir=Path(state_dir),
            wait_vehicles_s=20.0,
            time_scale=speedup,
            exit_when_done=True,
            plan=plan,
            fresh=True,
            # the vehicles flying on are planned from where they will be when the new plan takes
            # effect: half a second (wall) to start with (replans take 0.2-1.3 s at 0-20 %
            # loss), then as measured. Not the initial planning time: a cold start (numba's
            # cache loading, a loaded machine) made it 4 s, 80 s of flight at 20x, and the
            # vehicles flying on were planned from 430 m ahead of where they were
            replan_lead_s=0.5,
            replan_hold=replan_hold,
        )
        orch = Orchestrator(mission, cfg)
        await orch.start()
        port = orch.gcs_port
        assert port is not None
        sim = Simulation(team_sim_config(mission, port, speedup, loss))
        await sim.start()
        say(
            f"simulated vehicles on UDP ports {sim.ports}; daemon on {port}; API {orch.api.url if orch.api else '-'}"
        )
        if orch.api is not None:  # the live page (gcs_planner.daemon.live)
            from gcs_planner.daemon import journal, live

            token = journal.ensure_token(orch.journal.dir / journal.TOKEN_FILE)  # the daemon's
            live.announce(orch.api.url, token, say, open_browser=open_page)
        watcher = asyncio.create_task(_narrate(orch, say))
        try:
            report = await asyncio.wait_for(orch.serve(), timeout_s)
        except asyncio.TimeoutError as exc:
            raise GcsPlannerError(f"the demo did not finish within {timeout_s:.0f} s") from exc
        finally:
            watcher.cancel()
            snapshot = sim.snapshot()
            await sim.stop()
    flight = report
    report = _full_report(orch, flight, snapshot, speedup, out, plan_wall_s)
    say("")
    say(_table(flight))
    for ev in flight["events"]:
        if ev.get("replan_latency_s") is not None:
            say(
                f"\nreplan '{ev['zone']}' at {ev['at_s']:.1f} s: affected {ev['affected']}, "
                f"latency {ev['replan_latency_s']:.2f} s wall (planning {ev['planning_s']:.2f} s)"
            )
    arrivals = [v["arrival_time_s"] for v in flight["vehicles"] if v["arrival_time_s"] is not None]
    if arrivals:
        say(
            f"arrivals within {max(arrivals) - min(arrivals):.1f} s of each other; "
            f"entered a no-fly zone: {sum(v['entered_no_fly_zone'] for v in report['vehicles'])}; "
            f"closest two vehicles came (telemetry): {report.get('flown_min_separation_m')} m"
        )
    fs = report["flown_safety"]
    if fs["ok"]:
        say(
            f"flown safety ok: every track kept the safety distances within the "
            f"{fs['tracking_tolerance_m']} m tracking tolerance"
        )
    else:
        say("UNSAFE FLIGHT: " + "; ".join(fs["violations"]))
    for w in fs["zones_in_force"]:
        if w["since_s"] is None:
            continue  # the mission's own
        passes = [
            p for p in fs["zone_passes"] if p["zone"] == w["zone"] and p["since_s"] == w["since_s"]
        ]
        near = min(
            (p for p in passes if p["clearance_m"] is not None and not p["inside_at_activation"]),
            key=lambda p: p["clearance_m"],
            default=None,
        )
        until = "" if w["until_s"] is None else f" to {w['until_s']:.1f} s"
        closest = "" if near is None else f": closest {near['vehicle']} {near['clearance_m']} m"
        left = [
            f"{p['vehicle']} was inside when it appeared, left at {p['left_at_s']} s"
            for p in passes
            if p["inside_at_activation"]
        ]
        say(
            f"zone '{w['zone']}' in force from {w['since_s']:.1f} s{until}{closest}"
            + ("; " + "; ".join(left) if left else "")
        )
    written = ["report.json", *(["replan.png"] if orch.replans else []), "flight.png"]
    say(f"wrote {', '.join(str(out / n) for n in written)}")
    if not orch.replans:
        say("no replan happened in flight, so there is no replan.png")
    return report


def _along(w: np.ndarray, d: float) -> np.ndarray:
    from gcs_planner.daemon.progress import walk_along

    return walk_along(np.asarray(w, dtype=float), d)[0]


def _zones_across_paths(mission: Any, plan: Any, say: Any) -> Any:
    """The demo's point is the replan: a scheduled zone that misses every planned path is moved
    onto the path that has the most flying left at its time (and the move is said out loud)."""
    from dataclasses import replace

    from gcs_planner.planning.emergency import VehicleState, affected_vehicles

    events = []
    for ev in mission.events:
        z = ev.zone
        if z is None or not z.is_circle:
            events.append(ev)
            continue
        states, rest = [], {}
        for vp in plan.vehicles:
            w = np.asarray(vp.waypoints_m, dtype=float)
            flown = vp.cruise_speed_mps * max(ev.at_s - 10.0, 0.0)  # ~10 s of take-off first
            seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
            k = int(np.searchsorted(np.cumsum(seg), flown)) + 1
            pos = _along(w, flown)
            states.append(VehicleState(vp.sysid, pos, np.zeros(3), min(k, len(w) - 1)))
            rest[vp.sysid] = (np.vstack([pos[None], w[min(k, len(w) - 1) :]]), vp.length_m - flown)
        if affected_vehicles(plan, states, z, mission.planner):
            events.append(ev)
            continue
        sysid = max(rest, key=lambda s: rest[s][1])
        path, left = rest[sysid]
        clear = z.radius_m + mission.planner.no_fly_margin_m + 60.0
        center = _along(path, min(max(0.45 * left, clear), left - clear))[:2]
        zone = replace(z, center_m=center)
        say(
            f"the scheduled zone '{z.name}' misses every planned path; moved onto "
            f"{plan.vehicle(sysid).name}'s path at ({center[0]:.0f}, {center[1]:.0f}) m"
        )
        events.append(replace(ev, zone=zone))
    return replace(mission, events=tuple(events))


async def _narrate(orch: Any, say: Any) -> None:
    seen = 0
    while True:
        await asyncio.sleep(0.2)
        for ev in orch.history[seen:]:
            extra = ""
            if ev.get("replan_latency_s") is not None:
                extra = f" affected {ev['affected']} latency {ev['replan_latency_s']:.2f} s"
            elif ev["kind"] in ("arrival", "upload_failed"):
                extra = f" {ev['affected']}"
            say(f"  t={ev['at_s']:6.1f} s  {ev['kind']}{extra}")
        seen = len(orch.history)


def _full_report(
    orch: Any, report: dict[str, Any], snapshot: Any, speedup: float, out: Path, plan_wall_s: float
) -> dict[str, Any]:
    """The planner's report.json of the launched plan, plus what happened in flight."""
    from gcs_planner.daemon.figures import replan_figure
    from gcs_planner.export.plots import write_replan_png
    from gcs_planner.export.report import report as plan_report

    doc = plan_report(orch.mission, orch.team.initial_plan, wall_time_s=plan_wall_s)
    flight = {v["sysid"]: v for v in report["vehicles"]}
    from gcs_planner.daemon.verdict import flown_verdict

    safety = flown_verdict(orch)
    for msg in safety.violations:
        log.error("unsafe flight: %s", msg)
    doc["flown_safety"] = safety.as_dict()
    for v in doc["vehicles"]:
        f = flight[v["sysid"]]
        v.update(
            {
                k: f[k]
                for k in (
                    "arrived",
                    "arrival_time_s",
                    "entered_no_fly_zone",
                    "replans",
                    "uploads",
                    "flown_length_m",
                    "fence_uploads",
                    "upload_failures",
                    "flown_min_clearance_m",
                )
            }
        )
        v["final_cruise_speed_mps"] = f["cruise_speed_mps"]
        sid = v["sysid"]
        v["flown_min_clearance_exact_m"] = doc["flown_safety"]["min_clearance_m"].get(str(sid))
        v["flown_min_separation_m"] = doc["flown_safety"]["min_separation_m"].get(str(sid))
        v["flown_safe"] = not any(x.startswith(f"{v['name']} ") for x in safety.violations)
    doc["events"] = [
        {**e, "replan_latency_s": e.get("replan_latency_s")}
        for e in report["events"]
        if e["kind"] not in ("arrival",)
    ]
    doc["arrivals_s"] = {str(k): f["arrival_time_s"] for k, f in flight.items()}
    doc["final_plan"] = plan_report(orch.mission, orch.team.plan)
    doc["speedup"] = speedup
    doc["flown_min_separation_m"] = report.get("flown_min_separation_m")
    doc["links"] = report["links"]
    doc["simulator"] = {
        str(k): {kk: (list(vv) if isinstance(vv, tuple) else vv) for kk, vv in v.items()}
        for k, v in (snapshot or {}).items()
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(doc, indent=1, default=str))
    if not orch.replans:
        (out / "replan.png").unlink(missing_ok=True)  # a previous run's figure would mislead
    else:
        r = orch.replans[0]
        write_replan_png(
            out / "replan.png",
            orch.mission,
            r["before"],
            r["after"],
            r["zone"],
            positions_m=r["positions_m"],
            new_starts_m=r["new_starts_m"],
            title=f"{orch.mission.name}: pop-up zone '{r['zone'].name}' at "
            f"{r['at_s']:.0f} s, dashed before, solid after",
        )
    tracks = {s: np.asarray([p[1:] for p in tr]) for s, tr in orch.trajectories.items() if tr}
    replan_figure(
        out / "flight.png",
        orch.mission.world,
        orch.team.initial_plan,
        orch.team.plan,
        [z for z, _ in orch.team.zones],
        tracks,
        title=f"{orch.mission.name}: planned at launch / flown",
    )
    return doc


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from gcs_planner.mission import load

    mission = load(str(args.mission or _embedded_mission()))
    if args.seed is not None:
        mission = replace(mission, planner=replace(mission.planner, seed=args.seed))
    report = asyncio.run(
        run_demo(
            mission,
            out=args.out,
            speedup=args.speedup,
            loss=args.loss,
            timeout_s=args.timeout,
            replan_hold=not args.replan_fly_on,
            open_page=args.open,
        )
    )
    ok = all(v["arrived"] for v in report["vehicles"])
    # an unsafe flight is an error, never a silent exit 0: the flown-safety verdict counts every
    # zone in force (a vehicle that entered one after it took effect; one inside when it
    # appeared may leave it) and the daemon's own sampled zone flags it cannot explain
    return 0 if ok and report["flown_safety"]["ok"] else 1
