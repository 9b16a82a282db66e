"""Forwarding endpoints: let QGroundControl, Mission Planner or MAVProxy watch the same vehicles.

``gcs-planner run --forward udpout:HOST:PORT`` (repeatable) sends every frame the daemon receives
from a vehicle, byte for byte as the vehicle sent it (its sequence numbers, and its signature when
it signs), to each watcher, the way mavlink-router does. The daemon's own traffic is not forwarded.

Policy for what a watcher sends (stated, counted, never silent): **read-only**. Nothing a watcher
sends reaches a vehicle. A ground station other than the daemon talking to the vehicles would
interleave with the daemon's transfers: the mission protocol allows one uploader at a time, QGC
uses the daemon's own system id 255 so the vehicle's answers to it would be taken for answers to
the daemon, and a mode or arming command would fight the daemon's plan. Watchers' frames are
decoded and counted per message type in ``refused``; their heartbeats only mark them alive. A
watcher that wants control should go through the daemon's API (hold, replan), which serialises
everything sent to a vehicle.
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter
from typing import Any

from gcs_planner.errors import LinkError
from gcs_planner.mavlink.codec import Codec

log = logging.getLogger(__name__)

POLICY = "read-only"


class _WatcherProtocol(asyncio.DatagramProtocol):
    def __init__(self, owner: Watcher) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.owner.received(data)

    def error_received(self, exc: Exception) -> None:  # ICMP unreachable: nobody listening yet
        self.owner.send_errors += 1


class Watcher:
    """One ``udpout:HOST:PORT`` forwarding endpoint."""

    def __init__(self, url: str) -> None:
        scheme, _, rest = url.partition(":")
        host, _, port = rest.rpartition(":")
        if scheme != "udpout" or not host or not port.isdigit():
            raise LinkError(f"bad forward '{url}': expected udpout:HOST:PORT")
        self.url, self.host, self.port = url, host, int(port)
        self.transport: asyncio.DatagramTransport | None = None
        self.codec = Codec()
        self.forwarded = 0
        self.send_errors = 0
        self.heartbeats = 0
        self.refused: Counter[str] = Counter()

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            tr, _ = await loop.create_datagram_endpoint(
                lambda: _WatcherProtocol(self), remote_addr=(self.host, self.port)
            )
        except OSError as exc:
            raise LinkError(f"{self.url}: cannot open: {exc.strerror or exc}") from exc
        self.transport = tr
        log.info("forwarding vehicle traffic to %s (policy %s)", self.url, POLICY)

    def forward(self, frame: bytes) -> None:
        if self.transport is None or self.transport.is_closing():
            return
        self.transport.sendto(frame)
        self.forwarded += 1

    def received(self, data: bytes) -> None:
        for msg in self.codec.decode(data):
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                self.heartbeats += 1
                continue
            if not self.refused[kind]:
                log.info("%s: refusing %s from a watcher (policy %s)", self.url, kind, POLICY)
            self.refused[kind] += 1

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
            self.transport = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "url": self.url,
            "policy": POLICY,
            "forwarded": self.forwarded,
            "watcher_heartbeats": self.heartbeats,
            "refused": dict(self.refused),
            "bad_packets": self.codec.bad_packets,
        }


class Forwarder:
    """Every watcher; subscribe ``on_message`` to the hub."""

    def __init__(self, urls: list[str], gcs_sysid: int = 255) -> None:
        self.watchers = [Watcher(u) for u in urls]
        self.gcs_sysid = gcs_sysid

    async def open(self) -> None:
        for w in self.watchers:
            await w.open()

    def on_message(self, msg: Any) -> None:
        if msg.get_srcSystem() == self.gcs_sysid:
            return  # another ground station on the vehicles' link is not ours to relay
        frame = bytes(msg.get_msgbuf() or b"")
        if frame:
            for w in self.watchers:
                w.forward(frame)

    def close(self) -> None:
        for w in self.watchers:
            w.close()

    def stats(self) -> list[dict[str, Any]]:
        return [w.as_dict() for w in self.watchers]
