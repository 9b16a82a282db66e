"""Transfers timed by the link's round trip (``rtt=``) under loss, duplication and reordering.

Same virtual-time loop and scripted vehicle as test_mavlink_transfer.py. The properties: every
transfer completes with the items intact whatever the vehicle does with a resent item (ArduPilot
refuses it with INVALID_SEQUENCE, PX4 1.x asks again, PX4 1.14 ignores it); driving the link from
the ground is faster in virtual time than waiting for the vehicle's own re-requests; duplicates do
not snowball (each request answered about once); the estimator learns the link's round trip.
"""

from __future__ import annotations

import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from test_mavlink_transfer import VEHICLE, FakeVehicle, Link, make_items, same_items

from gcs_planner.mavlink.codec import Codec
from gcs_planner.mavlink.command import CommandLong
from gcs_planner.mavlink.link_quality import LinkQuality, RttEstimator, SeqLoss
from gcs_planner.mavlink.param import ParamSet
from gcs_planner.mavlink.protocol import Done, Failed, Send
from gcs_planner.mavlink.transfer import MissionDownload, MissionUpload

LATENCY_S = (0.01, 0.03)  # one way: a 20-60 ms round trip


def upload(seed: int, rtt: RttEstimator | None, on_duplicate: str, loss: float, dup: float):  # noqa: ANN201
    items = make_items(40)
    veh = FakeVehicle(on_duplicate=on_duplicate, rerequest_s=1.0, cancel_s=30.0)
    link = Link(random.Random(seed), loss=loss, dup=dup, latency_s=LATENCY_S)
    up = MissionUpload(items, target_system=VEHICLE, rtt=rtt, max_retries=30, stall_timeout_s=30)
    res, t = link.run(up, veh)
    return res, t, veh, link, items


@pytest.mark.parametrize("on_duplicate", ["nack", "request", "ignore"])
@pytest.mark.parametrize("seed", range(4))
def test_rtt_timed_upload_completes_intact_under_loss_dup_reorder(
    on_duplicate: str, seed: int
) -> None:
    rtt = RttEstimator()
    res, t, veh, link, items = upload(seed, rtt, on_duplicate, loss=0.3, dup=0.1)
    assert isinstance(res, Done), res
    assert same_items(veh.stores[0], items)
    assert veh.completed_uploads == 1
    assert rtt.samples > 5 and 0.015 < (rtt.srtt_s or 0) < 0.1  # it learnt a 20-60 ms link
    # no snowball: items sent stay within a small multiple of what loss alone needs
    sent = sum(1 for m in link.sent_by_gcs if m.get_type() == "MISSION_ITEM_INT")
    assert sent < 6 * len(items)


@pytest.mark.parametrize("on_duplicate", ["nack", "request"])
def test_driving_from_the_ground_beats_waiting_for_the_vehicle(on_duplicate: str) -> None:
    """Same seeds, same vehicle (re-requesting every 1 s like ArduPilot): with the RTT estimator
    the upload takes a fraction of the virtual time the fixed 1 s item timer needs."""
    fast = [upload(s, RttEstimator(), on_duplicate, 0.3, 0.0)[1] for s in range(4)]
    slow = [upload(s, None, on_duplicate, 0.3, 0.0)[1] for s in range(4)]
    assert sum(fast) < 0.4 * sum(slow), (fast, slow)


def test_invalid_sequence_after_a_resend_sends_the_next_item() -> None:
    """ArduPilot holds item 1 (its request for 2 was lost); our resend of 1 gets INVALID_SEQUENCE:
    item 2 goes out at once. A refusal of that one goes back to 1 (never two past a request)."""
    rtt = RttEstimator()
    rtt.sample(0.02)
    up = MissionUpload(make_items(5), target_system=VEHICLE, rtt=rtt)
    veh, gcs = Codec(VEHICLE, 1), Codec()

    def rx(msg, now: float) -> list:  # noqa: ANN001
        return up.receive(gcs.decode(veh.encode(msg))[0], now)

    req, ack = mavlink2.MAVLink_mission_request_int_message, mavlink2.MAVLink_mission_ack_message
    up.start(0.0)
    rx(req(255, 190, 0, 0), 0.02)
    rx(req(255, 190, 1, 0), 0.04)
    assert rx(ack(255, 190, 13, 0), 0.05) == []  # not an answer to a resend: a stale duplicate
    ev = up.on_timer(up.deadline() or 0.0)
    assert [e.message.seq for e in ev if isinstance(e, Send)] == [1]
    t = (up.deadline() or 0.0) - 0.01
    ev = rx(ack(255, 190, 13, 0), t)
    assert [e.message.seq for e in ev if isinstance(e, Send)] == [2]
    ev = up.on_timer(up.deadline() or 0.0)  # that one was lost too; resend it
    ev = rx(ack(255, 190, 13, 0), (up.deadline() or 0.0) - 0.01)
    assert [e.message.seq for e in ev if isinstance(e, Send)] == [1]  # back, not on to 3


