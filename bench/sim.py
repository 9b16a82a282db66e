"""How many simulated vehicles one process keeps up with, at 10 Hz telemetry, per speed-up.

Every vehicle flies a looping AUTO mission (square legs of 300 m, DO_JUMP back) and streams its
default telemetry (4 messages at 10 Hz, 6 at 1 Hz, heartbeat) to a UDP sink nobody reads, so
the cost of encoding and sending is counted. The process is pinned to one core. For each
(vehicles, speed-up) it reports the achieved simulated-time / wall-time ratio, whether that
keeps up (>= 95 % of the requested speed-up), and the CPU used per wall second.

    python bench/sim.py [--vehicles 10,25,50,100] [--speedups 1,10,20,50] [--seconds 4]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
import time

import numpy as np

from gcs_planner.console import HelpFormatter
from vehicles_sim import items as it
from vehicles_sim.autopilot import Mode
from vehicles_sim.geo import enu_to_lla
from vehicles_sim.runner import SimConfig, Simulation, SimVehicleSpec

LAT, LON, ALT = 47.397742, 8.545594, 488.0


def looping_mission(sim: Simulation, i: int) -> list[it.MissionItem]:
    e0 = 12.0 * i
    corners = [(e0, 300.0), (e0 + 300.0, 300.0), (e0 + 300.0, 0.0), (e0, 0.0)]
    out = [it.MissionItem(0, 0, it.NAV_WAYPOINT), it.MissionItem(1, 3, it.NAV_TAKEOFF, z=20.0)]
    for k, (e, n) in enumerate(corners):
        lat, lon, _ = enu_to_lla([e, n, 20.0], sim.origin)
        out.append(
            it.MissionItem(2 + k, 3, it.NAV_WAYPOINT, x=int(lat * 1e7), y=int(lon * 1e7), z=20.0)
        )
    out.append(it.MissionItem(6, 2, it.DO_JUMP, param1=2, param2=-1))
    return out


async def measure(
    n: int, speedup: float, seconds: float, sink_port: int
) -> tuple[float, float, int]:
    specs = [SimVehicleSpec(i + 1, (12.0 * i, 0.0, 0.0), speed_max_mps=12.0) for i in range(n)]
    cfg = SimConfig(LAT, LON, ALT, specs, gcs_port=sink_port, speedup=speedup, telemetry_hz=10.0)
    sim = Simulation(cfg)
    await sim.start()
    try:
        for i, v in enumerate(sim.vehicles.values()):
            v.ap.set_mission(looping_mission(sim, i), 0.0)
            v.ap.set_mode(Mode.GUIDED, 0.0)
            v.ap.arm(0.0)
            v.ap.set_mode(Mode.AUTO, 0.0)
        await asyncio.sleep(0.5)  # warm up
        sim0, wall0, cpu0 = sim.sim_time_s, time.perf_counter(), time.process_time()
        tx0 = sum(v.endpoint.counters["tx"] for v in sim.vehicles.values())
        await asyncio.sleep(seconds)
        wall = time.perf_counter() - wall0
        ratio = (sim.sim_time_s - sim0) / wall
        cpu = (time.process_time() - cpu0) / wall
        tx = sum(v.endpoint.counters["tx"] for v in sim.vehicles.values()) - tx0
        flying = sum(1 for s in sim.snapshot().values() if not s["landed"])
        assert flying == n, f"only {flying}/{n} vehicles flying"
        return ratio, cpu, int(tx / wall)
    finally:
        await sim.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=HelpFormatter)
    ap.add_argument("--vehicles", default="10,25,50,100")
    ap.add_argument("--speedups", default="1,10,20,50")
    ap.add_argument("--seconds", type=float, default=4.0)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink_port = sink.getsockname()[1]
    print(f"one core, telemetry 10 Hz, {args.seconds:g} s per row, numpy {np.__version__}\n")
    print(
        "| vehicles | speed-up | sim/wall achieved | keeps up | CPU (core fraction) | datagrams/s |"
    )
    print("|---:|---:|---:|:---:|---:|---:|")
    for n in [int(x) for x in args.vehicles.split(",")]:
        for s in [float(x) for x in args.speedups.split(",")]:
            ratio, cpu, tx = asyncio.run(measure(n, s, args.seconds, sink_port))
            ok = "yes" if ratio >= 0.95 * s else "**no**"
            print(f"| {n} | {s:g}x | {ratio:.1f}x | {ok} | {cpu:.2f} | {tx} |", flush=True)
    sink.close()


if __name__ == "__main__":
    main()
