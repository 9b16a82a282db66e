"""Flown safety is measured from telemetry and enforced: ``gcs-planner demo`` flies ``small`` in
vehicles_sim (with and without packet loss) and its report carries each vehicle's exact closest
approach to the buildings and to the other vehicles; none may be closer than the safety distance
minus the 1 m tracking tolerance."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from gcs_planner.mission import load


@pytest.mark.parametrize("loss", [0.0, 0.2])
def test_small_flies_within_the_safety_distances(tmp_path: Path, loss: float) -> None:
    from gcs_planner.commands.demo import run_demo

    mission = load("small")
    report = asyncio.run(
        run_demo(mission, out=tmp_path, speedup=15.0, loss=loss, quiet=True, timeout_s=150)
    )
    fs = report["flown_safety"]
    assert fs["ok"], fs["violations"]
    s = mission.planner
    for v in report["vehicles"]:
        assert v["arrived"]
        assert v["flown_safe"]
        assert v["flown_min_clearance_exact_m"] >= s.building_safety_m - fs["tracking_tolerance_m"]
        assert v["flown_min_separation_m"] >= s.separation_m - fs["tracking_tolerance_m"]
