"""PURE link-quality estimates of one vehicle: round trip (for retry timers) and packet loss.

``RttEstimator`` is the smoothed round trip and its variation (the RFC 6298 recipe: gains 1/8 and
1/4, timeout = srtt + 4 rttvar) fed by request/answer pairs the transfer machines see (an item
sent once and the next request, a COMMAND_LONG and its COMMAND_ACK, PARAM_SET and its PARAM_VALUE,
a TIMESYNC ping and its echo). Only exchanges sent exactly once are sampled (Karn): an answer to a
resend cannot say which copy it answers. ``rto_s(retry)`` is the timeout of the retry-th
consecutive resend: the base for the first ``QUICK_RETRIES`` (random loss is not congestion), then doubling
up to ``max_rto_s``; a machine gives up after ``max_retries`` and at least ``give_up_s`` of silence.

``SeqLoss`` counts the vehicle's own MAVLink sequence numbers (one counter per system/component):
a gap is a lost packet on the way down, a repeated number a duplicate, a step back a late packet.
``LinkQuality`` joins both with the round-trip delivery of pings, which gives the loss on the way
up: P(ping answered) = (1 - up)(1 - down). Nothing here reads a clock or a socket.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

_ALPHA = 0.125  # srtt gain
_BETA = 0.25  # rttvar gain
_LOSS_GAIN = 0.02  # EWMA gain of the loss estimates (~50 packets of memory)
PING_WINDOW = 100  # pings (one a second) behind the loss-up estimate
QUICK_RETRIES = 4  # resends at the base timeout before backing off (0.51**4 = 7 % at 30 % loss)


@dataclass
class RttEstimator:
    initial_rto_s: float = 0.25  # before any sample: the specification's per-item timeout
    min_rto_s: float = 0.025
    max_rto_s: float = 1.0
    # machines timed by this estimator give up only after this long without an answer, however
    # many (quick) retries that took: 5 s is PX4's transfer abort time
    give_up_s: float = 5.0
    srtt_s: float | None = None
    rttvar_s: float = 0.0
    samples: int = 0

    def sample(self, rtt_s: float) -> None:
        if not math.isfinite(rtt_s) or rtt_s < 0.0:
            return
        self.samples += 1
        if self.srtt_s is None:
            self.srtt_s, self.rttvar_s = rtt_s, rtt_s / 2.0
            return
        self.rttvar_s = (1 - _BETA) * self.rttvar_s + _BETA * abs(self.srtt_s - rtt_s)
        self.srtt_s = (1 - _ALPHA) * self.srtt_s + _ALPHA * rtt_s

    def rto_s(self, retry: int = 0) -> float:
        """Timeout before the next resend after ``retry`` consecutive timeouts."""
        if self.srtt_s is None:
            base = self.initial_rto_s
        else:
            base = min(self.max_rto_s, max(self.min_rto_s, self.srtt_s + 4.0 * self.rttvar_s))
        return min(self.max_rto_s, base * 2.0 ** max(0, retry - QUICK_RETRIES))

    def duplicate_window_s(self) -> float:
        """A request for an item sent less than this ago crossed our answer on the way: answering
        it again would only make the vehicle see a duplicate (and re-request the next once more)."""
        if self.srtt_s is None:
            return 0.005
        return min(self.min_rto_s, max(0.005, 0.5 * self.srtt_s))


def retries_spent(
    retries: int, max_retries: int, rtt: RttEstimator | None, quiet_since: float | None, now: float
) -> bool:
    """``max_retries`` consecutive timeouts, and with an estimator ``give_up_s`` of silence."""
    if retries <= max_retries:
        return False
    return rtt is None or quiet_since is None or now - quiet_since >= rtt.give_up_s


@dataclass
class SeqLoss:
    """Loss, duplicates and reordering from one sender's 8-bit MAVLink sequence numbers."""

    last_seq: int | None = None
    received: int = 0
    lost: int = 0
    duplicates: int = 0
    late: int = 0
    loss_ewma: float = 0.0

    def observe(self, seq: int) -> None:
        self.received += 1
        if self.last_seq is None:
            self.last_seq = seq
            return
        delta = (seq - self.last_seq) % 256
        if delta == 0:
            self.duplicates += 1
            return
        if delta >= 128:  # a step back: a late packet already counted as lost
            self.late += 1
            if self.lost > 0:
                self.lost -= 1
            self.loss_ewma = max(0.0, self.loss_ewma - _LOSS_GAIN)
            return
        gap = delta - 1
        self.lost += gap
        for _ in range(min(gap, 50)):
            self.loss_ewma += _LOSS_GAIN * (1.0 - self.loss_ewma)
        self.loss_ewma += _LOSS_GAIN * (0.0 - self.loss_ewma)
        self.last_seq = seq

    @property
    def loss(self) -> float:
        """Fraction of packets lost on the way to us, recent (EWMA)."""
        return self.loss_ewma


@dataclass
class LinkQuality:
    """One vehicle's link as seen from the ground: round trip, loss down, loss up."""

    rtt: RttEstimator = field(default_factory=RttEstimator)
    down: dict[int, SeqLoss] = field(default_factory=dict)  # per source component
    pings_sent: int = 0
    pings_answered: int = 0
    recent_pings: deque[bool] = field(default_factory=lambda: deque(maxlen=PING_WINDOW))

    def observe(self, msg: Any) -> None:
        """Every message received from the vehicle (its sequence number)."""
        header = getattr(msg, "get_header", None)
        if header is None:
            return
        h = header()
        self.down.setdefault(int(h.srcComponent), SeqLoss()).observe(int(h.seq))

    def ping_sent(self) -> None:
        self.pings_sent += 1

    def ping_result(self, answered: bool, rtt_s: float | None = None) -> None:
        """A ping answered (with its round trip) or given up on."""
        if answered:
            self.pings_answered += 1
            if rtt_s is not None:
                self.rtt.sample(rtt_s)
        self.recent_pings.append(answered)

    @property
    def ping_delivery(self) -> float | None:
        """Fraction of the last ``PING_WINDOW`` pings answered (round-trip delivery)."""
        if not self.recent_pings:
            return None
        return sum(self.recent_pings) / len(self.recent_pings)

    @property
    def loss_down(self) -> float | None:
        counters = [c for c in self.down.values() if c.received]
        if not counters:
            return None
        return max(c.loss for c in counters)

    @property
    def loss_up(self) -> float | None:
        down, delivered = self.loss_down, self.ping_delivery
        if delivered is None or down is None or down >= 1.0:
            return None
        return min(1.0, max(0.0, 1.0 - delivered / (1.0 - down)))

    def as_dict(self) -> dict[str, Any]:
        def r(x: float | None, n: int = 3) -> float | None:
            return None if x is None else round(x, n)

        return {
            "rtt_ms": r(None if self.rtt.srtt_s is None else self.rtt.srtt_s * 1000.0, 1),
            "rto_ms": round(self.rtt.rto_s() * 1000.0, 1),
            "loss_down": r(self.loss_down),
            "loss_up": r(self.loss_up),
            "rtt_samples": self.rtt.samples,
            "pings_sent": self.pings_sent,
            "pings_answered": self.pings_answered,
            "packets_lost_down": sum(c.lost for c in self.down.values()),
            "duplicates_down": sum(c.duplicates for c in self.down.values()),
        }
