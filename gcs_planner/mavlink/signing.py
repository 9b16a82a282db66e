"""PURE MAVLink 2 message signing: keys, signing a frame, checking one (replay included).

A signed frame sets bit 0 of the header's incompat flags (so its CRC changes) and carries 13 more
bytes: link id (1), timestamp (6, little endian, units of 10 us since 2015-01-01 00:00 UTC) and the
first 6 bytes of SHA-256(secret key + header + payload + CRC + link id + timestamp).

A receiver accepts a frame whose signature matches and whose timestamp is newer than the last one
accepted on its stream (link id, system id, component id); the first frame of a new stream may be
at most one minute older than our own clock. Everything else is a replay (an old or repeated
frame: network duplicates and reordered frames too, as the specification wants) or a bad
signature. The hash is checked first: a forged frame must never move a stream's timestamp (it
would lock the real sender out). With ``require`` unsigned frames are dropped as well; every drop
is counted by kind.

Keys: 32 bytes, the team's and/or one per vehicle system id (a vehicle's own key signs what is sent
to it and checks what it sends). ``key_from_text`` takes 64 hex digits as the key itself, anything else as a
passphrase whose SHA-256 is the key (what MAVProxy's ``signing setup`` does). A key never appears
in a repr, a log line or a report. Nothing here reads a clock: callers pass timestamps
(``timestamp_from_unix``).
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import struct
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.errors import GcsPlannerError

EPOCH_UNIX_S = 1420070400  # 2015-01-01 00:00:00 UTC
NEW_STREAM_WINDOW = 60 * 100_000  # one minute, in 10 us units
SIGNATURE_LEN = 13
_IFLAG_SIGNED = 0x01
_MARKER_V2 = 0xFD


class SigningError(GcsPlannerError):
    """A signing key cannot be read or is not usable."""


class Verdict(enum.Enum):
    OK = "signed"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad signature"
    REPLAY = "replayed or stale timestamp"


def timestamp_from_unix(unix_s: float) -> int:
    return max(0, int((unix_s - EPOCH_UNIX_S) * 100_000))


def key_from_text(text: str) -> bytes:
    t = text.strip()
    if not t:
        raise SigningError("signing key is empty")
    if len(t) == 64:
        try:
            return bytes.fromhex(t)
        except ValueError:
            pass
    return hashlib.sha256(t.encode()).digest()


def load_key_file(path: str | Path) -> bytes:
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise SigningError(f"signing key file {path}: cannot read ({exc.strerror})") from None
    try:
        return key_from_text(text)
    except SigningError:
        raise SigningError(f"signing key file {path} is empty") from None


def _crc(frame_wo_crc: bytes, crc_extra: int) -> int:
    crc = mavlink2.x25crc(frame_wo_crc[1:])
    crc.accumulate(bytes([crc_extra]))
    return int(crc.crc)


def _signature(key: bytes, signed_part: bytes) -> bytes:
    return hashlib.sha256(key + signed_part).digest()[:6]


def sign_frame(frame: bytes, key: bytes, link_id: int, timestamp: int) -> bytes:
    """An unsigned MAVLink 2 frame, signed (flag set, CRC recomputed, signature appended)."""
    if not frame or frame[0] != _MARKER_V2:
        raise ValueError("only MAVLink 2 frames can be signed")
    if frame[2] & _IFLAG_SIGNED:
        return frame
    msgid = frame[7] | frame[8] << 8 | frame[9] << 16
    crc_extra = mavlink2.mavlink_map[msgid].crc_extra
    plen = frame[1]
    head = bytearray(frame[: 10 + plen])
    head[2] |= _IFLAG_SIGNED
    body = bytes(head) + struct.pack("<H", _crc(bytes(head), crc_extra))
    body += bytes([link_id & 0xFF]) + struct.pack("<Q", timestamp)[:6]
    return body + _signature(key, body)


def frame_parts(frame: bytes) -> tuple[int, int, int, int] | None:
    """(link id, timestamp, system id, component id) of a signed MAVLink 2 frame, else None."""
    if len(frame) < 12 + SIGNATURE_LEN or frame[0] != _MARKER_V2 or not frame[2] & _IFLAG_SIGNED:
        return None
    sig = frame[-SIGNATURE_LEN:]
    ts = int.from_bytes(sig[1:7], "little")
    return sig[0], ts, frame[5], frame[6]


@dataclass
class SigningCounters:
    signed_ok: int = 0
    unsigned_accepted: int = 0
    unsigned_dropped: int = 0
    bad_signature: int = 0
    replayed: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass(repr=False)
class Signing:
    """One link's signing: the key, our outgoing timestamps, the receive check and its counts."""

    key: bytes | None  # the team's key (None: only the per-vehicle keys)
    link_id: int = 0
    require: bool = True  # drop unsigned frames (else accept and count them)
    keys: dict[int, bytes] = field(default_factory=dict)  # per vehicle system id
    counters: SigningCounters = field(default_factory=SigningCounters)
    _last_out: int = 0
    _streams: dict[tuple[int, int, int], int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        every = ([] if self.key is None else [self.key]) + list(self.keys.values())
        if not every:
            raise SigningError("signing needs a key (the team's or a vehicle's)")
        if any(len(k) != 32 for k in every):
            raise SigningError("a MAVLink signing key is 32 bytes")

    def __repr__(self) -> str:
        return (
            f"Signing(link_id={self.link_id}, require={self.require}, key=<hidden>, "
            f"vehicle keys={sorted(self.keys)})"
        )

    @property
    def per_vehicle(self) -> bool:
        return bool(self.keys)

    def key_for(self, sysid: int | None) -> bytes | None:
        """The key of a vehicle (its own, else the team's)."""
        if sysid is not None and sysid in self.keys:
            return self.keys[sysid]
        return self.key

    def sign(self, frame: bytes, now_ts: int, sysid: int | None = None) -> bytes:
        """Sign an outgoing frame for ``sysid``; timestamps strictly increase even within one
        10 us tick. Without a key for ``sysid`` the frame goes unsigned (counted nowhere: the
        vehicle decides)."""
        key = self.key_for(sysid)
        if key is None:
            return frame
        self._last_out = max(self._last_out + 1, now_ts)
        return sign_frame(frame, key, self.link_id, self._last_out)

    def check(self, frame: bytes, now_ts: int) -> Verdict:
        """Verdict on one complete incoming frame (counted); streams advance only on OK."""
        parts = frame_parts(frame)
        if parts is None:
            if self.require:
                self.counters.unsigned_dropped += 1
            else:
                self.counters.unsigned_accepted += 1
            return Verdict.UNSIGNED
        link_id, ts, sysid, compid = parts
        key = self.key_for(sysid)
        if key is None or not hmac.compare_digest(_signature(key, frame[:-6]), frame[-6:]):
            self.counters.bad_signature += 1
            return Verdict.BAD_SIGNATURE
        stream = (link_id, sysid, compid)
        last = self._streams.get(stream)
        if (last is not None and ts <= last) or (last is None and ts + NEW_STREAM_WINDOW < now_ts):
            self.counters.replayed += 1
            return Verdict.REPLAY
        self._streams[stream] = ts
        self.counters.signed_ok += 1
        return Verdict.OK

    def accepts(self, verdict: Verdict) -> bool:
        return verdict is Verdict.OK or (verdict is Verdict.UNSIGNED and not self.require)
