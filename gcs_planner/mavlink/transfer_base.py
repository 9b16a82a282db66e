"""PURE plumbing shared by the ground-station mission-protocol machines.

MAV_MISSION_RESULT / MAV_RESULT codes the machines act on, their names for messages a user can
read, and ``TransferBase``: target filtering (only the target system, addressed to us or to
everyone, of this mission type), the deadline, retry counting and finishing. The machines
themselves live in ``transfer.py`` (upload, download, clear) and ``set_current.py``.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.mavlink.link_quality import retries_spent
from gcs_planner.mavlink.protocol import Done, Event, Failed

MAV_MISSION_ACCEPTED = mavlink2.MAV_MISSION_ACCEPTED
MAV_MISSION_ERROR = mavlink2.MAV_MISSION_ERROR
MAV_MISSION_INVALID_SEQUENCE = mavlink2.MAV_MISSION_INVALID_SEQUENCE
MAV_MISSION_DENIED = mavlink2.MAV_MISSION_DENIED
MAV_MISSION_OPERATION_CANCELLED = mavlink2.MAV_MISSION_OPERATION_CANCELLED
MISSION_TYPE_ALL = mavlink2.MAV_MISSION_TYPE_ALL
MAV_CMD_DO_SET_MISSION_CURRENT = mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT
MAV_RESULT_ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
MAV_RESULT_IN_PROGRESS = mavlink2.MAV_RESULT_IN_PROGRESS


def mission_result_name(result: int) -> str:
    entry = mavlink2.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {result}"


def mav_result_name(result: int) -> str:
    entry = mavlink2.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT {result}"


class TransferBase:
    """Shared plumbing: target filtering, deadline, retry counting, finishing."""

    def __init__(
        self,
        *,
        target_system: int,
        target_component: int,
        mission_type: int,
        max_retries: int,
        gcs_system: int | None,
    ) -> None:
        self.target_system = target_system
        self.target_component = target_component
        self.mission_type = mission_type
        self.max_retries = max_retries
        self.gcs_system = gcs_system
        self.finished = False
        self.retries = 0  # consecutive timeouts without progress
        self.timeouts = 0  # total, for reports
        self.result: Done | Failed | None = None
        self._deadline_s: float | None = None
        self._quiet_since: float | None = None  # first timeout of the current silence

    def deadline(self) -> float | None:
        return None if self.finished else self._deadline_s

    def _from_target(self, msg: Any) -> bool:
        if msg.get_srcSystem() != self.target_system:
            return False
        ts = getattr(msg, "target_system", None)
        if self.gcs_system is not None and ts not in (None, 0, self.gcs_system):
            return False  # addressed to another ground station
        return True

    def _type_matches(self, msg: Any) -> bool:
        if self.mission_type == MISSION_TYPE_ALL:
            return True
        return int(getattr(msg, "mission_type", 0) or 0) == self.mission_type

    def _finish(self, event: Done | Failed) -> list[Event]:
        self.finished = True
        self.result = event
        self._deadline_s = None
        return [event]

    def _timed_out(self, now: float) -> bool:
        """True (and counts a retry) when the deadline has passed."""
        if self.finished or self._deadline_s is None or now < self._deadline_s:
            return False
        if self.retries == 0:
            self._quiet_since = now
        self.retries += 1
        self.timeouts += 1
        return True

    def _spent(self, now: float) -> bool:
        """Retries used up (and, timed by an RTT estimator, long enough without an answer)."""
        rtt = getattr(self, "rtt", None)
        return retries_spent(self.retries, self.max_retries, rtt, self._quiet_since, now)
