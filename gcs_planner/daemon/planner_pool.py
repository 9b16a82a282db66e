"""Planning off the event loop: a warm worker process (or a thread) running the planner.

The ECM-PIO loops hold the GIL long enough to starve heartbeats and telemetry if run in the loop's
process, so by default planning runs in one spawned worker process that imports the planner when
the daemon starts (the first replan then pays no import cost). ``kind="thread"`` is the fallback
(used automatically if a job cannot be pickled).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import multiprocessing
import pickle
from typing import Any

import numpy as np

from gcs_planner.mission.model import Mission
from gcs_planner.planning.result import Plan
from gcs_planner.world.model import NoFlyZone

log = logging.getLogger(__name__)


def _warm() -> bool:
    import gcs_planner.planning.emergency  # noqa: F401
    import gcs_planner.planning.planner  # noqa: F401

    return True


def plan_job(mission: Mission, seed: int) -> Plan:
    from gcs_planner.planning.planner import plan

    return plan(mission, np.random.default_rng(seed))


def replan_job(
    mission: Mission, plan: Plan, states: list[Any], zone: NoFlyZone, seed: int, force: bool = False
) -> tuple[list[int], Any]:
    """(affected sysids, ReplanResult or None when no remaining path meets the zone)."""
    from gcs_planner.planning import emergency

    # replan() adds the zone to the world itself; the daemon's mission may already hold it
    mission = mission.with_world(mission.world.without_no_fly_zone(zone.name))
    affected = list(emergency.affected_vehicles(plan, states, zone, mission.planner))
    if not affected and not force:
        return [], None
    return affected, emergency.replan(mission, plan, states, zone, np.random.default_rng(seed))


class PlannerPool:
    def __init__(self, kind: str = "process") -> None:
        self.kind = kind
        self._pool: concurrent.futures.Executor | None = None

    def start(self) -> None:
        if self.kind == "process":
            ctx = multiprocessing.get_context("spawn")  # fork next to a running loop is unsafe
            self._pool = concurrent.futures.ProcessPoolExecutor(max_workers=1, mp_context=ctx)
            self._warm = self._pool.submit(_warm)
        else:
            self._pool = concurrent.futures.ThreadPoolExecutor(
                max_workers=1, thread_name_prefix="planner"
            )

    async def _call(self, fn: Any, *args: Any) -> Any:
        assert self._pool is not None, "start() first"
        loop = asyncio.get_running_loop()
        try:
            return await loop.run_in_executor(self._pool, fn, *args)
        except concurrent.futures.process.BrokenProcessPool:
            log.warning("planner worker died; planning in a thread from now on")
        except (TypeError, AttributeError, pickle.PicklingError) as exc:
            if "pickl" not in str(exc).lower():
                raise
            log.warning("planner job cannot go to a process (%s); using a thread", exc)
        self._pool.shutdown(wait=False, cancel_futures=True)
        self.kind = "thread"
        self._pool = concurrent.futures.ThreadPoolExecutor(
            max_workers=1, thread_name_prefix="planner"
        )
        return await loop.run_in_executor(self._pool, fn, *args)

    async def plan(self, mission: Mission, seed: int) -> Plan:
        result: Plan = await self._call(plan_job, mission, seed)
        return result

    async def replan(
        self,
        mission: Mission,
        plan: Plan,
        states: list[Any],
        zone: NoFlyZone,
        seed: int,
        force: bool = False,
    ) -> tuple[list[int], Any]:
        result: tuple[list[int], Any] = await self._call(
            replan_job, mission, plan, states, zone, seed, force
        )
        return result

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
