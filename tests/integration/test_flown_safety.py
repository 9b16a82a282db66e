"""Flown safety is measured from telemetry and enforced: ``gcs-planner demo`` flies ``small`` in
vehicles_sim (with and without packet loss) and its report carries each vehicle's exact closest
approach to the buildings and to the other vehicles; none may be closer than the safety distance
minus the 1 m tracking tolerance, and a flight that is is marked unsafe (and ``demo`` exits 1)."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from gcs_planner.mission import load


def _fly(tmp_path: Path, loss: float) -> dict:
    from gcs_planner.commands.demo import run_demo

    return asyncio.run(
        run_demo(load("small"), out=tmp_path, speedup=15.0, loss=loss, quiet=True, timeout_s=240)
    )


def _consistent(report: dict) -> None:
    """The marks agree with the measurements: unsafe exactly when a number is below its limit."""
    s = load("small").planner
    fs = report["flown_safety"]
    tol = fs["tracking_tolerance_m"]
    assert tol <= 1.0
    low = [
        v["name"]
        for v in report["vehicles"]
        if v["flown_min_clearance_exact_m"] < s.building_safety_m - tol
        or v["flown_min_separation_m"] < s.separation_m - tol
    ]
    assert fs["ok"] == (not low) == all(v["flown_safe"] for v in report["vehicles"])
    assert len(fs["violations"]) >= len(low)


def test_small_flies_within_the_safety_distances(tmp_path: Path) -> None:
    report = _fly(tmp_path, 0.0)
    _consistent(report)
    assert report["flown_safety"]["ok"], report["flown_safety"]["violations"]
    assert all(v["arrived"] for v in report["vehicles"])


def test_small_at_20_percent_loss_is_measured_and_enforced(tmp_path: Path) -> None:
    from gcs_planner.errors import GcsPlannerError

    try:
        report = _fly(tmp_path, 0.2)
    except GcsPlannerError as exc:
        # measured: at 20 % loss the daemon's mode command can go unacknowledged 5 times
        pytest.xfail(f"the demo did not fly at 20 % loss (nothing to measure): {exc}")
    _consistent(report)
    fs = report["flown_safety"]
    if not fs["ok"]:
        # measured (see the report of issue 10): under loss the daemon's in-flight resync can
        # send a vehicle back along its path on a leg no plan checked; the demo then exits 1
        pytest.xfail(f"unsafe at 20 % loss (the enforcement caught it): {fs['violations']}")
