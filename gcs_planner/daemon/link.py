"""asyncio MAVLink links (UDP listen, UDP connect, TCP client) and the hub that routes by system id.

pymavlink is used as the codec only: one parser per peer address (so interleaved datagrams from
several vehicles never corrupt each other's frames) and one encoder per link (its own sequence
numbers). Bytes that do not parse are counted and logged at debug level, never raised.

URLs: ``udpin:HOST:PORT`` listens (the ground-station convention, default 127.0.0.1:14550; many
vehicles on one socket, each answered at the source address it is pinned to, see daemon.trust),
``udpout:HOST:PORT`` sends to one peer, ``tcp:HOST:PORT`` connects to a TCP server such as
ArduPilot SITL (5760 + 10 N) and reconnects when the connection drops.

The :class:`LinkHub` owns every link, learns which link and address each system id is heard on,
sends the 1 Hz GCS heartbeat (system 255, component 190, MAV_TYPE_GCS) and fans incoming messages
out to subscribers.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
# the daemon's modules take the dialect from here, imported once MAVLINK20 is set
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402, F401

from gcs_planner.daemon.trust import AddressPins  # noqa: E402
from gcs_planner.errors import LinkError  # noqa: E402
from gcs_planner.mavlink.codec import Codec, heartbeat  # noqa: E402
from gcs_planner.mavlink.link_quality import LinkQuality  # noqa: E402
from gcs_planner.mavlink.signing import Signing, timestamp_from_unix  # noqa: E402

log = logging.getLogger(__name__)

GCS_SYSID = 255
GCS_COMPID = 190  # MAV_COMP_ID_MISSIONPLANNER
DEFAULT_UDP_LISTEN = "udpin:127.0.0.1:14550"  # loopback: see README, "Opening the link"
_MAX_PEERS = 256  # parsers kept per listening socket; bounds memory under a garbage flood

MessageHandler = Callable[[Any, "Link"], None]


def new_codec(signing: Signing | None = None) -> Codec:
    """One peer's byte stream: our ids for encoding, a resynchronising decoder (mavlink.codec)."""
    return Codec(GCS_SYSID, GCS_COMPID, signing)


def signing_now() -> int:
    """The signing timestamp of this moment (the only clock signing reads, here at the edge)."""
    return timestamp_from_unix(time.time())


@dataclass
class LinkStats:
    rx_packets: int = 0
    rx_bad: int = 0
    tx_packets: int = 0
    tx_dropped: int = 0
    connects: int = 0
    connect_failures: int = 0  # TCP connection attempts that failed (refused, unreachable)
    rx_foreign: int = 0  # frames of a known system id from an address it is not pinned to
    rx_rejected_signature: int = 0  # unsigned, badly signed or replayed frames dropped

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