@pytest.mark.parametrize("seed", range(4))
def test_windowed_download_under_loss_dup_reorder(seed: int) -> None:
    items = make_items(60)
    veh = FakeVehicle()
    veh.stores[0] = items
    rtt = RttEstimator()
    link = Link(random.Random(seed), loss=0.3, dup=0.1, latency_s=LATENCY_S)
    res, t = link.run(MissionDownload(target_system=VEHICLE, rtt=rtt), veh)
    assert isinstance(res, Done) and same_items(res.value.items, items)
    link1 = Link(random.Random(seed), loss=0.3, dup=0.1, latency_s=LATENCY_S)
    res1, t1 = link1.run(MissionDownload(target_system=VEHICLE), veh)
    assert isinstance(res1, Done) and same_items(res1.value.items, items)
    assert t < 0.5 * t1


class ParamVehicle:
    """Answers PARAM_SET and PARAM_REQUEST_READ with PARAM_VALUE (what it holds)."""

    def __init__(self, value: float = 0.0, clamp: float | None = None) -> None:
        self.value = value
        self.clamp = clamp
        self.sets = 0

    def deadline(self) -> None:
        return None

    def on_timer(self, now: float) -> list:
        return []

    def receive(self, msg, now: float) -> list:  # noqa: ANN001
        kind = msg.get_type()
        if kind == "PARAM_SET":
            self.sets += 1
            self.value = msg.param_value if self.clamp is None else min(self.clamp, msg.param_value)
        elif kind != "PARAM_REQUEST_READ":
            return []
        return [mavlink2.MAVLink_param_value_message(b"FENCE_ENABLE", self.value, 9, 1, 0)]


@pytest.mark.parametrize("seed", range(6))
def test_param_set_confirmed_by_value_at_30_percent_loss(seed: int) -> None:
    veh = ParamVehicle()
    link = Link(random.Random(seed), loss=0.3, latency_s=LATENCY_S)
    res, _ = link.run(ParamSet("FENCE_ENABLE", 1.0, target_system=VEHICLE, rtt=RttEstimator()), veh)
    assert res == Done(1.0) and veh.value == 1.0


def test_param_set_lost_echo_is_retried_not_failed() -> None:
    """The FENCE_ENABLE echo lost: a resend (and a read) confirms; nothing is reported failed."""
    ps = ParamSet("FENCE_ENABLE", 1.0, target_system=VEHICLE, rtt=RttEstimator())
    veh, gcs = Codec(VEHICLE, 1), Codec()
    assert [e.message.get_type() for e in ps.start(0.0)] == ["PARAM_SET"]
    ev = ps.on_timer(ps.deadline() or 0.0)  # the echo never came
    assert [e.message.get_type() for e in ev] == ["PARAM_SET", "PARAM_REQUEST_READ"]
    echo = mavlink2.MAVLink_param_value_message(b"FENCE_ENABLE", 1.0, 9, 1, 0)
    assert ps.receive(gcs.decode(veh.encode(echo))[0], 0.6) == [Done(1.0)]


def test_param_set_refused_value_fails_saying_what_the_vehicle_holds() -> None:
    veh = ParamVehicle(clamp=0.0)
    rtt = RttEstimator()
    res, t = Link(random.Random(0)).run(
        ParamSet("FENCE_ENABLE", 1.0, target_system=VEHICLE, rtt=rtt, max_retries=4), veh
    )
    assert isinstance(res, Failed) and "reports 0" in res.reason
    assert veh.sets > 5 and t >= rtt.give_up_s  # quick retries, but never less than 5 s of it


