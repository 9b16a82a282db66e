"""mavlink.signing and the codec's signing path, pure (no sockets, timestamps given)."""

from __future__ import annotations

import hashlib

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.mavlink.codec import Codec
from gcs_planner.mavlink.signing import (
    NEW_STREAM_WINDOW,
    Signing,
    SigningError,
    Verdict,
    sign_frame,
    timestamp_from_unix,
)

KEY = hashlib.sha256(b"k").digest()
NOW = timestamp_from_unix(1.8e9)


def frame(seq: int = 0, sysid: int = 1) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.seq = seq
    return bytes(mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(mav))


def test_our_signature_is_what_pymavlink_checks() -> None:
    signed = sign_frame(frame(), KEY, 2, NOW)
    rx = mavlink2.MAVLink(None)
    rx.signing.secret_key = KEY
    rx.signing.timestamp = NOW
    msg = rx.decode(bytearray(signed))
    assert msg.get_type() == "HEARTBEAT" and rx.signing.goodsig_count == 1
    rx2 = mavlink2.MAVLink(None)
    rx2.signing.secret_key = hashlib.sha256(b"other").digest()
    with pytest.raises(mavlink2.MAVError):
        rx2.decode(bytearray(signed))


def test_pymavlink_signature_passes_our_check_and_replays_do_not() -> None:
    tx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    tx.signing.secret_key, tx.signing.sign_outgoing, tx.signing.timestamp = KEY, True, NOW
    first = bytes(mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(tx))
    second = bytes(mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(tx))
    s = Signing(KEY)
    assert s.check(first, NOW) is Verdict.OK
    assert s.check(first, NOW) is Verdict.REPLAY  # a duplicate is a replay
    assert s.check(second, NOW) is Verdict.OK
    assert s.check(first, NOW) is Verdict.REPLAY  # and so is a late one
    assert s.check(frame(), NOW) is Verdict.UNSIGNED and not s.accepts(Verdict.UNSIGNED)
    assert s.counters.as_dict() == {
        "signed_ok": 2,
        "unsigned_accepted": 0,
        "unsigned_dropped": 1,
        "bad_signature": 0,
        "replayed": 2,
    }


def test_new_stream_window_and_tampering() -> None:
    s = Signing(KEY)
    old = sign_frame(frame(sysid=3), KEY, 0, NOW - NEW_STREAM_WINDOW - 1)
    assert s.check(old, NOW) is Verdict.REPLAY  # a new stream more than a minute in the past
    ok = sign_frame(frame(sysid=4), KEY, 0, NOW - 10)
    bad = bytearray(ok)
    bad[12] ^= 1  # one payload bit
    assert s.check(bytes(bad), NOW) is Verdict.BAD_SIGNATURE
    assert s.check(ok, NOW) is Verdict.OK  # the forgery did not move the stream
    with pytest.raises(SigningError):
        Signing(b"short")
    assert "hidden" in repr(Signing(KEY)) and KEY.hex() not in repr(Signing(KEY))


def test_codec_signs_checks_and_skips_a_rejected_frame_whole() -> None:
    tx = Codec(1, 1, Signing(KEY, link_id=1))
    tx.now_ts = NOW
    hb = mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)
    good1, good2 = tx.encode(hb), tx.encode(hb)
    forged = sign_frame(frame(seq=9), hashlib.sha256(b"x").digest(), 1, NOW + 5)
    unsigned = frame(seq=10)
    rx = Codec(255, 190, Signing(KEY))
    rx.now_ts = NOW
    stream = b"\x01\xfe\xfd" + good1 + forged + unsigned + good1 + good2
    got = []
    for i in range(0, len(stream), 7):  # any chunking
        got += rx.decode(stream[i : i + 7])
    assert [m.get_header().seq for m in got] == [0, 1]  # the two good ones, once each
    assert rx.rejected_signature == 3 and rx.unsigned_from == {1}


def test_codec_notes_unsigned_senders_also_when_it_accepts_them() -> None:
    """Provisioning (TcpLink) reads ``unsigned_from``: a link that accepts unsigned frames
    (``--signing-allow-unsigned``) must still learn who sends them, or it never provisions."""
    rx = Codec(255, 190, Signing(KEY, require=False))
    rx.now_ts = NOW
    got = rx.decode(frame(sysid=3))
    assert [m.get_srcSystem() for m in got] == [3] and rx.unsigned_from == {3}
    assert rx.rejected_signature == 0