class Link:
    """Base of every link: parse incoming bytes per peer, deliver messages, encode outgoing ones."""

    kind = "link"

    def __init__(self, url: str, host: str, port: int) -> None:
        self.url = url
        self.host = host
        self.port = port
        self.stats = LinkStats()
        self.on_message: MessageHandler | None = None
        self.signing: Signing | None = None
        self._encoder = new_codec()  # one sequence counter per link
        self._codecs: OrderedDict[Any, Codec] = OrderedDict()

    def set_signing(self, signing: Signing | None) -> None:
        """Sign everything this link sends and check what it receives (shared by all peers)."""
        self.signing = signing
        self._encoder.signing = signing
        self._codecs.clear()

    def _encode(self, msg: Any, sysid: int | None = None) -> bytes:
        if self.signing is not None:
            self._encoder.now_ts = signing_now()
        return self._encoder.encode(msg, sysid)

    # -- receiving ----------------------------------------------------------------------------
    def _feed(self, data: bytes, addr: Any) -> list[Any]:
        # mavlink.codec.Codec, not pymavlink's parse_buffer: after garbage, parse_buffer skips a
        # claimed frame length and loses good frames; Codec resynchronises on the next marker and
        # also reads the opaque-id extensions this pymavlink does not know.
        codec = self._codecs.get(addr)
        if codec is None:
            codec = self._codecs[addr] = new_codec(self.signing)
            while len(self._codecs) > _MAX_PEERS:
                self._codecs.popitem(last=False)
        bad_before = codec.bad_packets + codec.unknown_packets
        rejected_before = codec.rejected_signature
        if self.signing is not None:
            codec.now_ts = signing_now()
        msgs = codec.decode(data)
        self.stats.rx_rejected_signature += codec.rejected_signature - rejected_before
        bad = codec.bad_packets + codec.unknown_packets - bad_before
        if bad:
            self.stats.rx_bad += bad
            log.debug("%s: %d bad frame(s) or garbage run(s) from %s", self.url, bad, addr)
        self.stats.rx_packets += len(msgs)
        return msgs

    def _deliver(self, msgs: list[Any]) -> None:
        if self.on_message is None:
            return
        for msg in msgs:
            try:
                self.on_message(msg, self)
            except Exception:  # a subscriber's bug must not kill the socket
                log.exception("%s: handler failed on %s", self.url, msg.get_type())

    # -- sending ------------------------------------------------------------------------------
    def send(self, msg: Any, sysid: int | None = None) -> None:
        """Send to the peer where ``sysid`` was heard (None: every known peer)."""
        raise NotImplementedError

    def send_all(self, msg: Any) -> None:
        self.send(msg, None)

    def sysids(self) -> set[int]:
        raise NotImplementedError

    async def open(self) -> None:
        raise NotImplementedError

    async def close(self) -> None:
        raise NotImplementedError

    @property
    def local_port(self) -> int | None:
        return None


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, link: UdpLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.link._datagram(data, addr)

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable on loopback
        log.debug("%s: %s", self.link.url, exc)


class UdpLink(Link):
    """UDP, listening (``udpin``) or connected to one peer (``udpout``)."""

    def __init__(self, url: str, host: str, port: int, *, listen: bool) -> None:
        super().__init__(url, host, port)
        self.listen = listen
        self.kind = "udpin" if listen else "udpout"
        self._transport: asyncio.DatagramTransport | None = None
        # sysid -> the source address it is pinned to (daemon.trust: one frame cannot move it)
        self.pins = AddressPins()
        self._addr_of: dict[int, Any] = self.pins.pinned

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            if self.listen:
                tr, _ = await loop.create_datagram_endpoint(
                    lambda: _UdpProtocol(self), local_addr=(self.host, self.port)
                )
            else:
                tr, _ = await loop.create_datagram_endpoint(
                    lambda: _UdpProtocol(self), remote_addr=(self.host, self.port)
                )
        except OSError as exc:
            raise LinkError(f"{self.url}: cannot open: {exc.strerror or exc}") from exc
        self._transport = tr
        self.stats.connects += 1
        log.info("link %s open (local port %s)", self.url, self.local_port)

    @property
    def local_port(self) -> int | None:
        if self._transport is None:
            return None
        sock = self._transport.get_extra_info("sockname")
        return int(sock[1]) if sock else None

    def _datagram(self, data: bytes, addr: Any) -> None:
        msgs, now_s, kept = self._feed(data, addr), time.monotonic(), []
        for msg in msgs:
            sysid = msg.get_srcSystem()
            if sysid != GCS_SYSID:
                was = self._addr_of.get(sysid)
                if not self.pins.accept(sysid, addr, msg.get_type() == "HEARTBEAT", now_s):
                    self.stats.rx_foreign += 1
                    continue
                if was is not None and was != addr:
                    log.warning("%s: system %d moved %s -> %s", self.url, sysid, was, addr)
            kept.append(msg)
        self._deliver(kept)

    def sysids(self) -> set[int]:
        return set(self._addr_of)

    def send(self, msg: Any, sysid: int | None = None) -> None:
        if self._transport is None or self._transport.is_closing():
            self.stats.tx_dropped += 1
            return
        if not self.listen:
            self._transport.sendto(self._encode(msg, sysid))
            self.stats.tx_packets += 1
            return
        if sysid is not None:
            targets = {self._addr_of.get(sysid): sysid}
        else:
            targets = {addr: s for s, addr in self._addr_of.items()}
        targets.pop(None, None)
        if not targets:
            self.stats.tx_dropped += 1
            return
        if self.signing is None or not self.signing.per_vehicle:
            data = self._encode(msg, sysid)
            for addr in targets:
                self._transport.sendto(data, addr)
                self.stats.tx_packets += 1
            return
        by_key: dict[bytes | None, list[Any]] = {}  # one frame per key, each vehicle its own
        for addr, s in targets.items():
            by_key.setdefault(self.signing.key_for(s), []).append((addr, s))
        for pairs in by_key.values():
            data = self._encode(msg, pairs[0][1])
            for addr, _ in pairs:
                self._transport.sendto(data, addr)
                self.stats.tx_packets += 1

    async def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None


