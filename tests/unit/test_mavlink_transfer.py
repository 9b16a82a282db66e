"""Mission transfer state machines driven by a scripted vehicle over a simulated lossy link.

No sockets, no clocks: a virtual-time event loop carries encoded frames between the GCS machine and
a minimal ArduPilot/PX4-like vehicle, with seeded loss, duplication and reordering (random latency).
"""

from __future__ import annotations

import math
import random
from dataclasses import replace
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from virtual_link import VEHICLE, Link

from gcs_planner.mavlink.codec import Codec
from gcs_planner.mavlink.items import MissionItem
from gcs_planner.mavlink.protocol import Done, Failed, Send
from gcs_planner.mavlink.retry import RetryPolicy
from gcs_planner.mavlink.transfer import (
    DownloadResult,
    MissionClear,
    MissionDownload,
    MissionUpload,
    SetCurrent,
)
from gcs_planner.mavlink.verified_upload import VerifiedBy, VerifiedUpload, VerifiedUploadResult


def make_items(n: int, mission_type: int = 0) -> list[MissionItem]:
    out = []
    for i in range(n):
        out.append(
            MissionItem(
                seq=i,
                frame=6 if mission_type == 0 else 0,
                command=16 if mission_type == 0 else 5002,
                current=1 if i == 0 else 0,
                autocontinue=1,
                param1=0.0 if mission_type == 0 else float(n),
                param2=2.0,
                param3=0.0,
                param4=float("nan") if mission_type == 0 else 0.0,
                x=473977420 + 1000 * i,
                y=85455940 - 700 * i,
                z=30.0 + i,
                mission_type=mission_type,
            )
        )
    return out


def same_items(a: list[MissionItem], b: list[MissionItem]) -> bool:
    """Equal up to float32 rounding of params and z (what the wire does)."""
    if len(a) != len(b):
        return False
    for p, q in zip(a, b, strict=True):
        if (p.seq, p.frame, p.command, p.x, p.y, p.mission_type) != (
            q.seq,
            q.frame,
            q.command,
            q.x,
            q.y,
            q.mission_type,
        ):
            return False
        for u, v in zip((*p.params, p.z), (*q.params, q.z), strict=True):
            if not (math.isnan(u) and math.isnan(v)) and abs(u - v) > 1e-4:
                return False
    return True


