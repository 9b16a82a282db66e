"""A replan that failed is never left alone (supervisor.replan_retry, virtual time; and the
daemon's bookkeeping of it without vehicles): retried on a backoff, at once when the zones
change, journalled so that a restarted daemon retries it too, given up on loudly after a few
attempts (the vehicle is stranded: ``--exit-when-done`` ends and says which and why), and a
vehicle whose goal a zone covers is never sent to the planner (no path can end in a zone)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.daemon.config import DaemonConfig, DaemonEvent
from gcs_planner.daemon.orchestrator import Orchestrator
from gcs_planner.mission import load
from gcs_planner.planning.result import Plan, VehiclePlan
from gcs_planner.supervisor.replan_retry import FailedReplans, RetrySchedule, relaxed
from gcs_planner.supervisor.zone_exit import goal_blocked
from gcs_planner.world.model import NoFlyZone

MISSION = load(Path(__file__).resolve().parents[2] / "missions" / "small.yaml")


def test_backoff_doubles_to_its_cap_and_strands_after_three() -> None:
    fr = FailedReplans(RetrySchedule(first_s=5, factor=2, max_s=60, stranded_after=3))
    t = 100.0
    f = fr.failed("7", "add_no_fly_zone", [3], "goal in zone", t)
    assert f.due_s == t + 5 and not fr.due(t + 4.9) and fr.due(t + 5) == [f]
    assert fr.stranded() == {} and fr.waiting() == {3}
    fr.taken("7")
    assert fr.due(t + 1000) == []  # not twice while an attempt runs
    f = fr.failed("7", "add_no_fly_zone", [3], "goal in zone", t + 5)
    assert f.attempts == 2 and f.due_s == t + 5 + 10 and fr.stranded() == {}
    f = fr.failed("7", "add_no_fly_zone", [3], "goal in zone", t + 15)
    assert f.attempts == 3 and fr.stranded() == {3: "goal in zone"}
    for _ in range(4, 10):
        f = fr.failed("7", "add_no_fly_zone", [3], "goal in zone", t)
    assert f.due_s == t + 60  # capped
    assert fr.succeeded("7") is not None and fr.stranded() == {} and not fr.waiting()


def test_a_zone_change_makes_every_failure_due_now_even_one_whose_attempt_runs() -> None:
    fr = FailedReplans()
    fr.failed("a", "add_no_fly_zone", [1], "x", 0.0)
    fr.failed("b", "fence_breach", [2], "y", 0.0)
    fr.taken("b")
    fr.zones_changed(1.0)
    assert [f.id for f in fr.due(1.0)] == ["a"]  # b is being tried
    # b's attempt started before the change: its failure is due again at once, not backed off
    assert fr.failed("b", "fence_breach", [2], "y", 2.0).due_s == 2.0


def test_an_arrived_vehicle_is_forgotten_and_a_journalled_failure_comes_back_due_now() -> None:
    fr = FailedReplans()
    fr.failed("a", "add_no_fly_zone", [1, 2], "x", 0.0)
    fr.forget_vehicle(1)
    assert fr.waiting() == {2}
    fr.forget_vehicle(2)
    assert not fr.failures
    f = fr.failed("c", "add_no_fly_zone", [3], "z", 0.0, attempts=4)
    again = FailedReplans()
    g = again.restored(f.to_json(), 50.0)
    assert (g.attempts, g.sysids, g.due_s, g.reason) == (4, (3,), 50.0, "z")
    assert again.stranded() == {3: "z"}


@settings(max_examples=200, deadline=None, database=None)
@given(
    ops=st.lists(
        st.tuples(
            st.sampled_from(["fail", "take", "zones", "succeed", "arrive"]), st.integers(0, 2)
        ),
        max_size=30,
    )
)
def test_a_failure_never_vanishes_unless_it_succeeded_or_its_vehicles_arrived(
    ops: list[tuple[str, int]],
) -> None:
    """Any interleaving (duplicated, reordered calls): a vehicle held by a failure is waiting
    until that failure succeeds or it arrives; due() never returns a running attempt; a
    journalled failure restores the same vehicles and attempts."""
    fr = FailedReplans()
    t = 0.0
    owner: dict[int, set[str]] = {}
    arrived: set[int] = set()
    for op, i in ops:
        t += 1.0
        fid = f"f{i}"
        if op == "fail" and i not in arrived:
            fr.failed(fid, "add_no_fly_zone", [i], "why", t)
            owner.setdefault(i, set()).add(fid)
        elif op == "take":
            fr.taken(fid)
        elif op == "zones":
            fr.zones_changed(t)
        elif op == "succeed":
            fr.succeeded(fid)
            for s in owner:
                owner[s].discard(fid)
        elif op == "arrive":
            fr.forget_vehicle(i)
            arrived.add(i)
            owner.pop(i, None)
        assert all(not f.running for f in fr.due(t + 1e9))
        assert fr.waiting() == {s for s, ids in owner.items() if ids}
    again = FailedReplans()
    for f in fr.failures.values():
        again.restored(f.to_json(), t)
    assert again.waiting() == fr.waiting()
    assert {k: f.attempts for k, f in again.failures.items()} == {
        k: f.attempts for k, f in fr.failures.items()
    }


def test_a_goal_inside_a_zone_or_its_margin_is_blocked() -> None:
    z = NoFlyZone("k", center_m=np.array([1000.0, 950.0]), radius_m=25.0)
    assert goal_blocked(z, np.array([1000.0, 950.0, 40.0]), 5.0)
    assert goal_blocked(z, np.array([1028.0, 950.0, 40.0]), 5.0)  # in the margin
    assert not goal_blocked(z, np.array([1040.0, 950.0, 40.0]), 5.0)
    high = NoFlyZone("h", center_m=np.array([0.0, 0.0]), radius_m=25.0, floor_m=100, ceiling_m=200)
    assert not goal_blocked(high, np.array([0.0, 0.0, 40.0]), 5.0)  # below its floor


def test_a_retry_searches_harder_never_with_smaller_safety_distances() -> None:
    p = MISSION.planner
    assert relaxed(MISSION, 0) is MISSION
    r1, r5 = relaxed(MISSION, 1).planner, relaxed(MISSION, 5).planner
    assert (r1.pigeons, r1.iterations_geomagnetic) == (2 * p.pigeons, 2 * p.iterations_geomagnetic)
    assert r5.pigeons == 4 * p.pigeons  # capped
    assert (r5.no_fly_margin_m, r5.building_safety_m, r5.separation_m) == (
        p.no_fly_margin_m,
        p.building_safety_m,
        p.separation_m,
    )


def _plan() -> Plan:
    vps = []
    for v in MISSION.vehicles:
        wp = np.array([v.start_m, v.goal_m], dtype=float)
        n = float(np.linalg.norm(wp[1] - wp[0]))
        vps.append(VehiclePlan(v.name, v.sysid, wp, n, 8.0, True, 1.0, 20.0, wp, wp))
    return Plan(tuple(vps), 100.0, 50.0, 50.0, "ecm-pio", 1, 1, {})


def _orch(state: Path) -> Orchestrator:
    cfg = DaemonConfig(links=[], api_port=None, state_dir=state, plan=_plan(), planner="thread")
    o = Orchestrator(MISSION, cfg)
    assert cfg.plan is not None
    o.team.start(cfg.plan)
    return o


def test_the_daemon_journals_a_failed_replan_strands_it_loudly_and_a_restart_retries_it(
    tmp_path: Path,
) -> None:
    """Without vehicles: a replan whose vehicle's goal a zone covers fails (no planner call), is
    journalled, is queued again when due, strands the vehicle after three attempts with a
    ``stranded`` event, and ``--exit-when-done`` then counts the team as done with that
    vehicle reported; a restart brings the failure back, due at once."""
    o = _orch(tmp_path)
    goal = MISSION.vehicles[2].goal_m
    zone = NoFlyZone("on-goal", center_m=np.asarray(goal[:2]), radius_m=25.0)
    o.team.add_zone(zone, 1.0)
    assert o._goals_blocked([1, 2, 3]).keys() == {3}
    ev = DaemonEvent("add_no_fly_zone", zone=zone, id="5")
    for attempt in (1, 2, 3):
        rec = o._replan_failed(ev, zone, [3], o._goals_blocked([3])[3])
        assert rec["retry"]["attempts"] == attempt
        assert rec["retry"]["stranded"] is (attempt == 3)
    assert [e["kind"] for e in o.history] == ["stranded"]
    assert o.vehicles[3].state.startswith("STRANDED") and "on-goal" in o.vehicles[3].state
    for s in (1, 2):
        o.vehicles[s].arrived = True
    assert o._all_done()
    nf = o.not_finished()
    assert [(v["name"], v["stranded"]) for v in nf] == [("uav3", True)]
    assert "on-goal" in nf[0]["reason"] and "goal" in nf[0]["reason"]
    # the journal carries it: a restart retries it at once, the vehicle still held, stranded
    again = _orch(tmp_path)
    assert again.restore()
    assert again.vehicles[3].held and again.team.failed_replans.stranded().keys() == {3}
    again.clock.launch({})
    again.phase = "flying"
    again._queue_due_retries()
    queued = again._events.get_nowait()
    assert (queued.kind, queued.id, queued.source) == ("retry_replan", "5", "retry")
    again._queue_due_retries()
    assert again._events.empty()  # not twice while it runs


def test_a_retry_whose_vehicle_was_refused_its_way_back_is_not_a_success(tmp_path: Path) -> None:
    """A retry whose new mission is on board but whose way back the gate refused is not done:
    the failure stays (the rejoin replans take the vehicle on, and hand it back here when they
    run out: one failure per vehicle, its count going on, so it strands instead of looping); a
    retry that resumes every vehicle ends it, with a ``replan_retry_succeeded`` event."""
    o = _orch(tmp_path)
    o.team.add_zone(NoFlyZone("z", center_m=np.array([500.0, 500.0]), radius_m=20.0), 1.0)
    o.team.failed_replans.failed("9", "add_no_fly_zone", [1, 3], "infeasible", 0.0)
    ev = DaemonEvent("retry_replan", source="retry", id="9")
    o._replan_succeeded(ev, {1, 3}, refused={3})
    assert o.team.failed_replans.waiting() == {3} and "9" in o.team.failed_replans.failures
    for _ in range(4):  # the rejoins ran out, again and again: one failure, stranded once
        while o.team.rejoins(3) < 3:
            o.team.count_rejoin(3)
        o._request_rejoin(o.vehicles[3], "no clear leg")
    assert list(o.team.failed_replans.failures) == [
        "9"
    ] and o.team.failed_replans.stranded().keys() == {3}
    assert [e["kind"] for e in o.history] == ["stranded"]
    o._replan_succeeded(ev, {3}, refused=set())
    assert not o.team.failed_replans.failures
    assert [e["kind"] for e in o.history] == ["stranded", "replan_retry_succeeded"]


def test_the_journal_carries_the_wanted_mission_not_the_superseded_one_on_board(
    tmp_path: Path,
) -> None:
    """A replan journals its new missions before uploading them; until the upload starts the old
    one is still ``vc.mission``. Killed there, the restart must want the new one (kill bench
    point 12: the old one came back, was re-uploaded to a vehicle already flying the new one,
    and flew it 1.7 m from a building)."""
    from gcs_planner.daemon.vehicle import FlownMission

    o = _orch(tmp_path)
    vc = o.vehicles[2]
    old = FlownMission(1, [], np.array([[0.0, 200, 30], [1000, 1000, 40]]), 1, False)
    new = FlownMission(2, [], np.array([[100.0, 250, 40], [1000, 1000, 40]]), 1, True)
    vc.mission, vc.wanted = old, new
    assert o.save()
    again = _orch(tmp_path)
    assert again.restore()
    got = again.vehicles[2].wanted
    assert got is not None and got.rev == 2 and got.in_flight
    assert np.allclose(got.waypoints_m, new.waypoints_m)
    vc.mission = new  # verified on board: the same, and said to be verified
    assert o._snapshot()["vehicles"]["2"]["verified"] is True
