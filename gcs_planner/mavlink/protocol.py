"""The contract every sans-IO protocol state machine follows.

A machine is driven by three calls, each returning a list of events:
``start(now)``, ``receive(msg, now)`` (a decoded pymavlink message) and ``on_timer(now)`` (called at or
after ``deadline()``). Events are ``Send(message)`` (a pymavlink message object to encode and send),
``Done(value)`` and ``Failed(reason, result)``; a machine that tries again by itself
(``mavlink/retry.py``) also says ``Retry(failed, delay_s, attempt)`` so its driver can tell the
operator why (the driver needs not act on it). After Done or Failed, ``finished`` is true and the
machine ignores further input. Time is seconds on any monotonic clock the caller chooses.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol


@dataclass(frozen=True)
class Send:
    message: Any  # a pymavlink MAVLink_message


@dataclass(frozen=True)
class Done:
    value: Any = None


@dataclass(frozen=True)
class Failed:
    reason: str
    result: int | None = None  # MAV_MISSION_RESULT or MAV_RESULT when the peer gave one


@dataclass(frozen=True)
class Retry:
    failed: Failed  # why the attempt that just ended failed
    delay_s: float  # the next attempt starts this long after
    attempt: int  # the number of the attempt that failed (1 = the first)


Event = Send | Done | Failed | Retry


class Machine(Protocol):
    finished: bool

    def start(self, now: float) -> list[Event]: ...

    def receive(self, msg: Any, now: float) -> list[Event]: ...

    def on_timer(self, now: float) -> list[Event]: ...

    def deadline(self) -> float | None: ...
