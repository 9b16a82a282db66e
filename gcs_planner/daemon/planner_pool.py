"""Planning off the event loop: a warm, bounded worker process (or a thread) running the planner.

The ECM-PIO loops hold the GIL long enough to starve heartbeats and telemetry if run in the loop's
process, so by default planning runs in one spawned worker process that imports the planner when
the daemon starts (the first replan then pays no import cost). ``kind="thread"`` is the fallback
(used automatically if a job cannot be pickled).

The worker is bounded and tied to the daemon: its address space is limited (``RLIMIT_AS``, so a
runaway allocation is a MemoryError in the worker, not the kernel's OOM killer choosing among the
host's processes), a job taking longer than the time limit is killed, and the worker dies with the
daemon (``PR_SET_PDEATHSIG`` on Linux, plus a parent-pid watchdog thread elsewhere or if the
signal is missed), so a SIGKILLed daemon leaves no orphan planner. A job that fails any of these
ways raises :class:`PlannerFailedError`; a fresh worker serves the next job.

With ``ray=ADDRESS`` (``"local"``: a Ray instance on this machine) the jobs go to a Ray cluster
first (:class:`RayJobs`) and the local worker stays warm beside it as the fallback: the cluster is
joined in a background thread (never on the event loop), a job waits for that connection at most
``ray_connect_timeout_s`` after the start, and a job the cluster cannot run (unreachable, a worker
or node lost, gcs-planner missing there) runs on the local worker instead, with a warning in the
log. A planning error the job itself raises (an infeasible mission) is the job's result either way.
The initial plan's vehicles fan out over the cluster as nested tasks. The plan is the same
wherever it runs: a job is a pure function of its arguments and seed.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import concurrent.futures.process  # BrokenProcessPool (not imported by concurrent.futures)
import contextlib
import ctypes
import logging
import multiprocessing
import os
import pickle
import signal
import sys
import threading
import time
from typing import Any

import numpy as np

from gcs_planner.errors import GcsPlannerError
from gcs_planner.mission.model import Mission
from gcs_planner.planning.result import Plan
from gcs_planner.world.model import NoFlyZone

log = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1


class PlannerFailedError(GcsPlannerError):
    """The planner worker ran out of memory or time, or died: the job has no result."""


def _watch_parent(parent_pid: int) -> None:
    while True:
        if os.getppid() != parent_pid:
            os._exit(1)
        time.sleep(0.5)


def _worker_init(parent_pid: int, memory_limit_bytes: int | None) -> None:
    """Runs first in each worker process: die with the daemon, and cap the address space."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent_pid:  # the daemon died before the signal was armed
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    if memory_limit_bytes is not None:
        import resource

        _, hard = resource.getrlimit(resource.RLIMIT_AS)
        soft = memory_limit_bytes if hard < 0 else min(memory_limit_bytes, hard)
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _warm() -> bool:
    """Import the planner and run every compiled kernel once (a two-building world, a few
    pigeons in both frames), so the machine code is loaded from numba's cache, or compiled,
    before the pool says it is ready and not in the first (re)plan after a worker start."""
    import gcs_planner.planning.emergency  # noqa: F401
    import gcs_planner.planning.planner  # noqa: F401
    from gcs_planner.mission.model import PlannerSettings, Vehicle
    from gcs_planner.planning.config import PlannerConfig
    from gcs_planner.planning.geometry import WorldGeometry
    from gcs_planner.planning.single import build_cost
    from gcs_planner.world.model import Building, World

    square = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]])
    world = World(
        (Building(square + [40.0, 40.0], 30.0), Building(square + [40.0, 100.0], 50.0)),
        np.array([0.0, 0.0, 0.0]),
        np.array([160.0, 160.0, 100.0]),
    )
    geo = WorldGeometry.build(world, building_required_m=5.0, no_fly_margin_m=5.0)
    start, goal = np.array([10.0, 10.0, 0.0]), np.array([150.0, 150.0, 40.0])
    vehicle = Vehicle("warm", 1, start, goal, 4.0, 12.0, 3000.0, 10.0)
    cfg = PlannerConfig(settings=PlannerSettings(waypoints=4, building_safety_m=5.0))
    route = np.array([[10.0, 10.0, 70.0], [90.0, 20.0, 70.0], [150.0, 150.0, 70.0]])
    rng = np.random.default_rng(0)
    points = rng.uniform([0.0, 0.0, 0.0], [160.0, 160.0, 100.0], (4, 3))
    geo.buildings.signed_distance(points, 50.0)  # the leg checks and telemetry clearance
    geo.buildings.segment_clearance(points[:-1], points[1:], 50.0)
    for cap_m in (5.0, 10.0):  # the leg tests' caps: the compiled branch and bound and its rings
        geo.buildings.signed_distance(points, cap_m)
        geo.buildings.segment_clearance(points[:-1], points[1:], cap_m, stop_below=(5.0, 0.05))
        geo.buildings.segment_clearance(points[:-1], points[1:], cap_m)
    from gcs_planner.planning import corridor
    from gcs_planner.planning.grid_search import ANY_ANGLE, shortest_cells

    # the corridor search's A*, its any-angle search (and the labelling before them)
    for moves in (8, 16, ANY_ANGLE):
        shortest_cells(np.ones((8, 8), dtype=bool), (0, 0), (7, 5), 1.0, moves)
    from gcs_planner.planning import kernels as planning_kernels

    planning_kernels.upper_hull(np.arange(4.0), np.array([0.0, 2.0, 1.0, 0.0]))  # taut_profile
    tube = np.array([[10.0, 150.0, 40.0], [150.0, 10.0, 40.0]])  # another vehicle's path
    # the corridor chain with tubes: the open chain's cells tested, then the cells closed
    corridor.chain(geo, start, goal, 40.0, 10.0, tubes=[tube], tube_radius_m=16.0)
    for frame, route_m, tubes in (
        ("route", route, ()),
        ("route", route, (tube,)),
        ("line", None, ()),
    ):
        c = build_cost(
            vehicle,
            start,
            goal,
            geo,
            cfg,
            frame=frame,
            route_m=route_m,
            tubes=tubes,
            tube_radius_m=16.0 if tubes else 0.0,
        )
        c.evaluate(rng.random((3, c.encoding.dim)))
        c.evaluate(rng.random(c.encoding.dim))
    from gcs_planner.planning.geometry import warm_leg_kernels

    return warm_leg_kernels()  # string pulling past zones, clear of the others


