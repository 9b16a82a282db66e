"""PURE sans-IO mission-protocol transfers (ground-station side): upload, download, clear.

``SetCurrent`` (set_current.py) and the shared plumbing (transfer_base.py) are re-exported here.

Each class follows ``protocol.Machine``: ``start(now)``, ``receive(msg, now)``, ``on_timer(now)`` return
``Send`` / ``Done`` / ``Failed`` events; ``deadline()`` says when ``on_timer`` is due. Only messages from
the target system (and, where the message says, for our GCS system id and this mission type) count;
everything else is ignored, so one daemon can run transfers to many vehicles side by side.

Timeouts: the specification suggests 1.5 s for the handshake and 0.25 s per item. The vehicle drives
an upload (it re-requests on its own schedule: PX4 every 0.25 s, ArduPilot every 1 s), so our item
timeout only decides when we resend the last item (which also recovers a lost final ACK); we use
1.0 s by default so a slow ArduPilot re-request does not eat our retries. Retries are consecutive
timeouts without progress; any valid answer from the vehicle resets the count.

Given a per-link ``RttEstimator`` (``rtt=``, link_quality.py) the machines drive a lossy link
themselves instead: every timer is the link's retransmission timeout, so the item the vehicle asked
for is sent again after about one round trip instead of after the vehicle's own 0.25-1 s re-request;
a request that crossed our answer on the way is not answered twice (a duplicate would make the
vehicle re-request once more, and so on: the sorcerer's-apprentice cascade); ArduPilot's
INVALID_SEQUENCE answer to a resent item says it already holds that item and waits for the next
(its request was lost), so the next one goes out; a download keeps a few requests in flight.
Exchanges sent exactly once feed the estimator back.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.mavlink.codec import GCS_SYSTEM_ID
from gcs_planner.mavlink.items import MissionItem
from gcs_planner.mavlink.link_quality import RttEstimator
from gcs_planner.mavlink.protocol import Done, Event, Failed, Send
from gcs_planner.mavlink.set_current import SetCurrent
from gcs_planner.mavlink.transfer_base import (
    MAV_CMD_DO_SET_MISSION_CURRENT,
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_DENIED,
    MAV_MISSION_ERROR,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_OPERATION_CANCELLED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    MISSION_TYPE_ALL,
    TransferBase,
    mav_result_name,
    mission_result_name,
)

# re-exported: callers import the whole ground-station side of the protocol from here
__all__ = [
    "MAV_CMD_DO_SET_MISSION_CURRENT",
    "MAV_MISSION_ACCEPTED",
    "MAV_MISSION_DENIED",
    "MAV_MISSION_ERROR",
    "MAV_MISSION_INVALID_SEQUENCE",
    "MAV_MISSION_OPERATION_CANCELLED",
    "MAV_RESULT_ACCEPTED",
    "MAV_RESULT_IN_PROGRESS",
    "MAV_RESULT_TEMPORARILY_REJECTED",
    "MAV_RESULT_UNSUPPORTED",
    "MISSION_TYPE_ALL",
    "DownloadResult",
    "MissionClear",
    "MissionDownload",
    "MissionUpload",
    "SetCurrent",
    "mav_result_name",
    "mission_result_name",
]


@dataclass(frozen=True)
class DownloadResult:
    items: list[MissionItem]
    opaque_id: int = 0  # 0: the vehicle gives none (ArduPilot); compare items instead


class MissionUpload(TransferBase):
    """GCS -> vehicle: MISSION_COUNT, answer each MISSION_REQUEST(_INT), finish on MISSION_ACK.

    Done(value=opaque_id or 0). Failed on an error ACK (INVALID_SEQUENCE is ignored: ArduPilot sends
    it for a duplicate item and then re-requests), on DENIED (result 14), when ``max_retries``
    consecutive timeouts pass without a word from the vehicle, and when it asks for no new item
    for ``stall_timeout_s`` (ArduPilot cancels after 8 s, PX4 after 5 s: normally they say so first).
    ``all_items_sent`` tells the caller whether the vehicle may hold the whole mission despite a
    failure (e.g. the final ACK was lost): download and compare before uploading again.
    """

    def __init__(
        self,
        items: Sequence[MissionItem],
        *,
        target_system: int,
        target_component: int = 1,
        mission_type: int = 0,
        handshake_timeout_s: float = 1.5,
        item_timeout_s: float = 1.0,
        max_retries: int = 5,
        stall_timeout_s: float = 10.0,
        gcs_system: int | None = GCS_SYSTEM_ID,
        rtt: RttEstimator | None = None,
    ) -> None:
        super().__init__(
            target_system=target_system,
            target_component=target_component,
            mission_type=mission_type,
            max_retries=max_retries,
            gcs_system=gcs_system,
        )
        self.items = [replace(it, seq=i, mission_type=mission_type) for i, it in enumerate(items)]
        self.handshake_timeout_s = handshake_timeout_s
        self.item_timeout_s = item_timeout_s
        self.stall_timeout_s = stall_timeout_s
        self.rtt = rtt
        self._progress_at: float | None = None  # when the vehicle last asked for a new seq
        self._sent: set[int] = set()
        self._last_sent: int | None = None  # the highest seq the vehicle asked for
        self._expect: int | None = None  # the seq we resend: what the vehicle waits for
        self._sends: dict[int, int] = {}  # seq (-1: MISSION_COUNT) -> copies sent
        self._sent_at: dict[int, float] = {}
        self.requests_answered = 0
        self.resends = 0

    @property
    def all_items_sent(self) -> bool:
        return len(self._sent) == len(self.items)

    def _count(self) -> Any:
        return mavlink2.MAVLink_mission_count_message(
            self.target_system, self.target_component, len(self.items), self.mission_type
        )

    def _item(self, seq: int) -> Any:
        return self.items[seq].to_message(self.target_system, self.target_component)

    def _timeout(self, handshake: bool) -> float:
        if self.rtt is not None:
            return self.rtt.rto_s(self.retries)
        return self.handshake_timeout_s if handshake else self.item_timeout_s

    def _send(self, seq: int, now: float) -> Send:
        self._sends[seq] = self._sends.get(seq, 0) + 1
        self._sent_at[seq] = now
        if seq >= 0:
            self._sent.add(seq)
        return Send(self._count() if seq < 0 else self._item(seq))

    def start(self, now: float) -> list[Event]:
        self._deadline_s = now + self._timeout(True)
        self._progress_at = now
        return [self._send(-1, now)]

    def deadline(self) -> float | None:
        if self.finished or self._deadline_s is None:
            return None
        if self._progress_at is None:
            return self._deadline_s
        return min(self._deadline_s, self._progress_at + self.stall_timeout_s)

    def _crossed(self, seq: int, now: float) -> bool:
        """A repeated request for an item we sent less than a round trip ago: it crossed ours."""
        if self.rtt is None or seq not in self._sent_at:
            return False
        return now - self._sent_at[seq] < self.rtt.duplicate_window_s()

    def receive(self, msg: Any, now: float) -> list[Event]:
        if self.finished or not self._from_target(msg) or not self._type_matches(msg):
            return []
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = int(msg.seq)
            if not 0 <= seq < len(self.items):
                return []  # not ours (a stale request from an older, longer transfer)
            self.retries = 0
            new = seq not in self._sent
            if self.rtt is not None and new and self._sends.get(seq - 1) == 1:
                self.rtt.sample(now - self._sent_at[seq - 1])  # answered our only copy
            if new:
                self._progress_at = now
            elif self._crossed(seq, now):
                return []
            # resend target on timeout: the vehicle asks in order, so the highest seq asked for is
            # where it stands (a late duplicate request must not pull us back)
            self._last_sent = seq if self._last_sent is None else max(self._last_sent, seq)
            self._expect = self._last_sent
            self.requests_answered += 1
            self._deadline_s = now + self._timeout(False)
            return [self._send(seq, now)]
        if kind == "MISSION_ACK":
            result = int(msg.type)
            if result == MAV_MISSION_ACCEPTED:
                # An ACCEPTED before the last item went out is a stale ACK of an earlier transfer.
                if self.items and (len(self.items) - 1) not in self._sent:
                    return []
                return self._finish(Done(int(getattr(msg, "opaque_id", 0) or 0)))
            if result == MAV_MISSION_INVALID_SEQUENCE:
                # the vehicle is alive and waiting for another seq (ArduPilot's answer to a
                # repeated item): not a retry spent; the stall watchdog bounds this
                self.retries = 0
                return self._after_invalid_sequence(now)
            if result == MAV_MISSION_DENIED:
                return self._finish(
                    Failed("vehicle denied the upload (another transfer is in progress)", result)
                )
            return self._finish(
                Failed(f"vehicle rejected the upload: {mission_result_name(result)}", result)
            )
        return []

    def _after_invalid_sequence(self, now: float) -> list[Event]:
        """ArduPilot refuses an item that is not the one it waits for. Refusing the item it asked
        for last, resent by us, means it holds it and its request for the next was lost: send the
        next. Never more than one past the highest request; a refusal of that one goes back."""
        k, hi = self._expect, self._last_sent
        if self.rtt is None or k is None or hi is None or self._sends.get(k, 0) < 2:
            return []  # not an answer to a resend (a network duplicate of an older item)
        if self._crossed(k, now):
            return []
        nxt = hi + 1 if k == hi and hi + 1 < len(self.items) else hi
        self._expect = nxt
        self._deadline_s = now + self._timeout(False)
        return [self._send(nxt, now)]

    def on_timer(self, now: float) -> list[Event]:
        if self.finished:
            return []
        if self._progress_at is not None and now >= self._progress_at + self.stall_timeout_s:
            stage = "MISSION_COUNT" if self._last_sent is None else f"item {self._last_sent}"
            return self._finish(
                Failed(f"upload stalled at {stage}: no new request for {self.stall_timeout_s:g} s")
            )
        if not self._timed_out(now):
            return []
        if self._spent(now):
            stage = "MISSION_COUNT" if self._last_sent is None else f"item {self._last_sent}"
            return self._finish(
                Failed(f"no answer from the vehicle after {stage} ({self.max_retries} retries)")
            )
        self.resends += 1
        if self._expect is None:
            self._deadline_s = now + self._timeout(True)
            return [self._send(-1, now)]
        self._deadline_s = now + self._timeout(False)
        return [self._send(self._expect, now)]


class MissionDownload(TransferBase):
    """Vehicle -> GCS: MISSION_REQUEST_LIST, MISSION_COUNT, MISSION_REQUEST_INT per seq, MISSION_ACK.

    Done(value=DownloadResult(items, opaque_id)). Items are requested in order, ``window`` of them
    in flight at once (1 without an RTT estimator); duplicates are ignored and out-of-order answers
    kept. Legacy MISSION_ITEM answers are accepted. The GCS drives a download and every request is
    idempotent, so resends are quick (the specification's 0.25 s per item, or the link's
    retransmission timeout) and many (20: give up after ~5 s of silence, PX4's abort time); at 30 %
    loss each way an item is then lost with probability 0.51**21 < 1e-6.
    """

    def __init__(
        self,
        *,
        target_system: int,
        target_component: int = 1,
        mission_type: int = 0,
        handshake_timeout_s: float = 0.5,
        item_timeout_s: float = 0.25,
        max_retries: int = 20,
        gcs_system: int | None = GCS_SYSTEM_ID,
        rtt: RttEstimator | None = None,
        window: int | None = None,
    ) -> None:
        super().__init__(
            target_system=target_system,
            target_component=target_component,
            mission_type=mission_type,
            max_retries=max_retries,
            gcs_system=gcs_system,
        )
        self.handshake_timeout_s = handshake_timeout_s
        self.item_timeout_s = item_timeout_s
        self.rtt = rtt
        self._window = window
        self.count: int | None = None
        self.opaque_id = 0
        self._got: dict[int, MissionItem] = {}
        self._next = 0  # the next seq not yet requested
        self._asked: dict[int, tuple[int, float]] = {}  # seq -> (copies, last sent); -1 the list

    @property
    def window(self) -> int:
        """Requests in flight: as given, else 4 when timed by the link's round trip, else 1."""
        if self._window is not None:
            return max(1, self._window)
        return 1 if self.rtt is None else 4

    @property
    def items(self) -> list[MissionItem]:
        """The items received so far, in order, up to the first missing one."""
        out: list[MissionItem] = []
        while len(out) in self._got:
            out.append(self._got[len(out)])
        return out

    def _timeout(self, handshake: bool) -> float:
        if self.rtt is not None:
            return self.rtt.rto_s(self.retries)
        return self.handshake_timeout_s if handshake else self.item_timeout_s

    def _ask(self, seq: int, now: float) -> Send:
        n, _ = self._asked.get(seq, (0, now))
        self._asked[seq] = (n + 1, now)
        if seq < 0:
            return Send(
                mavlink2.MAVLink_mission_request_list_message(
                    self.target_system, self.target_component, self.mission_type
                )
            )
        return Send(
            mavlink2.MAVLink_mission_request_int_message(
                self.target_system, self.target_component, seq, self.mission_type
            )
        )

    def _sample(self, seq: int, now: float) -> None:
        n, at = self._asked.get(seq, (0, now))
        if self.rtt is not None and n == 1:
            self.rtt.sample(now - at)

    def _ack(self) -> Any:
        return mavlink2.MAVLink_mission_ack_message(
            self.target_system, self.target_component, MAV_MISSION_ACCEPTED, self.mission_type
        )

    def start(self, now: float) -> list[Event]:
        self._deadline_s = now + self._timeout(True)
        return [self._ask(-1, now)]

    def _complete(self) -> list[Event]:
        return [
            Send(self._ack()),
            *self._finish(Done(DownloadResult(self.items, self.opaque_id))),
        ]

    def _fill(self, now: float) -> list[Event]:
        """Requests up to ``window`` outstanding items."""
        assert self.count is not None
        out: list[Event] = []
        while self._next < self.count and self._next - len(self._got) < self.window:
            if self._next not in self._got:
                out.append(self._ask(self._next, now))
            self._next += 1
        return out

    def _outstanding(self) -> list[int]:
        return [s for s in range(self._next) if s not in self._got]

    def receive(self, msg: Any, now: float) -> list[Event]:
        if self.finished or not self._from_target(msg) or not self._type_matches(msg):
            return []
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            if self.count is not None:
                return []  # duplicate
            self._sample(-1, now)
            self.count = int(msg.count)
            self.opaque_id = int(getattr(msg, "opaque_id", 0) or 0)
            self.retries = 0
            if self.count == 0:
                return self._complete()
            self._deadline_s = now + self._timeout(False)
            return self._fill(now)
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            seq = int(msg.seq)
            if self.count is None or seq in self._got or not 0 <= seq < self._next:
                return []
            if self.window == 1 and seq != len(self._got):
                return []
            self._sample(seq, now)
            self._got[seq] = MissionItem.from_message(msg)
            self.retries = 0
            if len(self._got) == self.count:
                return self._complete()
            self._deadline_s = now + self._timeout(False)
            return self._fill(now)
        if kind == "MISSION_ACK":
            result = int(msg.type)
            if result in (MAV_MISSION_ACCEPTED, MAV_MISSION_INVALID_SEQUENCE):
                return []  # not meant for a download (a stale upload ACK)
            why = (
                "denied (another transfer is in progress)"
                if result == MAV_MISSION_DENIED
                else mission_result_name(result)
            )
            return self._finish(Failed(f"vehicle refused the download: {why}", result))
        return []

    def on_timer(self, now: float) -> list[Event]:
        if not self._timed_out(now):
            return []
        if self._spent(now):
            stage = "MISSION_REQUEST_LIST" if self.count is None else f"item {len(self.items)}"
            return self._finish(
                Failed(f"no answer from the vehicle to {stage} ({self.max_retries} retries)")
            )
        if self.count is None:
            self._deadline_s = now + self._timeout(True)
            return [self._ask(-1, now)]
        self._deadline_s = now + self._timeout(False)
        return [self._ask(s, now) for s in self._outstanding()]


class MissionClear(TransferBase):
    """MISSION_CLEAR_ALL -> MISSION_ACK. Done(None) on ACCEPTED, Failed on an error ACK or silence.

    mission_type 255 (ALL) accepts the ACK of any type. ArduPilot refuses a clear while the mission
    runs (an error ACK).
    """

    def __init__(
        self,
        *,
        target_system: int,
        target_component: int = 1,
        mission_type: int = 0,
        timeout_s: float = 1.5,
        max_retries: int = 5,
        gcs_system: int | None = GCS_SYSTEM_ID,
    ) -> None:
        super().__init__(
            target_system=target_system,
            target_component=target_component,
            mission_type=mission_type,
            max_retries=max_retries,
            gcs_system=gcs_system,
        )
        self.timeout_s = timeout_s

    def _clear(self) -> Any:
        return mavlink2.MAVLink_mission_clear_all_message(
            self.target_system, self.target_component, self.mission_type
        )

    def start(self, now: float) -> list[Event]:
        self._deadline_s = now + self.timeout_s
        return [Send(self._clear())]

    def receive(self, msg: Any, now: float) -> list[Event]:
        if self.finished or not self._from_target(msg) or not self._type_matches(msg):
            return []
        if msg.get_type() != "MISSION_ACK":
            return []
        result = int(msg.type)
        if result == MAV_MISSION_ACCEPTED:
            return self._finish(Done(None))
        if result == MAV_MISSION_INVALID_SEQUENCE:
            return []
        return self._finish(
            Failed(f"vehicle refused to clear: {mission_result_name(result)}", result)
        )

    def on_timer(self, now: float) -> list[Event]:
        if not self._timed_out(now):
            return []
        if self._spent(now):
            return self._finish(
                Failed(f"no MISSION_ACK to MISSION_CLEAR_ALL ({self.max_retries} retries)")
            )
        self._deadline_s = now + self.timeout_s
        return [Send(self._clear())]
