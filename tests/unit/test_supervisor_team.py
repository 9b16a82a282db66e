"""supervisor.team: the team-level state as virtual-time unit tests of the pure object. Intents
opened and closed in sequences with duplication and reordering; a "kill" (to_json -> JSON text ->
from_json) after every step of a replan script leaves the same work pending and, once that work is
redone, the same team as without the kill; the operator's holds survive; the plan's revision only
grows; what the journal reader drops is said in one line each."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.daemon.config import DaemonConfig
from gcs_planner.daemon.events import EventKind
from gcs_planner.daemon.orchestrator import Orchestrator
from gcs_planner.mission import load
from gcs_planner.planning.result import Plan, VehiclePlan
from gcs_planner.supervisor.team import Intent, IntentKind, Team, ZoneNameTaken
from gcs_planner.world.model import NoFlyZone

SYSIDS = (1, 2, 3)


def _plan(arrival_s: float = 100.0, dx: float = 0.0) -> Plan:
    vps = []
    for s in SYSIDS:
        wp = np.array([[dx, 10.0 * s, 0.0], [400.0 + dx, 10.0 * s, 30.0]])
        n = float(np.linalg.norm(wp[1] - wp[0]))
        vps.append(VehiclePlan(f"uav{s}", s, wp, n, 8.0, True, 1.0, 20.0, wp, wp))
    return Plan(tuple(vps), arrival_s, 50.0, 50.0, "ecm-pio", 1, 1, {})


def _zone(i: int) -> NoFlyZone:
    return NoFlyZone(f"z{i}", center_m=np.array([100.0 + 40 * i, 50.0]), radius_m=15.0)


def _kill(t: Team, launched: bool = False) -> Team:
    """What a restart sees: the journal's text of the team, read back."""
    text = json.dumps(t.to_json(launched=launched))
    again, dropped = Team.from_json(json.loads(text), SYSIDS)
    assert dropped == []
    return again


def _pending(t: Team) -> list[dict[str, Any]]:
    return [i.to_json() for i in t.pending]


def _state(t: Team) -> dict[str, Any]:
    """Everything journalled except the plans' numbers (compared by arrival time)."""
    out = t.to_json()
    out["plan"] = out["plan"]["arrival_time_s"]
    out["initial_plan"] = out["initial_plan"]["arrival_time_s"]
    return out


def _team() -> Team:
    t = Team([NoFlyZone("mission-zone", center_m=np.array([0.0, 0.0]), radius_m=5.0)])
    assert t.start(_plan()) == 1
    return t


def test_intent_kinds_are_event_kinds_and_round_trip() -> None:
    assert {k.value for k in IntentKind} <= {k.value for k in EventKind}
    for i in (
        Intent("1", IntentKind.ADD_ZONE, _zone(1)),
        Intent("2", IntentKind.REMOVE_ZONE, _zone(2)),
        Intent("3", IntentKind.FENCE_BREACH, _zone(1), sysid=2, reason="uav2 breached z1"),
        Intent("4", IntentKind.REPLAN, reason="operator"),
        Intent("5", IntentKind.REJOIN, sysid=3, reason="no clear leg"),
    ):
        back = Intent.from_json(json.loads(json.dumps(i.to_json())), SYSIDS)
        assert back.to_json() == i.to_json()
        assert EventKind(back.kind) == back.kind
    with pytest.raises(KeyError):
        Intent("6", IntentKind.ADD_ZONE)  # a zone intent without its zone
    with pytest.raises(KeyError):
        Intent("7", IntentKind.REJOIN)  # a vehicle's intent without the vehicle


# -- intents with duplication and reordering ---------------------------------------------------
IntentOp = tuple[str, int]


@settings(max_examples=150, deadline=None, database=None)
@given(
    st.lists(st.tuples(st.sampled_from(["open", "close", "kill"]), st.integers(0, 5)), max_size=40)
)
def test_intents_opened_and_closed_in_any_order_match_a_model_and_survive_kills(
    ops: list[IntentOp],
) -> None:
    """Opens and closes duplicated and in any order (a close before its open, twice, of an id
    never opened): the open intents are those opened and not closed since, oldest first; an
    open of one already open keeps the first; a kill anywhere changes nothing."""
    t = _team()
    model: dict[str, Intent] = {}
    for op, k in ops:
        i = Intent(str(k), IntentKind.FENCE_BREACH, _zone(k), sysid=1 + k % 3, reason=f"r{k}")
        if op == "open":
            assert t.open(i) is (i.id not in model)
            model.setdefault(i.id, i)
        elif op == "close":
            gone = t.close(i.id)
            assert (gone is not None) is (i.id in model)
            model.pop(i.id, None)
        else:
            t = _kill(t)
        assert [p.id for p in t.pending] == list(model)
        assert _pending(t) == [p.to_json() for p in model.values()]


