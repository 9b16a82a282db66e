"""``gcs-planner run --ray``: planning jobs on a Ray cluster, the local worker as the fallback.

An address where a TCP port accepts connections but no Ray answers (the worst case: the connection
attempt does not fail, it hangs) still flies ``vehicles-sim`` to arrival, planned by the local
worker after the bounded wait, with the fallback in the log. With a local Ray instance the daemon's
plan is the one the local worker makes, and the replan around a pop-up zone runs there too. Without Ray installed the first test still holds (the
import fails, the local worker plans); the second skips.
"""

from __future__ import annotations

import asyncio
import json
import logging
import socket
import subprocess
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from daemon_rig import daemon_with_sim, tiny_mission_file
from test_daemon_mission import SPEEDUP, sim_process, zone_on_path

from gcs_planner.daemon.planner_pool import plan_job
from gcs_planner.mission import load
from gcs_planner.mission.model import ScheduledEvent


@pytest.mark.timeout(120)
def test_run_with_an_unreachable_cluster_flies_on_the_local_planner(
    tmp_path: Path, free_udp_port: Callable[[], int]
) -> None:
    path = tiny_mission_file(tmp_path)
    port = free_udp_port()
    silent = socket.socket()  # listens, never accepts, never speaks: ray.init would hang
    silent.bind(("127.0.0.1", 0))
    silent.listen(8)
    address = f"127.0.0.1:{silent.getsockname()[1]}"
    log = tmp_path / "daemon.log"
    report = tmp_path / "report.json"
    # nothing here depends on real-time margins (no replan, no hold): the flight runs at twice
    # the other tests' speed-up, the same in the simulator and the daemon's clock
    speedup = 2 * SPEEDUP
    try:
        with sim_process(path, port, tmp_path, speedup=speedup), open(log, "w") as out:
            proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "gcs_planner.cli",
                    "-v",
                    "run",
                    str(path),
                    "--link",
                    f"udpin:127.0.0.1:{port}",
                    "--launch",
                    "--no-api",
                    "--state-dir",
                    str(tmp_path / "state"),
                    "--time-scale",
                    str(speedup),
                    "--exit-when-done",
                    "--planner-thread",
                    "--ray",
                    address,
                    "--ray-connect-timeout",
                    "2",
                    "--report",
                    str(report),
                ],
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
            try:
                rc = proc.wait(100)
            finally:
                if proc.poll() is None:
                    import os
                    import signal

                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
    finally:
        silent.close()
    text = log.read_text()
    assert rc == 0, text[-3000:]
    assert f"Ray {address} not connected within 2 s; planning on the local worker" in text, text
    vehicles = json.loads(report.read_text())["vehicles"]
    assert vehicles and all(v["arrived"] for v in vehicles), vehicles


@pytest.mark.timeout(300)
def test_run_on_a_local_ray_plans_what_the_local_worker_plans(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    pytest.importorskip(
        "ray", reason="Ray is the optional 'scale' extra: pip install -e '.[scale]'"
    )
    mission = load(str(tiny_mission_file(tmp_path)))
    local = plan_job(mission, mission.planner.seed)
    # a pop-up zone on vehicle 1's path: the in-flight replan is a cluster job too
    zone = zone_on_path(local, 1, 0.55, 35.0)
    m = replace(mission, events=(ScheduledEvent(35.0, "add_no_fly_zone", zone),))

    async def main() -> tuple[object, dict]:
        async with daemon_with_sim(
            m, tmp_path, speedup=SPEEDUP, daemon={"ray": "local", "ray_connect_timeout_s": 150.0}
        ) as (
            orch,
            _sim,
            serving,
        ):
            report = await asyncio.wait_for(serving, 120)
            return orch, report

    with caplog.at_level(logging.INFO, logger="gcs_planner.daemon.planner_pool"):
        orch, report = asyncio.run(main())
    # (a local Ray instance took up to 26 s to start on this loaded 2-core machine: the
    # connection wait is long here so that the test checks the cluster path, not the fallback)
    pool = orch.pool  # type: ignore[attr-defined]
    assert pool.ray.jobs_on_cluster == 2 and pool.ray.fallbacks == 0, caplog.text
    assert "planning on Ray local" in caplog.text
    for a, b in zip(local.vehicles, orch.team.initial_plan.vehicles, strict=True):  # type: ignore[attr-defined]
        assert np.array_equal(a.waypoints_m, b.waypoints_m) and a.cost == b.cost
    assert all(v["arrived"] for v in report["vehicles"]), report
    replans = [e for e in report["events"] if e["kind"] == "add_no_fly_zone"]
    assert len(replans) == 1 and 1 in replans[0]["affected"], replans
    assert not any(v["entered_no_fly_zone"] for v in report["vehicles"]), report
