"""The autopilot personality interface (pure data and small functions, no I/O).

A personality answers, for one firmware family: which custom mode plays each role the daemon
needs (fly the mission, hold, the mode to arm in), how DO_SET_MODE encodes it, which modes a
vehicle switches to on its own after a breach or failsafe, the launch sequence, the fence
parameters that enforce the uploaded exclusion zones and nothing else, and mission quirks.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from enum import Enum


class FlightRole(Enum):
    """What the daemon wants a vehicle to do; each autopilot maps it to one of its modes."""

    MISSION = "mission"  # fly the uploaded mission
    HOLD = "hold"  # stop and hold position
    ARM = "arm"  # the mode to be in when arming on the ground


class LaunchStep(Enum):
    """One step of a launch: the daemon runs them in the personality's order."""

    MODE_ARM = "mode for arming"
    ARM = "arm"
    MODE_MISSION = "mission mode"
    MISSION_START = "MISSION_START"


@dataclass(frozen=True)
class ModeRequest:
    """DO_SET_MODE parameters and the HEARTBEAT.custom_mode that confirms them."""

    params: tuple[float, float, float]  # p1 base mode flags, p2 custom (main) mode, p3 sub mode
    custom_mode: int
    name: str


@dataclass(frozen=True)
class FenceParam:
    name: str
    value: float


class Autopilot(ABC):
    name: str
    home_placeholder: bool  # seq 0 of a mission is home (a placeholder is uploaded there)
    atomic_upload: bool  # a failed upload leaves the old mission (else it is truncated at COUNT)
    launch_steps: tuple[LaunchStep, ...]
    # (parameter, factor to m/s) of the autopilot's climb and descent speed limits in missions
    vertical_speed_params: tuple[tuple[str, float], tuple[str, float]]
    # (parameter, factor to SI) of the horizontal acceleration it brakes with (m/s^2) and of its
    # top horizontal speed (m/s): the bound of where a vehicle told to hold comes to rest
    stop_params: tuple[tuple[str, float], tuple[str, float]]
    # how its hold mode brakes, where it does not follow the braking parameter above: it flies
    # on about ``hold_response_s`` at its speed, then decelerates at ``hold_decel_mps2`` at least
    # (None: the braking parameter's), so it stops within v r + v^2 / (2 a) (supervisor.hold)
    hold_response_s: float = 0.0
    hold_decel_mps2: float | None = None

    @abstractmethod
    def mode_name(self, custom_mode: int) -> str:
        """A HEARTBEAT.custom_mode as the autopilot names it."""

    @abstractmethod
    def mode(self, name: str) -> ModeRequest:
        """The request for the mode of this name (ValueError for an unknown one)."""

    @abstractmethod
    def role_mode(self, role: FlightRole) -> ModeRequest:
        """The mode this autopilot uses for ``role``."""

    @abstractmethod
    def autonomous_stop_modes(self) -> frozenset[int]:
        """Custom modes a vehicle enters by itself on a fence breach or failsafe."""

    @abstractmethod
    def fence_params(self, *, altitude_max_m: float | None) -> list[FenceParam]:
        """Parameters that enforce exactly the uploaded fence items (plus a ceiling if given)."""

    def is_role(self, custom_mode: int, role: FlightRole) -> bool:
        return custom_mode == self.role_mode(role).custom_mode