# -- a replan script, killed after every step ---------------------------------------------------
def _handle(t: Team, intent: Intent, now_s: float) -> None:
    """What the daemon's event worker does with one intent, as far as the team is concerned:
    the zone in force (or gone), a replan's new revision and plan, then the intent closed."""
    if intent.kind is IntentKind.ADD_ZONE:
        assert intent.zone is not None
        t.add_zone(intent.zone, now_s)
    elif intent.kind is IntentKind.REMOVE_ZONE:
        assert intent.zone is not None
        t.remove_zone(intent.zone.name, now_s)
        t.new_fence_revision()
        t.close(intent.id)
        return
    t.new_fence_revision()
    rev = t.new_revision()
    assert t.adopt(_plan(100.0 + rev, dx=rev), now_s) == rev
    t.close(intent.id)


def _drain(t: Team, now_s: float) -> None:
    """A restart: every open intent redone, oldest first (``requeue_pending``)."""
    for intent in t.pending:
        _handle(t, intent, now_s)
    assert not t.pending


Script = list[tuple[str, int]]
SCRIPT_OPS = st.one_of(
    st.tuples(st.just("zone"), st.integers(0, 4)),  # the API accepts zone i
    st.tuples(st.just("unzone"), st.integers(0, 4)),  # the API removes zone i
    st.tuples(st.just("breach"), st.sampled_from(SYSIDS)),
    st.tuples(st.just("replan"), st.just(0)),  # the operator's
    st.tuples(st.just("rejoin"), st.sampled_from(SYSIDS)),
    st.tuples(st.just("handle"), st.just(0)),  # the worker finishes the oldest one
    st.tuples(st.just("handle"), st.just(1)),  # ... or the newest (another order)
    st.tuples(st.just("hold"), st.sampled_from([0, *SYSIDS])),  # 0: the team
    st.tuples(st.just("release"), st.sampled_from([0, *SYSIDS])),
)


def _step(t: Team, op: str, x: int, k: int) -> None:
    now_s = 10.0 * k
    ids = f"e{k}"
    if op == "zone":
        try:
            t.check_new_zone(_zone(x))
        except ZoneNameTaken:
            return
        t.open(Intent(ids, IntentKind.ADD_ZONE, _zone(x)))
    elif op == "unzone":
        z = t.zone(f"z{x}")
        if z is not None:
            t.open(Intent(ids, IntentKind.REMOVE_ZONE, z))
    elif op == "breach":
        t.open(Intent(ids, IntentKind.FENCE_BREACH, t.latest_zone(), sysid=x, reason="breach"))
    elif op == "replan":
        t.open(Intent(ids, IntentKind.REPLAN, reason="operator"))
    elif op == "rejoin":
        t.open(Intent(ids, IntentKind.REJOIN, sysid=x, reason="refused"))
        t.count_rejoin(x)
    elif op == "handle" and t.pending:
        _handle(t, t.pending[-x], now_s)
    elif op == "hold":
        t.hold(SYSIDS if x == 0 else [x], team=x == 0)
    elif op == "release":
        t.release(SYSIDS if x == 0 else [x])


