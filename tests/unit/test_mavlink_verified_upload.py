"""The one upload-and-verify machine and the one retry policy, in virtual time.

The machine the daemon runs (``VerifiedUpload``, timed by an ``RttEstimator`` as the daemon times
it) against the scripted vehicle of test_mavlink_transfer over the virtual lossy link: missions,
fences and rally points under loss, duplication and reordering; verification by opaque id only
once the vehicle streams it; the retry policy's backoff and budgets as virtual-time deadlines.
"""

from __future__ import annotations

import random
from dataclasses import replace
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from test_mavlink_transfer import FakeVehicle, make_items, same_items
from virtual_link import VEHICLE, Link

from gcs_planner.mavlink.codec import Codec
from gcs_planner.mavlink.command import arm
from gcs_planner.mavlink.link_quality import RttEstimator
from gcs_planner.mavlink.protocol import Done, Failed, Retry, Send
from gcs_planner.mavlink.retry import COMMANDS, Retrying, RetryPolicy, not_ready, transient
from gcs_planner.mavlink.verified_upload import (
    IdProof,
    Stage,
    VerifiedAttempt,
    VerifiedBy,
    VerifiedUpload,
)


def typed_items(n: int, mission_type: int) -> list[Any]:
    items = make_items(n, mission_type)
    if mission_type == 2:  # rally points
        items = [replace(it, command=5100, param1=0.0) for it in items]
    return items


class Recorder:
    """Wraps a machine: remembers when each message was sent and every event it gave."""

    def __init__(self, machine: Any) -> None:
        self.m = machine
        self.sent: list[tuple[float, str]] = []
        self.events: list[Any] = []

    @property
    def finished(self) -> bool:
        return bool(self.m.finished)

    def deadline(self) -> float | None:
        return self.m.deadline()

    def _note(self, events: list[Any], now: float) -> list[Any]:
        for ev in events:
            self.events.append(ev)
            if isinstance(ev, Send):
                self.sent.append((now, ev.message.get_type()))
        return events

    def start(self, now: float) -> list[Any]:
        return self._note(self.m.start(now), now)

    def receive(self, msg: Any, now: float) -> list[Any]:
        return self._note(self.m.receive(msg, now), now)

    def on_timer(self, now: float) -> list[Any]:
        return self._note(self.m.on_timer(now), now)


@pytest.mark.parametrize("mission_type", [0, 1, 2])
def test_rtt_timed_verified_upload_survives_loss_duplication_and_reordering(
    mission_type: int,
) -> None:
    items = typed_items(15 if mission_type == 0 else 6, mission_type)
    for seed in range(12):
        veh = FakeVehicle(frame_map=True)
        # latency spread far beyond the send spacing reorders frames both ways
        link = Link(random.Random(900 + seed), loss=0.25, dup=0.15, latency_s=(0.001, 0.3))
        rtt = RttEstimator()
        vu = VerifiedUpload(
            items,
            target_system=VEHICLE,
            autopilot="ardupilot",
            mission_type=mission_type,
            rtt=rtt,
            id_proof=IdProof.DOWNLOAD,
        )
        res, _ = link.run(vu, veh)
        assert isinstance(res, Done), (mission_type, seed, res)
        assert res.value.verified_by is VerifiedBy.DOWNLOAD
        stored = veh.stores[mission_type]
        assert same_items(stored, items)
        assert rtt.samples > 0  # its own exchanges timed the link


def test_failed_verification_is_retried_after_the_policy_backoff_in_virtual_time() -> None:
    veh = FakeVehicle(mangle_z_m=1.0)  # stores every altitude 1 m off: never verifies
    policy = RetryPolicy(attempts=3, backoff_s=(0.5, 2.0))
    rec = Recorder(
        VerifiedUpload(make_items(3), target_system=VEHICLE, autopilot="px4", policy=policy)
    )
    res, _ = Link(random.Random(0)).run(rec, veh)
    assert isinstance(res, Failed) and "after 3 attempts" in res.reason and "altitude" in res.reason
    counts = [t for t, kind in rec.sent if kind == "MISSION_COUNT"]
    ends = [t for t, kind in rec.sent if kind == "MISSION_ACK"]  # the download's closing ACK
    assert len(counts) == 3 and len(ends) == 3
    assert counts[1] - ends[0] == pytest.approx(0.5, abs=0.01)
    assert counts[2] - ends[1] == pytest.approx(2.0, abs=0.01)
    retries = [e for e in rec.events if isinstance(e, Retry)]
    assert [r.attempt for r in retries] == [1, 2] and [r.delay_s for r in retries] == [0.5, 2.0]


