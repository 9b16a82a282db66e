"""Flying a sweep cell's plan: the daemon and ``vehicles_sim`` in this process, over loopback UDP.

``fly`` runs the real ground station (``daemon.orchestrator``: upload, launch, telemetry, in-flight
replans of the mission's scheduled events) against simulated vehicles at ``speedup`` with
``loss`` on every link, until every vehicle arrived or ``timeout_s`` (wall) passed, and measures
the flight with ``daemon.verdict`` (``analysis.flown`` against every zone in force, each over
its time: the check ``run --exit-when-done`` and ``demo`` use). The flown numbers depend on timing (asyncio, UDP, the machine's
load), so unlike the planned columns they are not identical between runs.
"""

from __future__ import annotations

import asyncio
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

from gcs_planner.analysis.flown import FlownSafety
from gcs_planner.mission.model import Mission
from gcs_planner.planning.result import Plan


@dataclass(frozen=True)
class Flown:
    arrived: int  # vehicles that arrived
    arrival_spread_s: float  # between the first and the last arrival (mission seconds)
    safety: FlownSafety
    timed_out: bool


async def _fly(
    mission: Mission, plan: Plan, speedup: float, loss: float, seed: int, timeout_s: float
) -> Flown:
    from gcs_planner.daemon.config import DaemonConfig
    from gcs_planner.daemon.orchestrator import Orchestrator
    from gcs_planner.daemon.verdict import flown_verdict
    from gcs_planner.sim_team import team_sim_config
    from vehicles_sim.runner import Simulation

    with tempfile.TemporaryDirectory(prefix="gcs-planner-sweep-") as state:
        cfg = DaemonConfig(
            links=["udpin:127.0.0.1:0"],
            launch=True,
            api_port=None,
            state_dir=Path(state),
            wait_vehicles_s=30.0,
            time_scale=speedup,
            planner="thread",  # replans: this process is already a sweep worker
            exit_when_done=True,
            plan=plan,
            fresh=True,
        )
        orch = Orchestrator(mission, cfg)
        await orch.start()
        sim = Simulation(team_sim_config(mission, orch.gcs_port or 0, speedup, loss, seed))
        await sim.start()
        serving = asyncio.create_task(orch.serve())
        try:
            done, _ = await asyncio.wait({serving}, timeout=timeout_s)
            if not done:
                orch.stop()
            report = await serving
        finally:
            if not serving.done():
                orch.stop()
                await serving
            await sim.stop()
    arrivals = [v["arrival_time_s"] for v in report["vehicles"] if v["arrived"]]
    spread = max(arrivals) - min(arrivals) if arrivals else math.nan
    return Flown(len(arrivals), float(spread), flown_verdict(orch), not done)


def fly(
    mission: Mission,
    plan: Plan,
    *,
    speedup: float,
    loss: float,
    seed: int,
    timeout_s: float,
) -> Flown:
    """Fly ``plan`` (see the module docstring); ``seed`` seeds the simulated link loss."""
    return asyncio.run(_fly(mission, plan, speedup, loss, seed, timeout_s))
