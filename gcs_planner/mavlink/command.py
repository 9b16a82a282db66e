"""PURE sans-IO COMMAND_LONG with retries, and builders for the commands the daemon sends.

``CommandLong`` follows ``protocol.Machine``. It resends on timeout with ``confirmation``
incremented (so the vehicle can tell a resend from a new command), finishes Done(MAV_RESULT) on
ACCEPTED, treats IN_PROGRESS as "keep waiting, do not resend" (with a longer deadline that each
further IN_PROGRESS extends), retries TEMPORARILY_REJECTED, and fails on DENIED, UNSUPPORTED, FAILED
and the other final results. Only a COMMAND_ACK from the target system for this command counts.
With an ``RttEstimator`` the resend timeout is the link's retransmission timeout.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.mavlink.codec import GCS_SYSTEM_ID
from gcs_planner.mavlink.link_quality import RttEstimator, retries_spent
from gcs_planner.mavlink.protocol import Done, Event, Failed, Send
from gcs_planner.mavlink.transfer import mav_result_name

MAV_RESULT_ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED = mavlink2.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED = mavlink2.MAV_RESULT_FAILED
MAV_RESULT_IN_PROGRESS = mavlink2.MAV_RESULT_IN_PROGRESS
MAV_CMD_NAV_TAKEOFF = mavlink2.MAV_CMD_NAV_TAKEOFF
MAV_CMD_DO_SET_MODE = mavlink2.MAV_CMD_DO_SET_MODE
MAV_CMD_DO_SET_MISSION_CURRENT = mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT
MAV_CMD_MISSION_START = mavlink2.MAV_CMD_MISSION_START
MAV_CMD_COMPONENT_ARM_DISARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
MAV_CMD_SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
MAV_CMD_REQUEST_MESSAGE = mavlink2.MAV_CMD_REQUEST_MESSAGE
ARM_FORCE_MAGIC = 21196.0


def command_name(command: int) -> str:
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD {command}"


class CommandLong:
    """One COMMAND_LONG until the vehicle acknowledges it (or refuses, or never answers)."""

    def __init__(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        target_system: int,
        target_component: int = 1,
        timeout_s: float = 1.0,
        max_retries: int = 5,
        in_progress_timeout_s: float = 10.0,
        gcs_system: int | None = GCS_SYSTEM_ID,
        rtt: RttEstimator | None = None,
    ) -> None:
        p = [float(v) for v in params]
        if len(p) > 7:
            raise ValueError("COMMAND_LONG has 7 parameters")
        self.params = p + [0.0] * (7 - len(p))
        self.command = int(command)
        self.target_system = target_system
        self.target_component = target_component
        self.timeout_s = timeout_s
        self.max_retries = max_retries
        self.in_progress_timeout_s = in_progress_timeout_s
        self.gcs_system = gcs_system
        self.rtt = rtt  # timeouts from the link's round trip; answers to a single send sample it
        self.finished = False
        self.confirmation = 0  # of the last COMMAND_LONG sent
        self.retries = 0
        self.in_progress = False
        self.progress: int | None = None  # percent, from IN_PROGRESS acks when given
        self.last_result: int | None = None
        self.result: Done | Failed | None = None
        self._deadline_s: float | None = None
        self._sent_at = 0.0
        self._quiet_since = 0.0

    @property
    def name(self) -> str:
        return command_name(self.command)

    def message(self) -> Any:
        return mavlink2.MAVLink_command_long_message(
            self.target_system,
            self.target_component,
            self.command,
            min(self.confirmation, 255),
            *self.params,
        )

    def deadline(self) -> float | None:
        return None if self.finished else self._deadline_s

    def _finish(self, event: Done | Failed) -> list[Event]:
        self.finished = True
        self.result = event
        self._deadline_s = None
        return [event]

    def _timeout(self) -> float:
        return self.timeout_s if self.rtt is None else self.rtt.rto_s(self.retries)

    def start(self, now: float) -> list[Event]:
        self._sent_at = now
        self._deadline_s = now + self._timeout()
        return [Send(self.message())]

    def receive(self, msg: Any, now: float) -> list[Event]:
        if self.finished or msg.get_type() != "COMMAND_ACK":
            return []
        if msg.get_srcSystem() != self.target_system or int(msg.command) != self.command:
            return []
        ts = int(getattr(msg, "target_system", 0) or 0)
        if self.gcs_system is not None and ts not in (0, self.gcs_system):
            return []  # the answer to another ground station's command
        result = int(msg.result)
        if self.rtt is not None and self.confirmation == 0 and self.last_result is None:
            self.rtt.sample(now - self._sent_at)
        self.last_result = result
        if result == MAV_RESULT_ACCEPTED:
            return self._finish(Done(result))
        if result == MAV_RESULT_IN_PROGRESS:
            self.in_progress = True
            progress = int(getattr(msg, "progress", 255) or 0)
            self.progress = progress if progress <= 100 else None
            self._deadline_s = now + self.in_progress_timeout_s
            return []
        if result == MAV_RESULT_TEMPORARILY_REJECTED:
            self.in_progress = False
            return []  # resent (and counted) at the deadline
        return self._finish(Failed(f"{self.name} refused: {mav_result_name(result)}", result))

    def on_timer(self, now: float) -> list[Event]:
        if self.finished or self._deadline_s is None or now < self._deadline_s:
            return []
        if self.in_progress:
            return self._finish(
                Failed(
                    f"{self.name} still in progress after {self.in_progress_timeout_s} s",
                    MAV_RESULT_IN_PROGRESS,
                )
            )
        if self.retries == 0:
            self._quiet_since = now
        self.retries += 1
        if retries_spent(self.retries, self.max_retries, self.rtt, self._quiet_since, now):
            what = (
                "still temporarily rejected"
                if self.last_result == MAV_RESULT_TEMPORARILY_REJECTED
                else "no COMMAND_ACK"
            )
            return self._finish(
                Failed(f"{self.name}: {what} after {self.max_retries} retries", self.last_result)
            )
        self.confirmation += 1
        self._deadline_s = now + self._timeout()
        return [Send(self.message())]


def arm(*, target_system: int, force: bool = False, **kw: Any) -> CommandLong:
    return CommandLong(
        MAV_CMD_COMPONENT_ARM_DISARM,
        [1, ARM_FORCE_MAGIC if force else 0],
        target_system=target_system,
        **kw,
    )


def disarm(*, target_system: int, force: bool = False, **kw: Any) -> CommandLong:
    return CommandLong(
        MAV_CMD_COMPONENT_ARM_DISARM,
        [0, ARM_FORCE_MAGIC if force else 0],
        target_system=target_system,
        **kw,
    )


def set_mode(params: Sequence[float], *, target_system: int, **kw: Any) -> CommandLong:
    """DO_SET_MODE with (base mode flags, custom mode, sub mode) as an autopilot personality
    encodes them (``gcs_planner.autopilots``: ArduCopter numbers, PX4 main/sub modes)."""
    return CommandLong(MAV_CMD_DO_SET_MODE, list(params), target_system=target_system, **kw)


def mission_start(*, target_system: int, first: int = 0, last: int = 0, **kw: Any) -> CommandLong:
    """MISSION_START; ArduCopter wants first = last = 0."""
    return CommandLong(MAV_CMD_MISSION_START, [first, last], target_system=target_system, **kw)


def set_message_interval(
    msg_id: int, interval_us: float, *, target_system: int, **kw: Any
) -> CommandLong:
    """Ask for a telemetry stream: interval in microseconds (-1 disables, 0 default rate)."""
    return CommandLong(
        MAV_CMD_SET_MESSAGE_INTERVAL, [msg_id, interval_us], target_system=target_system, **kw
    )


def request_message(msg_id: int, *, target_system: int, **kw: Any) -> CommandLong:
    """Ask for one message now (e.g. HOME_POSITION 242)."""
    return CommandLong(MAV_CMD_REQUEST_MESSAGE, [msg_id], target_system=target_system, **kw)


def takeoff(alt_m: float, *, target_system: int, **kw: Any) -> CommandLong:
    """NAV_TAKEOFF to ``alt_m`` above home (Copter: in GUIDED, armed)."""
    return CommandLong(
        MAV_CMD_NAV_TAKEOFF, [0, 0, 0, float("nan"), 0, 0, alt_m], target_system=target_system, **kw
    )