def test_refusal_is_final_whatever_the_budget() -> None:
    vu = VerifiedUpload(
        make_items(3), target_system=VEHICLE, autopilot="px4", policy=RetryPolicy(attempts=9)
    )
    res, _ = Link(random.Random(0)).run(vu, FakeVehicle(deny=True))
    assert isinstance(res, Failed) and res.result == 14 and vu.uploads_started == 1


def _from_vehicle(msg: Any, **extra: int) -> Any:
    out = Codec().decode(Codec(VEHICLE, 1).encode(msg))[0]
    for k, v in extra.items():
        setattr(out, k, v)
    return out


@pytest.mark.parametrize("mission_type", [0, 1, 2])
def test_stream_proof_waits_for_the_streamed_id_of_its_own_type(mission_type: int) -> None:
    items = typed_items(2, mission_type)
    att = VerifiedAttempt(
        items,
        target_system=VEHICLE,
        autopilot="px4",
        mission_type=mission_type,
        id_proof=IdProof.STREAM,
        id_confirm_s=2.0,
    )
    att.start(0.0)
    for seq in range(2):
        req = mavlink2.MAVLink_mission_request_int_message(255, 190, seq, mission_type)
        att.receive(_from_vehicle(req), 0.1 + seq * 0.01)
    ack = mavlink2.MAVLink_mission_ack_message(255, 190, 0, mission_type)
    assert att.receive(_from_vehicle(ack, opaque_id=77), 0.2) == []
    assert att.stage is Stage.CONFIRM_ID and att.deadline() == pytest.approx(2.2)
    fields = ("mission_id", "fence_id", "rally_points_id")
    cur = mavlink2.MAVLink_mission_current_message(0, 2, 0, 0)
    other = {f: 77 for f in fields if f != fields[mission_type]}
    assert att.receive(_from_vehicle(cur, **other), 0.5) == []  # another type's id: not proof
    stale = {fields[mission_type]: 76}
    assert att.receive(_from_vehicle(cur, **stale), 0.6) == []  # the previous upload's id
    done = att.receive(_from_vehicle(cur, **{fields[mission_type]: 77}), 0.7)
    assert len(done) == 1 and isinstance(done[0], Done)
    assert done[0].value.verified_by is VerifiedBy.OPAQUE_ID and done[0].value.opaque_id == 77


def test_stream_proof_falls_back_to_download_when_the_id_never_comes() -> None:
    att = VerifiedAttempt(
        make_items(1), target_system=VEHICLE, autopilot="px4", id_proof=IdProof.STREAM
    )
    att.start(0.0)
    req = mavlink2.MAVLink_mission_request_int_message(255, 190, 0, 0)
    att.receive(_from_vehicle(req), 0.1)
    ack = mavlink2.MAVLink_mission_ack_message(255, 190, 0, 0)
    att.receive(_from_vehicle(ack, opaque_id=5), 0.2)
    assert att.on_timer(1.0) == []
    out = att.on_timer(2.2)
    assert att.stage is Stage.DOWNLOAD
    assert [e.message.get_type() for e in out if isinstance(e, Send)] == ["MISSION_REQUEST_LIST"]