@settings(max_examples=120, deadline=None, database=None)
@given(st.lists(SCRIPT_OPS, min_size=1, max_size=14))
def test_a_kill_after_any_step_leaves_the_same_work_pending_and_redoing_it_the_same_team(
    script: Script,
) -> None:
    """After every step of a script of zones, breaches, operator replans, rejoins and holds: the
    team read back from the journal has the same intents pending, the same zones (with their
    times), holds, launch and revisions; redoing its pending work gives the same team as
    redoing it without the kill; the revision never went back, whatever happened."""
    t = _team()
    t.launching()
    last_rev, last_fence = t.plan_rev, t.fence_rev
    for k, (op, x) in enumerate(script):
        _step(t, op, x, k)
        assert t.plan_rev >= last_rev and t.fence_rev >= last_fence
        last_rev, last_fence = t.plan_rev, t.fence_rev
        again = _kill(t)
        assert _pending(again) == _pending(t)
        assert _state(again) == _state(t)
        assert again.operator_held == t.operator_held and again.team_held == t.team_held
        assert again.launch_sent
        # the restart redoes the pending work; the uninterrupted daemon would have done the same
        alive = copy.deepcopy(t)  # the same daemon, not killed, finishing that work
        _drain(again, 1000.0)
        _drain(alive, 1000.0)
        assert _state(again) == _state(alive)
        assert again.plan_rev >= t.plan_rev
    # rejoin counts are not journalled: a restarted daemon counts afresh
    assert all(_kill(t).rejoins(s) == 0 for s in SYSIDS)


def test_zone_names_taken_count_accepted_zones_not_yet_in_force() -> None:
    t = _team()
    t.open(Intent("1", IntentKind.ADD_ZONE, _zone(1)))
    with pytest.raises(ZoneNameTaken, match="a zone named 'z1' exists"):
        t.check_new_zone(_zone(1))
    with pytest.raises(ZoneNameTaken):
        t.check_new_zone(NoFlyZone("mission-zone", center_m=np.zeros(2), radius_m=1.0))
    assert t.next_zone_name() == "zone-3"  # two names taken
    assert t.add_zone(_zone(1), 5.0) and not t.add_zone(_zone(1), 6.0)  # completing it again
    assert [(z.name, s) for z, s in t.zones] == [("mission-zone", -1.0), ("z1", 5.0)]
    assert t.remove_zone("z1", 9.0) is not None and t.remove_zone("z1", 9.5) is None
    assert t.latest_zone() is not None and t.latest_zone().name == "mission-zone"  # type: ignore[union-attr]


def test_holds_survive_a_restart_and_only_a_release_ends_them() -> None:
    t = _team()
    t.hold([2], team=False)
    assert not t.may_resume(2) and t.may_resume(1)
    t = _kill(t)
    assert t.operator_held == {2} and not t.team_held
    t.hold(SYSIDS, team=True)
    t = _kill(t)
    assert t.team_held and not any(t.may_resume(s) for s in SYSIDS)
    t.release([1])  # one vehicle resumed: the team as a whole is no longer held
    t = _kill(t)
    assert not t.team_held and t.operator_held == {2, 3} and t.may_resume(1)
    t.release(SYSIDS)
    assert _kill(t).operator_held == frozenset()


def test_the_revision_only_grows_and_a_restored_team_is_not_started_again() -> None:
    t = Team()
    with pytest.raises(ValueError):
        t.new_revision()  # nothing to revise before the first plan
    with pytest.raises(ValueError):
        t.to_json()
    assert t.start(_plan()) == 1
    revs = [t.new_revision() for _ in range(3)]
    assert revs == [2, 3, 4]
    t.adopt(_plan(130.0), 40.0)
    assert t.planned_arrival_s == 170.0
    again = _kill(t)
    assert again.plan_rev == 4 and again.new_revision() == 5
    assert again.initial_plan is not None and again.initial_plan.arrival_time_s == 100.0
    with pytest.raises(ValueError):
        again.start(_plan())


def test_launch_sent_and_scheduled_events_fire_once_across_a_restart() -> None:
    t = _team()
    assert not _kill(t).launch_sent
    assert _kill(t, launched=True).launch_sent  # a launch adopted counts as sent
    assert t.fire_due([5.0, 20.0, 20.0], 10.0) == [0]
    assert t.fire_due([5.0, 20.0, 20.0], 10.0) == []
    t = _kill(t)
    assert t.fire_due([5.0, 20.0, 20.0], 25.0) == [1, 2]
    assert _kill(t).fired == {0, 1, 2}


