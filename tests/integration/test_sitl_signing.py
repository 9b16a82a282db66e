"""MAVLink 2 signing against one real ArduCopter SITL (speed-up 1), over TCP, with the daemon's hub.

What ArduPilot does (GCS_Signing.cpp; measured here on this build): SETUP_SIGNING (accepted only
when disarmed) stores the key and turns it on for every channel at once, after which every frame it
sends is signed; its channel 0 (SERIAL0) still accepts anything, even replays, while SERIAL1 and
SERIAL2 drop unsigned, badly signed and replayed frames (one stream table for all channels, keyed
by link id, system and component). The checks, in order, on one instance:

1. the daemon's hub on SERIAL0 with a key and ``signing_provision`` hears ArduCopter unsigned,
   sends it SETUP_SIGNING, and from the first signed frame on (counted on a wire tap, not by the
   hub) every frame is signed with that key;
2. a hub with the same key requiring signing on SERIAL1 hears its heartbeats and gets PARAM_VALUE
   for its signed PARAM_REQUEST_READ;
3. on SERIAL2 an unsigned pymavlink client's request is not answered, pymavlink's own signing with
   the key is, and a hub with a wrong key delivers nothing and counts bad signatures;
4. our signed request, captured and resent verbatim later, is not answered on SERIAL1 nor from a
   fresh connection on SERIAL2 (a fresh signed one is); on SERIAL0 it is (channel 0);
5. an unsigned all-zero SETUP_SIGNING on SERIAL0 turns signing off, and a hub that accepts
   unsigned frames (``--signing-allow-unsigned``) with ``signing_provision`` keys it again.

SITL also forwards other ground stations' frames between its channels (our SERIAL1 hub's TIMESYNC
pings reach SERIAL0, signed by that hub): the wire counts are of SITL's own frames (system 1).

Skips, saying why, where the SITL binary is absent (``GCS_PLANNER_SITL`` points at another).
"""

from __future__ import annotations

import asyncio
import hashlib
import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from sitl_rig import (
    SitlInstance,
    TcpRelay,
    find_sitl,
    free_instance,
    launch_sitl,
    stop_sitl,
    wait_listening,
)

from gcs_planner.daemon.link import Link, LinkHub, TcpLink
from gcs_planner.mavlink.signing import Signing, Verdict, frame_parts, timestamp_from_unix

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]
BINARY, WHY = find_sitl()
KEY = hashlib.sha256(b"gcs-planner sitl signing test").digest()
WRONG = hashlib.sha256(b"not the key").digest()
PARAM = b"FENCE_RADIUS"  # copter.parm sets it to 150; nothing sets it during the test
SYSID = 1
QUIET_S = 2.0  # how long "no answer" is listened for (an answer comes within ~50 ms)


@pytest.fixture(scope="module")
def sitl() -> Iterator[SitlInstance]:
    if BINARY is None:
        pytest.skip(WHY)
    si = launch_sitl(
        BINARY, SYSID, (47.397742, 8.545594, 488.0), free_instance(60 + os.getpid() % 50 * 3), 1.0
    )
    try:
        wait_listening(si)
        yield si
    finally:
        stop_sitl([si])


# --- helpers ---------------------------------------------------------------------------------


def _request() -> Any:
    return mavlink2.MAVLink_param_request_read_message(SYSID, 1, PARAM, -1)


def _answers(msgs: list[Any]) -> int:
    return sum(
        1
        for m in msgs
        if m.get_type() == "PARAM_VALUE" and m.param_id == PARAM.decode() and m.param_value == 150
    )


