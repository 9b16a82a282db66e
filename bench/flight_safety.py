"""Flight safety benchmark: exact validation over the generated family, flown safety, arrivals.

    python bench/flight_safety.py offline --missions 50 --seeds 3 [--vehicles N]
    python bench/flight_safety.py flown [--missions small paper] [--generated 20] \
        [--loss 0 0.1 0.2 0.3] [--runs 1] [--speedup 20] [--out DIR]
    python bench/flight_safety.py ratio --missions 10

``offline``: each generated mission (``analysis.family``) x planner seed is planned; the uploaded
items are checked by the exact validator (``analysis.validate``, whole flight). Prints the plan
rate, the violation count, the offline arrival spread (flight-time model re-derived from the
items) and timings. ``flown``: ``gcs-planner demo`` (the daemon, vehicles_sim behind the lossy
relay) on each mission at each loss; prints per run the flown clearance and separation from
telemetry (``analysis.flown``, exact) and from the simulator's true positions, the flown arrival
spread, the largest distance flown from the planned polylines, and the pass rate per loss
(clearance >= safety - 1 m, separation >= separation_m, no vehicle inside a no-fly zone while
it was in force, pop-up zones included, true arrival spread <= 3 s at 0 % loss), and per loss and over all lossy flights (issue 14's row) the safe runs (clearance and
separation), the worst clearance against its limit, the worst separation, and the daemon's false
reboots (its ``reboot`` events: vehicles_sim is never rebooted here) and lost vehicles (its
"vehicle ... lost:" declarations, counted from its log and printed under the run). The daemon's arrival times are when it heard of the arrival; the true spread is from the
simulator's positions (within 2 m of each final plan's arrival point, its earlier waypoints passed in order).
``ratio``: the whole-flight length over ``gcs-planner reference``'s bound per vehicle.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ARRIVED_M = 2.0  # a vehicle's true position this close to a waypoint: it reached it


def _family():  # type: ignore[no-untyped-def]
    """analysis.family from this tree, also when PYTHONPATH points at another checkout (the
    "before" column of ``ratio`` plans with that checkout's planner)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "family", ROOT / "gcs_planner" / "analysis" / "family.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.generated_mission


def offline(missions: int, seeds: int, vehicles: int | None, first: int) -> None:
    from gcs_planner.analysis.validate import validate
    from gcs_planner.errors import InfeasibleMissionError
    from gcs_planner.mavlink.items import mission_items
    from gcs_planner.planning.planner import plan

    generated_mission = _family()
    rows = []
    planned = failed = violations = 0
    spreads: list[float] = []
    t_plan: list[float] = []
    for k in range(first, first + missions):
        for s in range(seeds):
            m = generated_mission(k, vehicles)
            m = replace(m, planner=replace(m.planner, seed=1000 * k + s))
            t0 = time.perf_counter()
            try:
                p = plan(m, np.random.default_rng(1000 * k + s))
            except InfeasibleMissionError as exc:
                failed += 1
                rows.append(f"mission {k} seed {s}: {len(m.vehicles)} vehicles INFEASIBLE {exc}")
                continue
            t_plan.append(time.perf_counter() - t0)
            planned += 1
            items = {
                vp.sysid: mission_items(vp, m.vehicle(vp.sysid), m.origin) for vp in p.vehicles
            }
            r = validate(m, items, planned_arrival_s=p.arrival_time_s)
            violations += len(r.violations)
            arr = list(r.arrival_s.values())
            spreads.append(max(arr) - min(arr))
            if r.violations:
                rows.append(f"mission {k} seed {s}: {r.violations}")
            print(
                f"mission {k:3d} seed {s}: {len(m.vehicles):2d} vehicles  plan {t_plan[-1]:5.1f} s  "
                f"clear {r.min_clearance_m:5.2f} m  sep {r.min_separation_m:6.2f} m  "
                f"4D {r.min_approach_4d_m:6.1f} m  buffered {r.min_buffered_m:6.1f} m  spread {spreads[-1]:.3f} s  "
                f"violations {len(r.violations)}",
                flush=True,
            )
    print()
    for row in rows:
        print(row)
    n = planned + failed
    print(
        f"\nplanned {planned}/{n} ({100.0 * planned / max(n, 1):.0f} %), exact-test violations "
        f"{violations}, offline arrival spread max {max(spreads, default=0):.3f} s "
        f"(median {statistics.median(spreads) if spreads else 0:.3f} s), plan time median "
        f"{statistics.median(t_plan) if t_plan else 0:.1f} s"
    )


def _flown_missions(names: list[str], generated: int, vehicles: int | None, first: int):  # type: ignore[no-untyped-def]
    from gcs_planner.mission import load

    generated_mission = _family()
    out = [load(n) for n in names]
    out += [generated_mission(k, vehicles) for k in range(first, first + generated)]
    return out


def _recording_simulation(
    truth: dict[int, list[tuple[float, float, float, float]]], every_s: float
):  # type: ignore[no-untyped-def]
    """vehicles_sim's Simulation that also records every vehicle's true position (the physics
    state, not telemetry) every ``every_s`` simulated seconds: the ground truth the telemetry
    check is compared with."""
    from vehicles_sim import runner

    class Recording(runner.Simulation):
        def _step(self) -> None:
            super()._step()
            t = self.sim_time_s
            for v in self.vehicles.values():
                tr = truth.setdefault(v.sysid, [])
                if not tr or t - tr[-1][0] >= every_s - 1e-9:
                    p = self.fleet.pos_m[v.index]
                    tr.append((t, float(p[0]), float(p[1]), float(p[2])))

    return Recording


def _deviation_m(track: np.ndarray, polylines: list[np.ndarray]) -> tuple[float, np.ndarray]:
    """The largest distance of the airborne track from the nearest of the planned polylines
    (the plan at launch and after each replan), and where it was."""
    from gcs_planner.analysis.exact import point_segment_m

    air = track[track[:, 3] > 1.0, 1:]
    if not len(air) or not polylines:
        return 0.0, np.zeros(3)
    d = np.full(len(air), np.inf)
    for w in polylines:
        if len(w) < 2:
            continue
        for a, b in zip(w[:-1], w[1:], strict=True):
            d = np.minimum(d, point_segment_m(air, a[None], b[None]))
    k = int(np.argmax(d))
    return float(d[k]), air[k]


def _true_arrivals_s(truth: dict[int, list], final_plan: dict) -> list[float]:
    """When each vehicle's true position came within ``ARRIVED_M`` (WPNAV_RADIUS) of its final
    plan's arrival point, having passed within it of each earlier waypoint of that plan in
    order: the flown arrival, free of the daemon's telemetry timing. (The first pass near the
    arrival point alone counted a vehicle holding 0.6 m before its landing column's top as
    arrived 2.6 s early.) A waypoint closer than twice ``ARRIVED_M`` to the one before it is
    reached within half that distance, nearer to it than to the one before: a vehicle stopped
    1.1 m above its arrival point was counted as arrived 4 s before it got there."""
    from gcs_planner.planning.flight import arrival_index

    out = []
    for v in final_plan["vehicles"]:
        w = np.asarray(v["waypoints_enu_m"], float)
        tr = np.asarray(truth.get(v["sysid"], []), float).reshape(-1, 4)
        if len(w) < 2 or not len(tr):
            continue
        i = 0
        for k in range(arrival_index(w) + 1):
            near_m = ARRIVED_M
            if k:
                step_m = float(np.linalg.norm(w[k] - w[k - 1]))
                if step_m < 1e-3:
                    continue  # the same point again: reached with the one before
                near_m = min(near_m, 0.5 * step_m)
            hit = np.flatnonzero(np.linalg.norm(tr[i:, 1:] - w[k], axis=1) <= near_m)
            if len(hit):
                i += int(hit[0])
            elif k == arrival_index(w):
                i = -1
        if i >= 0:
            out.append(float(tr[i, 0]))
    return out


def flown(
    names: list[str],
    generated: int,
    vehicles: int | None,
    first: int,
    losses: list[float],
    runs: int,
    speedup: float,
    out_dir: Path | None,
    timeout_s: float = 300.0,
) -> int:
    """Fly each mission at each loss through the daemon (``gcs-planner demo``: the daemon, the
    lossy vehicles_sim relay) and print per cell the flown clearance and separation (from
    telemetry, and from the simulator's true positions), the flown arrival spread and whether it
    passed; returns the number of failed runs."""
    import json
    from unittest import mock

    from gcs_planner.analysis import flown as flown_mod
    from gcs_planner.analysis.flown import flown_safety
    from gcs_planner.commands.demo import run_demo
    from gcs_planner.daemon import verdict as verdict_mod
    from gcs_planner.daemon.planner_pool import PlannerPool
    from gcs_planner.errors import GcsPlannerError

    plans: dict[str, object] = {}
    real_plan = PlannerPool.plan
    real_verdict = verdict_mod.flown_verdict

    async def cached_plan(self, mission, seed):  # type: ignore[no-untyped-def]
        # the plan depends on the mission and the seed only: plan once per mission, fly it at
        # every loss (saves the shared cores most of this benchmark's planning)
        key = f"{mission.name}/{len(mission.vehicles)}/{seed}"
        if key not in plans:
            plans[key] = await real_plan(self, mission, seed)
        return plans[key]

    import logging

    class LostCounter(logging.Handler):
        """Counts (and keeps) the daemon registry's "vehicle ... lost: ..." declarations."""

        def __init__(self) -> None:
            super().__init__(logging.WARNING)
            self.count = 0
            self.messages: list[str] = []

        def emit(self, record: logging.LogRecord) -> None:
            text = record.getMessage()
            if text.startswith("vehicle ") and ") lost: " in text:
                self.count += 1
                self.messages.append(text)

    lost_counter = LostCounter()
    registry_log = logging.getLogger("gcs_planner.daemon.registry")
    registry_log.addHandler(lost_counter)
    if registry_log.getEffectiveLevel() > logging.WARNING:
        registry_log.setLevel(logging.WARNING)

    cells: dict[float, list[bool]] = {x: [] for x in losses}
    rows: dict[float, list[dict[str, float]]] = {x: [] for x in losses}
    failed = 0
    for m in _flown_missions(names, generated, vehicles, first):
        s = m.planner
        for loss in losses:
            for r in range(runs):
                truth: dict[int, list[tuple[float, float, float, float]]] = {}
                seen: dict[int, list] = {}
                timeline: list = []  # the daemon's zones in force, each with its window

                def keep(mission, tracks, seen=seen, timeline=timeline, **kw):  # type: ignore[no-untyped-def]
                    seen.update({k: list(v) for k, v in tracks.items()})  # the daemon's telemetry
                    timeline[:] = list(kw.get("zones") or [])
                    return flown_safety(mission, tracks, **kw)

                launch_boot_s: dict[int, float] = {}  # each vehicle's boot clock at launch

                def keep_verdict(orch, launch_boot_s=launch_boot_s):  # type: ignore[no-untyped-def]
                    launch_boot_s.update(orch.clock.offsets_s)
                    return real_verdict(orch)

                t0 = time.perf_counter()
                lost_before = lost_counter.count
                with (
                    tempfile.TemporaryDirectory() as out,
                    mock.patch("vehicles_sim.runner.Simulation", _recording_simulation(truth, 0.2)),
                    mock.patch.object(PlannerPool, "plan", cached_plan),
                    mock.patch.object(flown_mod, "flown_safety", keep),
                    mock.patch.object(verdict_mod, "flown_verdict", keep_verdict),
                ):
                    try:
                        rep = asyncio.run(
                            run_demo(
                                m, out=Path(out), speedup=speedup, loss=loss, quiet=True,
                                timeout_s=timeout_s,
                            )
                        )  # fmt: skip
                    except GcsPlannerError as exc:
                        print(f"{m.name} loss {loss:.0%} run {r}: DID NOT FLY {exc}", flush=True)
                        cells[loss].append(False)
                        failed += 1
                        continue
                wall = time.perf_counter() - t0
                fs = rep["flown_safety"]
                # the zones' windows are in mission time: the simulator's clock (its vehicles'
                # boot clocks) minus the boot time at launch (the daemon's MissionClock)
                t0_s = min(launch_boot_s.values(), default=0.0)
                true = flown_safety(
                    m,
                    {s_: [(t - t0_s, *p) for t, *p in tr] for s_, tr in truth.items()},
                    zones=timeline or None,
                )
                arr = [
                    v["arrival_time_s"] for v in rep["vehicles"] if v["arrival_time_s"] is not None
                ]
                clr = min(
                    (x for x in fs["min_clearance_m"].values() if x is not None), default=np.inf
                )
                sep = min(
                    (x for x in fs["min_separation_m"].values() if x is not None), default=np.inf
                )
                t_clr = min(true.clearance_m.values(), default=np.inf)
                t_sep = min(true.separation_m.values(), default=np.inf)
                spread = max(arr) - min(arr) if arr else np.inf
                t_arr = _true_arrivals_s(truth, rep["final_plan"])
                t_spread = max(t_arr) - min(t_arr) if len(t_arr) == len(m.vehicles) else np.inf
                polys = {
                    v["sysid"]: [np.asarray(v["waypoints_enu_m"], float)] for v in rep["vehicles"]
                }
                for v in rep["final_plan"]["vehicles"]:
                    polys.setdefault(v["sysid"], []).append(np.asarray(v["waypoints_enu_m"], float))
                dev = {
                    sid: _deviation_m(np.asarray(tr, float), polys.get(sid, []))
                    for sid, tr in truth.items()
                }
                worst = max(dev, key=lambda k: dev[k][0]) if dev else None
                arrived = all(v["arrived"] for v in rep["vehicles"])
                # no vehicle inside a zone while it was in force (telemetry, and the truth)
                zones_ok = not any("no-fly zone" in x for x in fs["violations"] + true.violations)
                z_clr = min(
                    (x for x in fs["runtime_zone_clearance_m"].values() if x is not None),
                    default=np.inf,
                )
                t_zclr = min(true.runtime_zone_clearance_m.values(), default=np.inf)
                ok = (
                    arrived
                    and zones_ok
                    and clr >= s.building_safety_m - 1.0
                    and t_clr >= s.building_safety_m - 1.0
                    and sep >= s.separation_m
                    and t_sep >= s.separation_m
                    and (loss > 0 or t_spread <= 3.0)
                )
                cells[loss].append(ok)
                failed += not ok
                reboots = sum(e["kind"] == "reboot" for e in rep["events"])
                lost = lost_counter.count - lost_before
                rows[loss].append(
                    {
                        "safe": float(
                            min(clr, t_clr) >= s.building_safety_m - 1.0
                            and min(sep, t_sep) >= s.separation_m
                        ),
                        "clearance_margin_m": min(clr, t_clr) - (s.building_safety_m - 1.0),
                        "clearance_m": min(clr, t_clr),
                        "required_m": s.building_safety_m - 1.0,
                        "separation_m": min(sep, t_sep),
                        "separation_required_m": s.separation_m,
                        "spread_s": t_spread,
                        "reboots": reboots,
                        "lost": lost,
                        "arrived": float(arrived),
                    }
                )
                print(
                    f"{m.name:>14} {len(m.vehicles):2d} veh loss {loss:3.0%} run {r}: clearance "
                    f"{clr:6.2f} m (true {t_clr:6.2f}, >= {s.building_safety_m - 1.0:g})  "
                    f"separation {sep:6.1f} m (true {t_sep:6.1f}, >= {s.separation_m:g})  "
                    f"pop-up zones {z_clr:6.1f} m (true {t_zclr:6.1f}, >= 0)  "
                    f"spread {spread:5.1f} s (true {t_spread:5.1f})  max off-plan {dev[worst][0] if worst else 0:5.1f} m  "
                    f"gap {fs['max_sample_gap_s']:4.1f} s  unobserved {len(fs['unobserved'])}  "
                    f"reboots {reboots} lost {lost}  "
                    f"{'ok' if ok else 'FAIL'}  ({wall:.0f} s wall)",
                    flush=True,
                )
                for msg in lost_counter.messages[lost_before:]:
                    print(f"      {msg}", flush=True)
                for msg in fs["violations"] + true.violations + fs["unobserved"][:3]:
                    print(f"      {msg}", flush=True)
                if out_dir is not None:
                    out_dir.mkdir(parents=True, exist_ok=True)
                    name = f"{m.name}-{len(m.vehicles)}v-loss{round(100 * loss)}-run{r}.json"
                    (out_dir / name).write_text(
                        json.dumps(
                            {
                                "report": rep,
                                "truth": {str(k): v for k, v in truth.items()},
                                "telemetry": {str(k): v for k, v in seen.items()},
                                "telemetry_ok": fs["ok"],
                                "true_violations": true.violations,
                                "worst_off_plan": {
                                    str(k): [d, list(p)] for k, (d, p) in dev.items()
                                },
                            },
                            default=str,
                        )
                    )
    registry_log.removeHandler(lost_counter)
    print()
    for loss, oks in cells.items():
        print(
            f"loss {loss:3.0%}: {sum(oks)}/{len(oks)} runs passed "
            f"({100.0 * sum(oks) / max(len(oks), 1):.0f} %)"
        )
    print(
        "\n| loss | runs | passed | safe (clearance and separation) | arrived | worst clearance "
        "margin (clearance vs required) | worst separation (required) | true arrival spread max "
        "(median) | false reboots | lost vehicles |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    )
    groups = [(f"{x:.0%}", rows[x], cells[x]) for x in losses]
    lossy = [x for x in losses if x > 0]
    if len(lossy) > 1:
        groups.append(
            (
                "lossy (" + ", ".join(f"{x:.0%}" for x in lossy) + ")",
                [r for x in lossy for r in rows[x]],
                [c for x in lossy for c in cells[x]],
            )
        )
    for name, rs, oks in groups:
        if not rs:
            continue
        w = min(rs, key=lambda r: r["clearance_margin_m"])
        ws = min(rs, key=lambda r: r["separation_m"] - r["separation_required_m"])
        spreads = [r["spread_s"] for r in rs]
        print(
            f"| {name} | {len(rs)} | {sum(oks)} | {int(sum(r['safe'] for r in rs))} | "
            f"{int(sum(r['arrived'] for r in rs))} | {w['clearance_margin_m']:+.2f} m "
            f"({w['clearance_m']:.2f} vs {w['required_m']:g}) | {ws['separation_m']:.1f} m "
            f"({ws['separation_required_m']:g}) | {max(spreads):.1f} s "
            f"({statistics.median(spreads):.1f} s) | {int(sum(r['reboots'] for r in rs))} | "
            f"{int(sum(r['lost'] for r in rs))} |"
        )
    return failed


def ratio(missions: int, first: int) -> None:
    """Planned length to the goal (the landing column excluded: the reference has none) over the
    reference's upper bound, per vehicle of ``small`` and ``missions`` family members (``paper``'s
    5 km reference bounds take longer than this benchmark should)."""
    from gcs_planner.mission import load
    from gcs_planner.planning.planner import plan
    from gcs_planner.planning.reference import reference_bounds

    generated_mission = _family()
    ms = [load("small")] + [generated_mission(k, 3) for k in range(first, first + missions)]
    out = []
    for m in ms:
        p = plan(m, np.random.default_rng(m.planner.seed))
        s = m.planner
        for vp in p.vehicles:
            v = m.vehicle(vp.sysid)
            w = np.asarray(vp.waypoints_m, dtype=float)
            d = np.linalg.norm(w - v.goal_m, axis=1)
            k = int(np.flatnonzero(d < 1e-6)[-1]) if (d < 1e-6).any() else len(w) - 1
            length = float(np.linalg.norm(np.diff(w[: k + 1], axis=0), axis=1).sum())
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
            out.append(length / ref.upper_m)
            print(f"{m.name} {v.name}: {length:.0f} m / {ref.upper_m:.0f} m = {out[-1]:.3f}")
    print(
        f"length / reference upper bound: median {statistics.median(out):.3f}, max {max(out):.3f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    sub = ap.add_subparsers(dest="what", required=True)
    o = sub.add_parser("offline")
    o.add_argument("--missions", type=int, default=50)
    o.add_argument("--seeds", type=int, default=3)
    o.add_argument("--vehicles", type=int, default=None)
    o.add_argument("--first", type=int, default=0)
    f = sub.add_parser("flown")
    f.add_argument("--missions", nargs="*", default=["small", "paper"])
    f.add_argument("--generated", type=int, default=20, help="generated missions (family)")
    f.add_argument("--vehicles", type=int, default=None, help="vehicles per generated mission")
    f.add_argument("--first", type=int, default=0)
    f.add_argument("--loss", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3])
    f.add_argument("--runs", type=int, default=1)
    f.add_argument("--speedup", type=float, default=20.0)
    f.add_argument("--out", type=Path, default=None, help="write each run (tracks too) here")
    f.add_argument("--timeout", type=float, default=300.0, help="wall seconds per run")
    r = sub.add_parser("ratio")
    r.add_argument("--missions", type=int, default=10)
    r.add_argument("--first", type=int, default=0)
    a = ap.parse_args()
    if a.what == "offline":
        offline(a.missions, a.seeds, a.vehicles, a.first)
    elif a.what == "flown":
        failed = flown(
            a.missions, a.generated, a.vehicles, a.first, a.loss, a.runs, a.speedup, a.out,
            a.timeout,
        )  # fmt: skip
        raise SystemExit(1 if failed else 0)
    else:
        ratio(a.missions, a.first)


if __name__ == "__main__":
    main()
