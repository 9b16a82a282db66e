"""Flown safety from telemetry tracks: exact closest approaches, and what counts as unsafe."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs_planner.analysis.flown import flown_safety
from gcs_planner.mission import load


def _track(points, t0=0.0, dt=1.0):
    return [(t0 + k * dt, *p) for k, p in enumerate(points)]


def test_a_track_through_a_building_and_a_near_miss_are_violations() -> None:
    m = load("small")
    b = m.world.buildings[0]
    fp = np.asarray(b.footprint_m, float)
    lo, hi = fp.min(axis=0), fp.max(axis=0)
    y = 0.5 * (lo[1] + hi[1])
    low = 0.5 * b.height_m
    # straight through the building at half its height
    xs = np.linspace(lo[0] - 40, hi[0] + 40, 60)
    through = _track([(x, y, low) for x in xs])
    fs = flown_safety(replace(m, vehicles=m.vehicles[:1]), {1: through})
    assert not fs.ok and fs.clearance_m[1] < 0
    # 7.5 m beside it (8 m safety, 1 m tolerance): fine; 6.5 m: unsafe
    for gap, ok in ((7.5, True), (6.5, False)):
        beside = _track([(x, hi[1] + gap, low) for x in xs])
        fs = flown_safety(replace(m, vehicles=m.vehicles[:1]), {1: beside})
        assert fs.clearance_m[1] == pytest.approx(gap, abs=1e-6)
        assert fs.ok is ok


def test_separation_is_in_time_not_only_in_space() -> None:
    m = load("small")
    m = replace(m, world=replace(m.world, buildings=()))
    a = _track([(0, 0, 50), (100, 0, 50)], dt=10)
    b = _track([(50, -50, 50), (50, 50, 50)], dt=10)  # both at (50, 0) at t = 5 s
    fs = flown_safety(m, {1: a, 2: b})
    assert fs.separation_m[1] == pytest.approx(0.0, abs=1e-9) and not fs.ok
    late = _track([(50, -50, 50), (50, 50, 50)], t0=100, dt=10)
    fs = flown_safety(m, {1: a + [(200.0, 100, 0, 50)], 2: [(0.0, 50, -50, 50)] + late})
    assert fs.separation_m[1] > 40 and fs.ok


def test_a_cut_between_two_samples_is_seen_and_a_long_gap_is_reported() -> None:
    m = load("small")
    m = replace(m, vehicles=m.vehicles[:1])
    b = m.world.buildings[0]
    fp = np.asarray(b.footprint_m, float)
    lo, hi = fp.min(axis=0), fp.max(axis=0)
    y = 0.5 * (lo[1] + hi[1])
    low = 0.5 * b.height_m
    # two samples either side of the building, 30 s apart (telemetry lost): the chord through
    # the building is not taken as flown (the vehicle had time to fly round), so the flight is
    # neither passed on it nor failed, but the gap is reported
    a, c = (lo[0] - 9.0, y, low), (hi[0] + 9.0, y, low)
    fs = flown_safety(m, {1: _track([a, c], dt=30.0)})
    assert fs.ok and fs.clearance_m[1] == pytest.approx(9.0, abs=1e-6)
    assert fs.unobserved and "no telemetry for 30.0 s" in fs.unobserved[0]
    assert fs.as_dict()["unobserved"] == fs.unobserved


def test_the_chord_of_a_short_gap_counts_exactly() -> None:
    m = load("small")
    m = replace(m, vehicles=m.vehicles[:1])
    b = m.world.buildings[0]
    fp = np.asarray(b.footprint_m, float)
    hi = fp.max(axis=0)
    low = 0.5 * b.height_m
    # a 12 m chord flown in 1 s diagonally past the building's corner: both samples 7.8 m from
    # the building (safe on their own), the chord 5 m from the corner (unsafe)
    corner = np.array([hi[0], hi[1]])
    u = np.array([1.0, -1.0]) / np.sqrt(2.0)
    n = np.array([1.0, 1.0]) / np.sqrt(2.0)
    p0, p1 = corner + 5.0 * n - 6.0 * u, corner + 5.0 * n + 6.0 * u
    fs = flown_safety(m, {1: _track([(*p0, low), (*p1, low)], dt=1.0)})
    assert fs.clearance_m[1] == pytest.approx(5.0, abs=1e-6) and not fs.ok
    assert not fs.unobserved


def test_a_chord_faster_than_the_vehicle_flies_is_mistimed_not_flown() -> None:
    # family-3 at 10 % loss: after a 76 s stall of the receiving process, queued positions were
    # stamped 0.6 s apart but 100 m apart; their chord cut a building the vehicle had flown
    # round (3.3 m "flown", 8.0 m true). A chord longer than the vehicle can fly in its time is
    # not a straight flight: the points count, the flight between them is reported unobserved
    m = load("small")
    m = replace(m, vehicles=m.vehicles[:1])
    b = m.world.buildings[0]
    fp = np.asarray(b.footprint_m, float)
    lo, hi = fp.min(axis=0), fp.max(axis=0)
    y = 0.5 * (lo[1] + hi[1])
    low = 0.5 * b.height_m
    a, c = (lo[0] - 9.0, y, low), (hi[0] + 9.0, y, low)
    fs = flown_safety(m, {1: _track([a, c], dt=0.6)})
    assert fs.ok and fs.clearance_m[1] == pytest.approx(9.0, abs=1e-6)
    assert fs.unobserved and "faster than it flies" in fs.unobserved[0]
    # (a chord the vehicle can fly in its time still counts: the 12 m corner cut in 1 s above)


def test_a_long_gap_costs_exact_tests_only_on_its_own_chord(monkeypatch) -> None:  # noqa: ANN001
    """A 97 s gap lets the vehicle stray hundreds of metres from that chord: that chord is
    tested against every building in reach, but the other chords only against buildings near
    them (a gap's reach given to every chord made 159,417 exact tests of one daemon's report).
    The verdict is the same as with every chord tested against every building."""
    import gcs_planner.analysis.flown as flown_mod

    m = load("small")
    m = replace(m, vehicles=m.vehicles[:1])
    xs = np.linspace(0.0, 40.0, 12)  # a normal track (1 s steps), high over the city
    before = _track([(x, 20.0, 130.0) for x in xs])
    after = _track([(x + 400.0, 400.0, 130.0) for x in xs], t0=before[-1][0] + 97.0)
    calls = {"n": 0}
    real = flown_mod.exact.segment_prism_m

    def counting(*a, **k):  # noqa: ANN002, ANN003, ANN202
        calls["n"] += 1
        return real(*a, **k)

    monkeypatch.setattr(flown_mod.exact, "segment_prism_m", counting)
    fs = flown_safety(m, {1: before + after})
    n_buildings = len(m.world.buildings)
    assert calls["n"] < 4 * n_buildings, calls  # not (points + chords) x buildings
    assert fs.unobserved and "no telemetry for 97.0 s" in fs.unobserved[0]
    # the same verdict as an exact test of every chord against every building
    flown_mod_reach = flown_mod._segment_distances  # (12 + 12 points, 23 chords)

    def everything(a, b, fp, z0, z1, reach):  # noqa: ANN001, ANN202
        return flown_mod_reach(a, b, fp, z0, z1, np.inf)

    monkeypatch.setattr(flown_mod, "_segment_distances", everything)
    slow = flown_safety(m, {1: before + after})
    assert slow.ok == fs.ok and slow.unobserved == fs.unobserved