def test_rtt_timed_command_gives_up_only_after_the_silence_budget() -> None:
    """Quick retries must not shorten the time a vehicle has to answer: 5 retries of 40 ms would
    give up after 0.6 s, a 1.8 % chance per command at 30 % loss each way."""
    rtt = RttEstimator()
    rtt.sample(0.001)
    silent = FakeVehicle(silent=True, stream_current=False)
    res, t = Link(random.Random(0)).run(
        CommandLong(176, [1, 3], target_system=VEHICLE, rtt=rtt), silent
    )
    assert isinstance(res, Failed) and rtt.give_up_s <= t < rtt.give_up_s + 1.5


class AckVehicle:
    def deadline(self) -> None:
        return None

    def on_timer(self, now: float) -> list:
        return []

    def receive(self, msg, now: float) -> list:  # noqa: ANN001
        if msg.get_type() != "COMMAND_LONG":
            return []
        return [mavlink2.MAVLink_command_ack_message(msg.command, 0, 0, 0, 255, 190)]


def test_command_retries_on_the_link_round_trip() -> None:
    slow = [Link(random.Random(s), loss=0.3, latency_s=LATENCY_S) for s in range(16)]
    fast = [Link(random.Random(s), loss=0.3, latency_s=LATENCY_S) for s in range(16)]
    t_slow = sum(
        lk.run(CommandLong(176, [1, 3], target_system=VEHICLE), AckVehicle())[1] for lk in slow
    )
    rtt = RttEstimator()
    t_fast = sum(
        lk.run(CommandLong(176, [1, 3], target_system=VEHICLE, rtt=rtt), AckVehicle())[1]
        for lk in fast
    )
    assert rtt.samples >= 2 and t_fast < 0.5 * t_slow, (t_fast, t_slow, rtt.samples)


def test_rtt_estimator_timeouts() -> None:
    r = RttEstimator(min_rto_s=0.04, max_rto_s=1.0)
    assert r.rto_s() == 0.25  # nothing measured yet
    for _ in range(20):
        r.sample(0.1)
    assert r.srtt_s == pytest.approx(0.1, rel=1e-6) and r.rto_s() == pytest.approx(0.1, abs=0.01)
    assert r.rto_s(1) == r.rto_s(4) == r.rto_s()  # random loss is not congestion
    assert r.rto_s(5) == pytest.approx(2 * r.rto_s()) and r.rto_s(20) == 1.0
    r.sample(float("nan"))
    r.sample(-1.0)
    assert r.samples == 20
    for _ in range(50):
        r.sample(0.0001)
    assert r.rto_s() == 0.04  # the floor


def test_seq_loss_counts_gaps_duplicates_and_late_packets() -> None:
    c = SeqLoss()
    for seq in [250, 251, 253, 254, 254, 0, 255, 1]:  # 252 lost, 254 twice, 255 late
        c.observe(seq)
    assert (c.lost, c.duplicates, c.late) == (1, 1, 1)
    rng = random.Random(1)
    c = SeqLoss()
    for seq in range(5000):
        if rng.random() > 0.3:
            c.observe(seq % 256)
    assert c.loss == pytest.approx(0.3, abs=0.1)


def test_link_quality_splits_loss_up_and_down() -> None:
    q = LinkQuality()
    enc = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    dec = mavlink2.MAVLink(None)
    rng = random.Random(2)
    for _ in range(3000):
        frame = mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(enc)
        enc.seq = (enc.seq + 1) % 256
        if rng.random() > 0.2:  # 20 % lost on the way down
            q.observe(dec.decode(bytearray(frame)))
    for _ in range(600):  # pings: 10 % lost up, 20 % down
        q.ping_sent()
        q.ping_result(rng.random() > 0.1 and rng.random() > 0.2, 0.05)
    assert q.loss_down == pytest.approx(0.2, abs=0.08)
    assert q.loss_up == pytest.approx(0.1, abs=0.1)
    d = q.as_dict()
    assert d["rtt_ms"] == pytest.approx(50.0, abs=1.0) and d["pings_answered"] > 300
