"""MAVLink 2 framing for one simulated vehicle: pymavlink as the codec, plus extension fields.

pymavlink 2.4.x predates some MAVLink 2 extension fields the simulator sends: ``opaque_id`` on
MISSION_ACK / MISSION_COUNT and ``mission_id``/``fence_id``/``rally_points_id`` on
MISSION_CURRENT. Extensions do not change CRC_EXTRA, so they are appended to the payload here
and the frame re-checksummed; peers with an older dialect simply ignore the extra bytes.
Decoding never raises: malformed bytes are counted.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import ardupilotmega as mav

_EXTENSIONS = {
    mav.MAVLINK_MSG_ID_MISSION_ACK: ("_opaque_id",),
    mav.MAVLINK_MSG_ID_MISSION_COUNT: ("_opaque_id",),
    mav.MAVLINK_MSG_ID_MISSION_CURRENT: ("_mission_id", "_fence_id", "_rally_id"),
}


class Codec:
    """Encoder/decoder with the vehicle's own sequence numbers and counters."""

    def __init__(self, sysid: int, compid: int = 1) -> None:
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.bad_frames = 0

    def encode(self, msg: mav.MAVLink_message) -> bytes:
        """Frame ``msg`` with the next sequence number (pack() alone never advances it)."""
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
            else:
                out.append(m)
        return out