def test_stream_proof_asks_for_the_id_every_round_trip_until_it_comes() -> None:
    """Timed by the round trip, the id wait asks for MISSION_CURRENT (REQUEST_MESSAGE) at most
    every POLL_MIN_S instead of waiting for a stream report that loss may have eaten; a vehicle
    refusing the request is not asked again (its stream, or the download, decides)."""
    from gcs_planner.mavlink.set_current import POLL_MIN_S

    def waiting() -> VerifiedAttempt:
        att = VerifiedAttempt(
            make_items(1),
            target_system=VEHICLE,
            autopilot="px4",
            id_proof=IdProof.STREAM,
            rtt=RttEstimator(),
        )
        att.start(0.0)
        req = mavlink2.MAVLink_mission_request_int_message(255, 190, 0, 0)
        att.receive(_from_vehicle(req), 0.01)
        ack = mavlink2.MAVLink_mission_ack_message(255, 190, 0, 0)
        assert att.receive(_from_vehicle(ack, opaque_id=9), 0.02) == []
        assert att.stage is Stage.CONFIRM_ID
        return att

    att = waiting()
    t = att.deadline()
    assert t is not None and 0.02 + POLL_MIN_S <= t < 1.0
    out = att.on_timer(t)
    assert [(e.message.command, e.message.param1) for e in out] == [(512, 42.0)]
    cur = mavlink2.MAVLink_mission_current_message(0, 1, 0, 0)
    done = att.receive(_from_vehicle(cur, mission_id=9), t + 0.01)
    assert len(done) == 1 and isinstance(done[0], Done) and att.polls == 1

    att = waiting()
    t = att.deadline()
    assert t is not None and att.on_timer(t)  # asked once
    refused = mavlink2.MAVLink_command_ack_message(512, 3, 0, 0, 255, 190)
    assert att.receive(_from_vehicle(refused), t + 0.01) == []
    assert att.deadline() == pytest.approx(0.02 + att.id_confirm_s)  # no more asking


class ArmingVehicle:
    """Answers COMPONENT_ARM_DISARM with FAILED until ``ready_at_s``, then ACCEPTED."""

    def __init__(self, ready_at_s: float) -> None:
        self.ready_at_s = ready_at_s
        self.asked: list[float] = []

    def deadline(self) -> None:
        return None

    def on_timer(self, now: float) -> list[Any]:
        return []

    def receive(self, msg: Any, now: float) -> list[Any]:
        if msg.get_type() != "COMMAND_LONG" or msg.command != 400:
            return []
        self.asked.append(now)
        result = 0 if now >= self.ready_at_s else 4  # MAV_RESULT_FAILED while not ready
        return [mavlink2.MAVLink_command_ack_message(400, result, 0, 0, 255, 190)]


def test_arming_retries_refusals_with_backoff_until_ready() -> None:
    veh = ArmingVehicle(ready_at_s=5.0)
    policy = RetryPolicy(attempts=None, backoff_s=(1.0, 2.0, 3.0), until_s=60.0)
    m = Retrying(lambda _n: arm(target_system=VEHICLE), policy, retryable=not_ready)
    res, now = Link(random.Random(3), dup=0.3).run(m, veh)
    assert isinstance(res, Done) and now >= 5.0
    first = [t for i, t in enumerate(veh.asked) if i == 0 or t - veh.asked[i - 1] > 0.5]
    gaps = [b - a for a, b in zip(first, first[1:], strict=False)]
    assert gaps[:3] == pytest.approx([1.0, 2.0, 3.0], abs=0.2)  # duplicated ACKs add no attempt
    assert m.attempts == len(first)


def test_arming_gives_up_at_the_time_budget_and_a_refusal_is_final_for_commands() -> None:
    veh = ArmingVehicle(ready_at_s=1e9)
    m = Retrying(lambda _n: arm(target_system=VEHICLE), COMMANDS.until(8.0), retryable=not_ready)
    res, now = Link(random.Random(4)).run(m, veh)
    assert isinstance(res, Failed) and res.result == 4 and "attempts" in res.reason
    assert veh.asked[-1] <= 8.0 and now <= 8.0 + 0.2
    plain = Retrying(lambda _n: arm(target_system=VEHICLE), COMMANDS, retryable=transient)
    res, _ = Link(random.Random(4)).run(plain, ArmingVehicle(ready_at_s=1e9))
    assert isinstance(res, Failed) and plain.attempts == 1  # FAILED is final for other commands


def test_retry_policy_budgets() -> None:
    p = RetryPolicy(attempts=3, backoff_s=(0.5, 1.0))
    assert [p.delay_s(k) for k in (1, 2, 3, 7)] == [0.5, 1.0, 1.0, 1.0]
    assert p.next_attempt_s(1, 10.0) == 10.5 and p.next_attempt_s(3, 10.0) is None
    q = p.until(12.0)
    assert q.next_attempt_s(40, 11.0) == 12.0 and q.next_attempt_s(40, 11.5) is None
    with pytest.raises(ValueError):
        RetryPolicy(attempts=None)
    with pytest.raises(ValueError):
        RetryPolicy(backoff_s=())
