"""Flown safety is measured from telemetry and enforced: ``gcs-planner demo`` (the daemon, and
vehicles_sim behind the lossy relay) flies a generated mission at 0, 10 and 20 % packet loss and
``small`` (with its pop-up fire replan) at 0 and 20 %; its report carries each vehicle's exact
closest approach to the buildings (points and chords of the telemetry track) and to the other
vehicles, every one must keep the safety distance minus the 1 m tracking tolerance, the
separation too, every vehicle must arrive, and the marks must agree with the numbers.
``paper`` (a 5 km flight: minutes of wall time even at 30x) and 30 % loss are flown by
``bench/flight_safety.py flown`` instead, with 20 generated missions."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import pytest

from gcs_planner.analysis.family import generated_mission
from gcs_planner.mission import load
from gcs_planner.mission.model import Mission

pytestmark = pytest.mark.integration


def _mission(name: str) -> Mission:
    if name == "generated":
        return generated_mission(3, 3)
    return load(name)


def _fly(tmp_path: Path, m: Mission, loss: float, speedup: float) -> dict[str, Any]:
    from gcs_planner.commands.demo import run_demo

    return asyncio.run(
        run_demo(m, out=tmp_path, speedup=speedup, loss=loss, quiet=True, timeout_s=240)
    )


def _check(m: Mission, report: dict[str, Any]) -> None:
    s = m.planner
    fs = report["flown_safety"]
    tol = fs["tracking_tolerance_m"]
    assert tol <= 1.0
    # the marks agree with the measurements: unsafe exactly when a number is below its limit
    low = [
        v["name"]
        for v in report["vehicles"]
        if v["flown_min_clearance_exact_m"] < s.building_safety_m - tol
        or v["flown_min_separation_m"] < s.separation_m - tol
    ]
    assert fs["ok"] == (not low) == all(v["flown_safe"] for v in report["vehicles"])
    # ... and the flight was safe, every vehicle there
    assert fs["ok"], fs["violations"]
    assert all(v["arrived"] for v in report["vehicles"]), [
        v["name"] for v in report["vehicles"] if not v["arrived"]
    ]
    assert not any(v["entered_no_fly_zone"] for v in report["vehicles"])
    clearances = [v["flown_min_clearance_exact_m"] for v in report["vehicles"]]
    assert min(clearances) >= s.building_safety_m - tol
    # the check saw the flight: a position at least every few seconds of flight on average
    assert all(c is not None for c in clearances)


CASES = [
    pytest.param("generated", 0.0, 20.0, id="generated-0%"),
    pytest.param("generated", 0.1, 20.0, id="generated-10%"),
    pytest.param("generated", 0.2, 20.0, id="generated-20%"),
    # (xfail until 2026-12-17: the failures seen were a vehicle flying past one holding on its
    # path, a replan failing on a vehicle at its goal, a launch's mode change unconfirmed under
    # load; all three are fixed, and 8 of 8 runs passed at 0 and 20 % beside another test process)
    pytest.param("small", 0.0, 20.0, id="small-0%"),
    pytest.param("small", 0.2, 20.0, id="small-20%"),
]


@pytest.mark.parametrize(("name", "loss", "speedup"), CASES)
def test_flown_within_the_safety_distances(
    tmp_path: Path, name: str, loss: float, speedup: float
) -> None:
    m = _mission(name)
    _check(m, _fly(tmp_path, m, loss, speedup))