def _frames(wire: bytes) -> list[bytes]:
    """The MAVLink frames (CRC-checked) in a recorded byte stream, in order; other bytes (the
    console text SITL writes to SERIAL0 too) are skipped."""
    mav = mavlink2.MAVLink(None)
    out, i = [], 0
    while i < len(wire):
        if wire[i] == 0xFD and i + 10 <= len(wire):
            size = 12 + wire[i + 1] + (13 if wire[i + 2] & 1 else 0)
        elif wire[i] == 0xFE and i + 6 <= len(wire):
            size = 8 + wire[i + 1]
        else:
            i += 1
            continue
        frame = bytes(wire[i : i + size])
        try:
            ok = len(frame) == size and mav.decode(bytearray(frame)).get_type() != "BAD_DATA"
        except Exception:
            ok = False
        if ok:
            out.append(frame)
            i += size
        else:
            i += 1
    return out


def _signed(msg: Any) -> bool:
    """Whether a decoded message came signed (its frame's flag: pymavlink's ``get_signed`` is
    True only when pymavlink itself checked a key)."""
    buf = bytes(msg.get_msgbuf() or b"")
    return len(buf) > 2 and buf[0] == 0xFD and bool(buf[2] & 1)


def _signed_heartbeats(msgs: list[Any]) -> int:
    return sum(
        1 for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == SYSID and _signed(m)
    )


def _tally(frames: list[bytes]) -> tuple[dict[str, int], bytes | None]:
    """SITL's own frames on a tap: how many came before its first signed one, and after it how
    many are signed with our key in timestamp order (our own check), unsigned, or neither; the
    other ground stations' frames it forwarded; and that first signed frame."""
    own = [f for f in frames if (f[5] if f[0] == 0xFD else f[3]) == SYSID]
    first = next((i for i, f in enumerate(own) if frame_parts(f) is not None), len(own))
    check = Signing(KEY)
    verdicts = [check.check(f, 0) for f in own[first:]]
    return {
        "before_first_signed": first,
        "signed_after": verdicts.count(Verdict.OK),
        "unsigned_after": verdicts.count(Verdict.UNSIGNED),
        "bad_after": len(verdicts) - verdicts.count(Verdict.OK) - verdicts.count(Verdict.UNSIGNED),
        "v1_frames": sum(f[0] == 0xFE for f in own),
        "forwarded": len(frames) - len(own),
    }, (own[first] if first < len(own) else None)


def _tap_sends(link: Link) -> list[tuple[str, bytes]]:
    """Every frame ``link`` sends, as (message type, the bytes on the wire)."""
    sent: list[tuple[str, bytes]] = []
    encode: Callable[..., bytes] = link._encode

    def tapped(msg: Any, sysid: int | None = None) -> bytes:
        data = encode(msg, sysid)
        sent.append((msg.get_type(), data))
        return data

    link._encode = tapped  # type: ignore[method-assign]
    return sent


class Peer:
    """A third-party client on a TCP port: pymavlink's codec (and its own signing), no hub."""

    def __init__(self, key: bytes | None) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=254, srcComponent=191)
        self.mav.robust_parsing = True  # SITL writes console text to SERIAL0 too
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 7
            self.mav.signing.timestamp = timestamp_from_unix(time.time())
        self.got: list[Any] = []
        self._writer: asyncio.StreamWriter | None = None
        self._task: asyncio.Task[None] | None = None

    async def connect(self, port: int) -> None:
        reader, self._writer = await asyncio.open_connection("127.0.0.1", port)

        async def read() -> None:
            while data := await reader.read(65536):
                self.got += self.mav.parse_buffer(data) or []

        self._task = asyncio.create_task(read())

    def send(self, msg: Any) -> None:
        self.write(bytes(msg.pack(self.mav)))

    def write(self, data: bytes) -> None:
        assert self._writer is not None
        self._writer.write(data)

    async def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)


async def _hub(
    port: int, key: bytes, *, provision: bool = False, require: bool = True
) -> tuple[LinkHub, list[Any]]:
    hub = LinkHub(signing_key=key, signing_require=require, signing_provision=provision)
    await hub.add(f"tcp:127.0.0.1:{port}")
    got: list[Any] = []
    hub.subscribe(got.append)
    hub.start()
    return hub, got


