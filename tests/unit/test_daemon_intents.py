"""The journal cannot lie (virtual time, no vehicles): the orchestrator's own intent bookkeeping
(zone accepted, replan started, finished; launch sent) with the disk failing from any write on and
the daemon killed after any step. After the restart, every zone the API accepted (202) is in force
or pending (completed on restart), no invalid state comes back, and a sent launch is never sent
again; a failed write never raises into the daemon, it refuses the operation (503) instead."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs_planner.daemon.api import HttpError
from gcs_planner.daemon.config import DaemonConfig, DaemonEvent
from gcs_planner.daemon.orchestrator import Orchestrator
from gcs_planner.mission import load
from gcs_planner.planning.result import Plan, VehiclePlan
from gcs_planner.supervisor import vehicle_mission as vm
from gcs_planner.supervisor.breach import BreachKind
from gcs_planner.world.model import NoFlyZone

MISSION = load(Path(__file__).resolve().parents[2] / "missions" / "small.yaml")


def _straight_plan() -> Plan:
    """Start -> goal for every vehicle: the bookkeeping under test never looks at the paths."""
    vps = []
    for v in MISSION.vehicles:
        wp = np.array([v.start_m, v.goal_m], dtype=float)
        n = float(np.linalg.norm(wp[1] - wp[0]))
        vps.append(VehiclePlan(v.name, v.sysid, wp, n, 8.0, True, 1.0, 20.0, wp, wp))
    return Plan(tuple(vps), 100.0, 50.0, 50.0, "ecm-pio", 1, 1, {})


PLAN = _straight_plan()


def _orch(state: Path) -> Orchestrator:
    cfg = DaemonConfig(links=[], api_port=None, state_dir=state, plan=PLAN, planner="thread")
    return Orchestrator(MISSION, cfg)


def _fresh(state: Path) -> Orchestrator:
    o = _orch(state)
    o.team.start(PLAN)
    assert o.save()
    return o


def _zone(i: int) -> NoFlyZone:
    return NoFlyZone(f"z{i}", center_m=np.array([300.0 + 50 * i, 300.0]), radius_m=20.0)


# an operation script: accept zone i, start its replan, finish it; launch
Step = tuple[str, int]


def _script(n_zones: int, launch_at: int) -> list[Step]:
    out: list[Step] = []
    for i in range(n_zones):
        out += [("accept", i), ("begin", i), ("finish", i)]
    out.insert(min(launch_at, len(out)), ("launch", 0))
    return out


def _play(
    state: Path, steps: list[Step], failing: set[int], kill_after: int
) -> tuple[set[str], bool]:
    """Run ``steps`` until ``kill_after`` with the journal writes numbered in ``failing`` failing
    (a full disk, a vanished directory; it may recover); return (names of zones answered 202,
    whether the launch was sent)."""
    o = _fresh(state)
    o.journal.fail_at = failing
    accepted: dict[int, DaemonEvent] = {}
    launched = False

    async def run() -> None:
        nonlocal launched
        for k, (op, i) in enumerate(steps):
            if k >= kill_after:
                return  # kill -9: nothing after this point happens
            if op == "accept":
                try:
                    o.submit_zone(_zone(i))
                except HttpError as exc:
                    assert exc.status == 503 and "journal" in str(exc)
                    continue
                accepted[i] = o._events.get_nowait()
            elif op == "begin" and i in accepted:
                o._begin_zone(_zone(i))
            elif op == "finish" and i in accepted:
                o._finish_event(accepted[i], {"affected": []})
            elif op == "launch":
                # what _main does: the intent first, and no launch if it cannot be recorded
                o.team.launching()
                if o.save():
                    launched = True

    asyncio.run(run())
    return {f"z{i}" for i in accepted}, launched


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    database=None,
)
@given(
    n_zones=st.integers(1, 3),
    launch_at=st.integers(0, 9),
    failing=st.one_of(
        st.integers(2, 14).map(lambda k: set(range(k, 100))),  # full from write k on
        st.sets(st.integers(2, 20)),  # failing now and then
    ),
    kill_after=st.integers(0, 12),
)
def test_a_restart_after_any_failure_and_any_kill_loses_nothing_and_repeats_no_launch(
    tmp_path_factory: pytest.TempPathFactory,
    n_zones: int,
    launch_at: int,
    failing: set[int],
    kill_after: int,
) -> None:
    state = tmp_path_factory.mktemp("state")
    steps = _script(n_zones, launch_at)
    accepted, launched = _play(state, steps, failing, kill_after)
    again = _orch(state)
    assert again.restore()  # the snapshot written at start survives any later failure
    in_force = {z.name for z, _ in again.team.zones}
    pending = {p.zone.name for p in again.team.pending if p.zone is not None}
    assert accepted <= in_force | pending, (accepted, in_force, pending)
    assert not (in_force | pending) - accepted - {z.name for z in MISSION.world.no_fly_zones}
    if launched:
        assert again.team.launch_sent  # so _launch_would_repeat() holds the team back
    # and what it brings back is what the API would accept
    again.requeue_pending()
    assert {ev.zone.name for ev in _drain(again)} == pending


def _drain(o: Orchestrator) -> list[DaemonEvent]:
    out = []
    while not o._events.empty():
        out.append(o._events.get_nowait())
    return out


def test_every_write_failing_is_refused_not_raised(tmp_path: Path) -> None:
    o = _fresh(tmp_path)
    o.journal.fail_at = set(range(0, 10_000))
    with pytest.raises(HttpError, match="journal cannot be written"):
        o.submit_zone(_zone(1))
    assert not o.team.pending and o.journal_error and "No space left" in o.journal_error
    assert o.status()["journal"]["ok"] is False
    o.journal.fail_at = set()
    o.submit_zone(_zone(1))  # recovered: taken again
    assert o.journal_error is None and [p.zone.name for p in o.team.pending if p.zone] == ["z1"]


# a script of the daemon's own replans and the operator's holds: a vehicle breaches one of our
# zones (the daemon journals the replan it starts), the operator asks for a replan, a replan holds
# its vehicles and is finished, the operator holds or resumes one vehicle
Op = tuple[str, int]
OPS = st.one_of(
    st.tuples(st.just("breach"), st.sampled_from([1, 2, 3])),
    st.tuples(st.just("replan"), st.just(0)),
    st.tuples(st.just("begin"), st.integers(0, 5)),
    st.tuples(st.just("finish"), st.integers(0, 5)),
    st.tuples(st.just("hold"), st.sampled_from([1, 2, 3])),
    st.tuples(st.just("resume"), st.sampled_from([1, 2, 3])),
)


@settings(
    max_examples=80,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    database=None,
)
@given(
    ops=st.lists(OPS, min_size=1, max_size=12),
    failing=st.one_of(
        st.just(set()),
        st.integers(2, 14).map(lambda k: set(range(k, 100))),
        st.sets(st.integers(2, 20)),
    ),
    kill_after=st.integers(0, 12),
)
def test_a_restart_after_any_kill_redoes_every_started_replan_and_keeps_operator_holds(
    tmp_path_factory: pytest.TempPathFactory,
    ops: list[Op],
    failing: set[int],
    kill_after: int,
) -> None:
    """Kill -9 after any step: every breach or operator replan whose intent reached the disk is
    redone after the restart unless it finished (none is silently dropped, none invented); a
    vehicle a started replan held is still held; the operator's holds are those the last write
    that reached the disk knew (a hold or resume goes ahead when the disk is full: a hold is the
    safe side, and a resume the disk missed comes back as a hold)."""
    state = tmp_path_factory.mktemp("state")
    o = _fresh(state)
    o.journal.fail_at = failing
    for vc in o.vehicles.values():  # a launched team in flight, past its first uploads
        vc.mission_state.handle(vm.Resumed(0.0))
        vc.mission_state.handle(vm.Syncing(0.0))
    started: list[DaemonEvent] = []  # replans started, in order
    durable: set[str] = set()  # their ids whose intent was journalled
    finished: set[str] = set()
    held_by: dict[str, int] = {}  # replan id -> the vehicle it held (breach replans)
    hold_on_disk: set[str] = set()  # those whose hold a later successful write carried
    op_held: set[int] = set()  # the operator's holds as the last successful write saw them

    async def run() -> None:
        nonlocal op_held
        for k, (op, x) in enumerate(ops):
            if k >= kill_after:
                return  # kill -9
            if op == "breach":  # reported to its supervisor, as telemetry does
                cmds = o._feed(o.vehicles[x], vm.BreachReported(0.0, BreachKind.OWN_ZONE))
                if not any(isinstance(c, vm.ReplanBreach) for c in cmds):
                    continue  # one already pending for it
                started.append(o._events.get_nowait())
                if o.journal_error is None:
                    durable.add(str(started[-1].id))
            elif op == "replan":
                try:
                    o.submit_replan()
                except HttpError as exc:
                    assert exc.status == 503 and "journal" in str(exc)
                    continue
                started.append(o._events.get_nowait())
                durable.add(str(started[-1].id))
            elif op == "begin" and x < len(started) and started[x].sysid is not None:
                # what _replan does first: hold the vehicle, then journal the new missions
                ev = started[x]
                o.vehicles[ev.sysid].held = True  # type: ignore[index]
                held_by[str(ev.id)] = ev.sysid  # type: ignore[assignment]
                o.save()
            elif op == "finish" and x < len(started) and str(started[x].id) not in finished:
                ev = started[x]
                if ev.sysid is not None:  # what the breach handler says when it is done
                    o.vehicles[ev.sysid].mission_state.handle(vm.BreachHandled(0.0))
                o._finish_event(ev, {"affected": []})
                finished.add(str(ev.id))
            elif op in ("hold", "resume"):
                submit = o.submit_hold if op == "hold" else o.submit_resume
                event_id = submit(x)
                await o.wait_event(event_id)  # no link: nothing is sent, nothing hangs
            if o.journal_error is None:  # the last write succeeded: the disk has what is held
                hold_on_disk.update(held_by)
                op_held = set(o.team.operator_held)

    asyncio.run(run())
    again = _orch(state)
    assert again.restore()
    redone = {p.id: p for p in again.team.pending}
    # none silently dropped, none invented
    assert durable - finished <= set(redone), (durable, finished, redone)
    assert set(redone) <= {str(ev.id) for ev in started}
    for ev in started:
        p = redone.get(str(ev.id))
        if p is None:
            continue
        assert p.kind == ev.kind and p.sysid == ev.sysid
        assert p.reason  # why it was started: which vehicle breached, or the operator
    # held by a started replan that is redone after the restart: still held (never resumed on
    # the mission the breach interrupted); where no write after the hold reached the disk, the
    # redone replan holds it again from its mode (not modelled here)
    for rid, sysid in held_by.items():
        if rid in redone and rid in hold_on_disk:
            assert again.vehicles[sysid].held, (rid, sysid)
    assert again.team.operator_held == op_held
    assert all(again.vehicles[s].held for s in op_held)
    # and the restart queues each again, with its vehicle
    again.requeue_pending()
    assert [(e.kind, e.sysid, e.id) for e in _drain(again)] == [
        (p.kind, p.sysid, p.id) for p in again.team.pending
    ]