class FakeVehicle:
    """The vehicle side of the mission protocol, ArduPilot-like by default.

    Upload: requests items in order (legacy MISSION_REQUEST when ``legacy``), re-requests every
    ``rerequest_s``, cancels after ``cancel_s``, answers an out-of-order item with INVALID_SEQUENCE
    (``on_duplicate``: or with its request again, or not at all),
    answers a repeated last item after completion with the ACK again.
    """

    def __init__(
        self,
        *,
        sysid: int = VEHICLE,
        legacy: bool = False,
        rerequest_s: float = 1.0,
        cancel_s: float = 8.0,
        deny: bool = False,
        reject_seq: int | None = None,
        reject_result: int = 1,
        silent: bool = False,
        support_cmd_set_current: bool = True,
        ack_set_current: bool = True,
        ignore_set_current_cmd: bool = False,
        reack_last: bool = True,
        mangle_z_m: float = 0.0,
        stream_current: bool = True,
        frame_map: bool = False,
        on_duplicate: str = "nack",
        request_message: bool | None = None,
    ) -> None:
        self.sysid = sysid
        # REQUEST_MESSAGE(MISSION_CURRENT): None ignores it, True answers, False refuses it
        self.request_message = request_message
        self.on_duplicate = on_duplicate  # nack (ArduPilot), request (PX4 1.x), ignore (PX4 1.14)
        self.legacy = legacy
        self.rerequest_s = rerequest_s
        self.cancel_s = cancel_s
        self.deny = deny
        self.reject_seq = reject_seq
        self.reject_result = reject_result
        self.silent = silent
        self.support_cmd = support_cmd_set_current
        self.ack_set_current = ack_set_current
        self.ignore_set_current_cmd = ignore_set_current_cmd
        self.reack_last = reack_last
        self.mangle_z_m = mangle_z_m
        self.completed_uploads = 0
        self.stream_current = stream_current
        self.frame_map = frame_map
        self.stores: dict[int, list[MissionItem]] = {0: [], 1: [], 2: []}
        self.rx: dict[str, Any] | None = None  # upload in progress
        self.last_done: dict[int, int] = {}  # mission_type -> count of last completed upload
        self.current = 0
        self.next_stream = 0.0
        self.log: list[str] = []
        self.set_current_confirmations: list[int] = []

    def _request(self, seq: int, mtype: int) -> Any:
        cls = (
            mavlink2.MAVLink_mission_request_message
            if self.legacy
            else mavlink2.MAVLink_mission_request_int_message
        )
        return cls(255, 190, seq, mtype)

    def _ack(self, result: int, mtype: int) -> Any:
        return mavlink2.MAVLink_mission_ack_message(255, 190, result, mtype)

    def deadline(self) -> float | None:
        times = []
        if self.rx is not None:
            times.append(self.rx["next"])
        if self.stream_current:
            times.append(self.next_stream)
        return min(times) if times else None

    def on_timer(self, now: float) -> list[Any]:
        out: list[Any] = []
        if self.rx is not None and now >= self.rx["next"]:
            if now - self.rx["started"] > self.cancel_s:
                out.append(self._ack(15, self.rx["type"]))
                self.rx = None
            else:
                self.rx["next"] = now + self.rerequest_s
                out.append(self._request(self.rx["expect"], self.rx["type"]))
        if self.stream_current and now >= self.next_stream:
            self.next_stream = now + 1.0
            out.append(
                mavlink2.MAVLink_mission_current_message(self.current, len(self.stores[0]), 0, 0)
            )
        return out

    def receive(self, msg: Any, now: float) -> list[Any]:
        if self.silent:
            return []
        kind = msg.get_type()
        self.log.append(kind)
        if getattr(msg, "target_system", self.sysid) not in (0, self.sysid):
            return []
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        if kind == "MISSION_COUNT":
            if self.deny:
                return [self._ack(14, mtype)]
            if msg.count == 0:
                self.stores[mtype] = []
                self.rx = None
                return [self._ack(0, mtype)]
            self.rx = dict(
                n=msg.count,
                expect=0,
                items=[],
                type=mtype,
                started=now,
                next=now + self.rerequest_s,
            )
            return [self._request(0, mtype)]
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if self.rx is None or mtype != self.rx["type"]:
                if self.reack_last and self.last_done.get(mtype) == msg.seq + 1:
                    return [self._ack(0, mtype)]  # our ACK was lost: say it again
                return []
            if msg.seq != self.rx["expect"]:
                if self.on_duplicate == "request":
                    return [self._request(self.rx["expect"], mtype)]
                if self.on_duplicate == "ignore":
                    return []
                return [self._ack(13, mtype)]
            if self.reject_seq is not None and msg.seq == self.reject_seq:
                self.rx = None
                return [self._ack(self.reject_result, mtype)]
            got = MissionItem.from_message(msg)
            self.rx["items"].append(replace(got, z=got.z + self.mangle_z_m))
            self.rx["expect"] += 1
            self.rx["started"] = now
            if self.rx["expect"] == self.rx["n"]:
                self.stores[mtype] = self.rx["items"]
                self.last_done[mtype] = self.rx["n"]
                self.completed_uploads += 1
                self.rx = None
                return [self._ack(0, mtype)]
            self.rx["next"] = now + self.rerequest_s
            return [self._request(self.rx["expect"], mtype)]
        if kind == "MISSION_REQUEST_LIST":
            if self.deny or self.rx is not None:
                return [self._ack(14, mtype)]
            return [
                mavlink2.MAVLink_mission_count_message(255, 190, len(self.stores[mtype]), mtype)
            ]
        if kind == "MISSION_REQUEST_INT":
            store = self.stores[mtype]
            if msg.seq >= len(store):
                return []
            it = store[msg.seq]
            if self.frame_map:  # ArduPilot: float frames, frame 2 as 0 with no position, real home
                it = replace(it, frame={6: 3, 5: 0, 11: 10}.get(it.frame, it.frame))
                if it.frame == 2:
                    it = replace(it, frame=0, x=0, y=0, z=0.0)
                if msg.seq == 0 and mtype == 0:
                    it = replace(it, x=it.x + 1234, z=491.5)
            return [it.to_message(255, 190)]
        if kind == "MISSION_CLEAR_ALL":
            if self.deny:
                return [self._ack(14, mtype)]
            self.stores[mtype] = []
            return [self._ack(0, mtype)]
        if kind == "COMMAND_LONG" and msg.command == 224:
            self.set_current_confirmations.append(msg.confirmation)
            if self.ignore_set_current_cmd:
                return []
            if not self.support_cmd:
                return [mavlink2.MAVLink_command_ack_message(224, 3, 0, 0, 255, 190)]
            self.current = int(msg.param1)
            out = (
                [mavlink2.MAVLink_command_ack_message(224, 0, 0, 0, 255, 190)]
                if self.ack_set_current
                else []
            )
            return out  # MISSION_CURRENT follows on the 1 Hz stream
        if kind == "COMMAND_LONG" and msg.command == 512 and self.request_message is not None:
            result = 0 if self.request_message and int(msg.param1) == 42 else 3
            out = [mavlink2.MAVLink_command_ack_message(512, result, 0, 0, 255, 190)]
            if result == 0:
                current = len(self.stores[0])
                out.append(mavlink2.MAVLink_mission_current_message(self.current, current, 0, 0))
            return out
        if kind == "MISSION_SET_CURRENT":
            self.current = int(msg.seq)
            return [
                mavlink2.MAVLink_mission_current_message(self.current, len(self.stores[0]), 0, 0)
            ]
        return []


