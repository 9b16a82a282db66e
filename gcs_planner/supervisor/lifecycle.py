"""One vehicle's flight lifecycle as a typed state machine that cannot re-arm a landed vehicle.

    WAITING --launch--> LAUNCHING --armed--> AIRBORNE --disarmed, at goal--> ARRIVED (final)
                            |                    \\--disarmed elsewhere / reboot on ground-->
                            |                         LANDED_AWAY --operator confirms--> CONFIRMED
                            \\--launch failed (never armed)--> WAITING       CONFIRMED --launch-->
                                                                             LAUNCHING

Only WAITING (the team's first launch) and CONFIRMED (an operator asked for it through the
API) may be launched. ARRIVED is final. After a daemon restart a launched vehicle starts in
AIRBORNE and its first observation moves it on: disarmed at its goal is ARRIVED (ArduCopter
resets the mission's current item on disarm, so MISSION_CURRENT cannot say), disarmed
elsewhere is LANDED_AWAY.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class Phase(Enum):
    WAITING = "waiting"  # on the ground before the team's launch
    LAUNCHING = "launching"
    AIRBORNE = "airborne"
    ARRIVED = "arrived"
    LANDED_AWAY = "landed away from its goal"  # needs an operator's confirmation
    CONFIRMED = "confirmed for relaunch"


@dataclass(frozen=True)
class Observation:
    armed: bool
    on_ground: bool
    near_goal: bool  # within the landing tolerance of its goal (plan view)
    reached_goal: bool  # MISSION_ITEM_REACHED / MISSION_CURRENT past the goal waypoint


class LaunchRefused(Exception):
    """Arming a vehicle in a phase that forbids it (a bug or an operator's mistake)."""


@dataclass
class Lifecycle:
    phase: Phase = Phase.WAITING
    ever_armed_in_launch: bool = False

    @property
    def arrived(self) -> bool:
        return self.phase is Phase.ARRIVED

    @property
    def needs_confirmation(self) -> bool:
        return self.phase is Phase.LANDED_AWAY

    def may_launch(self) -> bool:
        return self.phase in (Phase.WAITING, Phase.CONFIRMED)

    def launching(self) -> None:
        if not self.may_launch():
            raise LaunchRefused(f"a vehicle {self.phase.value} may not be launched")
        self.phase, self.ever_armed_in_launch = Phase.LAUNCHING, False

    def launch_failed(self, was_confirmed: bool) -> None:
        if self.phase is Phase.LAUNCHING and not self.ever_armed_in_launch:
            self.phase = Phase.CONFIRMED if was_confirmed else Phase.WAITING

    def resumed_in_flight(self) -> None:
        """A restarted daemon whose journal says the team was launched and this one not done."""
        if self.phase is not Phase.ARRIVED:
            self.phase = Phase.AIRBORNE

    def confirm(self) -> bool:
        """The operator's go-ahead to relaunch a vehicle that came down away from its goal."""
        if self.phase is Phase.LANDED_AWAY:
            self.phase = Phase.CONFIRMED
            return True
        return False

    def rebooted(self, on_ground: bool) -> None:
        if self.phase in (Phase.AIRBORNE, Phase.LAUNCHING) and on_ground:
            self.phase = Phase.LANDED_AWAY

    def observe(self, o: Observation) -> Phase:
        if self.phase is Phase.ARRIVED:
            return self.phase
        if self.phase is Phase.LAUNCHING:
            if o.armed:
                self.ever_armed_in_launch = True
                if not o.on_ground:
                    self.phase = Phase.AIRBORNE
            elif self.ever_armed_in_launch:  # armed, then disarmed on the ground: takeoff failed
                self.phase = Phase.LANDED_AWAY
            return self.phase
        if self.phase is Phase.AIRBORNE:
            if o.reached_goal:
                self.phase = Phase.ARRIVED
            elif not o.armed and o.on_ground:
                self.phase = Phase.ARRIVED if o.near_goal else Phase.LANDED_AWAY
        return self.phase
