"""Shared rig of the daemon integration tests (imported by them; not a test module).

``tiny_mission_file`` writes small.yaml with a tiny planner budget; ``daemon_with_sim`` runs the
daemon on an ephemeral loopback port with the mission's vehicles simulated in-process, and always
stops both, whatever the test does. ``streams_for(speedup)``: the telemetry rates for a test that
flies faster than ``REFERENCE_SPEEDUP``, so that its flight is sampled as densely in simulated time
(zone entries, flown lengths, clearances) as one at 15x.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import json
import os
import re
import signal
import subprocess
import urllib.error
import urllib.request
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from gcs_planner.daemon.orchestrator import DaemonConfig, Orchestrator
from gcs_planner.daemon.registry import DEFAULT_STREAMS_HZ
from gcs_planner.mission.model import Mission
from vehicles_sim.runner import SimConfig, Simulation, SimVehicleSpec

SMALL = Path(__file__).resolve().parents[2] / "missions" / "small.yaml"
# the speed-up the daemon tests' margins were set at: telemetry at the daemon's default wall rates
REFERENCE_SPEEDUP = 15.0


def streams_for(speedup: float) -> dict[int, float]:
    """The daemon's default stream rates (wall Hz), scaled up so that above 15x the samples per
    simulated second stay those of a 15x flight (the simulator's rates are wall-clock rates)."""
    k = max(1.0, speedup / REFERENCE_SPEEDUP)
    return {msg_id: hz * k for msg_id, hz in DEFAULT_STREAMS_HZ.items()}


def stop_process(proc: subprocess.Popen[bytes]) -> None:
    """End a process a test started: continued if it was stopped, SIGTERM, then SIGKILL."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGCONT)
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def api_call(
    url: str, token: str | None, path: str, method: str = "GET", body: Any = None
) -> tuple[int, Any]:
    """One request to the daemon's local API: (HTTP status, the JSON body or None)."""
    req = urllib.request.Request(
        url + path, method=method, data=None if body is None else json.dumps(body).encode()
    )
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, None


def two_lanes_mission(name: str, goal_x_m: float) -> str:
    """A mission file's text: two vehicles, a and b, flying east in parallel lanes 300 m apart
    over open ground to ``goal_x_m``, on a tiny planner budget (the flown-zone tests)."""
    lane = "speed_mps: {min: 4, max: 12}, range_m: 4000, turn_radius_m: 15"
    return f"""\
name: {name}
origin: {{lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}}
world:
  bounds: {{min_m: [-300, -500, 0], max_m: [900, 500, 150]}}
vehicles:
  - {{name: a, sysid: 1, start_m: [0, 150, 0], goal_m: [{goal_x_m:g}, 150, 30], {lane}}}
  - {{name: b, sysid: 2, start_m: [0, -150, 0], goal_m: [{goal_x_m:g}, -150, 30], {lane}}}
planner:
  pigeons: 10
  iterations: {{geomagnetic: 15, landmark: 8}}
  waypoints: 5
  separation_m: 15
  altitude_m: {{min: 25, max: 35}}
  seed: 1
"""


STOP_WITHIN_S = 10.0  # SIGTERM's budget is 2 s (README); in-process under a loaded test run


def tiny_mission_file(tmp_path: Path, *, keep_events: bool = False) -> Path:
    """small.yaml with a tiny planner budget; without its scheduled events unless asked. With
    them, the pop-up fire is centred on uav1's planned path (``_fire_on_path``): where the
    tiny budget's paths go is the planner's business, the tests need the fire across one."""
    txt = SMALL.read_text()
    txt = re.sub(r"pigeons: \d+", "pigeons: 10", txt)
    txt = re.sub(r"iterations: \{[^}]*\}", "iterations: {geomagnetic: 15, landmark: 8}", txt)
    txt = re.sub(r"waypoints: \d+", "waypoints: 5", txt)
    if not keep_events and "events:" in txt:
        txt = txt[: txt.index("events:")]
    path = tmp_path / "tiny.yaml"
    path.write_text(txt)
    if keep_events:
        x, y = _fire_on_path(path)
        path.write_text(re.sub(r"center_m: \[[^]]*\]", f"center_m: [{x:.1f}, {y:.1f}]", txt))
    return path


_FIRE: dict[str, tuple[float, float]] = {}


def _fire_on_path(path: Path) -> tuple[float, float]:
    """A centre for the fire on uav1's planned path (the daemon plans the same: same mission,
    same seed), 40-70 % along it and at least its radius, its margin and 150 m from every
    start and goal: the zone crosses uav1's remaining path when it pops up at 40 s, and no
    vehicle starts, ends or (that early) flies inside it."""
    import numpy as np

    from gcs_planner.mission import load
    from gcs_planner.planning.planner import plan

    key = path.read_text()
    if key in _FIRE:
        return _FIRE[key]
    m = load(str(path))
    zone = m.events[0].zone
    assert zone is not None and zone.radius_m is not None
    w = plan(m, np.random.default_rng(m.planner.seed)).vehicle(1).waypoints_m[:, :2]
    cum = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(w, axis=0), axis=1))]
    ends = [p[:2] for v in m.vehicles for p in (v.start_m, v.goal_m)]
    keep_m = zone.radius_m + m.planner.no_fly_margin_m + 150.0
    for frac in (0.55, 0.5, 0.6, 0.45, 0.65, 0.4, 0.7):
        c = np.array([np.interp(frac * cum[-1], cum, w[:, k]) for k in (0, 1)])
        if all(float(np.linalg.norm(c - e)) > keep_m for e in ends):
            _FIRE[key] = (float(c[0]), float(c[1]))
            return _FIRE[key]
    raise AssertionError("no place for the fire on uav1's path away from the starts and goals")


