"""PURE the arrival trim's decision: the speed each flying vehicle is told so the team arrives together.

Planned speeds assume the flight-time model's legs (``planning.flight``); turns, stops, wind and
holds make vehicles early or late. Every trim period the daemon describes each vehicle
(:class:`TrimVehicle`: its remaining path from where it is, the speed it was last confirmed to
fly, its ground speed and limits) and executes the :class:`SetSpeed` commands :func:`trim`
returns; a command whose acknowledgement is lost leaves the confirmed speed as it was, so the
next period asks again (the decision depends only on what it is given).

The common arrival is the plan's, moved later when a vehicle (flying at its top speed, or held
in the air with a mission to finish) cannot make it (``cooperation.slid_arrival_s``, at most
``slide_max_s``). Vehicles at rest are not trimmed (on a held corner the remaining path does not
know the hold will end), nor in the last ``MIN_TIME_LEFT_S`` before the arrival (the stops ahead
dominate), nor by less than ``DEADBAND_MPS``.

The remaining flight is timed from the vehicle's motion: the first stretch's ramp from its
speed now to the cruise speed (``flight._Timing.times_s``). Timed from rest, a vehicle cruising
into its last stretches was seen seconds late, sped up and arrived early (family-12's v1: 2.6 s
before the team; bench/RESULTS.md, fifteenth round). (Timing it as if already at the cruise
speed, ramp-free, was tried in the eighth round and made the spread worse: a vehicle just out
of a stop corner is slow.) A command that would move the predicted arrival by less than
``LEVER_S`` is not sent: near the end the remaining stretches are too short to reach any cruise
speed, every speed gives about the same time, and the search answers the top or the lowest one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning import cooperation, flight

FloatArray = NDArray[np.float64]

MOVING_MPS = 1.0  # a vehicle slower than this over the ground is at rest: not trimmed
# no trim this close to the common arrival: braking from 10 m/s on the S-curve takes 6.5 s, and
# in the last seconds a command mostly changes ramps the model times least well (5 s let the
# toy team of test_supervisor_arrival_trim end 3 s apart, 10 s 1 s)
MIN_TIME_LEFT_S = 10.0
DEADBAND_MPS = 0.05  # smaller changes are not sent (0.15 m/s let a vehicle end 4-5 s late)
LEVER_S = 0.2  # a change that moves the predicted arrival by less than this is not sent


@dataclass(frozen=True, eq=False)
class TrimVehicle:
    """What the trim needs of one vehicle: ``remaining_m`` its position then the waypoints it
    has still to fly (K, 3); ``speed_mps`` the cruise speed it was last confirmed to fly;
    ``speed_now_mps`` how fast it moves now (3-D)."""

    sysid: int
    remaining_m: FloatArray
    speed_mps: float
    ground_speed_mps: float
    speed_now_mps: float
    speed_min_mps: float
    speed_max_mps: float
    climb_mps: float
    descent_mps: float

    def earliest_s(self) -> float:
        """Seconds until it arrives at its top speed (the flight-time model, from its motion:
        see the module docstring)."""
        return self.time_at_s(self.speed_max_mps)

    def time_at_s(self, speed_mps: float) -> float:
        """Seconds until it arrives at cruise speed ``speed_mps`` (stops decided at its top)."""
        return flight.arrival_time_s(
            self.remaining_m,
            speed_mps,
            self.climb_mps,
            self.descent_mps,
            stop_speed_mps=self.speed_max_mps,
            start_speed_mps=self.speed_now_mps,
        )

    def speed_for_mps(self, time_left_s: float) -> float:
        """The cruise speed that brings it in ``time_left_s`` from now, within its limits."""
        return flight.speed_for_time_mps(
            self.remaining_m,
            time_left_s,
            self.speed_min_mps,
            self.speed_max_mps,
            self.climb_mps,
            self.descent_mps,
            start_speed_mps=self.speed_now_mps,
        )


@dataclass(frozen=True)
class SetSpeed:
    """Tell vehicle ``sysid`` to cruise at ``speed_mps`` (DO_CHANGE_SPEED)."""

    sysid: int
    speed_mps: float


@dataclass(frozen=True)
class Trim:
    """One period's decision: the common arrival (mission s), how much later than planned it
    is, and the speed commands."""

    arrival_s: float
    slide_s: float
    commands: tuple[SetSpeed, ...]


def trim(
    now_s: float,
    planned_arrival_s: float,
    flying: Sequence[TrimVehicle],
    held: Sequence[TrimVehicle],
    slide_max_s: float,
) -> Trim | None:
    """The speeds for ``flying`` (the vehicles the trim may adjust) to arrive together; ``held``
    vehicles are not commanded but their earliest arrival can move the common one later. None
    when the common arrival is less than ``MIN_TIME_LEFT_S`` away."""
    arrival_s = cooperation.slid_arrival_s(
        planned_arrival_s,
        [now_s + v.earliest_s() for v in [*flying, *held]],
        slide_max_s,
    )
    left_s = arrival_s - now_s
    if left_s < MIN_TIME_LEFT_S:
        return None
    commands = []
    for v in flying:
        if v.ground_speed_mps < MOVING_MPS:
            continue
        speed = v.speed_for_mps(left_s)
        if abs(speed - v.speed_mps) <= DEADBAND_MPS:
            continue
        if abs(v.time_at_s(speed) - v.time_at_s(v.speed_mps)) < LEVER_S:
            continue  # no lever: the remaining time hardly depends on the speed
        commands.append(SetSpeed(v.sysid, speed))
    return Trim(arrival_s, arrival_s - planned_arrival_s, tuple(commands))
