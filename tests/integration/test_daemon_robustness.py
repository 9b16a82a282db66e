"""The daemon process against its operator and its host: one daemon per state directory (a second
gets a clean error), an unusable state directory is a one-line error, SIGTERM ends any phase at
once with the planner workers, SIGKILL leaves no orphan worker."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from daemon_rig import tiny_mission_file

pytestmark = pytest.mark.integration


def _run(path: Path, state: Path, log: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "run",
            str(path),
            "--link",
            "udpin:127.0.0.1:0",
            "--launch",
            "--state-dir",
            str(state),
            "--api-port",
            "0",
            "--wait",
            "120",
            *extra,
        ],
        stdout=open(log, "a"),  # noqa: SIM115
        stderr=subprocess.STDOUT,
        start_new_session=True,  # its own process group: the test can always end it all
    )


def _status(state: Path) -> dict | None:
    try:
        url = json.loads((state / "api.json").read_text())["url"]
        token = (state / "api-token").read_text().strip()
        req = urllib.request.Request(url + "/status")
        req.add_header("Authorization", f"Bearer {token}")
        with urllib.request.urlopen(req, timeout=5) as r:
            return json.loads(r.read())
    except (OSError, ValueError, KeyError, urllib.error.URLError):
        return None


def _wait_phase(state: Path, proc: subprocess.Popen, log: Path, phase: str) -> dict:
    end = time.monotonic() + 60
    while time.monotonic() < end:
        assert proc.poll() is None, log.read_text()[-3000:]
        st = _status(state)
        if st is not None and st["phase"] == phase:
            return st
        time.sleep(0.1)  # polling another process's API: nothing local to await
    raise AssertionError(f"never reached {phase}:\n" + log.read_text()[-3000:])


def _children(pid: int) -> set[int]:
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        out |= {int(x) for x in (task / "children").read_text().split()}
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _wait_gone(pids: set[int], timeout_s: float) -> set[int]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and any(_alive(p) for p in pids):
        time.sleep(0.05)
    return {p for p in pids if _alive(p)}


def _end(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads children from /proc")
@pytest.mark.timeout(180)
def test_one_daemon_per_state_dir_sigkill_leaves_no_orphans_sigterm_is_prompt(
    tmp_path: Path,
) -> None:
    path = tiny_mission_file(tmp_path)
    state, log = tmp_path / "state", tmp_path / "daemon.log"
    first = _run(path, state, log)
    try:
        _wait_phase(state, first, log, "connecting")  # no vehicles: it waits for them
        api_json = (state / "api.json").read_text()
        second = subprocess.run(
            [sys.executable, "-m", "gcs_planner.cli", "run", str(path), "--state-dir", str(state)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert second.returncode == 2, second.stderr
        assert "in use by another daemon" in second.stderr and "Traceback" not in second.stderr
        assert (state / "api.json").read_text() == api_json  # not repointed to the second one
        workers = _children(first.pid)
        assert workers, "the planner worker runs in its own process"
        first.send_signal(signal.SIGKILL)
        first.wait(10)
        assert not _wait_gone(workers, 10.0), "planner workers outlived the SIGKILLed daemon"
    finally:
        _end(first)
    third = _run(path, state, log)  # the lock died with the first daemon
    try:
        _wait_phase(state, third, log, "connecting")
        workers = _children(third.pid)
        t0 = time.monotonic()
        third.send_signal(signal.SIGTERM)
        third.wait(20)  # bench/robustness.py measures the time; here: it ends, cleanly
        took_s = time.monotonic() - t0
        assert third.returncode == 0, log.read_text()[-3000:]
        assert not _wait_gone(workers, 5.0)
        assert took_s < 10.0, took_s  # was 55 s: the wait for vehicles ignored the stop
    finally:
        _end(third)


@pytest.mark.timeout(60)
def test_unusable_state_dir_is_one_line(tmp_path: Path) -> None:
    path = tiny_mission_file(tmp_path)
    (tmp_path / "file").write_text("not a directory")
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "run",
            str(path),
            "--state-dir",
            str(tmp_path / "file" / "state"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "cannot use the state directory" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr


@pytest.mark.timeout(150)
def test_a_planner_worker_that_cannot_plan_is_a_reported_failure_with_the_vehicles_held(
    tmp_path: Path,
) -> None:
    """The worker's address space is capped far below what planning needs, so every replan in
    it fails (out of memory, or the worker dies importing numpy): the zone is still in force,
    the replan is reported failed, the affected vehicle holds, and the daemon goes on."""
    import asyncio

    import numpy as np
    from daemon_rig import daemon_with_sim

    from gcs_planner.daemon.progress import walk_along
    from gcs_planner.mission import load
    from gcs_planner.planning.planner import plan as plan_team
    from gcs_planner.world.model import NoFlyZone

    mission = load(str(tiny_mission_file(tmp_path)))
    precomputed = plan_team(mission, np.random.default_rng(mission.planner.seed))

    async def main() -> tuple[dict, dict, bool]:
        async with daemon_with_sim(
            mission,
            tmp_path,
            speedup=15.0,
            daemon={
                "plan": precomputed,
                "planner": "process",
                "planner_memory_limit_bytes": 64 << 20,
            },
        ) as (orch, sim, serving):
            while orch.phase != "flying" or orch.mission_time_s() < 20.0:
                assert not serving.done(), serving.result()
                await asyncio.sleep(0.05)
            w = np.asarray(orch.team.plan.vehicle(1).waypoints_m, dtype=float)
            c = walk_along(w, 0.5 * float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum()))[0]
            # halfway along its path, not at its middle waypoint: that can be near the goal
            zone = NoFlyZone("blocked", center_m=c[:2], radius_m=30.0, floor_m=0, ceiling_m=400)
            out = await orch.add_zone(zone)
            await asyncio.sleep(0.5)
            vehicle = orch.vehicles[1].describe()
            alive = not serving.done()
            return out, vehicle, alive and "blocked" in [z.name for z, _ in orch.team.zones]

    out, vehicle, alive = asyncio.run(main())
    assert "error" in out["result"] and "planner" in out["result"]["error"], out
    assert alive
    assert vehicle["held"] and vehicle["mode"] == "BRAKE", vehicle
