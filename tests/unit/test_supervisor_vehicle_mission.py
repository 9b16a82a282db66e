"""supervisor.vehicle_mission: reboot, link loss, breach, restart and upload-failure scenarios as
virtual-time unit tests of the pure machine (events in, commands out), with duplicated and
reordered events."""

from __future__ import annotations

import random

import pytest

from gcs_planner.mavlink.retry import RetryPolicy
from gcs_planner.supervisor.breach import BreachKind
from gcs_planner.supervisor.lifecycle import LaunchRefused, Observation, Phase
from gcs_planner.supervisor.vehicle_mission import (
    Arrived,
    BreachHandled,
    BreachReported,
    Discovered,
    ForeignBreach,
    Hold,
    HoldResult,
    LinkBack,
    LinkLost,
    NeedsOperator,
    Observed,
    OperatorConfirmed,
    Rebooted,
    ReplanBreach,
    Resumed,
    Resync,
    ResyncReason,
    RetryUpload,
    Sync,
    Syncing,
    UploadFailed,
    UploadRetrying,
    UploadStarted,
    UploadVerified,
    VehicleMission,
    Wanted,
)

FLYING = Observation(armed=True, on_ground=False, near_goal=False, reached_goal=False)
LANDED_AWAY = Observation(armed=False, on_ground=True, near_goal=False, reached_goal=False)
LANDED_HOME = Observation(armed=False, on_ground=True, near_goal=True, reached_goal=False)


def airborne(serial: int = 1) -> VehicleMission:
    """A vehicle launched with the team, flying its verified mission ``serial``."""
    vm = VehicleMission()
    assert vm.handle(Syncing(0.0)) == []
    assert vm.handle(Discovered(0.0)) == [Resync(ResyncReason.DISCOVERED)]
    vm.handle(Wanted(0.5, serial))
    vm.handle(UploadVerified(1.0, serial))
    vm.lifecycle.launching()
    assert vm.handle(Observed(2.0, FLYING)) == []
    assert vm.lifecycle.phase is Phase.AIRBORNE and vm.verified
    return vm


def test_a_reboot_on_the_ground_needs_the_operator_before_any_launch() -> None:
    vm = airborne()
    out = vm.handle(Rebooted(30.0, on_ground=True))
    assert out == [NeedsOperator(), Resync(ResyncReason.REBOOT)]
    assert vm.sync is Sync.UNKNOWN  # what it holds now is not what was verified
    with pytest.raises(LaunchRefused):
        vm.lifecycle.launching()
    assert vm.handle(Rebooted(31.0, on_ground=True)) == [Resync(ResyncReason.REBOOT)]  # once
    vm.handle(OperatorConfirmed(40.0))
    assert vm.lifecycle.may_launch()


def test_a_reboot_in_the_air_resyncs_and_keeps_it_airborne() -> None:
    vm = airborne()
    assert vm.handle(Rebooted(30.0, on_ground=False)) == [Resync(ResyncReason.REBOOT)]
    assert vm.lifecycle.phase is Phase.AIRBORNE


def test_a_ten_second_link_loss_is_a_loss_not_a_reboot() -> None:
    vm = airborne()
    assert vm.handle(LinkLost(20.0)) == []
    assert vm.handle(LinkLost(20.5)) == []  # reported twice
    assert vm.on_timer(25.0) == []
    out = vm.handle(LinkBack(30.0))
    assert out == [Resync(ResyncReason.BACK)]
    assert vm.handle(LinkBack(30.1)) == []  # a duplicate "back"
    assert vm.losses == 1 and vm.reboots == 0
    assert vm.lifecycle.phase is Phase.AIRBORNE and not vm.lifecycle.may_launch()
    assert vm.verified  # a silence says nothing about what it holds; the resync checks


def test_shuffled_link_events_never_land_relaunch_or_arrive_a_flying_vehicle() -> None:
    rng = random.Random(7)
    for _ in range(200):
        vm = airborne()
        events = []
        t = 3.0
        for _ in range(rng.randint(1, 6)):
            events += [LinkLost(t), LinkBack(t + rng.uniform(1, 15))]
            t += 20
        events += [rng.choice(events) for _ in range(3)]  # duplicates
        rng.shuffle(events)  # and any order
        out = [c for ev in events for c in vm.handle(ev)]
        assert all(c == Resync(ResyncReason.BACK) for c in out), out
        assert len(out) <= sum(isinstance(e, LinkBack) for e in events)
        assert vm.lifecycle.phase is Phase.AIRBORNE and vm.reboots == 0


def test_one_replan_per_breach_of_our_zone_and_foreign_fences_only_reported() -> None:
    vm = airborne()
    assert vm.handle(BreachReported(50.0, BreachKind.OWN_ZONE)) == [ReplanBreach()]
    assert vm.handle(BreachReported(50.1, BreachKind.OWN_ZONE)) == []  # FENCE_STATUS and text
    assert vm.handle(BreachReported(50.2, BreachKind.HOME_CIRCLE)) == [
        ForeignBreach(BreachKind.HOME_CIRCLE)
    ]
    vm.handle(BreachHandled(52.0))
    assert vm.handle(BreachReported(80.0, BreachKind.OWN_ZONE)) == [ReplanBreach()]
    grounded = VehicleMission()
    grounded.handle(Syncing(0.0))
    assert grounded.handle(BreachReported(1.0, BreachKind.OWN_ZONE)) == []  # not launched


