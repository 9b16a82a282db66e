"""PURE sans-IO upload-then-verify: the one transfer the daemon runs for every mission, fence and
rally change (``daemon/vehicle.py`` drives it on the event loop; the tests in virtual time).

One attempt (:class:`VerifiedAttempt`) composes ``MissionUpload`` and ``MissionDownload`` (same
``protocol.Machine`` contract, both timed by the link's round trip when given an ``RttEstimator``):

1. upload; an ACCEPTED ack with a non-zero ``opaque_id`` is the vehicle's own proof: taken as it
   is (``IdProof.ACK``), or only once its MISSION_CURRENT streams that id for this mission type
   (``IdProof.STREAM``, what the daemon asks of a vehicle seen streaming ids; PX4 and the
   simulator do), falling back to a download when that does not come within ``id_confirm_s``;
   timed by the round trip, that wait asks for MISSION_CURRENT (REQUEST_MESSAGE, as
   ``set_current`` does) instead of waiting for a report lost on a lossy link;
2. otherwise (ArduPilot leaves opaque ids at 0, or ``IdProof.DOWNLOAD``) download and compare
   with ``items_match`` (ArduPilot's frame and home-item quirks included);
3. an upload that timed out after every item went out (the final ACK lost: MAVSDK's server, for
   one, does not answer a repeated last item) is checked by download before anything is re-sent
   (docs/mavlink.md).

:class:`VerifiedUpload` runs attempts under the one retry policy (``mavlink/retry.py``): a
timeout, OPERATION_CANCELLED, a mismatch or a failed verification download is tried again after
the policy's backoff; an explicit refusal (DENIED, NO_SPACE, UNSUPPORTED_FRAME, ...) fails at once.

Done(value=VerifiedUploadResult).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from gcs_planner.mavlink.codec import GCS_SYSTEM_ID
from gcs_planner.mavlink.items import MissionItem
from gcs_planner.mavlink.link_quality import RttEstimator
from gcs_planner.mavlink.protocol import Done, Event, Failed, Send
from gcs_planner.mavlink.retry import UPLOADS, Retrying, RetryPolicy
from gcs_planner.mavlink.set_current import POLL_MIN_S, poll_mission_current, refuses_poll
from gcs_planner.mavlink.transfer import (
    MAV_MISSION_OPERATION_CANCELLED,
    DownloadResult,
    MissionDownload,
    MissionUpload,
)
from gcs_planner.mavlink.verify import items_match

# MISSION_CURRENT's opaque-id field of each mission type (MISSION, FENCE, RALLY)
ID_FIELD = {0: "mission_id", 1: "fence_id", 2: "rally_points_id"}


class IdProof(Enum):
    ACK = "ack"  # a non-zero opaque id in the ACK proves the upload
    STREAM = "stream"  # ... once MISSION_CURRENT reports the same id
    DOWNLOAD = "download"  # always download and compare


class VerifiedBy(Enum):
    OPAQUE_ID = "opaque_id"
    DOWNLOAD = "download"


@dataclass(frozen=True)
class VerifiedUploadResult:
    opaque_id: int  # 0 when the vehicle gives none
    verified_by: VerifiedBy
    attempts: int  # uploads started
    stored: list[MissionItem] = field(default_factory=list)  # what the download returned


class Stage(Enum):
    UPLOAD = "upload"
    CONFIRM_ID = "confirm id"
    DOWNLOAD = "download"


class VerifiedAttempt:
    """One upload and its verification. ``retryable`` says, once it failed, whether another
    attempt could succeed."""

    def __init__(
        self,
        items: Sequence[MissionItem],
        *,
        target_system: int,
        autopilot: str,
        attempt: int = 1,
        target_component: int = 1,
        mission_type: int = 0,
        id_proof: IdProof = IdProof.ACK,
        id_confirm_s: float = 2.0,
        handshake_timeout_s: float = 1.5,
        item_timeout_s: float = 1.0,
        max_retries: int = 5,
        download_item_timeout_s: float = 0.25,
        download_max_retries: int = 20,
        gcs_system: int | None = GCS_SYSTEM_ID,
        rtt: RttEstimator | None = None,
    ) -> None:
        self.items = list(items)
        self.target_system = target_system
        self.mission_type = mission_type
        self.autopilot = autopilot
        self.attempt = attempt
        self.id_proof = id_proof
        self.id_confirm_s = id_confirm_s
        self.target_component = target_component
        self.rtt = rtt
        self.polls = 0
        self._poll_at_s: float | None = None  # the next REQUEST_MESSAGE of the id wait
        common: dict[str, Any] = dict(
            target_system=target_system,
            target_component=target_component,
            mission_type=mission_type,
            gcs_system=gcs_system,
            rtt=rtt,
        )
        self._download_kw = dict(
            common, item_timeout_s=download_item_timeout_s, max_retries=download_max_retries
        )
        self.finished = False
        self.retryable = False
        self.stage = Stage.UPLOAD
        self.problems: list[str] = []  # of the verification
        self.opaque_id = 0
        self._id_deadline_s: float | None = None
        self._sub: MissionUpload | MissionDownload = MissionUpload(
            self.items,
            handshake_timeout_s=handshake_timeout_s,
            item_timeout_s=item_timeout_s,
            max_retries=max_retries,
            **common,
        )

    def deadline(self) -> float | None:
        if self.finished:
            return None
        if self.stage is Stage.CONFIRM_ID:
            if self._poll_at_s is not None and self._id_deadline_s is not None:
                return min(self._poll_at_s, self._id_deadline_s)
            return self._id_deadline_s
        return self._sub.deadline()

    def start(self, now: float) -> list[Event]:
        return self._handle(self._sub.start(now), now)

    def receive(self, msg: Any, now: float) -> list[Event]:
        if self.finished:
            return []
        if self.stage is Stage.CONFIRM_ID:
            return self._confirm(msg)
        return self._handle(self._sub.receive(msg, now), now)

    def on_timer(self, now: float) -> list[Event]:
        if self.finished:
            return []
        if self.stage is Stage.CONFIRM_ID:
            if self._id_deadline_s is not None and now >= self._id_deadline_s:
                return self._start_download(now)  # the id was not streamed back: compare items
            if self._poll_at_s is not None and now >= self._poll_at_s:
                self._schedule_poll(now)
                self.polls += 1
                return [Send(poll_mission_current(self.target_system, self.target_component))]
            return []
        return self._handle(self._sub.on_timer(now), now)

    # -- stages -------------------------------------------------------------------------------
    def _schedule_poll(self, now: float) -> None:
        self._poll_at_s = None if self.rtt is None else now + max(self.rtt.rto_s(0), POLL_MIN_S)

    def _confirm(self, msg: Any) -> list[Event]:
        if msg.get_srcSystem() == self.target_system and refuses_poll(msg):
            self._poll_at_s = None  # it will not be asked: its stream it is
            return []
        if msg.get_type() != "MISSION_CURRENT" or msg.get_srcSystem() != self.target_system:
            return []
        if int(getattr(msg, ID_FIELD.get(self.mission_type, ""), 0) or 0) != self.opaque_id:
            return []
        return self._done(VerifiedBy.OPAQUE_ID, [])

    def _start_download(self, now: float) -> list[Event]:
        self.stage = Stage.DOWNLOAD
        self._sub = MissionDownload(**self._download_kw)
        return self._handle(self._sub.start(now), now)

    def _done(self, by: VerifiedBy, stored: list[MissionItem]) -> list[Event]:
        self.finished = True
        return [Done(VerifiedUploadResult(self.opaque_id, by, self.attempt, stored))]

    def _fail(self, reason: str, result: int | None, retryable: bool) -> list[Event]:
        self.finished, self.retryable = True, retryable
        return [Failed(reason, result)]

    def _handle(self, events: list[Event], now: float) -> list[Event]:
        out: list[Event] = []
        for ev in events:
            if isinstance(ev, Done):
                return [*out, *self._on_done(ev, now)]
            if isinstance(ev, Failed):
                return [*out, *self._on_failed(ev, now)]
            out.append(ev)
        return out

    def _on_done(self, ev: Done, now: float) -> list[Event]:
        if self.stage is Stage.UPLOAD:
            self.opaque_id = int(ev.value or 0)
            if self.opaque_id and self.id_proof is IdProof.ACK:
                return self._done(VerifiedBy.OPAQUE_ID, [])
            if self.opaque_id and self.id_proof is IdProof.STREAM:
                self.stage, self._id_deadline_s = Stage.CONFIRM_ID, now + self.id_confirm_s
                self._schedule_poll(now)  # its report after the change may be on its way
                return []
            return self._start_download(now)
        assert isinstance(ev.value, DownloadResult)
        self.problems = items_match(self.items, ev.value.items, autopilot=self.autopilot)
        if not self.problems:
            return self._done(VerifiedBy.DOWNLOAD, list(ev.value.items))
        shown = "; ".join(self.problems[:3]) + (" ..." if len(self.problems) > 3 else "")
        return self._fail(f"vehicle stored a different mission: {shown}", None, True)

    def _on_failed(self, ev: Failed, now: float) -> list[Event]:
        if self.stage is Stage.UPLOAD:
            sub = self._sub
            assert isinstance(sub, MissionUpload)
            if ev.result is None and sub.all_items_sent:
                return self._start_download(now)  # the final ACK may just have been lost
            retry = ev.result is None or ev.result == MAV_MISSION_OPERATION_CANCELLED
            return self._fail(ev.reason, ev.result, retry)
        return self._fail(f"verification download failed: {ev.reason}", ev.result, True)


class VerifiedUpload(Retrying):
    """Verified attempts under ``policy`` (default ``retry.UPLOADS``); keyword arguments as for
    :class:`VerifiedAttempt`."""

    def __init__(
        self,
        items: Sequence[MissionItem],
        *,
        target_system: int,
        autopilot: str,
        policy: RetryPolicy = UPLOADS,
        **kw: Any,
    ) -> None:
        self.items = list(items)
        self.mission_type = int(kw.get("mission_type", 0))
        super().__init__(
            lambda n: VerifiedAttempt(
                self.items, target_system=target_system, autopilot=autopilot, attempt=n, **kw
            ),
            policy,
            retryable=lambda failed, attempt: bool(attempt.retryable),
        )

    @property
    def uploads_started(self) -> int:
        return self.attempts

    @property
    def stage(self) -> Stage:
        return self.current.stage if self.current is not None else Stage.UPLOAD

    @property
    def problems(self) -> list[str]:
        return list(self.current.problems) if self.current is not None else []

    @property
    def all_items_sent(self) -> bool:
        sub = getattr(self.current, "_sub", None)
        return isinstance(sub, MissionUpload) and sub.all_items_sent