class TcpLink(Link):
    """TCP client with reconnect (ArduPilot SITL serves MAVLink on TCP 5760 + 10 N).

    With ``provision_signing`` (a wire to SITL or a companion computer, never a radio: the key
    travels in the clear) a vehicle heard sending unsigned frames is sent SETUP_SIGNING with our
    key, at most once a second, so it signs from then on.
    """

    kind = "tcp"
    provision_signing = False
    PROVISION_EVERY_S = 1.0

    def __init__(self, url: str, host: str, port: int, *, retry_s: float = 1.0) -> None:
        super().__init__(url, host, port)
        self.retry_s = retry_s
        self._writer: asyncio.StreamWriter | None = None
        self._task: asyncio.Task[None] | None = None
        self._seen: set[int] = set()
        self._closing = False
        self._provisioned: dict[int, float] = {}

    async def open(self) -> None:
        self._task = asyncio.create_task(self._run(), name=f"tcp {self.url}")

    async def _run(self) -> None:
        refused = 0  # connection attempts failed in a row
        while not self._closing:
            try:
                reader, writer = await asyncio.open_connection(self.host, self.port)
            except OSError as exc:
                refused += 1
                self.stats.connect_failures += 1
                # the operator must see at once that nothing answers there (a wrong port, the
                # vehicle or SITL not up yet); repeats of the same failure only at debug level
                log.log(
                    logging.WARNING if refused == 1 else logging.DEBUG,
                    "link %s: cannot connect to %s:%d (%s); retrying every %g s",
                    self.url,
                    self.host,
                    self.port,
                    exc.strerror or exc,
                    self.retry_s,
                )
                await asyncio.sleep(self.retry_s)
                continue
            self._writer = writer
            self._codecs.clear()  # a new stream: no half frame from the old one
            self.stats.connects += 1
            if refused:
                log.info("link %s connected after %d failed attempts", self.url, refused)
            else:
                log.info("link %s connected", self.url)
            refused = 0
            try:
                while True:
                    data = await reader.read(65536)
                    if not data:
                        break
                    msgs = self._feed(data, "tcp")
                    self._seen.update(m.get_srcSystem() for m in msgs)
                    self._deliver(msgs)
                    if self.provision_signing:
                        self._provision()
            except (OSError, asyncio.IncompleteReadError) as exc:
                log.info("%s: connection lost: %s", self.url, exc)
            finally:
                self._writer = None
                writer.close()
                with contextlib.suppress(Exception):
                    await writer.wait_closed()
            if not self._closing:
                log.info("link %s disconnected; reconnecting", self.url)
                await asyncio.sleep(self.retry_s)

    def _provision(self) -> None:
        codec = self._codecs.get("tcp")
        if codec is None or not codec.unsigned_from or self.signing is None:
            return
        now = time.monotonic()
        for sysid in sorted(codec.unsigned_from):
            if now - self._provisioned.get(sysid, -1e9) < self.PROVISION_EVERY_S:
                continue
            key = self.signing.key_for(sysid)
            if key is None:
                continue
            self._provisioned[sysid] = now
            log.info(
                "%s: provisioning system %d with its signing key (SETUP_SIGNING)", self.url, sysid
            )
            self.send(
                mavlink2.MAVLink_setup_signing_message(sysid, 0, list(key), signing_now()), sysid
            )
        codec.unsigned_from.clear()

    def sysids(self) -> set[int]:
        return set(self._seen)

    def send(self, msg: Any, sysid: int | None = None) -> None:
        if self._writer is None or self._writer.is_closing():
            self.stats.tx_dropped += 1
            return
        if sysid is None and len(self._seen) == 1:
            sysid = next(iter(self._seen))  # one vehicle per TCP link: sign with its key
        self._writer.write(self._encode(msg, sysid))
        self.stats.tx_packets += 1

    async def close(self) -> None:
        self._closing = True
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
        if self._writer is not None:
            self._writer.close()