def test_the_reader_drops_what_is_invalid_and_says_so_in_one_line_each() -> None:
    t = _team()
    t.hold([3], team=False)
    t.failed_replans.failed("8", "add_no_fly_zone", [3], "infeasible", 0.0)
    st_ = t.to_json()
    st_["zones"].append({"name": "bad", "circle": {"center_m": [0, 0], "radius_m": -4}})
    st_["pending"] += [
        {"id": "1", "kind": "teleport", "zone": None},
        {"id": "2", "kind": "fence_breach", "zone": None, "sysid": 9},
        {"id": "3", "kind": "add_no_fly_zone"},
        {"id": "4", "kind": "replan", "reason": "operator"},  # written before intents were typed
    ]
    st_["operator_held"] += [7, "x"]
    st_["failed_replans"] += [{"id": "9", "kind": "replan", "sysids": [5], "attempts": 1}, {}]
    again, dropped = Team.from_json(st_, SYSIDS)
    assert [p.id for p in again.pending] == ["4"] and again.pending[0].reason == "operator"
    assert [z.name for z, _ in again.zones] == ["mission-zone"]
    assert again.operator_held == {3} and set(again.failed_replans.failures) == {"8"}
    assert again.failed_replans.due(-1e9)  # a restart retries it at once
    assert all("\n" not in d and d.startswith("dropping ") for d in dropped)
    assert [d.split(":")[0] for d in dropped] == [
        "dropping an invalid zone",
        "dropping an invalid pending operation",
        "dropping an invalid pending operation",
        "dropping an invalid pending operation",
        "dropping an operator hold of unknown vehicle 7",
        "dropping an operator hold of unknown vehicle 'x'",
        "dropping failed replan 9 of unknown vehicles [5]",
        "dropping an invalid failed replan",
    ]
    assert "unknown operation 'teleport'" in dropped[1] and "no vehicle 9" in dropped[2]


def test_zones_in_the_old_journal_vocabulary_are_read() -> None:
    st_ = _team().to_json()
    st_["zones"] = [{"name": "old", "center_m": [1.0, 2.0], "radius_m": 30.0, "since_s": 12.5}]
    again, dropped = Team.from_json(st_, SYSIDS)
    assert not dropped
    ((z, since_s),) = again.zones
    assert z.name == "old" and z.radius_m == 30.0 and since_s == 12.5


def test_the_daemon_journal_keeps_the_keys_it_had_and_reads_intents_written_before(
    tmp_path: Path,
) -> None:
    """state.json as the daemon writes it through the team: the same top-level keys as before the
    team supervisor; intents in the dict shape the daemon wrote before they were typed are read
    back and queued again with their vehicle and zone."""
    mission = load(Path(__file__).resolve().parents[2] / "missions" / "small.yaml")
    plan = _plan()  # its vehicles are the mission's (uav1..3, system ids 1..3)
    cfg = DaemonConfig(links=[], api_port=None, state_dir=tmp_path, plan=plan, planner="thread")
    o = Orchestrator(mission, cfg)
    o.team.start(plan)
    assert o.save()
    st_ = json.loads((tmp_path / "state.json").read_text(encoding="utf-8"))
    assert set(st_) == {
        "version",
        "mission",
        "plan",
        "initial_plan",
        "plan_rev",
        "plan_t0_s",
        "fence_rev",
        "zones",
        "removed_zones",  # the zones removed in flight, with their windows (2026-12-17)
        "fired",
        "clock",
        "history",
        "vehicles",
        "pending",
        "launch_sent",
        "team_held",
        "operator_held",
        "next_event",
        "failed_replans",
    }
    z = {
        "name": "zb",
        "floor_m": 0.0,
        "ceiling_m": None,
        "circle": {"center_m": [300.0, 300.0], "radius_m": 20.0},
    }
    st_["pending"] = [  # as _accept, _intend and submit_replan wrote them
        {"id": "1", "kind": "add_no_fly_zone", "zone": z},
        {"id": "2", "kind": "fence_breach", "sysid": 2, "reason": "uav2 breached zb", "zone": z},
        {"id": "3", "kind": "replan", "reason": "operator"},
    ]
    (tmp_path / "state.json").write_text(json.dumps(st_), encoding="utf-8")
    again = Orchestrator(mission, cfg)
    assert again.restore()
    again.requeue_pending()
    queued = []
    while not again._events.empty():
        ev = again._events.get_nowait()
        queued.append((ev.kind, ev.id, ev.sysid, None if ev.zone is None else ev.zone.name))
    assert queued == [
        ("add_no_fly_zone", "1", None, "zb"),
        ("fence_breach", "2", 2, "zb"),
        ("replan", "3", None, None),
    ]
    assert again.vehicles[2].mission_state.breach_pending  # one replan for it, not two
