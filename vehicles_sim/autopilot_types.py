"""What the autopilot hands out (pure data): flight modes, guidance for the model, and events.

Guidance goes to the vectorised kinematic model every tick; events (items reached, mode and
arming changes, text, fence breaches) queue up for the vehicle's MAVLink side to encode.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from pymavlink import mavutil

_ACM = {name: number for number, name in mavutil.mode_mapping_acm.items()}


class Mode(IntEnum):
    """The flight modes simulated, numbered as ArduCopter numbers them (pymavlink's map)."""

    STABILIZE = _ACM["STABILIZE"]
    AUTO = _ACM["AUTO"]
    GUIDED = _ACM["GUIDED"]
    LOITER = _ACM["LOITER"]
    RTL = _ACM["RTL"]
    LAND = _ACM["LAND"]
    BRAKE = _ACM["BRAKE"]


@dataclass(frozen=True)
class Guidance:
    target_m: np.ndarray
    speed_mps: float
    stop: bool
    active: bool
    origin_m: np.ndarray | None = None  # start of the leg to track (None: fly at the target)
    # seconds since BRAKE began, while it still brakes along its line (model.brake_decel_mps2)
    brake_s: float | None = None
    climb_mps: float | None = None  # a vertical rate to fly whatever the target's height


@dataclass(frozen=True)
class ItemReached:
    seq: int


@dataclass(frozen=True)
class ModeChanged:
    mode: Mode
    reason: str


@dataclass(frozen=True)
class ArmedChanged:
    armed: bool
    reason: str


@dataclass(frozen=True)
class Text:
    severity: int  # MAV_SEVERITY: 2 critical, 4 warning, 6 info
    text: str


@dataclass(frozen=True)
class FenceBreached:
    breach_type: int


@dataclass
class NavLeg:
    """The nav command being flown: where to, how close counts, how long to hold."""

    seq: int
    command: int
    target_m: np.ndarray
    radius_m: float
    hold_s: float
    stop: bool
    phase: str = "go"
    t_arrived: float | None = None
    origin_m: np.ndarray | None = None  # where the leg starts (the previous waypoint)
    turn_k: float = 0.0  # tan(turn / 2) at the next waypoint: the arc starts v^2 / a * this early
    blend_max_m: float = 0.0  # ... but no earlier than half of either leg
    t_start: float | None = None  # when it began (a vertical column's climb or descent ramps up)
