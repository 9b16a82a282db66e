"""Flown safety against the zones that appear in flight: each zone counts from the mission time it
took effect (until it was removed), exactly on the telemetry chords; a vehicle inside a zone when
it appears may leave it; the daemon's zone history survives its journal."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.analysis import exact
from gcs_planner.analysis.flown import ZoneWindow, flown_safety
from gcs_planner.mission import load
from gcs_planner.mission.model import Mission
from gcs_planner.planning.result import Plan
from gcs_planner.supervisor.team import Team
from gcs_planner.world.model import NoFlyZone

FIRE = NoFlyZone("fire", center_m=np.array([500.0, 0.0]), radius_m=40.0, ceiling_m=200.0)
BLOCK = NoFlyZone(
    "block",
    polygon_m=np.array([[480.0, -30.0], [520.0, -30.0], [520.0, 30.0], [480.0, 30.0]]),
    ceiling_m=200.0,
)


def _open_sky() -> Mission:
    m = load("small")
    return replace(m, vehicles=m.vehicles[:1], world=replace(m.world, buildings=()))


def _line(x0: float, x1: float, t0: float, speed_mps: float = 10.0, dt: float = 0.5) -> list:
    """A track flying east along y = 0 at 50 m from x0 to x1 at ``speed_mps``, from time t0."""
    n = int(round(abs(x1 - x0) / (speed_mps * dt)))
    xs = np.linspace(x0, x1, n + 1)
    return [(t0 + k * dt, float(x), 0.0, 50.0) for k, x in enumerate(xs)]


@pytest.mark.parametrize("zone", [FIRE, BLOCK], ids=["circle", "polygon"])
def test_entering_a_zone_after_it_took_effect_is_a_violation_named_with_time_and_depth(
    zone: NoFlyZone,
) -> None:
    track = _line(300.0, 700.0, 0.0)  # at x = 460 (circle) / 480 (block) at 16 s / 18 s
    fs = flown_safety(_open_sky(), {1: track}, zones=[ZoneWindow(zone, since_s=10.0)])
    assert not fs.ok
    (msg,) = fs.violations
    t_in = (500.0 - 40.0 - 300.0) / 10.0 if zone.is_circle else (480.0 - 300.0) / 10.0
    assert f"entered no-fly zone '{zone.name}' at {t_in:.1f} s" in msg
    assert "40.00 m deep" in msg if zone.is_circle else "20.00 m deep" in msg  # its middle
    assert "in force since 10.0 s" in msg
    (zp,) = fs.zone_passes
    assert not zp.inside_at_activation and zp.entries[0][0] == pytest.approx(t_in, abs=1e-9)
    assert fs.runtime_zone_clearance_m[1] < 0 and fs.runtime_zone_nearest[1] == zone.name
    assert fs.as_dict()["zones_in_force"] == [{"zone": zone.name, "since_s": 10.0, "until_s": None}]


def test_crossing_the_area_before_it_took_effect_or_after_it_was_removed_is_fine() -> None:
    track = _line(300.0, 700.0, 0.0)  # in the area from 16 s to 24 s
    m = _open_sky()
    for w in (ZoneWindow(FIRE, since_s=30.0), ZoneWindow(FIRE, since_s=2.0, until_s=12.0)):
        fs = flown_safety(m, {1: track}, zones=[w])
        assert fs.ok, fs.violations
        # the clearance is that of the window: 60 m past it from 30 s, 40 m before it to 12 s
        expected = 60.0 if w.since_s == 30.0 else 500.0 - 40.0 - 420.0
        assert fs.runtime_zone_clearance_m[1] == pytest.approx(expected, abs=1e-6)
    # one second more in force and it is an entry
    fs = flown_safety(m, {1: track}, zones=[ZoneWindow(FIRE, since_s=2.0, until_s=17.0)])
    assert not fs.ok and "at 16.0 s, 10.00 m deep" in fs.violations[0]


def test_inside_when_it_appears_and_leaving_is_fine_coming_back_is_not() -> None:
    m = _open_sky()
    # the zone appears at 20 s with the vehicle 20 m inside it; it brakes 5 m deeper, then
    # flies out by the nearest way (back west, out at x = 460 m at 24 s) and on
    inside = [(20.5, 483.0, 0.0, 50.0), (21.0, 485.0, 0.0, 50.0), (21.5, 484.0, 0.0, 50.0)]
    track = _line(300.0, 480.0, 2.0) + inside + _line(480.0, 440.0, 22.0)
    fs = flown_safety(m, {1: track}, zones=[ZoneWindow(FIRE, since_s=20.0)])
    assert fs.ok, fs.violations
    (zp,) = fs.zone_passes
    assert zp.inside_at_activation and zp.left_at_s == pytest.approx(24.0, abs=1e-6)
    assert zp.depth_at_activation_m == pytest.approx(20.0, abs=1e-6)
    assert zp.excused_depth_m == pytest.approx(25.0, abs=1e-6)
    assert fs.as_dict()["inside_at_activation"] == {"1": ["fire"]}
    # ... and back in after leaving: a violation, said so
    back = track + _line(440.0, 470.0, track[-1][0] + 1.0)
    fs = flown_safety(m, {1: back}, zones=[ZoneWindow(FIRE, since_s=20.0)])
    assert not fs.ok and "'fire' again after leaving it at 29.0 s, 10.00 m deep" in fs.violations[0]
    # the same track with the zone in force before the vehicle got there: an entry at 18 s
    fs = flown_safety(m, {1: track}, zones=[ZoneWindow(FIRE, since_s=5.0)])
    assert not fs.ok and "at 18.0 s, 25.00 m deep" in fs.violations[0]


@pytest.mark.parametrize("zone", [FIRE, BLOCK], ids=["circle", "polygon"])
def test_a_chord_through_a_zone_between_two_samples_outside_it_is_an_entry(
    zone: NoFlyZone,
) -> None:
    # two samples 1 s apart, both outside the zone: their chord cuts into it (the circle's rim
    # 0.5 m deep over 12.6 m; the block's north-east corner 2 m deep)
    if zone.is_circle:
        a, b, depth = (492.5, 39.5, 50.0), (507.5, 39.5, 50.0), 0.5
    else:
        a, b, depth = (512.0, 34.0, 50.0), (524.0, 22.0, 50.0), 2.0
    for p in (np.array(a), np.array(b)):
        if zone.is_circle:
            assert exact.point_cylinder_m(p, FIRE.center_m, 40.0, 0.0, 200.0) > 0
        else:
            assert exact.segment_prism_m(p, p, zone.outline_m(), 0.0, 200.0) > 0
    track = [(10.0, *a), (11.0, *b)]
    fs = flown_safety(_open_sky(), {1: track}, zones=[ZoneWindow(zone, since_s=5.0)])
    assert not fs.ok and f"entered no-fly zone '{zone.name}'" in fs.violations[0], fs.violations
    assert not fs.unobserved
    assert fs.zone_passes[0].entries[0][1] == pytest.approx(depth, abs=1e-6)


def test_without_a_timeline_the_missions_own_zones_count_throughout() -> None:
    m = _open_sky()
    m = replace(m, world=replace(m.world, no_fly_zones=(FIRE,)))
    fs = flown_safety(m, {1: _line(300.0, 700.0, 0.0)})
    assert not fs.ok and "(a mission zone)" in fs.violations[0]
    assert fs.runtime_zone_clearance_m == {}  # none appeared in flight


def test_the_zone_history_survives_the_journal_and_old_journals_read() -> None:
    t = Team([FIRE])
    t.start(Plan((), 10.0, 50.0, 50.0, "ecm-pio", 1, 1, {}))
    t.add_zone(BLOCK, 12.5)
    t.remove_zone("block", 30.0)
    t.add_zone(BLOCK, 40.0)  # the name again: a second window
    text = json.dumps(t.to_json())
    again, dropped = Team.from_json(json.loads(text), [])
    assert dropped == []
    hist = [(z.name, a, b) for z, a, b in again.zone_history()]
    assert hist == [("fire", -1.0, np.inf), ("block", 12.5, 30.0), ("block", 40.0, np.inf)]
    old = json.loads(text)
    del old["removed_zones"]  # a state.json written before the history was kept
    again, dropped = Team.from_json(old, [])
    assert dropped == [] and [(z.name, a) for z, a, _ in again.zone_history()] == [
        ("fire", -1.0),
        ("block", 40.0),
    ]


def test_the_verdict_counts_the_daemons_zones_and_its_sampled_flags(tmp_path: Path) -> None:
    from gcs_planner.daemon.orchestrator import DaemonConfig, Orchestrator
    from gcs_planner.daemon.verdict import flown_verdict

    m = _open_sky()
    cfg = DaemonConfig(links=[], api_port=None, state_dir=tmp_path, planner="thread")
    orch = Orchestrator(m, cfg)
    orch.team.start(Plan((), 10.0, 50.0, 50.0, "ecm-pio", 1, 1, {}))
    orch.team.add_zone(FIRE, 10.0)  # the API's or the schedule's zone, at 10 s
    orch.trajectories[1] = _line(300.0, 400.0, 0.0)  # never near it
    assert flown_verdict(orch).ok
    orch.trajectories[1] = _line(300.0, 700.0, 0.0)  # through it at 16 s
    fs = flown_verdict(orch)
    assert not fs.ok and "at 16.0 s, 40.00 m deep" in fs.violations[0]
    # the daemon's own sampled test saw it inside a zone the recorded track misses: unsafe
    orch.trajectories[1] = _line(300.0, 400.0, 0.0)
    orch.vehicles[1].zones_entered = {"fire"}
    fs = flown_verdict(orch)
    assert not fs.ok and "seen inside no-fly zone 'fire'" in fs.violations[0]
