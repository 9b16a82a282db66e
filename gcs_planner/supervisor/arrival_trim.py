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

The remaining flight is timed from rest at the vehicle's position (``flight``'s default), also
for a vehicle in motion: timing it from its motion was tried and made the flown arrival spread
worse (bench/RESULTS.md, eighth round).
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

    def earliest_s(self) -> float:
        """Seconds until it arrives at its top speed (the flight-time model, from rest where it
        is: see the module docstring)."""
        return flight.arrival_time_s(
            self.remaining_m, self.speed_max_mps, self.climb_mps, self.descent_mps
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
