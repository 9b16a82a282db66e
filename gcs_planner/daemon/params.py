"""PARAM_SET with confirmation, as a sans-IO machine (the ``mavlink/protocol.py`` contract).

The mission layer has no parameter machine, and the daemon needs one thing from parameters:
turning the geofence on (``FENCE_ENABLE``; ArduPilot enforces fences only then) and giving it an
altitude limit above the mission's ceiling. A PARAM_SET is confirmed by the PARAM_VALUE echo
carrying the new value; resent on timeout.
"""

from __future__ import annotations

import math
from typing import Any

from gcs_planner.daemon.link import GCS_SYSID, mavlink2
from gcs_planner.mavlink.protocol import Done, Event, Failed, Send

MAV_PARAM_TYPE_REAL32 = 9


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
        max_retries: int = 5,
    ) -> None:
        self.name = name
        self.value = float(value)
        self.target_system = target_system
        self.target_component = target_component
        self.param_type = param_type
        self.timeout_s = timeout_s
        self.max_retries = max_retries
        self.retries = 0
        self.finished = False
        self._deadline: float | None = None

    def _msg(self) -> Any:
        return mavlink2.MAVLink_param_set_message(
            self.target_system,
            self.target_component,
            self.name.encode(),
            self.value,
            self.param_type,
        )

    def deadline(self) -> float | None:
        return None if self.finished else self._deadline

    def start(self, now: float) -> list[Event]:
        self._deadline = now + self.timeout_s
        return [Send(self._msg())]

    def receive(self, msg: Any, now: float) -> list[Event]:
        if (
            self.finished
            or msg.get_type() != "PARAM_VALUE"
            or msg.get_srcSystem() != self.target_system
        ):
            return []
        pid = msg.param_id.decode() if isinstance(msg.param_id, bytes) else str(msg.param_id)
        if pid.rstrip("\x00") != self.name:
            return []
        if math.isclose(float(msg.param_value), self.value, rel_tol=1e-6, abs_tol=1e-6):
            self.finished = True
            return [Done(self.value)]
        return []  # an older value (a reply to someone's read): wait for ours

    def on_timer(self, now: float) -> list[Event]:
        if self.finished or self._deadline is None or now < self._deadline:
            return []
        self.retries += 1
        if self.retries > self.max_retries:
            self.finished = True
            return [Failed(f"no PARAM_VALUE confirming {self.name}={self.value:g}")]
        self._deadline = now + self.timeout_s
        return [Send(self._msg())]


__all__ = ["ParamSet", "GCS_SYSID"]
