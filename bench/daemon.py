"""Daemon benchmarks (run by hand): prints Markdown tables.

1. Upload time of a 100-item mission to one simulated vehicle at 0 %, 10 % and 30 % packet loss
   (each direction), verified (opaque id or download and compare) every time.
2. Replan latency: a no-fly zone (70 m radius) raised mid-flight across the first vehicle's
   remaining path (40 % of the way along it), from the event to every
   affected vehicle confirmed (MISSION_CURRENT) on its new first waypoint, for 3 and 20 vehicles,
   the 3-vehicle rows at each of ``--losses`` (each way); where the time goes: the hold acked,
   planning (in parallel with the hold), every new mission verified on board, every vehicle back
   in AUTO, and whether each resumed from a confirmed hold or from its bounded stopping point.

3. ``--sitl``: the small mission with its scheduled pop-up zone flown by 3 real ArduCopter SITL
   copters (speed-up 5, ``tests/integration/sitl_rig.py``): spurious breaches, re-arms (from
   each copter's second port), replan latency, arrival spread, landed at the goal.

    python bench/daemon.py [--repeats N] [--sizes 3,20] [--losses 0,0.1,0.2,0.3] [--skip-upload]
        [--skip-replan] [--debug]
    python bench/daemon.py --sitl [--repeats N]
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.console import HelpFormatter
from gcs_planner.daemon.link import LinkHub
from gcs_planner.daemon.orchestrator import DaemonConfig, Orchestrator
from gcs_planner.daemon.registry import Registry
from gcs_planner.daemon.vehicle import VehicleControl
from gcs_planner.mavlink.items import mission_items_from_waypoints
from gcs_planner.mavlink.retry import UPLOADS
from gcs_planner.mission import load
from gcs_planner.mission.model import Mission, Vehicle
from gcs_planner.world.model import NoFlyZone
from vehicles_sim.runner import SimConfig, Simulation, SimVehicleSpec

sys.path.insert(0, str(Path(__file__).resolve().parent))
import scenarios  # noqa: E402  (bench/ is not a package)

SMALL = Path(__file__).resolve().parents[1] / "missions" / "small.yaml"


async def upload_once(
    seed: int, *, rerequest_on_duplicate: bool = True, **impairment: float
) -> tuple[float, int, bool, float]:
    """One verified upload of a 100-item mission to one simulated vehicle with the simulator's
    ``impairment`` (loss, latency_s, duplicate, reorder): (seconds, failed attempts, stored ==
    sent, the link's measured rtt ms). bench/links.py runs it with more impairments."""
    mission = load(str(SMALL))
    o = mission.origin
    hub = LinkHub()
    link = await hub.add("udpin:127.0.0.1:0")
    reg = Registry(hub, {1: "bench"}, o)
    hub.start()
    reg.start()
    sim = Simulation(
        SimConfig(
            o.lat_deg,
            o.lon_deg,
            o.alt_m,
            [SimVehicleSpec(1, (0.0, 0.0, 0.0))],
            gcs_port=link.local_port or 0,
            seed=seed,
            rerequest_on_duplicate=rerequest_on_duplicate,
            **impairment,  # type: ignore[arg-type]
        )
    )
    await sim.start()
    try:
        assert await reg.wait_connected({1}, 20.0) == {1}
        v = Vehicle("bench", 1, np.zeros(3), np.array([900.0, 900, 40]), 4, 12, 10000, 15)
        t = np.linspace(0.0, 1.0, 96)[:, None]
        wps = np.vstack([[0.0, 0, 0], np.hstack([900 * t, 900 * t**2, 30 + 10 * t])])
        items = mission_items_from_waypoints(wps, 8.0, v, o, takeoff=True)
        assert len(items) == 100, len(items)
        vc = VehicleControl(v, reg.tracks[1], hub, reg)
        t0 = time.monotonic()
        await vc.upload_verified(items, policy=UPLOADS.with_attempts(5))
        dt = time.monotonic() - t0
        stored = sim.vehicles[1].store.items(0)
        ok = len(stored) == len(items) and all(
            (a.command, a.x, a.y) == (b.command, b.x, b.y)
            for a, b in zip(items[1:], stored[1:], strict=True)
        )
        return dt, vc.upload_failures, ok, hub.link_quality(1)["rtt_ms"]
    finally:
        await sim.stop()
        await reg.close()
        await hub.close()


def team_mission(n: int):
    """small.yaml's city with ``n`` vehicles from the south edge to the north edge."""
    m = load(str(SMALL))
    if n <= len(m.vehicles):
        return m
    base = m.vehicles[0]
    xs = np.linspace(-60.0, 1060.0, n)
    vehicles = tuple(
        replace(
            base,
            name=f"uav{i + 1}",
            sysid=i + 1,
            start_m=np.array([x, -70.0, 0.0]),
            goal_m=np.array([x, 1070.0, 40.0 + 20.0 * (i % 3)]),
        )
        for i, x in enumerate(xs)
    )
    planner = replace(
        m.planner,
        pigeons=12,
        iterations_geomagnetic=20,
        iterations_landmark=10,
        waypoints=5,
        separation_m=6.0,
    )
    return replace(m, vehicles=vehicles, planner=planner, events=())


BENCH_ZONE = NoFlyZone("bench", center_m=np.zeros(2), radius_m=70.0, floor_m=0, ceiling_m=400)


async def replan_once(mission: Mission, speedup: float, **impairment: float) -> dict[str, Any]:
    """Fly ``mission`` on the simulator (with its ``impairment``: loss, seed, ...) under the daemon
    and raise a no-fly zone across the first vehicle's path 30 s into the flight: the zone's replan record
    (affected, planning_s, latency_s, ok), the initial plan + upload + launch time and each
    vehicle's link estimates. bench/links.py runs it on lossy links."""
    o = mission.origin
    with tempfile.TemporaryDirectory() as state:
        cfg = DaemonConfig(
            links=["udpin:127.0.0.1:0"],
            launch=True,
            api_port=None,
            state_dir=Path(state),
            time_scale=speedup,
            fresh=True,
            wait_vehicles_s=30.0,
            exit_when_done=False,
        )
        orch = Orchestrator(mission, cfg)
        await orch.start()
        sim = Simulation(
            SimConfig(
                o.lat_deg,
                o.lon_deg,
                o.alt_m,
                [
                    SimVehicleSpec(
                        v.sysid, tuple(float(x) for x in v.start_m), speed_max_mps=v.speed_max_mps
                    )
                    for v in mission.vehicles
                ],
                gcs_port=orch.gcs_port or 0,
                speedup=speedup,
                **impairment,  # type: ignore[arg-type]
            )
        )
        await sim.start()
        serving = asyncio.create_task(orch.serve())
        t_plan = time.monotonic()
        try:
            while orch.phase != "flying" or orch.mission_time_s() < 30.0:
                if serving.done():
                    serving.result()
                await asyncio.sleep(0.1)
            plan_s = time.monotonic() - t_plan
            # across the first vehicle's remaining path, 40 % of the way along it (a fixed
            # circle missed every path once a planner change moved them)
            on = scenarios.zone_on_path(
                orch.plan_view(), orch.vehicle_states(0.0), 0, 0.4, BENCH_ZONE
            )
            zone = replace(on, name="bench")
            rec = (await orch.add_zone(zone))["result"]
            links = [vc.describe()["link"] for vc in orch.vehicles.values()]
        finally:
            orch.stop()
            await serving
            await sim.stop()
    nan = float("nan")
    return {
        "affected": len(rec.get("affected", [])),
        "planning_s": rec.get("planning_s") or 0.0,
        "latency_s": rec.get("replan_latency_s") or nan,
        "hold_s": rec.get("hold_s") or nan,
        "uploaded_s": rec.get("uploaded_s") or nan,
        "resumed_s": rec.get("resumed_s") or nan,
        "resumed_from": sorted((rec.get("resumed_from") or {}).values()),
        "stop_past_m": sorted((rec.get("stop_past_m") or {}).values()),
        "refused": len(rec.get("refused") or {}),
        "initial_s": plan_s,
        "ok": all((rec.get("uploads_ok") or {}).values()) and "error" not in rec,
        "links": links,
    }


async def sitl_once(speedup: float) -> dict[str, float | int | bool]:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "integration"))
    from sitl_rig import SitlFleet, Watcher, find_sitl

    binary, why = find_sitl()
    if binary is None:
        raise SystemExit(why)
    mission = load(str(SMALL))
    fleet = SitlFleet(binary, mission, speedup=speedup)
    watcher = None
    try:
        fleet.start()  # inside the try: a start that fails half way still stops what it started
        watcher = Watcher(fleet)
        watcher.start()
        with tempfile.TemporaryDirectory() as state:
            cfg = DaemonConfig(
                links=[f"tcp:127.0.0.1:{si.port}" for _, si in sorted(fleet.instances.items())],
                launch=True,
                api_port=None,
                state_dir=Path(state),
                time_scale=speedup,
                fresh=True,
                wait_vehicles_s=90.0,
                exit_when_done=True,
            )
            report = await asyncio.wait_for(Orchestrator(mission, cfg).run(), 400)
        end = time.monotonic() + 120
        while any(t.armed for t in watcher.tracks.values()) and time.monotonic() < end:
            await asyncio.sleep(0.2)  # let them land and disarm
    finally:
        if watcher is not None:
            watcher.close()
        fleet.close()
    assert watcher is not None
    events = report["events"]
    popups = [e for e in events if e["kind"] == "add_no_fly_zone"]
    arrivals = [v["arrival_time_s"] for v in report["vehicles"]]
    landed = all(
        t.positions_m
        and float(np.hypot(*(t.positions_m[-1][:2] - v.goal_m[:2]))) < 5.0
        and t.positions_m[-1][2] < 1.0
        for v in mission.vehicles
        for t in [watcher.tracks[v.sysid]]
    )
    return {
        "breaches": sum(e["kind"] in ("fence_breach", "foreign_fence_breach") for e in events),
        "rearms": sum(max(0, t.armings - 1) for t in watcher.tracks.values()),
        "latency_s": popups[0].get("replan_latency_s") or float("nan") if popups else float("nan"),
        "affected": len(popups[0].get("affected", [])) if popups else 0,
        "spread_s": max(arrivals) - min(arrivals) if all(a is not None for a in arrivals) else -1,
        "zones": sum(bool(v["entered_no_fly_zone"]) for v in report["vehicles"]),
        "landed": landed,
        "arrival_s": max(a or 0 for a in arrivals),
        "planning_s": popups[0].get("planning_s") or float("nan") if popups else float("nan"),
        **{
            k: (popups[0].get(k) or float("nan")) if popups else float("nan")
            for k in ("hold_s", "uploaded_s", "resumed_s")
        },
        "resumed_from": sorted((popups[0].get("resumed_from") or {}).values()) if popups else [],
        "stop_past_m": sorted((popups[0].get("stop_past_m") or {}).values()) if popups else [],
    }