def worker_pid() -> int:
    return os.getpid()


def plan_job(mission: Mission, seed: int) -> Plan:
    from gcs_planner.planning.planner import plan

    return plan(mission, np.random.default_rng(seed))


def plan_job_on_cluster(mission: Mission, seed: int) -> Plan:
    """``plan_job`` as a Ray task: the vehicles' initial plans fan out as nested tasks
    (``cluster.RayMap``, the geometry through the object store); the same plan."""
    from gcs_planner.cluster import RayMap
    from gcs_planner.planning.planner import plan

    return plan(mission, np.random.default_rng(seed), map_fn=RayMap("auto"))


def replan_job(
    mission: Mission,
    plan: Plan,
    states: list[Any],
    zone: NoFlyZone,
    seed: int,
    force: bool = False,
    also: tuple[int, ...] = (),
    exits: dict[int, np.ndarray] | None = None,
) -> tuple[list[int], Any]:
    """(affected sysids, ReplanResult or None when no remaining path meets the zone). ``also``:
    vehicles replanned from where they are whatever the zone, ``exits``: the ways out of it of
    those inside it (emergency.replan's)."""
    from gcs_planner.planning import emergency

    # replan() adds the zone to the world itself; the daemon's mission may already hold it
    mission = mission.with_world(mission.world.without_no_fly_zone(zone.name))
    found = emergency.affected_vehicles(plan, states, zone, mission.planner)
    affected = list(dict.fromkeys([*found, *also]))
    if not affected and not force:
        return [], None
    rng = np.random.default_rng(seed)
    return affected, emergency.replan(mission, plan, states, zone, rng, also=also, exits=exits)


class _Fallback(Exception):
    """The cluster could not run a job (why in the message): run it locally."""


