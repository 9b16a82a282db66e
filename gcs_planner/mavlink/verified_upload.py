"""PURE sans-IO upload-then-verify: the transfer the daemon should run after every plan change.

``VerifiedUpload`` composes ``MissionUpload`` and ``MissionDownload`` (same Machine contract):

1. upload; an ACCEPTED ack with a non-zero ``opaque_id`` is the vehicle's own proof (PX4) -> Done;
2. otherwise download and compare with ``items_match`` (ArduPilot leaves opaque ids at 0);
3. an upload that timed out after every item went out (the final ACK lost: MAVSDK's server, for
   one, does not answer a repeated last item) is also checked by download before anything is
   re-sent (docs/mavlink.md);
4. a timeout, OPERATION_CANCELLED or a mismatch retries the whole upload up to ``attempts``
   times; an explicit refusal (DENIED, NO_SPACE, UNSUPPORTED_FRAME, ...) fails at once.

Done(value=VerifiedUploadResult).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from gcs_planner.mavlink.codec import GCS_SYSTEM_ID
from gcs_planner.mavlink.items import MissionItem
from gcs_planner.mavlink.protocol import Done, Event, Failed
from gcs_planner.mavlink.transfer import (
    MAV_MISSION_OPERATION_CANCELLED,
    DownloadResult,
    MissionDownload,
    MissionUpload,
)
from gcs_planner.mavlink.verify import items_match


@dataclass(frozen=True)
class VerifiedUploadResult:
    opaque_id: int  # 0 when the vehicle gives none
    verified_by: str  # "opaque_id" or "download"
    attempts: int  # uploads started
    stored: list[MissionItem] = field(default_factory=list)  # what the download returned


class VerifiedUpload:
    def __init__(
        self,
        items: Sequence[MissionItem],
        *,
        target_system: int,
        autopilot: str,
        target_component: int = 1,
        mission_type: int = 0,
        attempts: int = 3,
        handshake_timeout_s: float = 1.5,
        item_timeout_s: float = 1.0,
        max_retries: int = 5,
        download_item_timeout_s: float = 0.25,
        download_max_retries: int = 20,
        gcs_system: int | None = GCS_SYSTEM_ID,
    ) -> None:
        self.items = list(items)
        self.target_system = target_system
        self.target_component = target_component
        self.mission_type = mission_type
        self.autopilot = autopilot
        self.attempts = attempts
        common: dict[str, Any] = dict(
            target_system=target_system,
            target_component=target_component,
            mission_type=mission_type,
            gcs_system=gcs_system,
        )
        self._kw: dict[str, Any] = dict(
            common,
            handshake_timeout_s=handshake_timeout_s,
            item_timeout_s=item_timeout_s,
            max_retries=max_retries,
        )
        self._download_kw: dict[str, Any] = dict(
            common, item_timeout_s=download_item_timeout_s, max_retries=download_max_retries
        )
        self.finished = False
        self.result: Done | Failed | None = None
        self.uploads_started = 0
        self.stage = "upload"
        self.problems: list[str] = []  # of the last verification
        self._opaque_id = 0
        self._sub: MissionUpload | MissionDownload = MissionUpload(self.items, **self._kw)

    def deadline(self) -> float | None:
        return None if self.finished else self._sub.deadline()

    def start(self, now: float) -> list[Event]:
        return self._start_upload(now)

    def receive(self, msg: Any, now: float) -> list[Event]:
        if self.finished:
            return []
        return self._handle(self._sub.receive(msg, now), now)

    def on_timer(self, now: float) -> list[Event]:
        if self.finished:
            return []
        return self._handle(self._sub.on_timer(now), now)

    def _start_upload(self, now: float) -> list[Event]:
        self.uploads_started += 1
        self.stage = "upload"
        self._sub = MissionUpload(self.items, **self._kw)
        return self._handle(self._sub.start(now), now)

    def _start_download(self, now: float) -> list[Event]:
        self.stage = "download"
        self._sub = MissionDownload(**self._download_kw)
        return self._handle(self._sub.start(now), now)

    def _finish(self, event: Done | Failed) -> list[Event]:
        self.finished = True
        self.result = event
        return [event]

    def _retry_or_fail(self, now: float, reason: str, result: int | None) -> list[Event]:
        if self.uploads_started < self.attempts:
            return self._start_upload(now)
        return self._finish(Failed(f"{reason} (after {self.uploads_started} uploads)", result))

    def _handle(self, events: list[Event], now: float) -> list[Event]:
        out: list[Event] = []
        for ev in events:
            if isinstance(ev, Done):
                out += self._on_done(ev, now)
            elif isinstance(ev, Failed):
                out += self._on_failed(ev, now)
            else:
                out.append(ev)
        return out

    def _on_done(self, ev: Done, now: float) -> list[Event]:
        if self.stage == "upload":
            self._opaque_id = int(ev.value or 0)
            if self._opaque_id:
                return self._finish(
                    Done(VerifiedUploadResult(self._opaque_id, "opaque_id", self.uploads_started))
                )
            return self._start_download(now)
        assert isinstance(ev.value, DownloadResult)
        self.problems = items_match(self.items, ev.value.items, autopilot=self.autopilot)
        if not self.problems:
            return self._finish(
                Done(
                    VerifiedUploadResult(
                        self._opaque_id, "download", self.uploads_started, list(ev.value.items)
                    )
                )
            )
        shown = "; ".join(self.problems[:3]) + (" ..." if len(self.problems) > 3 else "")
        return self._retry_or_fail(now, f"vehicle stored a different mission: {shown}", None)

    def _on_failed(self, ev: Failed, now: float) -> list[Event]:
        if self.stage == "upload":
            sub = self._sub
            assert isinstance(sub, MissionUpload)
            if ev.result is None and sub.all_items_sent:
                return self._start_download(now)  # the final ACK may just have been lost
            if ev.result is None or ev.result == MAV_MISSION_OPERATION_CANCELLED:
                return self._retry_or_fail(now, ev.reason, ev.result)
            return self._finish(ev)
        return self._retry_or_fail(now, f"verification download failed: {ev.reason}", ev.result)
