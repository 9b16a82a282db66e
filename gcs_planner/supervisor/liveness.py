"""Link liveness and reboot detection for one vehicle (pure, virtual time).

:class:`LinkMonitor` declares a vehicle lost when nothing at all has been heard from it (its
heartbeats, and every other frame of its autopilot: each one proves the link up) for a timeout
scaled to the heartbeat gaps seen on its link, at least ``base_s``. Heartbeats alone are too
few to tell, above all before any gaps are learnt (the timeout then is ``base_s``): at 1 Hz a
link losing 30 % of its frames drops 5 in a row about once in 600 heartbeats, while the
telemetry streamed beside them (tens of frames a second) is never silent that long unless the
link (or the vehicle) really is gone. A stall of the daemon itself (``excuse``) does not count
as silence. :class:`BootClock` tells a reboot from a link loss by the vehicle's own boot
clock (``time_boot_ms`` of SYSTEM_TIME and the position messages): after a link loss it has run
on; after a reboot it went back, or advanced far less than the wall time since (at the rate it
was seen to run, so a SITL speed-up is no reboot). A silence alone is never a reboot.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field


@dataclass
class LinkMonitor:
    base_s: float = 5.0  # never declare a loss sooner than this
    gap_factor: float = 4.0  # ... nor sooner than this many typical (95th percentile) gaps
    cap_s: float = 30.0  # ... nor later than this
    window: int = 60  # heartbeat gaps remembered
    last_heartbeat_s: float = -math.inf
    last_heard_s: float = -math.inf  # the last frame of any kind (a heartbeat too)
    connected: bool = False
    gaps_s: deque[float] = field(default_factory=lambda: deque(maxlen=60))

    def heartbeat(self, now_s: float) -> bool:
        """A heartbeat at ``now_s``; True when the vehicle was lost (or never seen) before."""
        if math.isfinite(self.last_heartbeat_s) and self.connected:
            self.gaps_s.append(max(0.0, now_s - self.last_heartbeat_s))
        back = not self.connected
        self.last_heartbeat_s = now_s
        self.heard(now_s)
        self.connected = True
        return back

    def heard(self, now_s: float) -> None:
        """Any other frame of the vehicle's autopilot at ``now_s``: the link is up. (It keeps a
        connected vehicle from being declared lost; only a heartbeat brings a lost one back.)"""
        self.last_heard_s = max(self.last_heard_s, now_s)

    def silence_s(self, now_s: float) -> float:
        """How long nothing has been heard from the vehicle at ``now_s``."""
        return now_s - self.last_heard_s

    def typical_gap_s(self) -> float:
        if not self.gaps_s:
            return 0.0  # nothing seen yet: the base timeout alone
        g = sorted(self.gaps_s)
        return g[min(len(g) - 1, int(0.95 * len(g)))]

    def timeout_s(self) -> float:
        return min(self.cap_s, max(self.base_s, self.gap_factor * self.typical_gap_s()))

    def excuse(self, stalled_s: float) -> None:
        """We did not run for ``stalled_s`` (our own process stalled: its frames wait unread in
        the socket): that time is no silence of the vehicle's."""
        if stalled_s > 0.0 and math.isfinite(self.last_heartbeat_s):
            self.last_heartbeat_s += stalled_s
        if stalled_s > 0.0 and math.isfinite(self.last_heard_s):
            self.last_heard_s += stalled_s

    def check(self, now_s: float) -> bool:
        """True exactly once when the vehicle becomes lost at ``now_s``."""
        if self.connected and self.silence_s(now_s) > self.timeout_s():
            self.connected = False
            return True
        return False


@dataclass
class BootClock:
    """The vehicle's boot clock against our wall clock."""

    slack_ms: float = 3000.0  # reordered packets and jitter
    boot_ms: int | None = None
    at_s: float = 0.0  # wall time of ``boot_ms``
    rate: float | None = None  # boot ms per wall ms, as observed (a SITL speed-up shows here)
    _first: tuple[int, float] | None = None

    def observe(self, boot_ms: int, now_s: float) -> bool:
        """A time_boot_ms heard at ``now_s``; True when it shows a reboot."""
        if self.boot_ms is None:
            self.boot_ms, self.at_s, self._first = boot_ms, now_s, (boot_ms, now_s)
            return False
        elapsed_ms = (now_s - self.at_s) * 1000.0
        if boot_ms < self.boot_ms - self.slack_ms:
            self._reset(boot_ms, now_s)
            return True
        if self.rate is not None and elapsed_ms > 2.0 * self.slack_ms:
            # after a silence: a clock that ran on (at half its usual rate or more) is no reboot;
            # nor is one that stood still (a stalled simulator) with more uptime than the
            # silence lasted: only an uptime shorter than the silence means it booted meanwhile
            expected_ms = self.boot_ms + 0.5 * self.rate * elapsed_ms
            booted_meanwhile = boot_ms + self.slack_ms < self.rate * elapsed_ms
            if boot_ms < expected_ms - self.slack_ms and booted_meanwhile:
                self._reset(boot_ms, now_s)
                return True
        if boot_ms > self.boot_ms:
            self.boot_ms, self.at_s = boot_ms, now_s
            assert self._first is not None
            b0, t0 = self._first
            if now_s - t0 > 2.0:
                self.rate = (boot_ms - b0) / ((now_s - t0) * 1000.0)
        return False

    def _reset(self, boot_ms: int, now_s: float) -> None:
        self.boot_ms, self.at_s, self._first, self.rate = boot_ms, now_s, (boot_ms, now_s), None
