"""asyncio UDP endpoint of one simulated vehicle: socket, peers and link impairment.

Each vehicle binds its own port on 127.0.0.1 (0 = ephemeral), sends everything to the
configured ground-station address and to every peer that has talked to it recently (so a
client on any port gets answers, as ArduPilot SITL does), and hands decoded messages to its
owner. Impairment for tests, applied independently in both directions with a seeded
Generator: loss, fixed latency, duplication and reordering (an extra random delay). A link
can be taken down (nothing sent, everything received dropped) to simulate a lost vehicle.
Malformed datagrams are counted by the codec, never raised.

With a signing key every frame sent is signed and unsigned, badly signed or replayed frames
are dropped (codec.py, counted). SETUP_SIGNING addressed to this vehicle, arriving through that
check (over a trusted unsigned link when none is set yet), installs a new key (all zeros: signing
off), as an autopilot does when a ground station provisions it.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from .codec import Codec, SimSigning, signing_timestamp

log = logging.getLogger("vehicles_sim.endpoint")
PEER_EXPIRY_S = 30.0
Addr = tuple[str, int]


@dataclass(frozen=True)
class Impairment:
    loss: float = 0.0
    latency_s: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0

    @property
    def none(self) -> bool:
        return not (self.loss or self.latency_s or self.duplicate or self.reorder)


class VehicleEndpoint(asyncio.DatagramProtocol):
    """The socket side of one vehicle."""

    def __init__(
        self,
        sysid: int,
        gcs_addr: Addr | None,
        on_message: Callable[[mav.MAVLink_message, Addr], None],
        impairment: Impairment,
        rng: np.random.Generator,
        signing: SimSigning | None = None,
    ) -> None:
        self.sysid = sysid
        self.signing = signing
        self.codec = Codec(sysid, 1, signing)
        self.gcs_addr = gcs_addr
        self.on_message = on_message
        self.impairment = impairment
        self.rng = rng
        self.transport: asyncio.DatagramTransport | None = None
        self.peers: dict[Addr, float] = {}
        self.down = False
        self.counters = {"rx": 0, "tx": 0, "dropped": 0, "send_errors": 0}
        self._loop: asyncio.AbstractEventLoop | None = None

    # ---------------------------------------------------------------- lifecycle
    async def open(self, host: str, port: int) -> int:
        self._loop = asyncio.get_running_loop()
        await self._loop.create_datagram_endpoint(lambda: self, local_addr=(host, port))
        assert self.transport is not None
        return int(self.transport.get_extra_info("sockname")[1])

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
            self.transport = None

    def reset_codec(self) -> None:
        self.codec = Codec(self.sysid, 1, self.signing)

    def _setup_signing(self, msg: mav.MAVLink_message) -> None:
        key = bytes(msg.secret_key)
        if not any(key):
            self.signing = None
            log.info("sysid %d: signing turned off by SETUP_SIGNING", self.sysid)
        else:
            require = True if self.signing is None else self.signing.require
            self.signing = SimSigning(key, require=require)
            self.signing._last_out = int(msg.initial_timestamp)
            log.info("sysid %d: signing key provisioned by SETUP_SIGNING", self.sysid)
        self.codec.signing = self.signing

    @property
    def bad_frames(self) -> int:
        return self.codec.bad_frames

    # ---------------------------------------------------------------- receive
    def datagram_received(self, data: bytes, addr: Addr) -> None:
        if self.down:
            self.counters["dropped"] += 1
            return
        if self.impairment.none:
            self._deliver(data, addr)
            return
        for delay in self._fates():
            if delay <= 0.0:
                self._deliver(data, addr)
            elif self._loop is not None:
                self._loop.call_later(delay, self._deliver, data, addr)

    def _deliver(self, data: bytes, addr: Addr) -> None:
        if self.down:
            return
        if self.codec.signing is not None:
            self.codec.now_ts = signing_timestamp(time.time())
        msgs = self.codec.decode(data)
        now = self._loop.time() if self._loop is not None else 0.0
        for msg in msgs:
            if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == 1:
                continue  # our own echo (a peer looping traffic back)
            self.peers[addr] = now
            self.counters["rx"] += 1
            if msg.get_type() == "SETUP_SIGNING" and msg.target_system in (0, self.sysid):
                self._setup_signing(msg)
                continue
            try:
                self.on_message(msg, addr)
            except Exception:  # a bad message must never take the vehicle down
                log.exception("sysid %d: error handling %s", self.sysid, msg.get_type())

    # ---------------------------------------------------------------- send
    def _fates(self) -> list[float]:
        """Delays (s) of the copies of one datagram: [] lost, two entries duplicated."""
        imp = self.impairment
        if imp.loss and self.rng.random() < imp.loss:
            self.counters["dropped"] += 1
            return []
        copies = 2 if imp.duplicate and self.rng.random() < imp.duplicate else 1
        out = []
        for _ in range(copies):
            delay = imp.latency_s
            if imp.reorder and self.rng.random() < imp.reorder:
                delay += float(self.rng.uniform(0.0, max(0.05, 2.0 * imp.latency_s)))
            out.append(delay)
        return out

    def destinations(self) -> list[Addr]:
        now = self._loop.time() if self._loop is not None else 0.0
        for addr in [a for a, t in self.peers.items() if now - t > PEER_EXPIRY_S]:
            del self.peers[addr]
        dests = [] if self.gcs_addr is None else [self.gcs_addr]
        dests += [a for a in self.peers if a != self.gcs_addr]
        return dests

    def send(self, msg: mav.MAVLink_message) -> None:
        if self.down or self.transport is None:
            return
        if self.codec.signing is not None:
            self.codec.now_ts = signing_timestamp(time.time())
        data = self.codec.encode(msg)
        for addr in self.destinations():
            if self.impairment.none:
                self._sendto(data, addr)
                continue
            for delay in self._fates():
                if delay <= 0.0:
                    self._sendto(data, addr)
                elif self._loop is not None:
                    self._loop.call_later(delay, self._sendto, data, addr)

    def _sendto(self, data: bytes, addr: Addr) -> None:
        if self.transport is None or self.down:
            return
        try:
            self.transport.sendto(data, addr)
            self.counters["tx"] += 1
        except OSError:
            self.counters["send_errors"] += 1

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable when no ground station listens yet: normal, not fatal.
        self.counters["send_errors"] += 1
