"""A vehicle reboots mid-flight (in-process simulator, real UDP on loopback): the daemon sees the
boot clock go back and the mission gone, uploads what is left of its path, and leaves it on the
ground until an operator confirms the relaunch through the API; then it finishes without
re-flying its finished legs. Also: `gcs-planner demo`'s own entry point."""

from __future__ import annotations

import asyncio
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from daemon_rig import daemon_with_sim, streams_for, tiny_mission_file

from gcs_planner.mission import load

SMALL = Path(__file__).resolve().parents[2] / "missions" / "small.yaml"


@pytest.mark.timeout(120)
def test_rebooted_vehicle_is_resynchronised_and_relaunched_only_when_confirmed(
    tmp_path: Path,
) -> None:
    mission = load(str(tiny_mission_file(tmp_path)))
    # twice the rig's reference speed-up (telemetry scaled with it): nothing here is a real-time
    # margin (the simulated reboot puts the vehicle on the ground at once, the relaunch waits)
    speedup = 30.0

    async def main() -> tuple[dict, dict]:
        async with daemon_with_sim(
            mission,
            tmp_path,
            speedup=speedup,
            daemon={"lost_after_s": 2.0, "streams_hz": streams_for(speedup)},
        ) as (orch, sim, serving):
            while orch.mission_time_s() < 70.0:
                assert not serving.done(), serving.result()
                await asyncio.sleep(0.05)
            before = sim.snapshot()[2]
            assert before["armed"] and before["current_seq"] >= 4, before
            sim.reboot(2)
            vc = orch.vehicles[2]
            while not (vc.lifecycle.needs_confirmation and vc.mission is not None):
                assert not serving.done(), serving.result()
                await asyncio.sleep(0.05)
            # its remaining path is on board, yet nothing arms it without the operator
            refused = await orch.confirm_relaunch(1)
            assert "error" in refused, refused  # uav1 is flying: nothing to confirm
            await asyncio.sleep(1.0)
            assert not sim.snapshot()[2]["armed"]
            out = await orch.confirm_relaunch(2)
            assert out.get("relaunched") == 2, out
            report = await asyncio.wait_for(serving, 90)
            return report, before

    report, before = asyncio.run(main())
    v = {x["sysid"]: x for x in report["vehicles"]}
    assert all(x["arrived"] for x in v.values()), report
    assert v[2]["uploads"] >= 2 and v[1]["uploads"] == 1
    kinds = [(e["kind"], e.get("affected")) for e in report["events"]]
    assert ("needs_confirmation", [2]) in kinds and ("relaunch", [2]) in kinds, kinds
    assert kinds.index(("relaunch_confirmed", [2])) < kinds.index(("relaunch", [2]))
    # It flew on from where it came down: its planned length plus the drop to the ground (the
    # simulated reboot puts it there at once) and the climb back (~70 m each), not the ~400 m of
    # legs it had flown before the reboot a second time.
    assert v[2]["flown_length_m"] < v[2]["path_length_m"] + 250.0, v[2]


@pytest.mark.timeout(150)
def test_demo_entry_point_flies_replans_and_writes_its_report(tmp_path: Path) -> None:
    from gcs_planner.commands.demo import run_demo

    mission = load(str(tiny_mission_file(tmp_path, keep_events=True)))
    mission = replace(mission, planner=replace(mission.planner, seed=2))
    out = tmp_path / "out"
    report = asyncio.run(run_demo(mission, out=out, speedup=15.0, quiet=True, timeout_s=140))
    assert (out / "replan.png").stat().st_size > 10_000 and (out / "flight.png").exists()
    doc = json.loads((out / "report.json").read_text())
    assert doc == json.loads(json.dumps(report, default=str))
    for v in doc["vehicles"]:
        assert v["arrived"] and not v["entered_no_fly_zone"] and v["uploads"] >= 1
        assert {"length_m", "cruise_speed_mps", "arrival_time_s", "replans"} <= set(v)
    popups = [e for e in doc["events"] if e["kind"] == "add_no_fly_zone"]
    assert len(popups) == 1 and popups[0]["affected"], popups
    assert popups[0]["replan_latency_s"] > 0 and np.isfinite(popups[0]["planning_s"])
