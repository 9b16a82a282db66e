"""Bounded planning work: input-sized work refused before allocation; the planner worker process
memory- and time-limited, a failed or killed worker reported (and replaced), never a dead caller;
workers die with their parent."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from gcs_planner.daemon.planner_pool import PlannerFailedError, PlannerPool, worker_pid
from gcs_planner.planning import limits
from gcs_planner.world.model import NoFlyZone, World


def _world() -> World:
    return World((), np.array([0.0, 0.0, 0.0]), np.array([1000.0, 1000.0, 200.0]))


def test_zones_and_points_far_outside_the_world_are_refused() -> None:
    w = _world()
    limits.check_zones(w, [NoFlyZone("ok", center_m=np.array([500.0, 500.0]), radius_m=300.0)])
    for r in (1e9, 1.1e78, float("inf")):
        with pytest.raises(limits.WorkTooLargeError, match="no-fly zone 'big'"):
            limits.check_zones(w, [NoFlyZone("big", center_m=np.array([500.0, 500.0]), radius_m=r)])
    with pytest.raises(limits.WorkTooLargeError):
        limits.check_points(w, np.array([[0.0, 1e7, 30.0]]), "a start")
    with pytest.raises(limits.WorkTooLargeError):
        limits.check_points(w, np.array([[np.nan, 0.0, 30.0]]), "a start")
    with pytest.raises(limits.WorkTooLargeError, match="cells"):
        limits.check_grid(1e5, 1e5, "a grid")
    with pytest.raises(limits.WorkTooLargeError, match="long"):
        limits.check_path(np.array([[0.0, 0, 0], [1e9, 0, 0]]), "a path")
    limits.check_path(np.array([[0.0, 0, 0], [1e4, 0, 0]]), "a path")


def _allocate(n_bytes: int) -> int:
    return int(np.ones(n_bytes // 8).sum())


def _sleep(s: float) -> float:
    time.sleep(s)
    return s


@pytest.mark.timeout(120)
def test_worker_memory_and_time_limits_are_reported_failures_and_the_pool_recovers() -> None:
    async def main() -> None:
        pool = PlannerPool(memory_limit_bytes=2 << 30, time_limit_s=3.0)
        pool.start()
        try:
            await pool.ready()
            assert await pool.call(_allocate, 8 << 20) == 1 << 20
            with pytest.raises(PlannerFailedError, match="out of memory"):
                await pool.call(_allocate, 16 << 30)
            with pytest.raises(PlannerFailedError, match="longer than 3 s"):
                await pool.call(_sleep, 30.0)
            await pool.ready()
            assert await pool.call(_sleep, 0.01) == 0.01  # a fresh worker serves the next job
            pid = await pool.call(worker_pid)
            os.kill(pid, signal.SIGKILL)  # e.g. the kernel's OOM killer
            with pytest.raises(PlannerFailedError, match="died"):
                await pool.call(_sleep, 5.0)
            await pool.ready()
            assert await pool.call(_sleep, 0.01) == 0.01
            assert pool.failures == 3
        finally:
            pool.close()

    asyncio.run(main())


@pytest.mark.timeout(60)
def test_workers_die_with_a_sigkilled_parent() -> None:
    code = textwrap.dedent(
        """
        import asyncio, sys
        from gcs_planner.daemon.planner_pool import PlannerPool, worker_pid
        async def main():
            pool = PlannerPool()
            pool.start()
            print(await pool.call(worker_pid), flush=True)
            sys.stdin.read()  # until killed
        asyncio.run(main())
        """
    )
    parent = subprocess.Popen(
        [sys.executable, "-c", code],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert parent.stdout is not None
        pid = int(parent.stdout.readline())
        os.kill(pid, 0)  # alive
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        end = time.monotonic() + 10
        while time.monotonic() < end:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                break
            try:  # reap it if it became our child's orphan re-parented to us (it does not)
                os.waitpid(pid, os.WNOHANG)
            except ChildProcessError:
                pass
            time.sleep(0.05)  # polling another process's death: no event to await
        else:
            os.kill(pid, signal.SIGKILL)
            pytest.fail(f"planner worker {pid} outlived its SIGKILLed parent")
    finally:
        if parent.poll() is None:
            os.killpg(parent.pid, signal.SIGKILL)
            parent.wait(10)
