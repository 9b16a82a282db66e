"""MAVLink 2 framing for one simulated vehicle: pymavlink as the codec, plus extension fields.

pymavlink 2.4.x predates some MAVLink 2 extension fields the simulator sends: ``opaque_id`` on
MISSION_ACK / MISSION_COUNT and ``mission_id``/``fence_id``/``rally_points_id`` on
MISSION_CURRENT. Extensions do not change CRC_EXTRA, so they are appended to the payload here
and the frame re-checksummed; peers with an older dialect simply ignore the extra bytes.
Decoding never raises: malformed bytes are counted.

Signing (``SimSigning``, the vehicle's own copy of the MAVLink 2 rules: the simulator imports
nothing from the ground station): every frame sent is signed; a received frame is accepted when its
signature matches and its timestamp is newer than the last on its stream (a new stream at most a
minute behind our clock), unsigned frames only without ``require``. Drops are counted by kind.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mav

_EXTENSIONS = {
    mav.MAVLINK_MSG_ID_MISSION_ACK: ("_opaque_id",),
    mav.MAVLINK_MSG_ID_MISSION_COUNT: ("_opaque_id",),
    mav.MAVLINK_MSG_ID_MISSION_CURRENT: ("_mission_id", "_fence_id", "_rally_id"),
}


SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01 00:00:00 UTC
_NEW_STREAM_WINDOW = 60 * 100_000  # one minute in 10 us units


def signing_key(text: str) -> bytes:
    """64 hex digits are the key itself; anything else is a passphrase (its SHA-256)."""
    t = text.strip()
    if not t:
        raise ValueError("signing key is empty")
    if len(t) == 64:
        try:
            return bytes.fromhex(t)
        except ValueError:
            pass
    return hashlib.sha256(t.encode()).digest()


def signing_timestamp(unix_s: float) -> int:
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000))


@dataclass(repr=False)
class SimSigning:
    key: bytes
    require: bool = True
    link_id: int = 0
    counters: dict[str, int] = field(
        default_factory=lambda: {"signed_ok": 0, "unsigned": 0, "bad_signature": 0, "replayed": 0}
    )
    _last_out: int = 0
    _streams: dict[tuple[int, int, int], int] = field(default_factory=dict)

    def __repr__(self) -> str:
        return f"SimSigning(require={self.require}, key=<hidden>)"

    def sign(self, frame: bytes, now_ts: int) -> bytes:
        if frame[0] != 0xFD or frame[2] & 1:
            return frame
        self._last_out = max(self._last_out + 1, now_ts)
        head = bytearray(frame[: 10 + frame[1]])
        head[2] |= 1
        msgid = head[7] | head[8] << 8 | head[9] << 16
        crc = mav.x25crc(bytes(head[1:]))
        crc.accumulate(bytes([mav.mavlink_map[msgid].crc_extra]))
        body = bytes(head) + struct.pack("<H", crc.crc)
        body += bytes([self.link_id]) + struct.pack("<Q", self._last_out)[:6]
        return body + hashlib.sha256(self.key + body).digest()[:6]

    def accept(self, frame: bytes, now_ts: int) -> bool:
        signed = len(frame) > 25 and frame[0] == 0xFD and frame[2] & 1
        if not signed:
            self.counters["unsigned"] += 1
            return not self.require
        if not hmac.compare_digest(hashlib.sha256(self.key + frame[:-6]).digest()[:6], frame[-6:]):
            self.counters["bad_signature"] += 1
            return False
        ts = int.from_bytes(frame[-12:-6], "little")
        stream = (frame[-13], frame[5], frame[6])
        last = self._streams.get(stream)
        if (last is not None and ts <= last) or (last is None and ts + _NEW_STREAM_WINDOW < now_ts):
            self.counters["replayed"] += 1
            return False
        self._streams[stream] = ts
        self.counters["signed_ok"] += 1
        return True


class Codec:
    """Encoder/decoder with the vehicle's own sequence numbers and counters."""

    def __init__(self, sysid: int, compid: int = 1, signing: SimSigning | None = None) -> None:
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.bad_frames = 0
        self.signing = signing
        self.rejected_signature = 0
        self.now_ts = 0  # signing timestamp of "now", set by the endpoint

    def encode(self, msg: mav.MAVLink_message) -> bytes:
        """Frame ``msg`` with the next sequence number (pack() alone never advances it)."""
        frame = self._encode(msg)
        return frame if self.signing is None else self.signing.sign(frame, self.now_ts)

    def _encode(self, msg: mav.MAVLink_message) -> bytes:
        frame = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        names = _EXTENSIONS.get(msg.id)
        if names is None:
            return frame
        values = [int(getattr(msg, n, 0) or 0) for n in names]
        if not any(values):
            return frame
        plen = frame[1]
        payload = frame[10 : 10 + plen]
        payload += b"\x00" * (type(msg).unpacker.size - plen)
        payload += struct.pack("<" + "I" * len(values), *values)
        payload = payload.rstrip(b"\x00") or b"\x00"
        header = bytes([0xFD, len(payload)]) + frame[2:10]
        crc = mav.x25crc(header[1:] + payload)
        crc.accumulate(bytes([type(msg).crc_extra]))
        return header + payload + struct.pack("<H", crc.crc)

    def decode(self, data: bytes) -> list[mav.MAVLink_message]:
        """Every valid message in ``data``; anything else is counted in ``bad_frames``."""
        out: list[mav.MAVLink_message] = []
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # pymavlink raises MAVError and struct errors on garbage
            self.bad_frames += 1
            msgs = []
        # A datagram holds whole frames: a partial frame left over is garbage, never the start of
        # the next datagram.
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mav.HEADER_LEN_V1 + 2
        self.mav.have_prefix_error = False
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.bad_frames += 1
            elif self.signing is not None and not self.signing.accept(
                bytes(m.get_msgbuf()), self.now_ts
            ):
                self.rejected_signature += 1
            else:
                out.append(m)
        return out
