"""PURE sans-IO PARAM_SET confirmed by value, and PARAM_REQUEST_READ by name (the
``protocol.Machine`` contract).

The vehicle answers a PARAM_SET with PARAM_VALUE carrying the value it now holds. Only that value
confirms: a PARAM_VALUE with another value (a reply to someone's read, an older echo) is not an
answer. A lost PARAM_SET or a lost echo looks the same from the ground, and PARAM_SET is
idempotent, so a timeout resends it (with an RTT estimator: after the link's retransmission
timeout, backing off) until ``max_retries`` consecutive timeouts pass; every resend also asks with
PARAM_REQUEST_READ, whose answer confirms a set whose echo was lost. A vehicle that keeps
answering with another value (it refuses the value) fails when the retries are spent, saying so.
ParamRead asks for one parameter by name until its PARAM_VALUE arrives (the daemon reads back the
parameters it sets and the autopilot's own climb and descent speeds).
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.mavlink.link_quality import RttEstimator, retries_spent
from gcs_planner.mavlink.protocol import Done, Event, Failed, Send

MAV_PARAM_TYPE_REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32


def _param_name(raw: object) -> str:
    text = raw.decode(errors="replace") if isinstance(raw, bytes) else str(raw)
    return text.rstrip("\x00")


def _read_request(target_system: int, target_component: int, name: str) -> Any:
    return mavlink2.MAVLink_param_request_read_message(
        target_system, target_component, name.encode(), -1
    )


def _is_value_of(msg: Any, target_system: int, name: str) -> bool:
    """Whether ``msg`` is a PARAM_VALUE of parameter ``name`` from ``target_system``."""
    return (
        msg.get_type() == "PARAM_VALUE"
        and msg.get_srcSystem() == target_system
        and _param_name(msg.param_id) == name
    )


class ParamSet:
    def __init__(
        self,
        name: str,
        value: float,
        *,
        target_system: int,
        target_component: int = 1,
        param_type: int = MAV_PARAM_TYPE_REAL32,
        timeout_s: float = 1.0,
        max_retries: int = 10,
        rtt: RttEstimator | None = None,
    ) -> None:
        self.name = name
        self.value = float(value)
        self.target_system = target_system
        self.target_component = target_component
        self.param_type = param_type
        self.timeout_s = timeout_s
        self.max_retries = max_retries
        self.rtt = rtt
        self.retries = 0
        self.sends = 0
        self.other_values: list[float] = []
        self.finished = False
        self.result: Done | Failed | None = None
        self._deadline_s: float | None = None
        self._sent_at = 0.0
        self._quiet_since = 0.0

    def _set(self) -> Any:
        return mavlink2.MAVLink_param_set_message(
            self.target_system,
            self.target_component,
            self.name.encode(),
            self.value,
            self.param_type,
        )

    def _read(self) -> Any:
        return _read_request(self.target_system, self.target_component, self.name)

    def _timeout(self) -> float:
        return self.timeout_s if self.rtt is None else self.rtt.rto_s(self.retries)

    def deadline(self) -> float | None:
        return None if self.finished else self._deadline_s

    def _finish(self, ev: Done | Failed) -> list[Event]:
        self.finished = True
        self.result = ev
        self._deadline_s = None
        return [ev]

    def start(self, now: float) -> list[Event]:
        self.sends = 1
        self._sent_at = now
        self._deadline_s = now + self._timeout()
        return [Send(self._set())]

    def receive(self, msg: Any, now: float) -> list[Event]:
        if self.finished or not _is_value_of(msg, self.target_system, self.name):
            return []
        got = float(msg.param_value)
        if math.isclose(got, self.value, rel_tol=1e-6, abs_tol=1e-6):
            if self.rtt is not None and self.sends == 1:
                self.rtt.sample(now - self._sent_at)
            return self._finish(Done(self.value))
        # an older value: the answer to our read when the set was lost, or to someone's read
        self.other_values.append(got)
        return []

    def on_timer(self, now: float) -> list[Event]:
        if self.finished or self._deadline_s is None or now < self._deadline_s:
            return []
        if self.retries == 0:
            self._quiet_since = now
        self.retries += 1
        if retries_spent(self.retries, self.max_retries, self.rtt, self._quiet_since, now):
            held = f"; it reports {self.other_values[-1]:g}" if self.other_values else ""
            return self._finish(
                Failed(
                    f"no PARAM_VALUE confirming {self.name}={self.value:g} "
                    f"({self.max_retries} retries{held})"
                )
            )
        self.sends += 1
        self._sent_at = now
        self._deadline_s = now + self._timeout()
        return [Send(self._set()), Send(self._read())]


class ParamRead:
    """PARAM_REQUEST_READ by name until its PARAM_VALUE arrives: Done(value)."""

    def __init__(
        self,
        name: str,
        *,
        target_system: int,
        target_component: int = 1,
        timeout_s: float = 1.0,
        max_retries: int = 5,
    ) -> None:
        self.name = name
        self.target_system = target_system
        self.target_component = target_component
        self.timeout_s = timeout_s
        self.max_retries = max_retries
        self.retries = 0
        self.finished = False
        self._deadline_s: float | None = None

    def _msg(self) -> Any:
        return _read_request(self.target_system, self.target_component, self.name)

    def deadline(self) -> float | None:
        return None if self.finished else self._deadline_s

    def start(self, now: float) -> list[Event]:
        self._deadline_s = now + self.timeout_s
        return [Send(self._msg())]

    def receive(self, msg: Any, now: float) -> list[Event]:
        if self.finished or not _is_value_of(msg, self.target_system, self.name):
            return []
        self.finished = True
        return [Done(float(msg.param_value))]

    def on_timer(self, now: float) -> list[Event]:
        if self.finished or self._deadline_s is None or now < self._deadline_s:
            return []
        self.retries += 1
        if self.retries > self.max_retries:
            self.finished = True
            return [Failed(f"no PARAM_VALUE for {self.name}")]
        self._deadline_s = now + self.timeout_s
        return [Send(self._msg())]