def test_upload_clean_link() -> None:
    items = make_items(10)
    veh = FakeVehicle()
    res, _ = Link(random.Random(0)).run(MissionUpload(items, target_system=VEHICLE), veh)
    assert res == Done(0)
    assert same_items(veh.stores[0], items)


def test_upload_answers_legacy_mission_request_with_item_int() -> None:
    items = make_items(5)
    veh = FakeVehicle(legacy=True)
    link = Link(random.Random(0))
    res, _ = link.run(MissionUpload(items, target_system=VEHICLE), veh)
    assert isinstance(res, Done)
    assert veh.log.count("MISSION_ITEM_INT") == 5 and "MISSION_ITEM" not in veh.log
    assert same_items(veh.stores[0], items)


@pytest.mark.parametrize("legacy", [False, True])
def test_upload_survives_20_percent_loss_duplication_reordering(legacy: bool) -> None:
    items = make_items(25)
    done = 0
    for seed in range(50):
        veh = FakeVehicle(legacy=legacy, rerequest_s=0.25 if seed % 2 else 1.0)
        link = Link(random.Random(seed), loss=0.2, dup=0.1, latency_s=(0.001, 0.3))
        res, _ = link.run(MissionUpload(items, target_system=VEHICLE), veh)
        if isinstance(res, Done):
            done += 1
            assert same_items(veh.stores[0], items), seed
        else:
            # a failure is only honest if the vehicle really holds nothing complete
            assert isinstance(res, Failed)
            assert not same_items(veh.stores[0], items) or "no answer" in res.reason
    assert done == 50


def test_upload_fence_type_and_ignores_other_types_and_systems() -> None:
    items = make_items(4, mission_type=1)
    veh = FakeVehicle()
    up = MissionUpload(items, target_system=VEHICLE, mission_type=1)
    up.start(0.0)
    codec_other = Codec(2, 1)
    codec_veh = Codec(VEHICLE, 1)

    def via(codec: Codec, msg: Any) -> Any:
        return Codec().decode(codec.encode(msg))[0]

    # a request from another system, and one of the wrong mission type, are ignored
    assert (
        up.receive(
            via(codec_other, mavlink2.MAVLink_mission_request_int_message(255, 190, 0, 1)), 0.1
        )
        == []
    )
    assert (
        up.receive(
            via(codec_veh, mavlink2.MAVLink_mission_request_int_message(255, 190, 0, 0)), 0.1
        )
        == []
    )
    # addressed to another ground station
    assert (
        up.receive(
            via(codec_veh, mavlink2.MAVLink_mission_request_int_message(245, 190, 0, 1)), 0.1
        )
        == []
    )
    ev = up.receive(
        via(codec_veh, mavlink2.MAVLink_mission_request_int_message(255, 190, 0, 1)), 0.1
    )
    assert len(ev) == 1 and ev[0].message.mission_type == 1 and ev[0].message.seq == 0
    res, _ = Link(random.Random(3)).run(
        MissionUpload(items, target_system=VEHICLE, mission_type=1), veh
    )
    assert isinstance(res, Done) and same_items(veh.stores[1], items) and veh.stores[0] == []