class RayJobs:
    """Planning jobs as Ray tasks on the cluster at ``address`` (see the module docstring)."""

    def __init__(self, address: str, connect_timeout_s: float = 30.0) -> None:
        self.address = address
        self.connect_timeout_s = connect_timeout_s
        self.jobs_on_cluster = 0
        self.fallbacks = 0
        self._ray: concurrent.futures.Future[Any] = concurrent.futures.Future()
        self._deadline_s = 0.0
        self._started_here = False
        self._remotes: dict[Any, Any] = {}
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._deadline_s = time.monotonic() + self.connect_timeout_s
        self._thread = threading.Thread(target=self._connect, name="ray", daemon=True)
        self._thread.start()

    def _connect(self) -> None:
        """The thread owning the Ray driver: it stays alive until ``close`` and shuts a local
        instance down itself (Ray's processes die with the *thread* that started them)."""
        try:
            from gcs_planner.cluster import INSTALL_HINT, ClusterError, connect, ray_available

            if not ray_available():
                raise ClusterError(INSTALL_HINT)
            import ray

            was = ray.is_initialized()
            got = connect(self.address)
            self._started_here = not was
            self._ray.set_result(got)
            log.info(
                "planning on Ray %s (%s CPUs)", self.address, got.cluster_resources().get("CPU")
            )
        except BaseException as exc:  # ImportError, ClusterError, whatever ray.init raises
            self._ray.set_exception(exc)
            return
        self._closing.wait()
        if self._started_here:
            with contextlib.suppress(Exception):
                got.shutdown()

    async def _cluster(self) -> Any:
        """The initialised ``ray`` module, waiting for the connection until the deadline."""
        try:
            return await asyncio.wait_for(
                asyncio.shield(asyncio.wrap_future(self._ray)),
                max(self._deadline_s - time.monotonic(), 0.0),
            )
        except asyncio.TimeoutError:
            raise _Fallback(
                f"Ray {self.address} not connected within {self.connect_timeout_s:.0f} s"
            ) from None
        except Exception as exc:
            raise _Fallback(f"Ray {self.address} unavailable: {exc}") from None

    async def run(self, fn: Any, args: tuple[Any, ...], time_limit_s: float) -> Any:
        """``fn(*args)`` on the cluster; raises ``_Fallback`` when the cluster cannot run it."""
        ray = await self._cluster()
        from ray.exceptions import RayError, RayTaskError

        fn = _ON_CLUSTER.get(fn, fn)
        remote = self._remotes.get(fn)
        if remote is None:
            remote = self._remotes[fn] = ray.remote(num_cpus=1, max_retries=1)(fn)
        try:  # pickling the mission and submitting are off the loop too (a client may block)
            ref = await asyncio.wait_for(asyncio.to_thread(remote.remote, *args), 30.0)
        except (asyncio.TimeoutError, RayError, ConnectionError, OSError) as exc:
            raise _Fallback(f"Ray {self.address}: cannot submit the job: {exc!r}") from None
        try:
            out = await asyncio.wait_for(asyncio.wrap_future(ref.future()), time_limit_s)
        except asyncio.TimeoutError as exc:
            asyncio.get_running_loop().run_in_executor(None, lambda: ray.cancel(ref, force=True))
            raise PlannerFailedError(
                f"the planner took longer than {time_limit_s:.0f} s on Ray and was stopped"
            ) from exc
        except RayTaskError as exc:
            cause = getattr(exc, "cause", None)
            if isinstance(cause, GcsPlannerError):
                raise cause from None  # the job's own answer (e.g. infeasible), not the cluster's
            why = f"{type(cause).__name__}: {cause}" if cause is not None else str(exc)
            last = why.strip().splitlines()[-1:] or [""]
            raise _Fallback(f"Ray {self.address}: the job failed there: {last[0]}") from None
        except (RayError, ConnectionError, OSError) as exc:
            raise _Fallback(f"Ray {self.address}: {type(exc).__name__}: {exc}") from None
        self.jobs_on_cluster += 1
        return out

    def close(self) -> None:
        self._closing.set()
        if self._thread is not None and self._ray.done():  # a connection still being tried
            self._thread.join(30.0)  # is left to the process exit (a daemon thread)


_ON_CLUSTER = {plan_job: plan_job_on_cluster}  # what a job runs as on the cluster