@asynccontextmanager
async def daemon_with_sim(
    mission: Mission,
    tmp_path: Path,
    *,
    speedup: float,
    daemon: dict[str, Any] | None = None,
    sim: dict[str, Any] | None = None,
) -> AsyncIterator[tuple[Orchestrator, Simulation, asyncio.Task[Any]]]:
    """Yield (orchestrator, simulation, the task serving the daemon) with everything running."""
    cfg = DaemonConfig(
        **{
            "links": ["udpin:127.0.0.1:0"],
            "launch": True,
            "api_port": None,
            "state_dir": tmp_path / "state",
            "time_scale": speedup,
            "planner": "thread",
            "fresh": True,
            "exit_when_done": True,
            **(daemon or {}),  # a test's settings win
        }
    )
    orch = Orchestrator(mission, cfg)
    await orch.start()
    o = mission.origin
    simulation = Simulation(
        SimConfig(
            o.lat_deg,
            o.lon_deg,
            o.alt_m,
            [
                SimVehicleSpec(v.sysid, tuple(float(x) for x in v.start_m), v.name, v.speed_max_mps)
                for v in mission.vehicles
            ],
            gcs_port=orch.gcs_port or 0,
            speedup=speedup,
            **(sim or {}),
        )
    )
    await simulation.start()
    serving = asyncio.create_task(orch.serve())
    try:
        yield orch, simulation, serving
    finally:
        if not serving.done():
            orch.stop()
            # a daemon that does not stop soon after being told is a defect: say where it is
            done, _ = await asyncio.wait({serving}, timeout=STOP_WITHIN_S)
            if not done:
                stacks = io.StringIO()
                for t in asyncio.all_tasks():
                    if t is not asyncio.current_task():
                        t.print_stack(limit=4, file=stacks)
                await simulation.stop()
                raise AssertionError(
                    f"the daemon did not stop within {STOP_WITHIN_S:g} s:\n{stacks.getvalue()}"
                )
            await serving
        await simulation.stop()
