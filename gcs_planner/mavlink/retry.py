"""PURE the one retry policy of the ground station, and the sans-IO machine that applies it.

Two things are easy to confuse. A machine *resends a message* it got no answer to after the
link's retransmission timeout (``link_quality.RttEstimator``): that is the transfer itself coping
with a lossy link. An *operation* (a verified upload, a parameter set, a command) that failed as
a whole is *tried again* from the start: that is this module, and nothing else in the daemon
decides it. :class:`RetryPolicy` is the budget (how many attempts, and optionally until when)
and the backoff between attempts; :class:`Retrying` runs any ``protocol.Machine`` under it,
in virtual time (the backoff is a deadline like any other): a failure it may retry becomes
``Retry(failed, delay_s, attempt)`` and a new attempt after the delay; a final one (a refusal
the machine says is not worth retrying, or the budget spent) is ``Failed`` naming the attempts.

``UPLOADS``, ``PARAMS`` and ``COMMANDS`` are the daemon's budgets: one policy, the same backoff,
tuned only in how many attempts each gets. Arming, which ArduCopter refuses until it is ready,
is the same policy with a time budget (``until(deadline_s)``) instead of a count.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.mavlink.protocol import Done, Event, Failed, Machine, Retry

MAV_MISSION_OPERATION_CANCELLED = mavlink2.MAV_MISSION_OPERATION_CANCELLED
MAV_RESULT_TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_FAILED = mavlink2.MAV_RESULT_FAILED


@dataclass(frozen=True)
class RetryPolicy:
    """Attempts of one operation: at most ``attempts`` (None: no count), none started after
    ``until_s`` (same clock as the machine's ``now``; None: no time limit), and between two
    attempts ``backoff_s[k]`` after the k-th failure (the last value repeats)."""

    attempts: int | None = 3
    backoff_s: tuple[float, ...] = (0.3, 1.0, 2.0, 3.0, 5.0)
    until_s: float | None = None

    def __post_init__(self) -> None:
        if self.attempts is None and self.until_s is None:
            raise ValueError("a retry policy needs an attempt count or a time limit")
        if self.attempts is not None and self.attempts < 1:
            raise ValueError("attempts must be at least 1")
        if not self.backoff_s or any(not math.isfinite(b) or b < 0 for b in self.backoff_s):
            raise ValueError("backoff_s must be finite, non-negative delays")

    def delay_s(self, failures: int) -> float:
        """The wait after the ``failures``-th failed attempt (1 = the first)."""
        return self.backoff_s[min(max(failures, 1), len(self.backoff_s)) - 1]

    def next_attempt_s(self, failures: int, now_s: float) -> float | None:
        """When the next attempt starts after ``failures`` failed ones at ``now_s``; None when
        the budget is spent."""
        if self.attempts is not None and failures >= self.attempts:
            return None
        at = now_s + self.delay_s(failures)
        if self.until_s is not None and at > self.until_s:
            return None
        return at

    def with_attempts(self, attempts: int) -> RetryPolicy:
        return replace(self, attempts=attempts)

    def until(self, until_s: float) -> RetryPolicy:
        """This backoff, attempts as long as they start before ``until_s`` (and no count)."""
        return replace(self, attempts=None, until_s=until_s)


UPLOADS = RetryPolicy(attempts=3)  # a verified upload (mission, fence, rally), from the count
PARAMS = RetryPolicy(attempts=2)  # a parameter set (its machine resends PARAM_SET itself)
# A COMMAND_LONG resends itself (on the link's round trip) until ~5 s of silence: one attempt.
# A second would only make a replan that holds a vehicle whose link is gone wait twice as long
# before it plans; arming, which is refused until the vehicle is ready, has a time budget.
COMMANDS = RetryPolicy(attempts=1)


def transient(failed: Failed, machine: Any) -> bool:
    """The default judgement: worth another attempt when the vehicle gave no final answer
    (silence, a cancelled transfer, TEMPORARILY_REJECTED); a refusal with a result is final."""
    return failed.result in (None, MAV_MISSION_OPERATION_CANCELLED) or (
        failed.result == MAV_RESULT_TEMPORARILY_REJECTED and hasattr(machine, "command")
    )


def not_ready(failed: Failed, machine: Any) -> bool:
    """Arming: ArduCopter answers FAILED while its pre-arm checks fail; that passes."""
    return transient(failed, machine) or failed.result == MAV_RESULT_FAILED


Retryable = Callable[[Failed, Any], bool]


class Retrying:
    """Run ``make(attempt)`` (attempt counts from 1) under ``policy`` until Done or final Failed."""

    def __init__(
        self,
        make: Callable[[int], Machine],
        policy: RetryPolicy,
        *,
        retryable: Retryable = transient,
    ) -> None:
        self.make = make
        self.policy = policy
        self.retryable = retryable
        self.attempts = 0  # started
        self.failures: list[Failed] = []
        self.finished = False
        self.result: Done | Failed | None = None
        self.current: Any = None
        self._wait_until: float | None = None  # backing off until then

    # -- the Machine contract -----------------------------------------------------------------
    def deadline(self) -> float | None:
        if self.finished:
            return None
        if self._wait_until is not None:
            return self._wait_until
        return self.current.deadline() if self.current is not None else None

    def start(self, now: float) -> list[Event]:
        return self._begin(now)

    def receive(self, msg: Any, now: float) -> list[Event]:
        if self.finished or self._wait_until is not None or self.current is None:
            return []
        return self._handle(self.current.receive(msg, now), now)

    def on_timer(self, now: float) -> list[Event]:
        if self.finished:
            return []
        if self._wait_until is not None:
            if now < self._wait_until:
                return []
            self._wait_until = None
            return self._begin(now)
        return self._handle(self.current.on_timer(now), now)

    # -- inside -------------------------------------------------------------------------------
    def _begin(self, now: float) -> list[Event]:
        self.attempts += 1
        self.current = self.make(self.attempts)
        return self._handle(self.current.start(now), now)

    def _handle(self, events: list[Event], now: float) -> list[Event]:
        out: list[Event] = []
        for ev in events:
            if isinstance(ev, Done):
                self.finished, self.result = True, ev
                return [*out, ev]
            if isinstance(ev, Failed):
                self.failures.append(ev)
                at = (
                    self.policy.next_attempt_s(self.attempts, now)
                    if self.retryable(ev, self.current)
                    else None
                )
                if at is None:
                    n = self.attempts
                    final = Failed(
                        ev.reason if n == 1 else f"{ev.reason} (after {n} attempts)", ev.result
                    )
                    self.finished, self.result = True, final
                    return [*out, final]
                self._wait_until = at
                return [*out, Retry(ev, at - now, self.attempts)]
            out.append(ev)
        return out
