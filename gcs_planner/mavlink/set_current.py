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


class SetCurrent(TransferBase):
    """Make ``seq`` the current mission item; Done(seq) only once MISSION_CURRENT reports it.

    Sends COMMAND_LONG DO_SET_MISSION_CURRENT (224) with ``confirmation`` counting resends; an
    UNSUPPORTED ack switches to the legacy MISSION_SET_CURRENT message, and while no COMMAND_ACK
    has come at all, each resend carries the legacy message too. An ACCEPTED ack alone does
    not finish: the vehicle's MISSION_CURRENT is the confirmation (it may stream at only 1 Hz, so
    after an ACCEPTED we wait ``confirm_timeout_s`` before resending).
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

    def start(self, now: float) -> list[Event]:
        self._sent_at = now
        self._deadline = now + self._timeout()
        return [Send(self._request())]

    def receive(self, msg: Any, now: float) -> list[Event]:
        if self.finished or not self._from_target(msg):
            return []
        kind = msg.get_type()
        if kind == "MISSION_CURRENT":
            if int(msg.seq) == self.seq:
                return self._finish(Done(self.seq))
            return []
        if kind != "COMMAND_ACK" or int(msg.command) != MAV_CMD_DO_SET_MISSION_CURRENT:
            return []
        result = int(msg.result)
        if self.rtt is not None and self.confirmation == 0 and self.last_result is None:
            self.rtt.sample(now - self._sent_at)
        self.last_result = result
        if result == MAV_RESULT_ACCEPTED:
            self.acked = True
            self._deadline = now + self.confirm_timeout_s
            return []
        if result == MAV_RESULT_IN_PROGRESS:
            self._deadline = now + self.confirm_timeout_s
            return []
        if result == MAV_RESULT_TEMPORARILY_REJECTED:
            return []  # resent at the deadline
        if result == MAV_RESULT_UNSUPPORTED and not self.legacy:
            self.legacy = True
            self._deadline = now + self._timeout()
            return [Send(self._request())]
        return self._finish(
            Failed(
                f"vehicle refused to set current item {self.seq}: {mav_result_name(result)}", result
            )
        )

    def on_timer(self, now: float) -> list[Event]:
        if not self._timed_out(now):
            return []
        if self._spent(now):
            return self._finish(
                Failed(
                    f"vehicle never confirmed current item {self.seq} in MISSION_CURRENT "
                    f"({self.max_retries} retries)",
                    self.last_result,
                )
            )
        self.confirmation += 1
        self._deadline = now + self._timeout()
        if self.last_result is None and not self.legacy:
            # No COMMAND_ACK at all (e.g. MAVSDK's mission server ignores the command): send the
            # legacy message alongside; both are idempotent and MISSION_CURRENT decides.
            legacy = mavlink2.MAVLink_mission_set_current_message(
                self.target_system, self.target_component, self.seq
            )
            return [Send(self._request()), Send(legacy)]
        return [Send(self._request())]
