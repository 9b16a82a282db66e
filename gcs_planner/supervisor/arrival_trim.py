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
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning import cooperation, flight

FloatArray = NDArray[np.float64]

MOVING_MPS = 1.0  # a vehicle slower than this over the ground is at rest: not trimmed
MIN_TIME_LEFT_S = 5.0  # no trim this close to the common arrival
DEADBAND_MPS = 0.05  # smaller changes are not sent (0.15 m/s let a vehicle end 4-5 s late)
EARLIEST_SPEEDS = 8  # cruise speeds tried for the earliest arrival, evenly over the limits


@dataclass(frozen=True, eq=False)
class TrimVehicle:
    """What the trim needs of one vehicle: ``remaining_m`` its position then the waypoints it
    has still to fly (K, 3); ``speed_mps`` the cruise speed it was last confirmed to fly."""

    sysid: int
    remaining_m: FloatArray
    speed_mps: float
    ground_speed_mps: float
    speed_min_mps: float
    speed_max_mps: float
    climb_mps: float
    descent_mps: float

    @property
    def from_rest(self) -> bool:
        """Whether its remaining flight is timed from rest: only at rest (a held vehicle). A
        moving one has no speed to build up from zero (timing it from rest added ~2-3 s to each
        vehicle's time left, more at higher speeds: the trim brought the faster ones in early),
        and one braking for a stop would be timed as if it set off again."""
        return self.ground_speed_mps < MOVING_MPS

    def earliest_s(self) -> float:
        """Seconds until it can arrive at the best speed within its limits (the flight-time
        model). Not always the top speed: cruising already, a vehicle timed at a higher speed
        also brakes longer, which near the end of its path costs more than it gains (timed at
        its top speed, one 20 m from its arrival moved the team's arrival 2.6 s later)."""
        speeds = {*np.linspace(self.speed_min_mps, self.speed_max_mps, EARLIEST_SPEEDS)}
        if self.speed_min_mps <= self.speed_mps <= self.speed_max_mps:
            speeds.add(self.speed_mps)
        return min(
            flight.arrival_time_s(
                self.remaining_m, v, self.climb_mps, self.descent_mps, from_rest=self.from_rest
            )
            for v in speeds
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
            from_rest=self.from_rest,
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
        if abs(speed - v.speed_mps) > DEADBAND_MPS:
            commands.append(SetSpeed(v.sysid, speed))
    return Trim(arrival_s, arrival_s - planned_arrival_s, tuple(commands))