def test_upload_recovers_from_invalid_sequence() -> None:
    items = make_items(3)
    up = MissionUpload(items, target_system=VEHICLE)
    veh = Codec(VEHICLE, 1)
    gcs = Codec()

    def rx(msg: Any, now: float) -> list[Any]:
        return up.receive(gcs.decode(veh.encode(msg))[0], now)

    up.start(0.0)
    req = mavlink2.MAVLink_mission_request_message
    assert len(rx(req(255, 190, 0, 0), 0.1)) == 1
    assert len(rx(req(255, 190, 1, 0), 0.2)) == 1
    # ArduPilot complains about a duplicate item mid-transfer, then re-requests: not fatal
    assert rx(mavlink2.MAVLink_mission_ack_message(255, 190, 13, 0), 0.3) == []
    assert not up.finished
    ev = rx(req(255, 190, 1, 0), 0.4)
    assert ev[0].message.seq == 1
    assert rx(req(255, 190, 2, 0), 0.5)[0].message.seq == 2
    assert rx(mavlink2.MAVLink_mission_ack_message(255, 190, 0, 0), 0.6) == [Done(0)]


def test_upload_ignores_stale_accept_before_last_item() -> None:
    items = make_items(3)
    up = MissionUpload(items, target_system=VEHICLE)
    veh, gcs = Codec(VEHICLE, 1), Codec()
    up.start(0.0)
    assert (
        up.receive(
            gcs.decode(veh.encode(mavlink2.MAVLink_mission_ack_message(255, 190, 0, 0)))[0], 0.1
        )
        == []
    )
    assert not up.finished


def test_upload_denied_reports_result_14() -> None:
    res, _ = Link(random.Random(0)).run(
        MissionUpload(make_items(3), target_system=VEHICLE), FakeVehicle(deny=True)
    )
    assert isinstance(res, Failed) and res.result == 14 and "denied" in res.reason


def test_upload_error_ack_fails_with_result() -> None:
    veh = FakeVehicle(reject_seq=2, reject_result=2)  # UNSUPPORTED_FRAME on item 2
    up = MissionUpload(make_items(5), target_system=VEHICLE)
    res, _ = Link(random.Random(0)).run(up, veh)
    assert isinstance(res, Failed) and res.result == 2 and "UNSUPPORTED_FRAME" in res.reason
    assert not up.all_items_sent


def test_upload_retries_exhausted_when_vehicle_silent() -> None:
    link = Link(random.Random(0))
    up = MissionUpload(make_items(3), target_system=VEHICLE, max_retries=5)
    res, t = link.run(up, FakeVehicle(silent=True, stream_current=False))
    assert isinstance(res, Failed) and res.result is None and "MISSION_COUNT" in res.reason
    counts = [m for m in link.sent_by_gcs if m.get_type() == "MISSION_COUNT"]
    assert len(counts) == 6  # first try + 5 retries
    assert t == pytest.approx(6 * 1.5)


def test_upload_resends_last_item_when_final_ack_lost() -> None:
    items = make_items(2)
    up = MissionUpload(items, target_system=VEHICLE)
    veh, gcs = Codec(VEHICLE, 1), Codec()
    up.start(0.0)
    for s in range(2):
        up.receive(
            gcs.decode(veh.encode(mavlink2.MAVLink_mission_request_int_message(255, 190, s, 0)))[0],
            0.1,
        )
    # the ACK was lost: at the item deadline the last item goes out again
    ev = up.on_timer(up.deadline() or 0.0)
    assert (
        len(ev) == 1 and ev[0].message.get_type() == "MISSION_ITEM_INT" and ev[0].message.seq == 1
    )
    assert up.all_items_sent


def test_upload_empty_mission_clears() -> None:
    veh = FakeVehicle()
    veh.stores[0] = make_items(3)
    res, _ = Link(random.Random(0)).run(MissionUpload([], target_system=VEHICLE), veh)
    assert res == Done(0) and veh.stores[0] == []