async def _until(cond: Callable[[], bool], timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            return False
        await asyncio.sleep(0.05)
    return True


def _counters(link: Link) -> dict[str, int]:
    assert link.signing is not None
    return link.signing.counters.as_dict()


# --- the test --------------------------------------------------------------------------------


def test_sitl_signing_provisioned_enforced_and_replay_refused(sitl: SitlInstance) -> None:
    t0 = time.monotonic()

    async def main() -> dict[str, Any]:
        out: dict[str, Any] = {}
        relay = TcpRelay(sitl.port, record=True)  # a wire tap on SERIAL0
        hub0, got0 = await _hub(await relay.start(), KEY, provision=True)
        link0 = hub0.links[0]
        assert isinstance(link0, TcpLink)
        sent0 = _tap_sends(link0)
        hubs = [hub0]
        try:
            # 1. SERIAL0: heard unsigned -> SETUP_SIGNING -> signed with our key
            heard = await _until(lambda: any(m.get_type() == "HEARTBEAT" for m in got0), 20)
            out["provision_s"] = time.monotonic() - t0
            assert heard, f"no signed heartbeat on SERIAL0: {hub0.stats()} {sitl.output()[-800:]}"
            await asyncio.sleep(3.0)  # traffic to count (heartbeats, TIMESYNC answers, texts)
            hub0.send(_request(), SYSID)
            await asyncio.sleep(0.5)
            out["serial0_answers"] = _answers(got0)

            # 2. SERIAL1: a hub with the key requiring signing. SITL keeps one stream table for
            # all its channels, keyed by (link id, system, component): two hubs with our ids and
            # both link id 0 are one stream with two clocks (measured: 40 requests on SERIAL1,
            # each followed at once by one on SERIAL0, got 0 answers; with link ids 0 and 1, 40).
            # One daemon numbers its links 0, 1, ...; this second hub plays its second link.
            hub1, got1 = await _hub(sitl.watch_port, KEY)
            hubs.append(hub1)
            link1 = hub1.links[0]
            assert link1.signing is not None
            link1.signing.link_id = 1
            sent1 = _tap_sends(link1)
            await _until(lambda: sum(m.get_type() == "HEARTBEAT" for m in got1) >= 2, 10)
            out["serial1_heartbeats"] = sum(m.get_type() == "HEARTBEAT" for m in got1)
            hub1.send(_request(), SYSID)
            await _until(lambda: _answers(got1) > 0, QUIET_S)
            out["serial1_answers"] = _answers(got1)
            captured = next(data for kind, data in sent1 if kind == "PARAM_REQUEST_READ")

            # 3. SERIAL2: unsigned pymavlink, then pymavlink signing with the key, then a hub
            # with a wrong key (one client at a time: SITL serves one per port)
            peer = Peer(None)
            await peer.connect(sitl.serial2_port)
            await _until(lambda: any(m.get_type() == "HEARTBEAT" for m in peer.got), 5)
            peer.send(_request())
            await asyncio.sleep(QUIET_S)
            out["serial2_unsigned"] = {
                "heartbeats": sum(m.get_type() == "HEARTBEAT" for m in peer.got),
                "answers": _answers(peer.got),
            }
            await peer.close()
            peer = Peer(KEY)
            await peer.connect(sitl.serial2_port)
            await _until(lambda: any(m.get_type() == "HEARTBEAT" for m in peer.got), 5)
            peer.send(_request())
            await _until(lambda: _answers(peer.got) > 0, QUIET_S)
            out["serial2_pymavlink_signed"] = {
                "answers": _answers(peer.got),
                "goodsig": peer.mav.signing.goodsig_count,
                "badsig": peer.mav.signing.badsig_count,
                "unsigned": peer.mav.signing.unsigned_count,
            }
            # 4b. an attacker replays our captured SERIAL1 request from a fresh connection
            await peer.close()
            peer = Peer(None)
            await peer.connect(sitl.serial2_port)
            await _until(lambda: any(m.get_type() == "HEARTBEAT" for m in peer.got), 5)
            peer.write(captured)
            await asyncio.sleep(QUIET_S)
            out["replay_serial2_answers"] = _answers(peer.got)
            await peer.close()

            # the wrong key hears nothing, so a tap on the wire shows whether SITL answers it
            relay2 = TcpRelay(sitl.serial2_port, record=True)
            hub2, got2 = await _hub(await relay2.start(), WRONG)
            hubs.append(hub2)
            await asyncio.sleep(2.5)
            hub2.links[0].send(_request(), SYSID)  # never heard, so not routable: on the link
            await asyncio.sleep(QUIET_S)
            out["serial2_wrong_key"] = {"delivered": len(got2), **_counters(hub2.links[0])}
            await hub2.close()
            hubs.remove(hub2)
            await relay2.close()
            assert relay2.from_target is not None
            wire2 = _frames(bytes(relay2.from_target))
            out["serial2_wrong_key"]["frames_on_wire"] = len(wire2)
            out["serial2_wrong_key"]["answers_on_wire"] = _answers(
                [mavlink2.MAVLink(None).decode(bytearray(f)) for f in wire2]
            )

            # 4a. the captured request resent verbatim on SERIAL1, then a fresh signed one
            before = _answers(got1)
            assert isinstance(link1, TcpLink) and link1._writer is not None
            link1._writer.write(captured)
            await asyncio.sleep(QUIET_S)
            out["replay_serial1_answers"] = _answers(got1) - before
            hub1.send(_request(), SYSID)
            await _until(lambda: _answers(got1) > before, QUIET_S)
            out["fresh_serial1_answers"] = _answers(got1) - before
            # 4c. and on SERIAL0 (channel 0 accepts anything)
            before = _answers(got0)
            captured0 = next(data for kind, data in sent0 if kind == "PARAM_REQUEST_READ")
            assert link0._writer is not None
            link0._writer.write(captured0)
            await _until(lambda: _answers(got0) > before, QUIET_S)
            out["replay_serial0_answers"] = _answers(got0) - before

            out["hub0"] = _counters(link0)
            out["hub1"] = _counters(link1)
            setups = [data for k, data in sent0 if k == "SETUP_SIGNING"]
            out["setup_signing_sent"] = len(setups)
            out["initial_timestamp"] = (
                mavlink2.MAVLink(None).decode(bytearray(setups[0])).initial_timestamp
            )
            out["setup_signing_serial1"] = sum(k == "SETUP_SIGNING" for k, _ in sent1)

            # 5. SERIAL0 again: an all-zero SETUP_SIGNING turns signing off; a hub that accepts
            # unsigned frames (--signing-allow-unsigned) and provisions keys it again
            await hub0.close()
            hubs.remove(hub0)
            await relay.close()
            assert relay.from_target is not None
            out["wire0"] = bytes(relay.from_target)
            peer = Peer(None)
            await peer.connect(sitl.port)
            await _until(lambda: any(m.get_type() == "HEARTBEAT" for m in peer.got), 5)
            peer.send(mavlink2.MAVLink_setup_signing_message(SYSID, 1, [0] * 32, 0))
            off_at = len(peer.got)
            await asyncio.sleep(2.0)
            off = [
                _signed(m)
                for m in peer.got[off_at:]
                if m.get_type() != "BAD_DATA" and m.get_srcSystem() == SYSID
            ]
            flight = off.index(False) if False in off else len(off)  # signed ones in flight
            out["signing_off"] = {
                "signed_before_zero_key": _signed_heartbeats(peer.got[:off_at]),
                "signed_in_flight": flight,
                "unsigned": off[flight:].count(False),
                "signed_after": off[flight:].count(True),
            }
            await peer.close()
            relay3 = TcpRelay(sitl.port, record=True)
            hub3, got3 = await _hub(await relay3.start(), KEY, provision=True, require=False)
            hubs.append(hub3)
            sent3 = _tap_sends(hub3.links[0])
            await _until(lambda: _signed_heartbeats(got3) >= 2, 10)
            out["allow_unsigned_provision"] = {
                "setup_signing_sent": sum(k == "SETUP_SIGNING" for k, _ in sent3),
                **_counters(hub3.links[0]),
            }
            await hub3.close()
            hubs.remove(hub3)
            await relay3.close()
            assert relay3.from_target is not None
            out["wire3"] = bytes(relay3.from_target)
        finally:
            for h in hubs:
                await h.close()
            await relay.close()
        return out

    out = asyncio.run(main())
    out["wall_s"] = time.monotonic() - t0

    # the wire taps on SERIAL0: SITL's own frames before its first signed one, and after it
    # (SITL also forwards other ground stations' frames, e.g. hub1's TIMESYNC: counted apart)
    out["wire0_frames"], first = _tally(_frames(out.pop("wire0")))
    # ArduPilot starts its own timestamps one minute past the key's (load_signing_key)
    parts = frame_parts(first)
    assert parts is not None
    out["sitl_ts_ahead_of_initial_s"] = (parts[1] - out.pop("initial_timestamp")) / 1e5
    out["wire3_frames"], _ = _tally(_frames(out.pop("wire3")))
    print(out)

    w = out["wire0_frames"]
    assert out["setup_signing_sent"] >= 1 and w["before_first_signed"] >= 1, out
    assert w["signed_after"] >= 5 and w["unsigned_after"] == 0 and w["bad_after"] == 0, out
    assert 59.0 < out["sitl_ts_ahead_of_initial_s"] < 62.0, out
    assert out["hub0"]["bad_signature"] == 0 and out["hub0"]["replayed"] == 0, out
    assert out["serial0_answers"] >= 1, out
    assert out["setup_signing_serial1"] == 0, out  # SERIAL1 was heard signed from the start
    assert out["serial1_heartbeats"] >= 2 and out["serial1_answers"] >= 1, out
    assert out["hub1"]["unsigned_dropped"] == 0 and out["hub1"]["bad_signature"] == 0, out
    assert out["serial2_unsigned"]["heartbeats"] >= 1, out  # SITL talks to it (signed) ...
    assert out["serial2_unsigned"]["answers"] == 0, out  # ... but drops its unsigned request
    s = out["serial2_pymavlink_signed"]
    assert s["answers"] >= 1 and s["goodsig"] >= 1 and s["badsig"] == 0, out
    wk = out["serial2_wrong_key"]
    assert wk["delivered"] == 0 and wk["signed_ok"] == 0, out
    assert wk["bad_signature"] >= 2 and wk["bad_signature"] == wk["frames_on_wire"], out
    assert wk["answers_on_wire"] == 0, out  # and SITL dropped its (badly signed) request
    assert out["replay_serial1_answers"] == 0 and out["replay_serial2_answers"] == 0, out
    assert out["fresh_serial1_answers"] >= 1, out
    assert out["replay_serial0_answers"] >= 1, out  # channel 0 accepts even a replay
    # 5. all-zero key: signing off; the allow-unsigned hub provisioned it again (the fix)
    o = out["signing_off"]
    assert o["signed_before_zero_key"] >= 1, out
    assert o["unsigned"] >= 1 and o["signed_after"] == 0, out
    a, w3 = out["allow_unsigned_provision"], out["wire3_frames"]
    assert a["setup_signing_sent"] >= 1 and a["unsigned_accepted"] >= 1, out
    assert w3["before_first_signed"] >= 1 and w3["signed_after"] >= 2, out
    assert w3["unsigned_after"] == 0 and w3["bad_after"] == 0, out