class PlannerPool:
    def __init__(
        self,
        kind: str = "process",
        *,
        memory_limit_bytes: int | None = 4 << 30,
        time_limit_s: float = 300.0,
        ray: str | None = None,
        ray_connect_timeout_s: float = 30.0,
    ) -> None:
        self.kind = kind
        self.memory_limit_bytes = memory_limit_bytes
        self.time_limit_s = time_limit_s
        self.failures = 0
        self.ray = None if ray is None else RayJobs(ray, ray_connect_timeout_s)
        self._pool: concurrent.futures.Executor | None = None
        self._warm: concurrent.futures.Future[bool] | None = None

    def _new_process_pool(self) -> concurrent.futures.ProcessPoolExecutor:
        ctx = multiprocessing.get_context("spawn")  # fork next to a running loop is unsafe
        pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=1,
            mp_context=ctx,
            initializer=_worker_init,
            initargs=(os.getpid(), self.memory_limit_bytes),
        )
        self._warm = pool.submit(_warm)
        return pool

    def start(self) -> None:
        if self.ray is not None:
            self.ray.start()
        if self.kind == "process":
            self._pool = self._new_process_pool()
        else:
            self._pool = concurrent.futures.ThreadPoolExecutor(
                max_workers=1, thread_name_prefix="planner"
            )

    async def ready(self) -> None:
        """Wait until the worker has imported the planner (the time limit counts from submit)."""
        if self._warm is not None:
            await asyncio.wrap_future(self._warm)

    def worker_pids(self) -> list[int]:
        procs = getattr(self._pool, "_processes", None) or {}
        return [p.pid for p in procs.values() if p.pid is not None]

    def _kill_workers(self) -> None:
        procs = getattr(self._pool, "_processes", None) or {}
        for p in list(procs.values()):
            with contextlib.suppress(Exception):
                p.kill()
        for p in list(procs.values()):
            with contextlib.suppress(Exception):
                p.join(1.0)

    def _restart(self) -> None:
        self._kill_workers()
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = self._new_process_pool()

    async def _call(self, fn: Any, *args: Any) -> Any:
        if self.ray is not None:
            try:
                return await self.ray.run(fn, args, self.time_limit_s)
            except _Fallback as exc:
                self.ray.fallbacks += 1
                log.warning("%s; planning on the local worker instead", exc)
        return await self._call_local(fn, *args)

    async def _call_local(self, fn: Any, *args: Any) -> Any:
        assert self._pool is not None, "start() first"
        loop = asyncio.get_running_loop()
        fut = loop.run_in_executor(self._pool, fn, *args)
        try:
            return await asyncio.wait_for(fut, self.time_limit_s)
        except asyncio.TimeoutError as exc:
            self.failures += 1
            if self.kind == "process":
                self._restart()
            raise PlannerFailedError(
                f"the planner took longer than {self.time_limit_s:.0f} s and was stopped"
            ) from exc
        except MemoryError as exc:
            self.failures += 1
            limit = (self.memory_limit_bytes or 0) / (1 << 30)
            raise PlannerFailedError(
                f"the planner ran out of memory (worker limit {limit:.1f} GiB): the job is too "
                "large for this input"
            ) from exc
        except concurrent.futures.process.BrokenProcessPool as exc:
            self.failures += 1
            log.error("the planner worker died; starting a new one")
            self._restart()
            raise PlannerFailedError("the planner worker died (killed, or out of memory)") from exc
        except (TypeError, AttributeError, pickle.PicklingError) as exc:
            if "pickl" not in str(exc).lower() or self.kind != "process":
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
        also: tuple[int, ...] = (),
        exits: dict[int, np.ndarray] | None = None,
    ) -> tuple[list[int], Any]:
        result: tuple[list[int], Any] = await self._call(
            replan_job, mission, plan, states, zone, seed, force, also, exits
        )
        return result

    async def call(self, fn: Any, *args: Any) -> Any:
        """Run a picklable module-level ``fn`` in the worker, under the same limits (tests)."""
        return await self._call(fn, *args)

    def close(self) -> None:
        """End the workers now (a stop must not wait for a plan in progress)."""
        if self.ray is not None:
            self.ray.close()
        if self._pool is not None:
            if self.kind == "process":
                self._kill_workers()
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
