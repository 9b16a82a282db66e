"""``gcs-planner run --exit-when-done`` exits 1 when a vehicle flew into a zone after it appeared.

The operator's zone (``POST /nofly``) goes up 10 m ahead of a vehicle flying at cruise speed,
with the daemon run ``--replan-fly-on`` (the vehicles keep flying while they are replanned, as in
the paper): it flies on into the zone for the replan's latency before its new mission takes it
out. That is a flight inside a no-fly zone after it took effect, so the daemon (its own process,
the simulator in another, real UDP) must end with exit status 1 and an error line naming the
vehicle, the zone, the time it entered and how deep, and ``report.json`` must say the same.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from daemon_rig import api_call, stop_process, two_lanes_mission

pytestmark = pytest.mark.integration

MISSION = two_lanes_mission("run-into-a-zone", 600)
SPEEDUP = 5.0
GAP_M = 10.0  # the zone's edge this far ahead of the vehicle when it goes up (~1.5 s of flight)
RADIUS_M = 25.0


@contextlib.contextmanager
def _running(cmd: list[str], log: Path) -> Iterator[subprocess.Popen[bytes]]:
    with open(log, "ab") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
        try:
            yield proc
        finally:
            stop_process(proc)


def _until(what: str, cond: Callable[[], Any], timeout_s: float, log: Path) -> Any:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        got = cond()
        if got:
            return got
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}:\n{log.read_text()[-3000:]}")


@pytest.mark.timeout(150)
@pytest.mark.parametrize("fence_action", ["report", "brake"])
def test_run_exits_1_naming_vehicle_zone_time_and_depth_when_one_flew_into_a_zone(
    tmp_path: Path, free_udp_port: Callable[[], int], fence_action: str
) -> None:
    """``brake``: the vehicle's own fence stops it in the zone; the breach replan holds it and,
    its way out verified on board, sends it back to its mission (it stayed in BRAKE, never
    arriving, when fly-on replans did not hold a breaching vehicle)."""
    path = tmp_path / "m.yaml"
    path.write_text(MISSION)
    state, log, sim_log = tmp_path / "state", tmp_path / "daemon.log", tmp_path / "sim.log"
    port = free_udp_port()
    ports = tmp_path / "ports.json"
    sim = [sys.executable, "-m", "vehicles_sim.cli", str(path), "--gcs", f"127.0.0.1:{port}"]
    sim += ["--base-port", "0", "--speedup", str(SPEEDUP), "--fence-action", fence_action]
    sim += ["--ports-file", str(ports)]
    daemon = [sys.executable, "-m", "gcs_planner.cli", "run", str(path), "--link"]
    daemon += [f"udpin:127.0.0.1:{port}", "--launch", "--state-dir", str(state), "--api-port"]
    daemon += ["0", "--time-scale", str(SPEEDUP), "--exit-when-done", "--planner-thread"]
    daemon += ["--replan-fly-on", "--report", str(tmp_path / "report.json")]
    with _running(sim, sim_log), _running(daemon, log) as proc:
        _until("the simulator", ports.exists, 20, sim_log)

        def api() -> tuple[str, str] | None:
            assert proc.poll() is None, log.read_text()[-3000:]
            with contextlib.suppress(OSError, ValueError, KeyError):
                url = json.loads((state / "api.json").read_text())["url"]
                token = (state / "api-token").read_text().strip()
                if api_call(url, token, "/status")[0] == 200:
                    return url, token
            return None

        url, token = _until("the daemon's API", api, 40, log)

        def cruising() -> dict[str, Any] | None:
            assert proc.poll() is None, log.read_text()[-3000:]
            st = api_call(url, token, "/status")[1]
            a = st["vehicles"][0]
            v = np.asarray(a["velocity_enu_mps"][:2])
            if st["launched"] and a["position_enu_m"] and a["position_enu_m"][2] > 20.0:
                if float(np.linalg.norm(v)) > 5.0 and st["mission_time_s"] > 10.0:
                    return a
            return None

        a = _until("a cruising", cruising, 60, log)
        p, v = np.asarray(a["position_enu_m"][:2]), np.asarray(a["velocity_enu_mps"][:2])
        centre = p + v / np.linalg.norm(v) * (GAP_M + RADIUS_M)
        zone = {"name": "ahead", "circle": {"center_m": centre.tolist(), "radius_m": RADIUS_M}}
        code, _ = api_call(url, token, "/nofly", "POST", {**zone, "ceiling_m": 300})
        assert code == 202
        proc.wait(100)
    text = log.read_text()
    assert proc.returncode == 1, text[-3000:]
    lines = [x for x in text.splitlines() if "unsafe flight: a entered no-fly zone 'ahead' at" in x]
    assert lines, text[-3000:]
    assert " m deep (in force since " in lines[0]
    report = json.loads((tmp_path / "report.json").read_text())
    fs = report["flown_safety"]
    assert not fs["ok"] and any("'ahead'" in x for x in fs["violations"])
    (zp,) = [x for x in fs["zone_passes"] if x["vehicle"] == "a" and x["zone"] == "ahead"]
    assert not zp["inside_at_activation"] and zp["entries"] and zp["entries"][0]["depth_m"] > 0
    assert zp["entries"][0]["at_s"] > zp["since_s"]
    assert [z["name"] for z in report["zone_history"]] == ["ahead"]
    # the other vehicle, far from it, is fine
    assert not any(x.startswith("b ") for x in fs["violations"])
