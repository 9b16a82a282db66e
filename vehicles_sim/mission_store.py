"""Vehicle side of the MAVLink mission protocol for mission, fence and rally (pure).

A sans-IO state machine: :meth:`MissionStore.receive` takes a decoded pymavlink message and
the time ``now`` (wall seconds: protocol timeouts are about the link, not the simulated
flight) and returns the messages to send; :meth:`MissionStore.on_timer` re-requests a stalled
item and cancels a dead upload; :meth:`MissionStore.deadline` says when to call it next.

Behaviour (ArduPilot unless noted): seq 0 of a mission is home when ``home_placeholder`` (what a
GCS sends there is accepted and discarded, a download returns the real home); uploads are
answered with MISSION_REQUEST_INT (legacy MISSION_REQUEST like ArduCopter 4.7 when
``legacy_requests``); MISSION_ITEM_INT and legacy MISSION_ITEM are accepted; an item is
re-requested every ``rerequest_s`` (and at once when the GCS resends an item already held, as
PX4 does, with ``rerequest_on_duplicate``) and the upload cancelled after ``stall_s`` of silence; one
uploader at a time (others, and downloads of that type, get DENIED); uploads are
double-buffered (PX4-like: a failed or partial upload leaves the previous items intact); a
repeated last item is answered with the ACK again; with ``ardupilot_frames`` a download maps
the _INT frames to their float twins and frame 2 to frame 0 at zero, as ArduCopter 4.7 does; ``opaque_id`` (a CRC32 of the items,
PX4-like; 0 when empty) rides on ACK and COUNT as the ``_opaque_id`` attribute of the outgoing
message, which the endpoint encodes as the MAVLink 2 extension field.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from pymavlink.dialects.v20 import ardupilotmega as mav

from . import items as it
from .fence import validate_fence
from .items import MissionItem

DEFAULT_LIMITS = {it.MISSION: 650, it.FENCE: 70, it.RALLY: 46}
LAST_ACK_MEMORY_S = 10.0
DUPLICATE_REREQUEST_GAP_S = 0.02


@dataclass
class _Upload:
    mission_type: int
    sysid: int
    compid: int
    count: int
    received: list[MissionItem] = field(default_factory=list)
    last_rx_s: float = 0.0
    last_request_s: float = 0.0


@dataclass
class _Completed:
    mission_type: int
    sysid: int
    compid: int
    last_seq: int
    at_s: float
    result: int


def opaque_id(items: list[MissionItem]) -> int:
    """CRC32 over the packed items (PX4 style); 0 for no items, as MISSION_CURRENT's
    mission_id/fence_id/rally_points_id say "none loaded", else never 0 (0 means unsupported)."""
    if not items:
        return 0
    crc = 0
    for item in items:
        crc = zlib.crc32(
            struct.pack(
                "<HHBBffffIIf",
                item.seq & 0xFFFF,
                item.command & 0xFFFF,
                item.frame & 0xFF,
                item.autocontinue & 0xFF,
                item.param1,
                item.param2,
                item.param3,
                item.param4,
                item.x & 0xFFFFFFFF,
                item.y & 0xFFFFFFFF,
                item.z,
            ),
            crc,
        )
    return crc or 1


def item_from_message(msg: object) -> MissionItem:
    """MISSION_ITEM_INT or legacy MISSION_ITEM -> a stored item (degE7 for global frames)."""
    frame = int(msg.frame)  # type: ignore[attr-defined]
    x, y = msg.x, msg.y  # type: ignore[attr-defined]
    if msg.get_type() == "MISSION_ITEM":  # type: ignore[attr-defined]
        scale = 1e7 if frame in it.ACCEPTED_FRAMES and frame != it.FRAME_MISSION else 1.0
        x, y = int(round(float(x) * scale)), int(round(float(y) * scale))
    return MissionItem(
        seq=int(msg.seq),  # type: ignore[attr-defined]
        frame=frame,
        command=int(msg.command),  # type: ignore[attr-defined]
        current=int(msg.current),  # type: ignore[attr-defined]
        autocontinue=int(msg.autocontinue),  # type: ignore[attr-defined]
        param1=float(msg.param1),  # type: ignore[attr-defined]
        param2=float(msg.param2),  # type: ignore[attr-defined]
        param3=float(msg.param3),  # type: ignore[attr-defined]
        param4=float(msg.param4),  # type: ignore[attr-defined]
        x=int(x),
        y=int(y),
        z=float(msg.z),  # type: ignore[attr-defined]
        mission_type=int(getattr(msg, "mission_type", 0) or 0),
    )


def item_message(item: MissionItem, ts: int, tc: int, legacy: bool = False) -> object:
    if legacy:
        scale = 1e-7 if item.frame != it.FRAME_MISSION else 1.0
        return mav.MAVLink_mission_item_message(
            ts, tc, item.seq, item.frame, item.command, item.current, item.autocontinue,
            item.param1, item.param2, item.param3, item.param4,
            item.x * scale, item.y * scale, item.z, item.mission_type,
        )  # fmt: skip
    return mav.MAVLink_mission_item_int_message(
        ts, tc, item.seq, item.frame, item.command, item.current, item.autocontinue,
        item.param1, item.param2, item.param3, item.param4,
        item.x, item.y, item.z, item.mission_type,
    )  # fmt: skip


_ARDUPILOT_FRAME_MAP = {
    it.FRAME_GLOBAL_INT: it.FRAME_GLOBAL,
    it.FRAME_GLOBAL_RELATIVE_ALT_INT: it.FRAME_GLOBAL_RELATIVE_ALT,
    it.FRAME_GLOBAL_TERRAIN_ALT_INT: it.FRAME_GLOBAL_TERRAIN_ALT,
}


def ardupilot_download_view(item: MissionItem) -> MissionItem:
    """How ArduCopter 4.7 returns a stored item: no _INT frames; frame 2 as frame 0 at zero."""
    if item.frame == it.FRAME_MISSION:
        return replace(item, frame=it.FRAME_GLOBAL, x=0, y=0, z=0.0)
    return replace(item, frame=_ARDUPILOT_FRAME_MAP.get(item.frame, item.frame))


_GLOBAL_FRAMES = it.ACCEPTED_FRAMES - {it.FRAME_MISSION}


def _coordinate_error(item: MissionItem) -> int | None:
    """INVALID_PARAM5_X / 6_Y for a latitude / longitude off the globe in a global frame (a
    legacy float MISSION_ITEM can carry any number there), else None."""
    if item.frame not in _GLOBAL_FRAMES:
        return None
    if not -900_000_000 <= item.x <= 900_000_000:
        return it.MISSION_INVALID_PARAM5_X
    if not -1_800_000_000 <= item.y <= 1_800_000_000:
        return it.MISSION_INVALID_PARAM6_Y
    return None


def _ack(ts: int, tc: int, result: int, mission_type: int, opaque: int = 0) -> object:
    msg = mav.MAVLink_mission_ack_message(ts, tc, result, mission_type)
    msg._opaque_id = opaque
    return msg


class MissionStore:
    """Mission, fence and rally items of one vehicle and the transfers that change them."""

    def __init__(
        self,
        sysid: int,
        home_item: Callable[[], MissionItem],
        compid: int = 1,
        home_placeholder: bool = True,
        legacy_requests: bool = False,
        limits: dict[int, int] | None = None,
        rerequest_s: float = 0.5,
        stall_s: float = 8.0,
        ardupilot_frames: bool = False,
        rerequest_on_duplicate: bool = True,
    ) -> None:
        self.sysid = sysid
        self.rerequest_on_duplicate = rerequest_on_duplicate
        self.compid = compid
        self.home_item = home_item
        self.home_placeholder = home_placeholder
        self.legacy_requests = legacy_requests
        self.limits = dict(DEFAULT_LIMITS if limits is None else limits)
        self.rerequest_s = rerequest_s
        self.stall_s = stall_s
        self.ardupilot_frames = ardupilot_frames
        self._items: dict[int, list[MissionItem]] = {it.MISSION: [], it.FENCE: [], it.RALLY: []}
        self._opaque: dict[int, int] = {t: opaque_id([]) for t in self._items}
        self._upload: _Upload | None = None
        self._completed: _Completed | None = None
        self._changed: list[int] = []
        self.mission_busy = False  # set by the owner while a mission runs (CLEAR_ALL refused)
        self.counters = {"uploads": 0, "downloads": 0, "denied": 0, "cancelled": 0, "ignored": 0}

    # ------------------------------------------------------------------ queries
    def items(self, mission_type: int = it.MISSION) -> list[MissionItem]:
        """Stored items; for a mission with the placeholder, seq 0 is the current home."""
        stored = list(self._items[mission_type])
        if mission_type == it.MISSION and self.home_placeholder and stored:
            stored[0] = self.home_item()
        return stored

    def opaque_id(self, mission_type: int = it.MISSION) -> int:
        return self._opaque[mission_type]

    def drain_changes(self) -> list[int]:
        out, self._changed = self._changed, []
        return out

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    def deadline(self) -> float | None:
        up = self._upload
        if up is None:
            return None
        return min(up.last_request_s + self.rerequest_s, up.last_rx_s + self.stall_s)

    def reset(self) -> None:
        """Reboot: items are gone (the simulator keeps no mission storage across a reboot)."""
        for t in self._items:
            self._set(t, [])
        self._upload = None
        self._completed = None

    # ------------------------------------------------------------------ input
    def receive(self, msg: object, now: float) -> list[object]:
        kind = msg.get_type()  # type: ignore[attr-defined]
        handler = _HANDLERS.get(kind)
        if handler is None:
            return []
        target = getattr(msg, "target_system", self.sysid)
        if target not in (self.sysid, 0):
            self.counters["ignored"] += 1
            return []
        try:
            return handler(self, msg, now)
        except (ValueError, OverflowError):  # NaN or absurd numbers in a field: drop the message
            self.counters["ignored"] += 1
            return []

    def on_timer(self, now: float) -> list[object]:
        up = self._upload
        if up is None:
            return []
        # compare against the same sums deadline() returns, so a timer fired exactly at the
        # deadline always acts (now - last >= d can be false by float rounding when now == last + d)
        if now >= up.last_rx_s + self.stall_s:
            self._upload = None
            self.counters["cancelled"] += 1
            return [_ack(up.sysid, up.compid, it.MISSION_OPERATION_CANCELLED, up.mission_type)]
        if now >= up.last_request_s + self.rerequest_s:
            return [self._request(up, now)]
        return []

    # ------------------------------------------------------------------ handlers
    def _src(self, msg: object) -> tuple[int, int]:
        return msg.get_srcSystem(), msg.get_srcComponent()  # type: ignore[attr-defined]

    def _busy_for(self, sysid: int, compid: int) -> bool:
        up = self._upload
        return up is not None and (up.sysid, up.compid) != (sysid, compid)

    def _on_count(self, msg: object, now: float) -> list[object]:
        sysid, compid = self._src(msg)
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        count = int(msg.count)  # type: ignore[attr-defined]
        if mtype not in self._items:
            return [_ack(sysid, compid, it.MISSION_UNSUPPORTED, mtype)]
        if self._busy_for(sysid, compid):
            self.counters["denied"] += 1
            return [_ack(sysid, compid, it.MISSION_DENIED, mtype)]
        self._upload = None  # the same uploader may restart
        if count > self.limits[mtype]:
            return [_ack(sysid, compid, it.MISSION_NO_SPACE, mtype)]
        if count == 0:
            self._set(mtype, [])
            return [_ack(sysid, compid, it.MISSION_ACCEPTED, mtype, self._opaque[mtype])]
        up = _Upload(mtype, sysid, compid, count, last_rx_s=now)
        self._upload = up
        self._completed = None
        return [self._request(up, now)]

    def _request(self, up: _Upload, now: float) -> object:
        up.last_request_s = now
        seq = len(up.received)
        if self.legacy_requests:
            return mav.MAVLink_mission_request_message(up.sysid, up.compid, seq, up.mission_type)
        return mav.MAVLink_mission_request_int_message(up.sysid, up.compid, seq, up.mission_type)

    def _on_item(self, msg: object, now: float) -> list[object]:
        sysid, compid = self._src(msg)
        item = item_from_message(msg)
        up = self._upload
        if up is None or (up.sysid, up.compid) != (sysid, compid):
            done = self._completed
            if (
                up is None
                and done is not None
                and (done.sysid, done.compid, done.mission_type)
                == (sysid, compid, item.mission_type)
                and item.seq == done.last_seq
                and now - done.at_s <= LAST_ACK_MEMORY_S
            ):
                # The GCS lost our ACK and resent its last item: tell it again.
                return [
                    _ack(
                        sysid,
                        compid,
                        done.result,
                        done.mission_type,
                        self._opaque[done.mission_type],
                    )
                ]
            self.counters["ignored"] += 1
            return []
        if item.mission_type != up.mission_type or item.seq != len(up.received):
            # A duplicate or a reordered item: the GCS resent one we hold because our request
            # for the next was lost. Ask again for what we want now (PX4's "request next item
            # again"), unless a request went out a moment ago (its answer is on the way: asking
            # once more per duplicate would double the traffic on every round).
            self.counters["ignored"] += 1
            if (
                self.rerequest_on_duplicate
                and item.mission_type == up.mission_type
                and now - up.last_request_s >= DUPLICATE_REREQUEST_GAP_S
            ):
                return [self._request(up, now)]
            return []
        placeholder = up.mission_type == it.MISSION and self.home_placeholder and item.seq == 0
        if up.mission_type == it.MISSION and item.frame not in it.ACCEPTED_FRAMES:
            if not placeholder:
                self._upload = None
                return [_ack(sysid, compid, it.MISSION_UNSUPPORTED_FRAME, up.mission_type)]
        bad = None if placeholder else _coordinate_error(item)
        if bad is not None:
            # ArduPilot's check_lat/check_lng: the upload ends with INVALID_PARAM5_X / 6_Y
            self._upload = None
            return [_ack(sysid, compid, bad, up.mission_type)]
        up.received.append(item)
        up.last_rx_s = now
        if len(up.received) < up.count:
            return [self._request(up, now)]
        return self._finish(up, now)

    def _finish(self, up: _Upload, now: float) -> list[object]:
        self._upload = None
        new = list(up.received)
        result = it.MISSION_ACCEPTED
        if up.mission_type == it.FENCE and validate_fence(new) is not None:
            result = it.MISSION_ERROR
        if result == it.MISSION_ACCEPTED:
            self._set(up.mission_type, new)
            self.counters["uploads"] += 1
        self._completed = _Completed(
            up.mission_type, up.sysid, up.compid, up.count - 1, now, result
        )
        opaque = self._opaque[up.mission_type] if result == it.MISSION_ACCEPTED else 0
        return [_ack(up.sysid, up.compid, result, up.mission_type, opaque)]

    def _set(self, mtype: int, new: list[MissionItem]) -> None:
        if mtype == it.MISSION and self.home_placeholder and new:
            new[0] = self.home_item()
        self._items[mtype] = new
        body = new[1:] if mtype == it.MISSION and self.home_placeholder else new
        self._opaque[mtype] = opaque_id(body)
        self._changed.append(mtype)

    def _on_request_list(self, msg: object, now: float) -> list[object]:
        sysid, compid = self._src(msg)
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        if mtype not in self._items:
            return [_ack(sysid, compid, it.MISSION_UNSUPPORTED, mtype)]
        if self._upload is not None and self._upload.mission_type == mtype:
            self.counters["denied"] += 1
            return [_ack(sysid, compid, it.MISSION_DENIED, mtype)]
        self.counters["downloads"] += 1
        count = mav.MAVLink_mission_count_message(sysid, compid, len(self._items[mtype]), mtype)
        count._opaque_id = self._opaque[mtype]
        return [count]

    def _on_request(self, msg: object, now: float) -> list[object]:
        sysid, compid = self._src(msg)
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        seq = int(msg.seq)  # type: ignore[attr-defined]
        if mtype not in self._items:
            return [_ack(sysid, compid, it.MISSION_UNSUPPORTED, mtype)]
        if self._upload is not None and self._upload.mission_type == mtype:
            self.counters["denied"] += 1
            return [_ack(sysid, compid, it.MISSION_DENIED, mtype)]
        stored = self.items(mtype)
        if not 0 <= seq < len(stored):
            return [_ack(sysid, compid, it.MISSION_INVALID_SEQUENCE, mtype)]
        legacy = msg.get_type() == "MISSION_REQUEST"  # type: ignore[attr-defined]
        item = stored[seq].with_seq(seq)
        if self.ardupilot_frames and mtype == it.MISSION:
            item = ardupilot_download_view(item)
        return [item_message(item, sysid, compid, legacy=legacy)]

    def _on_clear_all(self, msg: object, now: float) -> list[object]:
        sysid, compid = self._src(msg)
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        types = list(self._items) if mtype == it.ALL else [mtype]
        if any(t not in self._items for t in types):
            return [_ack(sysid, compid, it.MISSION_UNSUPPORTED, mtype)]
        if self._upload is not None or (self.mission_busy and it.MISSION in types):
            self.counters["denied"] += 1
            return [_ack(sysid, compid, it.MISSION_DENIED, mtype)]
        for t in types:
            self._set(t, [])
        return [_ack(sysid, compid, it.MISSION_ACCEPTED, mtype)]


_HANDLERS: dict[str, Callable[[MissionStore, object, float], list[object]]] = {
    "MISSION_COUNT": MissionStore._on_count,
    "MISSION_ITEM_INT": MissionStore._on_item,
    "MISSION_ITEM": MissionStore._on_item,
    "MISSION_REQUEST_LIST": MissionStore._on_request_list,
    "MISSION_REQUEST_INT": MissionStore._on_request,
    "MISSION_REQUEST": MissionStore._on_request,
    "MISSION_CLEAR_ALL": MissionStore._on_clear_all,
}