@pytest.mark.parametrize(
    "kw,min_done",
    [(dict(handshake_timeout_s=1.5, item_timeout_s=1.0, max_retries=5), 45), ({}, 50)],
    ids=["spec-5-retries", "defaults"],
)
def test_download_round_trip_under_loss(kw: dict, min_done: int) -> None:
    """20 % loss each way: a request/answer round trip fails 36 % of the time, so with the
    specification's 5 retries an item is given up with probability 0.36**6 = 0.2 %. A failure must
    then be a genuine retry exhaustion; with the defaults (20 quick retries) every run succeeds."""
    items = make_items(30)
    done = 0
    for seed in range(50):
        veh = FakeVehicle()
        veh.stores[0] = list(items)
        link = Link(random.Random(100 + seed), loss=0.2, dup=0.1, latency_s=(0.001, 0.3))
        dl = MissionDownload(target_system=VEHICLE, **kw)
        res, _ = link.run(dl, veh)
        if isinstance(res, Done):
            done += 1
            assert isinstance(res.value, DownloadResult)
            assert same_items(res.value.items, items)
        else:
            assert isinstance(res, Failed) and "retries" in res.reason
            assert dl.retries == dl.max_retries + 1
    assert done >= min_done


def test_download_empty_and_denied() -> None:
    res, _ = Link(random.Random(0)).run(MissionDownload(target_system=VEHICLE), FakeVehicle())
    assert res == Done(DownloadResult([], 0))
    res, _ = Link(random.Random(0)).run(
        MissionDownload(target_system=VEHICLE), FakeVehicle(deny=True)
    )
    assert isinstance(res, Failed) and res.result == 14


def test_download_accepts_legacy_mission_item() -> None:
    dl = MissionDownload(target_system=VEHICLE)
    veh, gcs = Codec(VEHICLE, 1), Codec()
    dl.start(0.0)
    ev = dl.receive(
        gcs.decode(veh.encode(mavlink2.MAVLink_mission_count_message(255, 190, 1, 0)))[0], 0.1
    )
    assert ev[0].message.get_type() == "MISSION_REQUEST_INT"
    legacy = mavlink2.MAVLink_mission_item_message(
        255, 190, 0, 3, 16, 0, 1, 0, 2, 0, 0, 47.3977420, 8.5455940, 30.0, 0
    )
    ev = dl.receive(gcs.decode(veh.encode(legacy))[0], 0.2)
    assert ev[0].message.get_type() == "MISSION_ACK"
    done = ev[1]
    assert isinstance(done, Done)
    it = done.value.items[0]
    # float32 latitude resolution is ~50 degE7 at 47 degrees: the reason MISSION_ITEM_INT exists
    assert it.frame == 3 and abs(it.x - 473977420) <= 50 and abs(it.y - 85455940) <= 50


def test_download_retries_exhausted() -> None:
    res, _ = Link(random.Random(0)).run(
        MissionDownload(target_system=VEHICLE, max_retries=3),
        FakeVehicle(silent=True, stream_current=False),
    )
    assert isinstance(res, Failed) and "MISSION_REQUEST_LIST" in res.reason


def test_clear_under_loss_and_denied() -> None:
    for seed in range(20):
        veh = FakeVehicle()
        veh.stores[0] = make_items(3)
        res, _ = Link(random.Random(seed), loss=0.2).run(MissionClear(target_system=VEHICLE), veh)
        assert res == Done(None) and veh.stores[0] == []
    res, _ = Link(random.Random(0)).run(MissionClear(target_system=VEHICLE), FakeVehicle(deny=True))
    assert isinstance(res, Failed) and res.result == 14


def test_set_current_confirmed_only_by_mission_current() -> None:
    sc = SetCurrent(4, target_system=VEHICLE)
    veh, gcs = Codec(VEHICLE, 1), Codec()
    ev = sc.start(0.0)
    assert ev[0].message.command == 224 and ev[0].message.param1 == 4.0
    ack = mavlink2.MAVLink_command_ack_message(224, 0, 0, 0, 255, 190)
    assert sc.receive(gcs.decode(veh.encode(ack))[0], 0.1) == []
    assert not sc.finished  # ACCEPTED alone is not a confirmation
    cur = mavlink2.MAVLink_mission_current_message(3, 10, 0, 0)
    assert sc.receive(gcs.decode(veh.encode(cur))[0], 0.5) == []
    cur = mavlink2.MAVLink_mission_current_message(4, 10, 0, 0)
    assert sc.receive(gcs.decode(veh.encode(cur))[0], 0.9) == [Done(4)]


