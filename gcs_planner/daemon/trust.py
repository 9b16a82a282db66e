"""What the daemon believes from the wire: a vehicle's source address, and its boot clock.

Any CRC-valid frame can carry any system id, so one frame must never be enough to move what the
daemon believes. :class:`AddressPins` pins each system id to the first address it is heard from;
frames carrying that id from elsewhere are dropped, and the pin moves only after a consistent
stream of heartbeats from the new address while the pinned one has gone silent (a vehicle whose
NAT mapping or radio changed). :class:`BootClock` takes a vehicle's ``time_boot_ms`` forward in
small steps; a jump (forward, or back as in a reboot) is believed only when several consecutive
frames agree with the new clock, so a single forged frame can neither fake a reboot nor jump the
mission clock. Pure state machines: the caller passes the time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

MOVE_HEARTBEATS = 3  # consecutive heartbeats from a new address before the pin moves
MOVE_SILENCE_S = 3.0  # ... while the pinned address has been silent this long
MOVE_GAP_S = 3.0  # heartbeats further apart than this do not count as one stream
STEP_MS = 2000  # a boot clock step forward bigger than this needs confirmation
JUMP_MS = 5000  # ... and one back bigger than this (smaller ones are reordered frames)
CONFIRM_FRAMES = 3  # consecutive frames agreeing with a jumped clock before it is believed


@dataclass
class _Candidate:
    addr: Any
    count: int
    last_s: float


@dataclass
class AddressPins:
    """System id -> the one source address its frames are accepted from."""

    pinned: dict[int, Any] = field(default_factory=dict)
    last_heard_s: dict[int, float] = field(default_factory=dict)
    dropped: int = 0  # frames refused for coming from another address
    moves: int = 0
    _candidates: dict[int, _Candidate] = field(default_factory=dict)

    def accept(self, sysid: int, addr: Any, heartbeat: bool, now_s: float) -> bool:
        """Whether a frame of ``sysid`` from ``addr`` is believed (and the pin's bookkeeping)."""
        pin = self.pinned.get(sysid)
        if pin is None or pin == addr:
            self.pinned[sysid] = addr
            self.last_heard_s[sysid] = now_s
            self._candidates.pop(sysid, None)
            return True
        self.dropped += 1
        if not heartbeat:
            return False
        c = self._candidates.get(sysid)
        if c is None or c.addr != addr or now_s - c.last_s > MOVE_GAP_S:
            c = self._candidates[sysid] = _Candidate(addr, 0, now_s)
        c.count += 1
        c.last_s = now_s
        silent_s = now_s - self.last_heard_s.get(sysid, now_s)
        if c.count >= MOVE_HEARTBEATS and silent_s >= MOVE_SILENCE_S:
            self.pinned[sysid] = addr
            self.last_heard_s[sysid] = now_s
            self._candidates.pop(sysid, None)
            self.moves += 1
            self.dropped -= 1
            return True
        return False


class ClockVerdict:
    SAME = "same"  # no news (a reordered or repeated frame)
    FORWARD = "forward"  # the clock moved forward (by a small step, or a confirmed jump)
    REBOOT = "reboot"  # a confirmed jump back: the vehicle rebooted
    DOUBTED = "doubted"  # a jump not (yet) confirmed: ignored


@dataclass
class BootClock:
    """One vehicle's believed boot clock (ms)."""

    ms: int = 0
    doubted: int = 0  # frames ignored as unconfirmed jumps
    _cand_ms: int | None = None
    _cand_count: int = 0

    def update(self, ms: int) -> str:
        if self.ms == 0 or self.ms <= ms <= self.ms + STEP_MS:
            self._cand_ms = None
            if ms > self.ms:
                self.ms = ms
                return ClockVerdict.FORWARD
            return ClockVerdict.SAME
        if self.ms - JUMP_MS <= ms < self.ms:
            return ClockVerdict.SAME  # reordered
        # a jump: believe it after CONFIRM_FRAMES consecutive frames on the new clock
        if self._cand_ms is not None and self._cand_ms <= ms <= self._cand_ms + JUMP_MS:
            self._cand_count += 1
            self._cand_ms = ms
        else:
            self._cand_ms, self._cand_count = ms, 1
        if self._cand_count < CONFIRM_FRAMES:
            self.doubted += 1
            return ClockVerdict.DOUBTED
        back = ms < self.ms
        self.ms, self._cand_ms = ms, None
        return ClockVerdict.REBOOT if back else ClockVerdict.FORWARD
