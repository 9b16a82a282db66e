"""vehicles_sim.codec: sequence numbers and the hand-encoded MAVLink 2 extension fields."""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs_planner.mavlink.codec import Codec as GcsCodec
from vehicles_sim.codec import Codec


def _payload(frame: bytes) -> bytes:
    assert frame[0] == 0xFD
    return frame[10 : 10 + frame[1]]


def test_sequence_number_advances_per_frame_and_wraps() -> None:
    codec = Codec(7)
    seqs = [codec.encode(mav.MAVLink_mission_item_reached_message(1))[4] for _ in range(300)]
    assert seqs[:3] == [0, 1, 2]
    assert seqs[256] == 0 and seqs[299] == 43


def test_opaque_id_is_appended_after_the_base_payload_with_zeros_truncated() -> None:
    msg = mav.MAVLink_mission_ack_message(255, 190, 0, 1)
    msg._opaque_id = 0x00ABCDEF
    frame = Codec(7).encode(msg)
    # target_system, target_component, type, mission_type, then opaque_id (uint32 LE) whose
    # zero top byte is truncated, as MAVLink 2 drops trailing zero bytes of a payload
    assert _payload(frame) == bytes([255, 190, 0, 1]) + b"\xef\xcd\xab"
    crc = mav.x25crc(frame[1 : 10 + frame[1]])
    crc.accumulate(bytes([mav.MAVLink_mission_ack_message.crc_extra]))  # CRC_EXTRA unchanged
    assert struct.unpack("<H", frame[-2:])[0] == crc.crc
    decoded = GcsCodec().decode(frame)
    assert len(decoded) == 1 and decoded[0].opaque_id == 0x00ABCDEF
    assert decoded[0].mission_type == 1 and decoded[0].get_srcSystem() == 7


def test_extension_after_truncated_zero_base_fields() -> None:
    # count 0 and mission_type 0 are truncated by pack(); the extension must still sit at offset 5
    msg = mav.MAVLink_mission_count_message(255, 190, 0, 0)
    msg._opaque_id = 5
    payload = _payload(Codec(2).encode(msg))
    assert payload == struct.pack("<HBBB", 0, 255, 190, 0) + b"\x05"
    assert GcsCodec().decode(Codec(2).encode(msg))[0].opaque_id == 5


def test_mission_current_ids_and_no_extension_when_all_zero() -> None:
    msg = mav.MAVLink_mission_current_message(3, 9, 3, 1)
    msg._mission_id, msg._fence_id, msg._rally_id = 0, 0x01020304, 0
    got = GcsCodec().decode(Codec(1).encode(msg))[0]
    assert (got.seq, got.total, got.mission_id, got.fence_id, got.rally_points_id) == (
        3, 9, 0, 0x01020304, 0,
    )  # fmt: skip
    plain = mav.MAVLink_mission_current_message(3, 9, 3, 1)
    plain._mission_id = plain._fence_id = plain._rally_id = 0
    assert _payload(Codec(1).encode(plain)) == struct.pack("<HHBB", 3, 9, 3, 1)
