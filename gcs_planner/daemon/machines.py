"""The asyncio adapter that runs one sans-IO machine (``mavlink/protocol.py``) against one vehicle.

It feeds the machine every message from that vehicle's system id, fires ``on_timer`` at
``deadline()``, sends what the machine says to send, hands every ``Retry`` (an attempt that
failed and will be tried again, ``mavlink/retry.py``) to ``on_retry``, and returns the Done value
or raises MissionTransferError (mission, fence and rally transfers) / ParameterError
(``ParamSet``, ``ParamRead``) / CommandError (``command=True``) with the machine's reason. The mission layer's timeouts are in seconds on the monotonic clock used here.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import Any

from gcs_planner.daemon.link import LinkHub
from gcs_planner.daemon.registry import Registry
from gcs_planner.errors import CommandError, MissionTransferError, ParameterError
from gcs_planner.mavlink.param import ParamRead, ParamSet
from gcs_planner.mavlink.protocol import Done, Failed, Machine, Retry, Send
from gcs_planner.mavlink.retry import Retrying


async def run_machine(
    machine: Machine,
    hub: LinkHub,
    registry: Registry,
    sysid: int,
    *,
    clock: Callable[[], float] = time.monotonic,
    idle_timeout_s: float = 60.0,
    command: bool | None = None,
    on_retry: Callable[[Retry], None] | None = None,
) -> Any:
    """Drive ``machine`` to completion for vehicle ``sysid``; its Done value, or raise.
    ``command`` None: a machine with a ``command`` and no ``mission_type`` is a command."""
    inbox: asyncio.Queue[Any] = asyncio.Queue()
    unsubscribe = registry.subscribe(sysid, inbox.put_nowait)
    is_command = (
        hasattr(machine, "command") and not hasattr(machine, "mission_type")
        if command is None
        else command
    )
    try:
        events = machine.start(clock())
        while True:
            for ev in events:
                if isinstance(ev, Send):
                    hub.send(ev.message, sysid)
                elif isinstance(ev, Retry) and on_retry is not None:
                    on_retry(ev)
            for ev in events:
                if isinstance(ev, Done):
                    return ev.value
                if isinstance(ev, Failed):
                    if is_command:
                        raise CommandError(f"vehicle {sysid}: {ev.reason}")
                    if isinstance(_attempt(machine), (ParamSet, ParamRead)):
                        raise ParameterError(ev.reason, sysid=sysid)
                    raise MissionTransferError(ev.reason, result=ev.result, sysid=sysid)
            deadline = machine.deadline()
            wait_s = idle_timeout_s if deadline is None else max(0.0, deadline - clock())
            try:
                msg = await asyncio.wait_for(inbox.get(), wait_s)
            except asyncio.TimeoutError:
                if deadline is None:  # a machine with no deadline that hears nothing: give up
                    raise MissionTransferError(
                        f"no progress for {idle_timeout_s:.0f} s", sysid=sysid
                    ) from None
                events = machine.on_timer(clock())
                continue
            events = machine.receive(msg, clock())
            # drain what else has arrived before sleeping again
            while not inbox.empty() and not machine.finished:
                more = machine.receive(inbox.get_nowait(), clock())
                events = [*events, *more]
            if not events and deadline is not None and clock() >= deadline:
                events = machine.on_timer(clock())
    finally:
        unsubscribe()


def _attempt(machine: Any) -> Any:
    """The machine that really talks to the vehicle: a ``Retrying``'s current attempt."""
    return machine.current if isinstance(machine, Retrying) else machine
