"""MAVLink 2 framing for one peer: bytes <-> pymavlink message objects, and the GCS heartbeat.

pymavlink is used as the codec only: no connection objects, no sockets. A ``Codec`` keeps the parser
state of one byte stream, so the edge keeps one Codec per peer address (partial frames from two
vehicles must never be spliced together). Decoding never raises: garbage and CRC failures are
counted in ``bad_packets`` and skipped. With a ``Signing`` (signing.py, usually shared by every
codec of one link so a replay from another address is caught too) every outgoing frame is signed
and every incoming one checked after its CRC: a rejected frame is skipped whole and counted in
``rejected_signature``. Decoded MISSION_ACK / MISSION_COUNT carry ``opaque_id`` and
MISSION_CURRENT ``mission_id`` / ``fence_id`` / ``rally_points_id``: MAVLink 2 extensions this
pymavlink does not know, read from the frame (0 when the sender has none).
"""

from __future__ import annotations

import struct
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.mavlink.signing import Signing, Verdict

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER

_MARKER_V1 = 0xFE
_MARKER_V2 = 0xFD
_MAX_BUFFER = 1 << 16
_REJECTED = object()  # _try_decode: a good frame the signing check refused

# MAVLink 2 extension fields pymavlink 2.4.x does not know: (name, payload offset, struct format).
# Extensions leave CRC_EXTRA unchanged, so they ride at the end of a valid frame; MAVLink 2
# truncates trailing zero bytes, hence the zero padding before reading.
_EXTENSIONS: dict[str, tuple[tuple[str, int, str], ...]] = {
    "MISSION_ACK": (("opaque_id", 4, "<I"),),
    "MISSION_COUNT": (("opaque_id", 5, "<I"),),
    "MISSION_CURRENT": (
        ("mission_id", 6, "<I"),
        ("fence_id", 10, "<I"),
        ("rally_points_id", 14, "<I"),
    ),
}


def read_extensions(msg: Any) -> None:
    """Set the extension fields above as attributes of a decoded message (0 when absent)."""
    fields = _EXTENSIONS.get(msg.get_type())
    if fields is None or hasattr(msg, fields[0][0]):
        return
    buf = bytes(msg.get_msgbuf() or b"")
    payload = (buf[10 : 10 + buf[1]] if len(buf) > 10 and buf[0] == _MARKER_V2 else b"") + bytes(24)
    for name, offset, fmt in fields:
        setattr(msg, name, struct.unpack_from(fmt, payload, offset)[0])


def _next_marker(buf: bytearray, start: int) -> int:
    a = buf.find(_MARKER_V2, start)
    b = buf.find(_MARKER_V1, start)
    if a < 0:
        return b
    if b < 0:
        return a
    return min(a, b)


def _frame_size(buf: bytearray, i: int) -> int | None:
    """Total frame length for the frame starting at ``i``, or None while the header is incomplete."""
    if len(buf) - i < 3:
        return None
    length = buf[i + 1]
    if buf[i] == _MARKER_V2:
        signed = buf[i + 2] & 0x01
        return 10 + length + 2 + (13 if signed else 0)
    return 6 + length + 2


class Codec:
    """Encoder (our ids, our sequence counter) and robust decoder for one peer's byte stream."""

    def __init__(
        self,
        src_system: int = GCS_SYSTEM_ID,
        src_component: int = GCS_COMPONENT_ID,
        signing: Signing | None = None,
    ) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self.mav.robust_parsing = True  # bad bytes become MAVLink_bad_data instead of exceptions
        self.signing = signing
        self.rejected_signature = 0  # well-formed frames the signing check refused
        self.unsigned_from: set[int] = set()  # system ids heard unsigned (refused or accepted)
        self.now_ts = 0  # signing timestamp of "now" (10 us units since 2015), set by the caller
        self.bad_packets = 0  # garbage, CRC errors, undecodable frames
        self.unknown_packets = 0  # valid framing but a message id this dialect does not know
        self.packets_decoded = 0
        self._buf = bytearray()

    @property
    def src_system(self) -> int:
        return int(self.mav.srcSystem)

    @property
    def src_component(self) -> int:
        return int(self.mav.srcComponent)

    def encode(self, msg: Any, dest_sysid: int | None = None) -> bytes:
        """Frame ``msg`` as MAVLink 2 with our system/component ids and the next sequence number
        (signed with the key of ``dest_sysid`` when signing)."""
        data = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        if self.signing is not None:
            data = self.signing.sign(data, self.now_ts, dest_sysid)
        return data

    def decode(self, data: bytes) -> list[Any]:
        """Feed raw bytes; return the complete, CRC-checked messages they finish (maybe none).

        Framing is done here rather than by pymavlink's parser because that parser skips a whole
        claimed frame length on a CRC error, which can swallow the good frames after a burst of
        garbage; we resynchronise one byte after a bad start marker instead.
        """
        self._buf.extend(data)
        out: list[Any] = []
        i = 0
        buf = self._buf
        while True:
            j = _next_marker(buf, i)
            if j < 0:
                if len(buf) > i:
                    self.bad_packets += 1
                i = len(buf)
                break
            if j > i:
                self.bad_packets += 1  # bytes before a start marker
            i = j
            size = _frame_size(buf, i)
            if size is None or len(buf) - i < size:
                # Incomplete: either a real frame still arriving or a fake marker in garbage.
                # If a complete valid frame starts later in the buffer, the marker was garbage.
                k = self._later_valid_frame(buf, i + 1)
                if k is None:
                    break
                self.bad_packets += 1
                i = k
                continue
            msg = self._try_decode(buf, i, size)
            if msg is _REJECTED:
                self.rejected_signature += 1
                i += size  # a whole, well-formed frame: skip it, do not resynchronise inside it
                continue
            if msg is None:
                self.bad_packets += 1
                i += 1  # resynchronise on the next marker
                continue
            self.packets_decoded += 1
            out.append(msg)
            i += size
        del buf[:i]
        if len(buf) > _MAX_BUFFER:
            self.bad_packets += 1
            buf.clear()
        return out

    def _try_decode(self, buf: bytearray, i: int, size: int) -> Any | None:
        try:
            msg = self.mav.decode(bytearray(buf[i : i + size]))
        except Exception:
            return None
        kind = msg.get_type()
        if kind == "BAD_DATA" or kind.startswith("UNKNOWN"):
            # an unknown id cannot be CRC-checked: treat as noise so it cannot swallow frames
            self.unknown_packets += 1
            return None
        if self.signing is not None:
            verdict = self.signing.check(bytes(buf[i : i + size]), self.now_ts)
            if verdict is Verdict.UNSIGNED:  # refused or (without require) accepted
                self.unsigned_from.add(msg.get_srcSystem())
            if not self.signing.accepts(verdict):
                return _REJECTED
        read_extensions(msg)
        return msg

    def _later_valid_frame(self, buf: bytearray, start: int) -> int | None:
        k = _next_marker(buf, start)
        while k >= 0:
            size = _frame_size(buf, k)
            if size is not None and len(buf) - k >= size:
                try:
                    msg = self.mav.decode(bytearray(buf[k : k + size]))
                    if not msg.get_type().startswith(("UNKNOWN", "BAD_DATA")):
                        return k
                except Exception:
                    pass
            k = _next_marker(buf, k + 1)
        return None


def heartbeat(system_status: int = mavlink2.MAV_STATE_ACTIVE) -> Any:
    """The 1 Hz GCS heartbeat: MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, no modes."""
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, system_status, 3
    )