def parse_link_url(url: str) -> Link:
    """``udpin:HOST:PORT`` | ``udpout:HOST:PORT`` | ``tcp:HOST:PORT`` -> an unopened link."""
    scheme, _, rest = url.partition(":")
    host, _, port_s = rest.rpartition(":")
    if scheme not in ("udpin", "udpout", "udp", "tcp") or not host or not port_s.isdigit():
        raise LinkError(
            f"bad link '{url}': expected udpin:HOST:PORT, udpout:HOST:PORT or tcp:HOST:PORT"
        )
    port = int(port_s)
    if scheme in ("udpin", "udp"):
        return UdpLink(url, host, port, listen=True)
    if scheme == "udpout":
        return UdpLink(url, host, port, listen=False)
    return TcpLink(url, host, port)


PING_EXPIRY_S = 3.0  # a TIMESYNC ping unanswered this long counts as lost


class LinkHub:
    """Every open link; routes by system id, sends the GCS heartbeat, fans messages out.

    It also keeps each vehicle's :class:`LinkQuality`: the vehicle's packet sequence numbers give
    the loss on the way down; a TIMESYNC ping with every heartbeat (autopilots echo ``ts1``) gives
    the round trip and, with the loss down, the loss on the way up. The transfer machines take
    their retry timers from ``quality(sysid).rtt`` and feed it their own exchanges.
    """

    def __init__(
        self,
        heartbeat_hz: float = 1.0,
        *,
        ping: bool = True,
        signing_key: bytes | None = None,
        signing_require: bool = True,
        signing_provision: bool = False,
        signing_keys: dict[int, bytes] | None = None,
    ) -> None:
        self.links: list[Link] = []
        self._signing_key = signing_key  # never logged
        self._signing_keys = dict(signing_keys or {})  # per vehicle system id, never logged
        self.signing_require = signing_require
        self.signing_provision = signing_provision  # SETUP_SIGNING over TCP links (wires) only
        self.heartbeat_period_s = 1.0 / heartbeat_hz
        self.ping = ping
        self._route: dict[int, Link] = {}
        self._subscribers: list[Callable[[Any], None]] = []
        self._hb_task: asyncio.Task[None] | None = None
        self.heartbeats_sent = 0
        self._quality: dict[int, LinkQuality] = {}
        self.forwarders: list[Any] = []  # forward.Forwarder: watchers fed every vehicle frame
        self._pings: dict[int, tuple[float, set[int]]] = {}  # ts1 -> (sent at, sysids to answer)

    def quality(self, sysid: int) -> LinkQuality:
        """The link-quality estimate of ``sysid`` (created empty before it is heard)."""
        q = self._quality.get(sysid)
        if q is None:
            q = self._quality[sysid] = LinkQuality()
        return q

    def link_quality(self, sysid: int) -> dict[str, Any]:
        """Round trip and loss of ``sysid`` for ``status`` and the report."""
        return self.quality(sysid).as_dict()

    def _timesync(self, msg: Any, sysid: int) -> None:
        if int(msg.tc1) == 0:
            return  # the vehicle's own ping, not an answer to ours
        sent = self._pings.get(int(msg.ts1))
        if sent is None or sysid not in sent[1]:
            return  # a duplicate answer, or one to another ground station
        sent[1].discard(sysid)
        self.quality(sysid).ping_result(True, time.monotonic() - sent[0])

    def _send_ping(self) -> None:
        now = time.monotonic()
        for ts1, (at, waiting) in list(self._pings.items()):
            if now - at > PING_EXPIRY_S:
                for sysid in waiting:
                    self.quality(sysid).ping_result(False)
                del self._pings[ts1]
        if not self._route:
            return
        ts1 = time.monotonic_ns()
        self._pings[ts1] = (now, set(self._route))
        for sysid in self._route:
            self.quality(sysid).ping_sent()
        self.send_all(mavlink2.MAVLink_timesync_message(0, ts1))

    async def add(self, link: Link | str) -> Link:
        if isinstance(link, str):
            link = parse_link_url(link)
        link.on_message = self._on_message
        if self._signing_key is not None or self._signing_keys:
            # one signing state per link: its own link id, stream timestamps and counters
            link.set_signing(
                Signing(
                    self._signing_key,
                    link_id=len(self.links),
                    require=self.signing_require,
                    keys=dict(self._signing_keys),
                )
            )
            if isinstance(link, TcpLink):
                link.provision_signing = self.signing_provision
        await link.open()
        self.links.append(link)
        return link

    def add_forwarder(self, forwarder: Any) -> None:
        """Feed ``forwarder.on_message`` every message; its counters join ``stats()``."""
        self.forwarders.append(forwarder)
        self.subscribe(forwarder.on_message)

    def subscribe(self, fn: Callable[[Any], None]) -> Callable[[], None]:
        self._subscribers.append(fn)
        return lambda: self._subscribers.remove(fn) if fn in self._subscribers else None

    def _on_message(self, msg: Any, link: Link) -> None:
        sysid = msg.get_srcSystem()
        if sysid != GCS_SYSID:
            self._route[sysid] = link
            self.quality(sysid).observe(msg)
            if msg.get_msgId() == mavlink2.MAVLINK_MSG_ID_TIMESYNC:
                self._timesync(msg, sysid)
        for fn in list(self._subscribers):
            try:
                fn(msg)
            except Exception:
                log.exception("subscriber failed on %s", msg.get_type())

    def send(self, msg: Any, sysid: int) -> bool:
        """Send to ``sysid`` on the link it was last heard on; False when it was never heard."""
        link = self._route.get(sysid)
        if link is None:
            return False
        link.send(msg, sysid)
        return True

    def send_all(self, msg: Any) -> None:
        for link in self.links:
            link.send_all(msg)

    def start(self) -> None:
        self._hb_task = asyncio.create_task(self._heartbeat(), name="gcs heartbeat")

    def heartbeat_message(self) -> Any:
        return heartbeat()

    async def _heartbeat(self) -> None:
        while True:
            self.send_all(self.heartbeat_message())
            self.heartbeats_sent += 1
            if self.ping:
                self._send_ping()
            await asyncio.sleep(self.heartbeat_period_s)

    def stats(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for link in self.links:
            d: dict[str, Any] = link.stats.as_dict()
            if link.signing is not None:
                d["signing"] = link.signing.counters.as_dict()
            out[link.url] = d
        for f in self.forwarders:
            for w in f.stats():
                out[f"forward {w['url']}"] = w
        return out

    async def close(self) -> None:
        if self._hb_task is not None:
            self._hb_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._hb_task
        for link in self.links:
            await link.close()
        for f in self.forwarders:
            f.close()
