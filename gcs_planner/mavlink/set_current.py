"""PURE sans-IO "make this the current mission item" (ground-station side), confirmed by MISSION_CURRENT.

Follows ``protocol.Machine``. Kept apart from the mission transfers: it is a command with a
legacy fallback, not an item exchange, and it finishes only on the vehicle's own report.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.mavlink.codec import GCS_SYSTEM_ID
from gcs_planner.mavlink.link_quality import RttEstimator
from gcs_planner.mavlink.protocol import Done, Event, Failed, Send
from gcs_planner.mavlink.transfer_base import (
    MAV_CMD_DO_SET_MISSION_CURRENT,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    TransferBase,
    mav_result_name,
)

POLL_MIN_S = 0.1  # the fastest a machine asks for a report it waits for (REQUEST_MESSAGE)
MAV_CMD_REQUEST_MESSAGE = mavlink2.MAV_CMD_REQUEST_MESSAGE


def poll_mission_current(target_system: int, target_component: int) -> Any:
    """COMMAND_LONG REQUEST_MESSAGE(MISSION_CURRENT): the vehicle sends its report now."""
    return mavlink2.MAVLink_command_long_message(
        target_system,
        target_component,
        MAV_CMD_REQUEST_MESSAGE,
        0,
        float(mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT),
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    )


def refuses_poll(msg: Any) -> bool:
    """A COMMAND_ACK saying the vehicle will not answer REQUEST_MESSAGE."""
    return (
        msg.get_type() == "COMMAND_ACK"
        and int(msg.command) == MAV_CMD_REQUEST_MESSAGE
        and int(msg.result) not in (MAV_RESULT_ACCEPTED, MAV_RESULT_IN_PROGRESS)
    )


class SetCurrent(TransferBase):
    """Make ``seq`` the current mission item; Done(seq) only once MISSION_CURRENT reports it.

    Sends COMMAND_LONG DO_SET_MISSION_CURRENT (224) with ``confirmation`` counting resends; an
    UNSUPPORTED ack switches to the legacy MISSION_SET_CURRENT message, and while no COMMAND_ACK
    has come at all, each resend carries the legacy message too. An ACCEPTED ack alone does
    not finish: the vehicle's MISSION_CURRENT is the confirmation (it may stream at only 1 Hz, so
    after an ACCEPTED we wait ``confirm_timeout_s`` before resending). Timed by the link's round
    trip (``rtt``), that wait asks for MISSION_CURRENT (``poll_mission_current``, REQUEST_MESSAGE)
    every retransmission timeout, at least ``POLL_MIN_S`` apart, rather than waiting for the
    stream when the report after the change was lost; a vehicle that refuses the request is not
    asked again.
    """

    def __init__(
        self,
        seq: int,
        *,
        target_system: int,
        target_component: int = 1,
        timeout_s: float = 1.0,
        confirm_timeout_s: float = 2.5,
        max_retries: int = 5,
        reset_jumps: bool = False,
        gcs_system: int | None = GCS_SYSTEM_ID,
        rtt: RttEstimator | None = None,
    ) -> None:
        super().__init__(
            target_system=target_system,
            target_component=target_component,
            mission_type=0,
            max_retries=max_retries,
            gcs_system=gcs_system,
        )
        self.seq = int(seq)
        self.timeout_s = timeout_s
        self.confirm_timeout_s = confirm_timeout_s
        self.reset_jumps = reset_jumps
        self.legacy = False  # MISSION_SET_CURRENT instead of the command
        self.confirmation = 0
        self.acked = False
        self.last_result: int | None = None
        self.rtt = rtt
        self._sent_at = 0.0
        self._confirm_by_s: float | None = None  # after an ACCEPTED: resend the command then
        self.polls = 0
        self._may_poll = rtt is not None

    def _timeout(self) -> float:
        # a confirmed command waits for MISSION_CURRENT; with an estimator the resend comes after
        # the link's retransmission timeout (the vehicle answers set-current at once)
        return self.timeout_s if self.rtt is None else self.rtt.rto_s(self.retries)

    def _request(self) -> Any:
        if self.legacy:
            return mavlink2.MAVLink_mission_set_current_message(
                self.target_system, self.target_component, self.seq
            )
        return mavlink2.MAVLink_command_long_message(
            self.target_system,
            self.target_component,
            MAV_CMD_DO_SET_MISSION_CURRENT,
            min(self.confirmation, 255),
            float(self.seq),
            1.0 if self.reset_jumps else 0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        )

    def _wait_confirmation(self, now: float) -> None:
        """After an ACCEPTED: resend the command at ``confirm_timeout_s``, poll before that."""
        self._confirm_by_s = now + self.confirm_timeout_s
        self._schedule_poll(now)

    def _schedule_poll(self, now: float) -> None:
        assert self._confirm_by_s is not None
        self._deadline_s = self._confirm_by_s
        if self._may_poll and self.rtt is not None:
            self._deadline_s = min(self._deadline_s, now + max(self.rtt.rto_s(0), POLL_MIN_S))

    def start(self, now: float) -> list[Event]:
        self._sent_at = now
        self._deadline_s = now + self._timeout()
        return [Send(self._request())]

    def receive(self, msg: Any, now: float) -> list[Event]:
        if self.finished or not self._from_target(msg):
            return []
        kind = msg.get_type()
        if kind == "MISSION_CURRENT":
            if int(msg.seq) == self.seq:
                return self._finish(Done(self.seq))
            return []
        if refuses_poll(msg):
            self._may_poll = False
            return []
        if kind != "COMMAND_ACK" or int(msg.command) != MAV_CMD_DO_SET_MISSION_CURRENT:
            return []
        result = int(msg.result)
        if self.rtt is not None and self.confirmation == 0 and self.last_result is None:
            self.rtt.sample(now - self._sent_at)
        self.last_result = result
        if result == MAV_RESULT_ACCEPTED:
            self.acked = True
            self._wait_confirmation(now)
            return []
        if result == MAV_RESULT_IN_PROGRESS:
            self._wait_confirmation(now)
            return []
        if result == MAV_RESULT_TEMPORARILY_REJECTED:
            return []  # resent at the deadline
        if result == MAV_RESULT_UNSUPPORTED and not self.legacy:
            self.legacy = True
            self._deadline_s = now + self._timeout()
            return [Send(self._request())]
        return self._finish(
            Failed(
                f"vehicle refused to set current item {self.seq}: {mav_result_name(result)}", result
            )
        )

    def on_timer(self, now: float) -> list[Event]:
        by = self._confirm_by_s
        if by is not None and self._deadline_s is not None and self._deadline_s <= now < by:
            self._schedule_poll(now)
            if not self._may_poll:  # refused meanwhile: the stream, until the resend
                return []
            self.polls += 1
            return [Send(poll_mission_current(self.target_system, self.target_component))]
        if not self._timed_out(now):
            return []
        self._confirm_by_s = None
        if self._spent(now):
            return self._finish(
                Failed(
                    f"vehicle never confirmed current item {self.seq} in MISSION_CURRENT "
                    f"({self.max_retries} retries)",
                    self.last_result,
                )
            )
        self.confirmation += 1
        self._deadline_s = now + self._timeout()
        if self.last_result is None and not self.legacy:
            # No COMMAND_ACK at all (e.g. MAVSDK's mission server ignores the command): send the
            # legacy message alongside; both are idempotent and MISSION_CURRENT decides.
            legacy = mavlink2.MAVLink_mission_set_current_message(
                self.target_system, self.target_component, self.seq
            )
            return [Send(self._request()), Send(legacy)]
        return [Send(self._request())]