def test_set_current_under_loss_counts_confirmation() -> None:
    for seed in range(30):
        veh = FakeVehicle()
        veh.stores[0] = make_items(8)
        res, _ = Link(random.Random(seed), loss=0.2, dup=0.1).run(
            SetCurrent(5, target_system=VEHICLE), veh
        )
        assert res == Done(5), seed
        assert veh.current == 5
        assert veh.set_current_confirmations == sorted(veh.set_current_confirmations)


def test_set_current_asks_for_mission_current_instead_of_waiting_for_the_stream() -> None:
    """Timed by the round trip, an ACCEPTED set-current asks for MISSION_CURRENT (REQUEST_MESSAGE)
    and is confirmed in a few round trips, without the stream; a vehicle that refuses the request
    is asked once and confirms on its stream. Under loss it is confirmed every time."""
    from gcs_planner.mavlink.link_quality import RttEstimator

    veh = FakeVehicle(stream_current=False, request_message=True)
    sc = SetCurrent(4, target_system=VEHICLE, rtt=RttEstimator())
    res, t_s = Link(random.Random(0), latency_s=(0.01, 0.02)).run(sc, veh)
    assert res == Done(4) and veh.current == 4
    assert sc.polls == 1 and t_s < 0.3  # the 1 Hz stream, off here, would have taken up to 1 s
    assert veh.set_current_confirmations == [0]  # confirmed without resending the command
    refusing = FakeVehicle(request_message=False)
    sc = SetCurrent(4, target_system=VEHICLE, rtt=RttEstimator())
    res, _ = Link(random.Random(0), latency_s=(0.01, 0.02)).run(sc, refusing)
    assert res == Done(4) and sc.polls == 1
    for seed in range(30):
        veh = FakeVehicle(stream_current=False, request_message=True)
        sc = SetCurrent(5, target_system=VEHICLE, rtt=RttEstimator())
        res, _ = Link(random.Random(seed), loss=0.3, dup=0.1).run(sc, veh)
        assert res == Done(5), seed


def test_set_current_falls_back_to_legacy_message() -> None:
    veh = FakeVehicle(support_cmd_set_current=False, stream_current=False)
    link = Link(random.Random(0))
    res, _ = link.run(SetCurrent(2, target_system=VEHICLE), veh)
    assert res == Done(2) and veh.current == 2
    assert "MISSION_SET_CURRENT" in veh.log


def test_set_current_fails_when_never_confirmed() -> None:
    veh = FakeVehicle(stream_current=False)  # acks, but never reports MISSION_CURRENT
    link = Link(random.Random(0))
    res, _ = link.run(SetCurrent(2, target_system=VEHICLE, max_retries=3), veh)
    assert isinstance(res, Failed) and res.result == 0 and "never confirmed" in res.reason
    assert veh.set_current_confirmations == [0, 1, 2, 3]


def test_set_current_adds_legacy_message_when_command_is_ignored() -> None:
    # MAVSDK's mission server, for one, never answers DO_SET_MISSION_CURRENT
    veh = FakeVehicle(ignore_set_current_cmd=True, stream_current=False)
    link = Link(random.Random(0))
    res, _ = link.run(SetCurrent(6, target_system=VEHICLE), veh)
    assert res == Done(6) and veh.current == 6
    kinds = [m.get_type() for m in link.sent_by_gcs]
    assert kinds == ["COMMAND_LONG", "COMMAND_LONG", "MISSION_SET_CURRENT"]


def test_verified_upload_under_loss() -> None:
    items = make_items(20)
    for seed in range(30):
        veh = FakeVehicle()
        link = Link(random.Random(500 + seed), loss=0.2, dup=0.1, latency_s=(0.001, 0.2))
        vu = VerifiedUpload(items, target_system=VEHICLE, autopilot="px4")
        res, _ = link.run(vu, veh)
        assert isinstance(res, Done), (seed, res)
        assert (
            isinstance(res.value, VerifiedUploadResult)
            and res.value.verified_by is VerifiedBy.DOWNLOAD
        )
        assert same_items(veh.stores[0], items) and same_items(res.value.stored, items)


