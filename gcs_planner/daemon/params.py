"""PARAM_REQUEST_READ by name, as a sans-IO machine (the ``mavlink/protocol.py`` contract).

The daemon reads back the parameters it sets (the fence type and switch) and the autopilot's own
climb and descent speeds; setting is ``mavlink/param.py``'s ParamSet, confirmed by value.
"""

from __future__ import annotations

from typing import Any

from gcs_planner.daemon.link import mavlink2
from gcs_planner.mavlink.protocol import Done, Event, Failed, Send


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
        self._deadline: float | None = None

    def _msg(self) -> Any:
        return mavlink2.MAVLink_param_request_read_message(
            self.target_system, self.target_component, self.name.encode(), -1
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
        self.finished = True
        return [Done(float(msg.param_value))]

    def on_timer(self, now: float) -> list[Event]:
        if self.finished or self._deadline is None or now < self._deadline:
            return []
        self.retries += 1
        if self.retries > self.max_retries:
            self.finished = True
            return [Failed(f"no PARAM_VALUE for {self.name}")]
        self._deadline = now + self.timeout_s
        return [Send(self._msg())]


__all__ = ["ParamRead"]