async def main(args: argparse.Namespace) -> None:
    if args.sitl:
        print("\n### 3 ArduCopter SITL copters (speed-up 5), small mission with its pop-up zone\n")
        print(
            "| run | spurious breaches | re-arms | affected | replan latency s | of it planning s "
            "| hold acked s | uploaded s | resumed (AUTO) s | resumed from | at rest past the bound m "
            "| arrival spread s | arrival s | entered zones | landed at goals | ok |"
        )
        print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---:|---:|---:|:---:|:---:|")
        rows: list[dict[str, Any]] = []
        for i in range(args.repeats):
            try:
                r: dict[str, Any] = dict(await sitl_once(5.0))
            except Exception as exc:  # a failed flight is a row, and the batch goes on
                print(f"| {i + 1} | FAILED: {type(exc).__name__}: {exc} |", flush=True)
                rows.append({"ok": False})
                continue
            r["ok"] = (
                r["breaches"] == 0
                and r["rearms"] == 0
                and r["zones"] == 0
                and bool(r["landed"])
                and r["spread_s"] >= 0
            )
            rows.append(r)
            print(
                f"| {i + 1} | {r['breaches']} | {r['rearms']} | {r['affected']} | "
                f"{r['latency_s']:.2f} | {r['planning_s']:.2f} | {r['hold_s']:.2f} | "
                f"{r['uploaded_s']:.2f} | {r['resumed_s']:.2f} | {', '.join(r['resumed_from'])} | "
                f"{', '.join(f'{x:.1f}' for x in r['stop_past_m']) or '-'} | {r['spread_s']:.2f} | "
                f"{r['arrival_s']:.1f} | {r['zones']} | "
                f"{'yes' if r['landed'] else 'NO'} | {'yes' if r['ok'] else 'NO'} |",
                flush=True,
            )
        lat = [r["latency_s"] for r in rows if r.get("ok")]
        rest = [r["latency_s"] - r["planning_s"] for r in rows if r.get("ok")]
        print(f"\n{sum(bool(r.get('ok')) for r in rows)} of {len(rows)} flights succeeded.")
        if lat:
            print(
                f"Replan latency median {statistics.median(lat):.2f} s (max {max(lat):.2f} s, "
                f"{sum(x < 0.5 for x in lat)} of {len(lat)} under 0.5 s); without the planning: "
                f"median {statistics.median(rest):.2f} s, max {max(rest):.2f} s."
            )
        return
    if not args.skip_upload:
        print("\n### Upload of a 100-item mission (verified), one simulated vehicle\n")
        print("| loss each way | median s | min s | max s | failed attempts | stored == sent |")
        print("|---:|---:|---:|---:|---:|:---:|")
        for loss in (0.0, 0.1, 0.3):
            runs = [await upload_once(seed, loss=loss) for seed in range(args.repeats)]
            times = [r[0] for r in runs]
            print(
                f"| {loss:.0%} | {statistics.median(times):.2f} | {min(times):.2f} | {max(times):.2f} "
                f"| {sum(r[1] for r in runs)} | {'yes' if all(r[2] for r in runs) else 'NO'} |"
            )
    if not args.skip_replan:
        print(
            "\n### Replan latency: event -> every affected vehicle confirmed on its new first waypoint\n"
        )
        print(
            "| vehicles | loss each way | affected | latency s | planning s | hold acked s "
            "| uploaded s | resumed (AUTO) s | resumed from | at rest past the bound m | refused "
            "| all uploads ok | initial plan + upload + launch s |"
        )
        print("|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---:|:---:|---:|")
        for n in args.sizes:
            for loss in args.losses if n <= 3 else [0.0]:
                for seed in range(args.repeats if n <= 3 else 1):
                    mission = team_mission(n)
                    if n <= 3:
                        mission = replace(mission, events=())
                    r = await replan_once(mission, args.speedup, loss=loss, seed=seed)
                    print(
                        f"| {n} | {loss:.0%} | {r['affected']} | {r['latency_s']:.2f} "
                        f"| {r['planning_s']:.2f} | {r['hold_s']:.2f} | {r['uploaded_s']:.2f} "
                        f"| {r['resumed_s']:.2f} | {', '.join(r['resumed_from']) or '-'} "
                        f"| {', '.join(f'{x:.1f}' for x in r['stop_past_m']) or '-'} "
                        f"| {r['refused']} | {'yes' if r['ok'] else 'NO'} | {r['initial_s']:.1f} |",
                        flush=True,
                    )


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--sizes", type=lambda s: [int(x) for x in s.split(",")], default=[3, 20])
    p.add_argument("--speedup", type=float, default=4.0)
    p.add_argument(
        "--losses",
        type=lambda s: [float(x) for x in s.split(",")],
        default=[0.0],
        help="packet loss each way of the replan rows (3 vehicles), e.g. 0,0.1,0.2,0.3",
    )
    p.add_argument("--skip-upload", action="store_true")
    p.add_argument("--skip-replan", action="store_true")
    p.add_argument("--sitl", action="store_true", help="3 ArduCopter SITL copters instead")
    p.add_argument("--debug", action="store_true", help="the daemon's and simulator's debug log")
    args = p.parse_args()
    logging.basicConfig(
        level=logging.DEBUG if args.debug else logging.ERROR,
        format="%(relativeCreated)8.0f ms %(name)s %(message)s",
    )
    asyncio.run(main(args))