def test_verified_upload_recovers_lost_final_ack_by_download() -> None:
    """A vehicle that never re-acks a repeated last item, and whose final ACK is lost."""
    items = make_items(4)
    veh = FakeVehicle(reack_last=False)

    class DropFinalAck(Link):
        def _post(self, now: float, dest: str, data: bytes) -> None:
            msgs = Codec().decode(data)
            if (
                dest == "gcs"
                and msgs
                and msgs[0].get_type() == "MISSION_ACK"
                and not getattr(self, "dropped", False)
            ):
                self.dropped = True
                return
            super()._post(now, dest, data)

    link = DropFinalAck(random.Random(0))
    vu = VerifiedUpload(items, target_system=VEHICLE, autopilot="px4")
    res, _ = link.run(vu, veh)
    assert isinstance(res, Done) and res.value.verified_by is VerifiedBy.DOWNLOAD
    assert vu.uploads_started == 1 and veh.completed_uploads == 1  # nothing was uploaded twice


def test_verified_upload_with_ardupilot_download_quirks() -> None:
    import numpy as np

    from gcs_planner.mavlink.items import mission_items_from_waypoints
    from gcs_planner.mission.model import Vehicle
    from gcs_planner.world.geodesy import Origin

    v = Vehicle(
        name="a",
        sysid=1,
        start_m=np.zeros(3),
        goal_m=np.array([200.0, 100.0, 40.0]),
        speed_min_mps=4,
        speed_max_mps=12,
        range_m=4000,
        turn_radius_m=15,
    )
    wps = np.array([[0.0, 0.0, 0.0], [100.0, 20.0, 35.0], [200.0, 100.0, 40.0]])
    items = mission_items_from_waypoints(wps, 6.0, v, Origin(47.39, 8.54, 488.0), takeoff=True)
    veh = FakeVehicle(frame_map=True)
    res, _ = Link(random.Random(1), loss=0.1).run(
        VerifiedUpload(items, target_system=VEHICLE, autopilot="ardupilot"), veh
    )
    assert isinstance(res, Done), res
    assert res.value.stored[1].frame == 3  # what came back is ArduPilot's view, and it matched


def test_verified_upload_mismatch_retries_then_fails() -> None:
    veh = FakeVehicle(mangle_z_m=1.0)
    vu = VerifiedUpload(
        make_items(3), target_system=VEHICLE, autopilot="px4", policy=RetryPolicy(attempts=2)
    )
    res, _ = Link(random.Random(0)).run(vu, veh)
    assert (
        isinstance(res, Failed) and "different mission" in res.reason and "altitude" in res.reason
    )
    assert vu.uploads_started == 2 and veh.completed_uploads == 2


def test_verified_upload_refusal_is_final() -> None:
    vu = VerifiedUpload(make_items(3), target_system=VEHICLE, autopilot="px4")
    res, _ = Link(random.Random(0)).run(vu, FakeVehicle(deny=True))
    assert isinstance(res, Failed) and res.result == 14 and vu.uploads_started == 1


def test_upload_invalid_sequence_is_liveness_but_stall_watchdog_ends_it() -> None:
    """A vehicle that only ever complains INVALID_SEQUENCE keeps the retries fresh, but never
    asking for a new item ends the upload after stall_timeout_s."""
    up = MissionUpload(
        make_items(3),
        target_system=VEHICLE,
        item_timeout_s=1.0,
        max_retries=2,
        stall_timeout_s=10.0,
    )
    veh, gcs = Codec(VEHICLE, 1), Codec()

    def rx(msg: Any, now: float) -> list[Any]:
        return up.receive(gcs.decode(veh.encode(msg))[0], now)

    up.start(0.0)
    rx(mavlink2.MAVLink_mission_request_int_message(255, 190, 0, 0), 0.1)
    now, result = 0.1, None
    while not up.finished:
        now = up.deadline() or now
        for ev in up.on_timer(now):
            if isinstance(ev, Send):
                rx(mavlink2.MAVLink_mission_ack_message(255, 190, 13, 0), now + 0.01)
            else:
                result = ev
    assert isinstance(result, Failed) and "stalled" in result.reason
    assert now == pytest.approx(10.1)  # not after 3 timeouts: INVALID_SEQUENCE reset the count