def test_a_restart_after_landing_recognises_arrival_and_never_relaunches() -> None:
    vm = VehicleMission()  # a restarted daemon: the journal says launched, not arrived
    vm.handle(Resumed(0.0))
    vm.handle(Syncing(0.0))
    vm.handle(Discovered(0.1))
    assert vm.handle(Observed(0.5, LANDED_HOME)) == [Arrived()]
    assert vm.handle(Observed(0.6, LANDED_HOME)) == []
    assert vm.handle(LinkLost(5.0)) == [] and vm.handle(LinkBack(9.0)) == []  # nothing to resync
    with pytest.raises(LaunchRefused):
        vm.lifecycle.launching()
    away = VehicleMission()
    away.handle(Resumed(0.0))
    assert away.handle(Observed(0.5, LANDED_AWAY)) == [NeedsOperator()]
    assert not away.lifecycle.may_launch()


def test_a_failed_upload_holds_the_vehicle_and_is_retried_on_the_policy_backoff() -> None:
    vm = airborne()
    vm.policy = RetryPolicy(attempts=3, backoff_s=(0.5, 2.0))
    vm.handle(Wanted(10.0, 2))
    assert vm.handle(UploadFailed(11.0, 2, airborne=True, held=False)) == [Hold()]
    assert vm.sync is Sync.FAILED and vm.deadline() == 11.5
    assert vm.on_timer(11.4) == []
    assert vm.on_timer(11.5) == [RetryUpload(2)]
    assert vm.on_timer(11.6) == []  # only once
    assert vm.handle(UploadFailed(12.0, 2, airborne=True, held=True)) == []  # already held
    assert vm.deadline() == 14.0
    vm.handle(LinkLost(13.0))
    assert vm.on_timer(14.0) == []  # unreachable: its return resyncs it
    assert vm.handle(LinkBack(15.0)) == [Resync(ResyncReason.BACK)]
    vm.handle(UploadVerified(16.0, 1))  # a stale verification of the superseded mission
    assert vm.sync is Sync.FAILED
    vm.handle(Wanted(17.0, 3))  # a newer mission supersedes the failing one
    assert vm.handle(UploadFailed(17.5, 2, airborne=True, held=False)) == []
    vm.handle(UploadVerified(18.0, 3))
    assert vm.verified and vm.deadline() is None


def test_nothing_is_resynced_before_the_team_is_uploaded() -> None:
    vm = VehicleMission()
    assert vm.handle(Discovered(0.0)) == []
    vm.handle(LinkLost(5.0))
    assert vm.handle(LinkBack(6.0)) == []  # the team's own uploads come next
    assert vm.handle(Syncing(7.0)) == []
    vm.handle(LinkLost(8.0))
    assert vm.handle(LinkBack(9.0)) == [Resync(ResyncReason.BACK)]


def test_a_truncating_autopilot_is_held_at_the_first_failed_attempt_and_again_until_confirmed() -> (
    None
):
    vm = airborne()
    vm.handle(Wanted(10.0, 2))
    vm.handle(UploadStarted(10.0, 2))
    # PX4 keeps its old mission on a failed upload; on the ground nothing flies it: no hold
    assert vm.handle(UploadRetrying(11.0, 2, airborne=True, held=False, truncated=False)) == []
    assert vm.handle(UploadRetrying(11.0, 2, airborne=False, held=False, truncated=True)) == []
    assert vm.handle(UploadRetrying(11.0, 1, airborne=True, held=False, truncated=True)) == []
    # ArduPilot truncated its mission at MISSION_COUNT: hold now, not ~20 s later
    assert vm.handle(UploadRetrying(11.0, 2, airborne=True, held=False, truncated=True)) == [Hold()]
    # duplicated failures while the order is out: one order at a time
    assert vm.handle(UploadRetrying(12.0, 2, airborne=True, held=False, truncated=True)) == []
    assert vm.handle(UploadFailed(13.0, 2, airborne=True, held=False)) == []
    # the hold was not confirmed (refused or lost): the next failure orders it again
    assert vm.handle(HoldResult(13.5, confirmed=False)) == []
    assert vm.handle(HoldResult(13.5, confirmed=False)) == []  # a duplicate changes nothing
    assert vm.on_timer(20.0) == [RetryUpload(2)]
    assert vm.handle(UploadRetrying(21.0, 2, airborne=True, held=False, truncated=True)) == [Hold()]
    assert vm.handle(HoldResult(21.5, confirmed=True)) == []
    # confirmed: the vehicle is held now, later failures do not order it again
    assert vm.handle(UploadFailed(22.0, 2, airborne=True, held=True)) == []
