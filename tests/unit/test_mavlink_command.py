"""COMMAND_LONG machine: retries with confirmation counting, IN_PROGRESS, final results, filtering."""

from __future__ import annotations

import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs_planner.autopilots import ARDUPILOT, PX4_AUTOPILOT
from gcs_planner.mavlink import command as cmd
from gcs_planner.mavlink.codec import Codec
from gcs_planner.mavlink.protocol import Done, Failed, Send

VEH = Codec(1, 1)
OTHER = Codec(2, 1)


def ack(
    command: int, result: int, *, codec: Codec = VEH, target: int = 255, progress: int = 0
) -> Any:
    m = mavlink2.MAVLink_command_ack_message(command, result, progress, 0, target, 190)
    return Codec().decode(codec.encode(m))[0]


def sent(events: list[Any]) -> list[Any]:
    return [e.message for e in events if isinstance(e, Send)]


def test_accepted_first_try() -> None:
    c = cmd.arm(target_system=1)
    msgs = sent(c.start(0.0))
    assert msgs[0].command == 400 and msgs[0].param1 == 1 and msgs[0].confirmation == 0
    assert c.receive(ack(400, 0), 0.1) == [Done(0)]
    assert c.finished and c.deadline() is None
    assert c.receive(ack(400, 0), 0.2) == []  # ignores input once finished


def test_resends_with_confirmation_incremented_then_fails() -> None:
    c = cmd.CommandLong(300, [0, 0], target_system=1, timeout_s=1.0, max_retries=5)
    confirmations = [m.confirmation for m in sent(c.start(0.0))]
    now = 0.0
    result = None
    while not c.finished:
        now = c.deadline() or now
        for e in c.on_timer(now):
            if isinstance(e, Send):
                confirmations.append(e.message.confirmation)
            else:
                result = e
    assert confirmations == [0, 1, 2, 3, 4, 5]
    assert isinstance(result, Failed) and "no COMMAND_ACK" in result.reason
    assert now == pytest.approx(6.0)


def test_on_timer_before_deadline_does_nothing() -> None:
    c = cmd.disarm(target_system=1)
    c.start(0.0)
    assert c.on_timer(0.5) == []
    assert sent(c.on_timer(1.0))[0].confirmation == 1


def test_in_progress_extends_deadline_without_resending() -> None:
    c = cmd.takeoff(30.0, target_system=1, timeout_s=1.0, in_progress_timeout_s=10.0)
    msg = sent(c.start(0.0))[0]
    assert msg.command == 22 and msg.param7 == 30.0 and math.isnan(msg.param4)
    assert c.receive(ack(22, 5, progress=40), 0.5) == []
    assert c.progress == 40
    assert c.deadline() == pytest.approx(10.5)
    assert c.on_timer(5.0) == []  # well inside the extended deadline: no resend
    assert c.receive(ack(22, 5, progress=80), 8.0) == []
    assert c.deadline() == pytest.approx(18.0)
    assert c.receive(ack(22, 0), 12.0) == [Done(0)]


def test_in_progress_that_never_finishes_fails() -> None:
    c = cmd.takeoff(30.0, target_system=1, in_progress_timeout_s=3.0)
    c.start(0.0)
    c.receive(ack(22, 5), 0.2)
    ev = c.on_timer(3.2)
    assert len(ev) == 1 and isinstance(ev[0], Failed) and ev[0].result == 5


def test_temporarily_rejected_is_retried() -> None:
    c = cmd.set_mode(ARDUPILOT.mode("GUIDED").params, target_system=1)
    m = sent(c.start(0.0))[0]
    assert m.command == 176 and m.param1 == 1 and m.param2 == 4
    assert c.receive(ack(176, 1), 0.1) == []
    again = sent(c.on_timer(1.0))
    assert again and again[0].confirmation == 1
    assert c.receive(ack(176, 0), 1.1) == [Done(0)]


@pytest.mark.parametrize("result,name", [(2, "DENIED"), (3, "UNSUPPORTED"), (4, "FAILED")])
def test_final_refusals(result: int, name: str) -> None:
    c = cmd.mission_start(target_system=1)
    c.start(0.0)
    ev = c.receive(ack(300, result), 0.1)
    assert len(ev) == 1 and isinstance(ev[0], Failed)
    assert ev[0].result == result and name in ev[0].reason


def test_only_matching_acks_from_target_count() -> None:
    c = cmd.arm(target_system=1)
    c.start(0.0)
    assert c.receive(ack(400, 0, codec=OTHER), 0.1) == []  # another vehicle
    assert c.receive(ack(176, 0), 0.1) == []  # another command
    assert c.receive(ack(400, 0, target=245), 0.1) == []  # MAVSDK's command, not ours
    heartbeat = Codec().decode(VEH.encode(mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)))[0]
    assert c.receive(heartbeat, 0.1) == []
    assert not c.finished
    assert c.receive(ack(400, 0, target=0), 0.2) == [Done(0)]  # target 0: sender left it unset


def test_builders() -> None:
    m = cmd.set_message_interval(33, 200_000, target_system=3).message()
    assert (m.target_system, m.command, m.param1, m.param2) == (3, 511, 33, 200_000)
    assert cmd.arm(target_system=1, force=True).message().param2 == 21196
    assert cmd.set_mode(ARDUPILOT.mode("BRAKE").params, target_system=1).message().param2 == 17
    px4 = cmd.set_mode(PX4_AUTOPILOT.mode("MISSION").params, target_system=1).message()
    assert (px4.param2, px4.param3) == (4, 4)  # PX4 main mode AUTO, sub mode MISSION
    assert cmd.request_message(242, target_system=1).message().param1 == 242
    with pytest.raises(ValueError):
        cmd.CommandLong(16, [0] * 8, target_system=1)
