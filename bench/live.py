"""Live page benchmark (run by hand): 50 simulated vehicles at 10 Hz, the page in headless Chromium.

The daemon (this process) flies a given straight-line plan (no planning: the load is the point)
over small.yaml's city with ``--vehicles`` vehicles of ``vehicles-sim`` (a separate process) that
stream position at ``--hz``. Measured:

- first paint: navigation start to the first frame drawn with live data (``performance.now()``);
- browser frame time: the page's own draw time per frame (p50 / p95 / max), and ticks received
  per second;
- daemon CPU: this process's CPU time per wall second, without the page and with it connected
  (the difference is the live feed's cost).

    python bench/live.py [--vehicles 50] [--hz 10] [--seconds 20]

Prints one Markdown row for bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import platform
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gcs_planner.daemon.orchestrator import DaemonConfig, Orchestrator
from gcs_planner.mission import load
from gcs_planner.planning.result import Plan, VehiclePlan

ROOT = Path(__file__).resolve().parents[1]
SMALL = ROOT / "missions" / "small.yaml"
CHROMIUM = "/usr/bin/chromium"
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
ALT_M = 110.0  # above every roof of the city: straight legs are safe


def mission_file(dir_: Path, n: int) -> Path:
    txt = SMALL.read_text()
    txt = txt[: txt.index("events:")] if "events:" in txt else txt
    xs = np.linspace(-80.0, 1080.0, n)
    rows = "\n".join(
        f"  - {{name: v{i + 1}, sysid: {i + 1}, start_m: [{x:.1f}, -70, 0], "
        f"goal_m: [{1000 - x:.1f}, 1070, {ALT_M}], speed_mps: {{min: 4, max: 12}}, "
        f"range_m: 6000, turn_radius_m: 15}}"
        for i, x in enumerate(xs)
    )
    txt = re.sub(r"vehicles:\n(  - .*\n(     .*\n)?)+", f"vehicles:\n{rows}\n", txt)
    txt = re.sub(r"altitude_m: \{[^}]*\}", "altitude_m: {min: 10, max: 140}", txt)
    path = dir_ / "fleet.yaml"
    path.write_text(txt)
    return path


def straight_plan(mission: object) -> Plan:
    vps = []
    for v in mission.vehicles:  # type: ignore[attr-defined]
        s, g = np.asarray(v.start_m, float), np.asarray(v.goal_m, float)
        w = np.array([s, [s[0], s[1], ALT_M], [g[0], g[1], ALT_M]])
        length = float(np.sum(np.linalg.norm(np.diff(w, axis=0), axis=1)))
        vps.append(
            VehiclePlan(
                name=v.name,
                sysid=v.sysid,
                waypoints_m=w,
                length_m=length,
                cruise_speed_mps=10.0,
                feasible=True,
                cost=0.0,
                min_clearance_m=10.0,
                smoothed_m=w,
                control_points_m=w,
            )
        )
    arrival = max(vp.length_m for vp in vps) / 10.0
    return Plan(tuple(vps), arrival, 20.0, 20.0, "straight", 0, 0)


def chromium_cpu_s(profile: Path) -> float:
    """CPU seconds used so far by the Chromium started on ``profile`` and every process under it
    (renderer, zygotes, utility), from /proc: other people's browsers are not counted."""
    tick = os.sysconf("SC_CLK_TCK")
    procs: dict[int, tuple[int, float, bytes]] = {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        procs[int(pid)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / tick, cmd)
    ours = {p for p, (_, _, cmd) in procs.items() if str(profile).encode() in cmd}
    grew = True
    while grew:
        more = {p for p, (ppid, _, _) in procs.items() if ppid in ours} - ours
        grew = bool(more)
        ours |= more
    return sum(procs[p][1] for p in ours)


async def measure_cpu(seconds: float) -> float:
    c0, t0 = time.process_time(), time.monotonic()
    await asyncio.sleep(seconds)
    return (time.process_time() - c0) / (time.monotonic() - t0)


async def main(args: argparse.Namespace) -> None:
    from playwright.async_api import async_playwright

    logging.basicConfig(level=logging.WARNING)
    with tempfile.TemporaryDirectory(prefix="bench-live-") as d:
        tmp = Path(d)
        path = mission_file(tmp, args.vehicles)
        mission = load(str(path))
        streams = {33: args.hz, 32: 1.0, 42: 2.0, 162: 1.0, 1: 1.0, 245: 1.0, 242: 0.2}
        cfg = DaemonConfig(
            links=["udpin:127.0.0.1:0"],
            launch=True,
            api_port=0,
            token="bench-token",
            state_dir=tmp / "state",
            planner="thread",
            plan=straight_plan(mission),
            fresh=True,
            wait_vehicles_s=60.0,
            streams_hz=streams,
        )
        orch = Orchestrator(mission, cfg)
        await orch.start()
        sim = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "vehicles_sim.cli",
                str(path),
                "--gcs",
                f"127.0.0.1:{orch.gcs_port}",
                "--base-port",
                "0",
                "--telemetry-hz",
                str(args.hz),
            ],
            start_new_session=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        serving = asyncio.create_task(orch.serve())
        try:
            t0 = time.monotonic()
            while orch.phase != "flying":
                if serving.done():
                    serving.result()
                await asyncio.sleep(0.2)
            print(f"flying after {time.monotonic() - t0:.1f} s", file=sys.stderr)
            await asyncio.sleep(2.0)
            idle = await measure_cpu(args.seconds / 2)
            assert orch.api is not None
            async with async_playwright() as pw:
                ctx = await pw.chromium.launch_persistent_context(
                    str(tmp / "profile"),
                    executable_path=CHROMIUM,
                    args=FLAGS,
                    headless=True,
                    viewport={"width": 1500, "height": 950},
                )
                page = ctx.pages[0] if ctx.pages else await ctx.new_page()
                await page.goto(orch.api.url + "/live/#token=bench-token")
                await page.wait_for_function(
                    "() => window.__live.firstPaintMs !== null", timeout=30000
                )
                first_paint = await page.evaluate("window.__live.firstPaintMs")
                stages = await page.evaluate(
                    "[performance.getEntriesByType('navigation')[0].domContentLoadedEventEnd,"
                    " window.__live.sceneMs, window.__live.snapshotMs]"
                )
                loaded, scene, snap = stages
                print(
                    f"page loaded {loaded:.0f} ms, scene {scene:.0f} ms, "
                    f"snapshot {snap:.0f} ms, drawn {first_paint:.0f} ms",
                    file=sys.stderr,
                )
                await page.click(".veh[data-s] >> nth=0")  # the altitude profile is drawn too
                t1 = time.monotonic()
                await page.evaluate(
                    "window.__live.frameMs = []; window.__live.rafGapMs = []; window.__live.ticks = 0"
                )
                b0 = chromium_cpu_s(tmp / "profile")
                live = await measure_cpu(args.seconds)
                browser_cpu = (chromium_cpu_s(tmp / "profile") - b0) / (time.monotonic() - t1)
                frames = await page.evaluate("window.__live.frameMs")
                gaps = await page.evaluate("window.__live.rafGapMs")
                ticks = await page.evaluate("window.__live.ticks") / (time.monotonic() - t1)
                moving = await page.evaluate(
                    "window.__live.tick.vehicles.filter(v => v.p && v.p[2] > 5).length"
                )
                if args.screenshot:
                    await page.screenshot(path=str(args.screenshot))
                await ctx.close()
        finally:
            orch.stop()
            with_timeout = asyncio.wait_for(serving, 30)
            try:
                await with_timeout
            except Exception as exc:  # report, but clean up the simulator anyway
                print(f"daemon: {exc!r}", file=sys.stderr)
            os.killpg(sim.pid, signal.SIGTERM)
            sim.wait(10)
    q = np.percentile(frames, [50, 95]) if frames else [float("nan")] * 2
    g = np.percentile(gaps, [50, 95]) if gaps else [float("nan")] * 2
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
    ).stdout.strip()
    print(
        "| vehicles | telemetry Hz | airborne | first paint ms | frames | draw p50 ms | draw p95 ms "
        "| draw max ms | frame gap p50/p95 ms | ticks/s | chromium CPU | daemon CPU idle | daemon CPU with page | commit | machine |"
    )
    print("|" + "---|" * 15)
    print(
        f"| {args.vehicles} | {args.hz:g} | {moving} | {first_paint:.0f} | {len(frames)} | {q[0]:.2f} "
        f"| {q[1]:.2f} | {max(frames, default=float('nan')):.2f} | {g[0]:.1f} / {g[1]:.1f} | {ticks:.1f} | {browser_cpu * 100:.0f} % | {idle * 100:.0f} % "
        f"| {live * 100:.0f} % | {commit} | {os.cpu_count()} cores, {platform.processor() or platform.machine()}, "
        f"load {os.getloadavg()[0]:.1f}, mean frame {statistics.fmean(frames) if frames else 0:.2f} ms |"
    )


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicles", type=int, default=50)
    p.add_argument("--hz", type=float, default=10.0)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--screenshot", type=Path, help="save the page at the end (PNG)")
    asyncio.run(main(p.parse_args()))
