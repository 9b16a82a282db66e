"""ArduCopter-like flight modes, arming checks, mission executor and fence logic (pure).

One :class:`Autopilot` per vehicle. Each physics tick the runner calls :meth:`Autopilot.update`
with the vehicle's position and velocity and the simulated time ``now`` (seconds); it returns a
:class:`Guidance` (a target point, a speed, whether to stop there) that the vectorised model
turns into velocity commands for every vehicle at once. Things a ground station should hear
about (items reached, mode changes, text) queue up as events for the endpoint to encode.

Semantics follow ArduCopter where it matters to a ground station: seq 0 is home when the store
uses the home placeholder; arming is refused without home and in AUTO (unless AUTO_OPTIONS bit
0); entering AUTO while armed starts or resumes the mission (a repeated AUTO while in AUTO is ignored, as by ArduCopter); a mission changed in flight
restarts the current nav command; MISSION_ITEM_REACHED is sent for every completed item (DO
items included, the last one too); a finished mission holds position in AUTO; LAND and RTL end
landed and disarmed. Difference: DO items run when the sequence reaches them, not when the
preceding nav command starts (same effect for DO_CHANGE_SPEED placed before its leg).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from . import items as it
from .autopilot_types import (
    ArmedChanged,
    FenceBreached,
    Guidance,
    ItemReached,
    Mode,
    ModeChanged,
    NavLeg,
    Text,
)
from .fence import BREACH_NONE, Fence
from .geo import GeoOrigin, lla_to_enu
from .model import JERK_MPS3, SCURVE_BLEND_K
from .params import Params

# re-exported: the vehicle glue and tests take the autopilot's vocabulary from here
__all__ = [
    "ArmedChanged",
    "Autopilot",
    "FenceBreached",
    "Guidance",
    "ItemReached",
    "Mode",
    "ModeChanged",
    "Text",
]

ON_GROUND_M = 0.05
TAKEOFF_TOLERANCE_M = 0.5
# ArduCopter's auto takeoff (SITL, 4.7-dev, WPNAV_SPEED_UP 2.5 and 5 m/s to 30 m): on the
# ground for ~2.5 s after the command (TKOFF_SLEW_TIME 2 s, MOT_SPOOL_TIME 0.5 s), the climb
# speeding up at WPNAV_ACCEL_Z (1 m/s/s) and easing into the altitude at half that (its sqrt
# controller), complete at rest on it: 13.9 s to within 1 m of 30 m at 5 m/s (16.3 s at 2.5)
TAKEOFF_DELAY_S = 2.5
TAKEOFF_ACCEL_MPS2 = 1.0
TAKEOFF_DECEL_MPS2 = 0.5
TAKEOFF_DONE_M = 0.01  # ... within this of the altitude (at 0.1 m/s, 0.2 s from rest)
HOLD_CAPTURE_MPS = 0.5
COLUMN_H_M = 0.5  # a waypoint leg with less horizontal extent than this is a vertical column
BRAKE_CAPTURE_MPS = 0.1  # BRAKE's profile runs to (near) rest before it holds the point
STOP_SETTLE_S = 0.9  # a held waypoint's time beyond its hold (measured in SITL)
BLEND_MAX_TURN_RAD = math.radians(60.0)  # corners blended into the next leg up to this turn
STOP_TURN_RAD = math.radians(120.0)  # ... and braked to rest from this turn on


def _dist_h(a: np.ndarray, b: np.ndarray) -> float:
    return math.hypot(float(a[0] - b[0]), float(a[1] - b[1]))


class Autopilot:
    """Modes, mission execution and fence of one simulated copter."""

    def __init__(
        self,
        origin: GeoOrigin,
        params: Params,
        ground_m: float,
        home_m: np.ndarray | None,
        home_placeholder: bool = True,
    ) -> None:
        self.origin = origin
        self.params = params
        self.ground_m = float(ground_m)
        self.home_m = None if home_m is None else np.asarray(home_m, dtype=float).copy()
        self.first_seq = 1 if home_placeholder else 0
        self.mode = Mode.STABILIZE
        self.armed = False
        self.landed = True
        self.items: list[it.MissionItem] = []
        self.fence = Fence()
        self.current_seq = 0
        self.mission_state = it.STATE_NO_MISSION
        self.running = False
        self.nav: NavLeg | None = None
        self._leg_from: np.ndarray | None = None  # set while sequencing from a completed item
        self.speed_mps = self.cruise_default()
        self.hold_m: np.ndarray | None = None
        self.brake_t0: float | None = None  # when BRAKE began (its stop profile runs from there)
        self.guided_target_m: np.ndarray | None = None
        self.rtl_phase = "climb"
        self._rtl_up = 0.0
        self.jumps: dict[int, int] = {}
        self.breach_type = BREACH_NONE
        self.breached = False
        self.breach_count = 0
        self.breach_time_ms = 0
        self.events: list[object] = []
        self.pos_m = np.zeros(3) if home_m is None else np.asarray(home_m, dtype=float).copy()
        self.vel_mps = np.zeros(3)

    # ------------------------------------------------------------------ queries
    def cruise_default(self) -> float:
        return max(0.5, self.params.get("WPNAV_SPEED", 1000.0) / 100.0)

    @property
    def n_commands(self) -> int:
        return max(0, len(self.items) - self.first_seq)

    def mission_total(self) -> int:
        """MISSION_CURRENT.total: item count, home excluded when it is stored at seq 0;
        UINT16_MAX with no mission (0 would mean "not supported")."""
        return self.n_commands if self.n_commands else 0xFFFF

    def landed_state(self) -> int:
        """MAV_LANDED_STATE: 1 on ground, 2 in air, 3 taking off, 4 landing."""
        if self.landed:
            return 1
        if self.mode == Mode.LAND or (self.mode == Mode.RTL and self.rtl_phase == "land"):
            return 4
        if self.nav is not None and self.nav.command == it.NAV_LAND and self.nav.phase == "descend":
            return 4
        if self.nav is not None and self.nav.command == it.NAV_TAKEOFF and self.running:
            return 3
        return 2

    def drain_events(self) -> list[object]:
        out, self.events = self.events, []
        return out

    # ------------------------------------------------------------------ commands
    def arm(self, now: float, force: bool = False) -> tuple[int, str]:
        """COMPONENT_ARM_DISARM(1): (MAV_RESULT, reason)."""
        if self.armed:
            return it.RESULT_ACCEPTED, "already armed"
        if not force:
            if self.home_m is None:
                return it.RESULT_FAILED, "PreArm: no home position"
            if self.mode == Mode.AUTO and not int(self.params.get("AUTO_OPTIONS")) & 1:
                return it.RESULT_FAILED, "Arm: Mode not armable"
            if self.mode in (Mode.RTL, Mode.LAND):
                return it.RESULT_FAILED, "Arm: Mode not armable"
        if self.landed:
            # ArduCopter moves home to where it arms.
            self.home_m = self.pos_m.copy()
            self.ground_m = float(self.pos_m[2])
        self.armed = True
        self.events.append(ArmedChanged(True, "armed"))
        self.hold_m = None
        if self.mode == Mode.AUTO:
            self._start_or_resume(now)
        return it.RESULT_ACCEPTED, "armed"

    def disarm(self, now: float, force: bool = False, reason: str = "disarmed") -> tuple[int, str]:
        if not self.armed:
            return it.RESULT_ACCEPTED, "already disarmed"
        if not self.landed and not force:
            return it.RESULT_FAILED, "Disarm: flying (force with 21196)"
        self.armed = False
        self.guided_target_m = None
        if self.running:
            self.running = False
            if self.mission_state == it.STATE_ACTIVE:
                self.mission_state = it.STATE_PAUSED
        self.events.append(ArmedChanged(False, reason))
        return it.RESULT_ACCEPTED, reason

    def set_mode(self, mode: int, now: float, reason: str = "GCS") -> bool:
        try:
            new = Mode(int(mode))
        except ValueError:
            return False
        if new == Mode.RTL and self.home_m is None:
            return False
        old = self.mode
        if new == old:
            # ArduCopter's set_mode returns at once when already in the mode: a ground station
            # repeating "AUTO" after a lost ACK must not restart a finished mission
            return True
        if old == Mode.AUTO and new != Mode.AUTO and self.running:
            self.running = False
            self.mission_state = it.STATE_PAUSED
        self.mode = new
        self.hold_m = None
        self.guided_target_m = None
        self.brake_t0 = now if new == Mode.BRAKE else None
        if new != old:
            self.events.append(ModeChanged(new, reason))
        if new == Mode.AUTO:
            if old != Mode.AUTO:
                self.speed_mps = self.cruise_default()
            if self.armed:
                self._start_or_resume(now)
        elif new == Mode.RTL:
            self.rtl_phase = "climb"
        return True

    def takeoff(self, alt_rel_m: float, now: float) -> tuple[int, str]:
        """NAV_TAKEOFF as a command (GUIDED)."""
        if not self.armed:
            return it.RESULT_FAILED, "Takeoff: not armed"
        if self.mode != Mode.GUIDED:
            return it.RESULT_FAILED, "Takeoff: not in GUIDED"
        if not self.landed:
            return it.RESULT_FAILED, "Takeoff: already flying"
        assert self.home_m is not None
        alt = max(1.0, float(alt_rel_m)) if math.isfinite(alt_rel_m) else 1.0
        self.guided_target_m = np.array([self.pos_m[0], self.pos_m[1], self.home_m[2] + alt])
        return it.RESULT_ACCEPTED, f"Takeoff to {alt:.1f} m"

    def goto(self, target_m: np.ndarray) -> bool:
        """GUIDED reposition (SET_POSITION_TARGET_* / DO_REPOSITION)."""
        if self.mode != Mode.GUIDED or not self.armed:
            return False
        self.guided_target_m = np.asarray(target_m, dtype=float).copy()
        return True

    def mission_start(self, now: float, first: int = 0) -> tuple[int, str]:
        """MISSION_START (300)."""
        if self.n_commands == 0:
            return it.RESULT_DENIED, "Mission: no mission"
        if not self.armed:
            return it.RESULT_FAILED, "Mission: not armed"
        if first >= self.first_seq and first < len(self.items):
            self.current_seq = first
            if self.mission_state == it.STATE_COMPLETE:
                self.mission_state = it.STATE_PAUSED
        if self.mode != Mode.AUTO:
            self.set_mode(Mode.AUTO, now, "MISSION_START")
        elif not self.running:
            self._start_or_resume(now)
        return it.RESULT_ACCEPTED, "Mission started"

    def set_current(self, seq: int, now: float) -> bool:
        """DO_SET_MISSION_CURRENT / MISSION_SET_CURRENT; seq 0 (home) means the first item."""
        if self.n_commands == 0 or seq < 0 or seq >= len(self.items):
            return False
        seq = max(seq, self.first_seq)
        self.current_seq = seq
        if self.mode == Mode.AUTO and self.armed:
            self.running = True
            self.mission_state = it.STATE_ACTIVE
            self._start_at(seq, now)
        else:
            self.nav = None
            if self.mission_state == it.STATE_COMPLETE:
                self.mission_state = it.STATE_PAUSED
        return True

    def set_mission(self, mission_items: Sequence[it.MissionItem], now: float) -> None:
        """A completed upload (or a clear): restart the current nav command if flying it."""
        self.items = list(mission_items)
        self.jumps.clear()
        if self.n_commands == 0:
            self.mission_state = it.STATE_NO_MISSION
            self.current_seq = 0
            self.nav = None
            self.running = False
            return
        if self.running:
            seq = min(max(self.current_seq, self.first_seq), len(self.items) - 1)
            self._start_at(seq, now)
            return
        if self.mission_state in (it.STATE_NO_MISSION, it.STATE_COMPLETE):
            self.mission_state = it.STATE_NOT_STARTED
            self.current_seq = self.first_seq
        elif self.current_seq >= len(self.items):
            self.current_seq = self.first_seq
        self.current_seq = max(self.current_seq, self.first_seq)

    def set_fence(self, fence_items: Sequence[it.MissionItem]) -> None:
        self.fence = Fence.from_items(fence_items, self.origin)

    # ------------------------------------------------------------------ mission executor
    def _start_or_resume(self, now: float) -> None:
        if self.n_commands == 0:
            self.mission_state = it.STATE_NO_MISSION
            return
        if self.mission_state in (it.STATE_COMPLETE, it.STATE_NO_MISSION):
            seq = self.first_seq
            self.jumps.clear()
        else:
            seq = max(self.current_seq, self.first_seq)
        self.running = True
        self.mission_state = it.STATE_ACTIVE
        self._start_at(seq, now)

    def _start_at(self, seq: int, now: float) -> None:
        """Run DO items from ``seq`` until a nav item, then start it; past the end: complete."""
        for _ in range(10 * len(self.items) + 10):
            if seq >= len(self.items):
                self._complete(now)
                return
            item = self.items[seq]
            self.current_seq = seq
            if item.command in it.NAV_COMMANDS:
                self._start_nav(item, now)
                return
            seq = self._run_do(item, now)
        self._complete(now)

    def _run_do(self, item: it.MissionItem, now: float) -> int:
        """Execute a DO item; returns the next seq."""
        if item.command == it.DO_CHANGE_SPEED and 0.0 < item.param2 < 1e4:
            self.speed_mps = float(item.param2)
        elif item.command == it.DO_JUMP:
            target, repeat = int(item.param1), int(item.param2)
            done = self.jumps.get(item.seq, 0)
            if self.first_seq <= target < len(self.items) and (repeat < 0 or done < repeat):
                self.jumps[item.seq] = done + 1
                return target
        self.events.append(ItemReached(item.seq))
        return item.seq + 1

    def _item_target(self, item: it.MissionItem) -> np.ndarray:
        """Item position in ENU; zero lat/lon keeps the current position, zero alt the height."""
        assert self.home_m is not None
        target = self.pos_m.copy()
        if item.x != 0 or item.y != 0:
            en = lla_to_enu([item.lat_deg, item.lon_deg, self.origin.alt_m], self.origin)
            target[0], target[1] = en[0], en[1]
        if item.z != 0.0 and math.isfinite(item.z) and item.frame != it.FRAME_MISSION:
            if item.frame in it.ABSOLUTE_FRAMES:
                target[2] = float(item.z) - self.origin.alt_m
            else:
                target[2] = self.home_m[2] + float(item.z)
        elif self.nav is not None:
            target[2] = self.nav.target_m[2]
        return target

    def _next_nav_is_waypoint(self, seq: int) -> bool:
        for nxt in self.items[seq + 1 :]:
            if nxt.command in it.NAV_COMMANDS:
                return nxt.command == it.NAV_WAYPOINT
        return False

    def _next_waypoint_target(self, seq: int) -> np.ndarray | None:
        for nxt in self.items[seq + 1 :]:
            if nxt.command in it.NAV_COMMANDS:
                return self._item_target(nxt) if nxt.command == it.NAV_WAYPOINT else None
        return None

    def _start_nav(self, item: it.MissionItem, now: float) -> None:
        assert self.home_m is not None
        # ArduCopter ignores the item's acceptance radius (stored as 0): WPNAV_RADIUS applies
        radius = self.params.get("WPNAV_RADIUS", 200.0) / 100.0
        # the leg starts at the waypoint just completed when the mission sequences on, and where
        # the vehicle is otherwise (a new or changed mission, MISSION_SET_CURRENT, the first item)
        prev = self._leg_from if self._leg_from is not None else self.pos_m.copy()
        self._leg_from = None
        if item.command == it.NAV_TAKEOFF:
            target = self.pos_m.copy()
            alt = float(item.z) if math.isfinite(item.z) else 0.0
            target[2] = self.home_m[2] + max(1.0, alt)
            if item.frame in it.ABSOLUTE_FRAMES and alt != 0.0:
                target[2] = float(item.z) - self.origin.alt_m
            self.nav = NavLeg(item.seq, item.command, target, TAKEOFF_TOLERANCE_M, 0.0, True)
        elif item.command == it.NAV_WAYPOINT:
            hold = max(0.0, float(item.param1))
            stop = hold > 0.0 or not self._next_nav_is_waypoint(item.seq)
            target = self._item_target(item)
            self.nav = NavLeg(
                item.seq, item.command, target, radius, hold, stop, origin_m=prev, t_start=now
            )
            nxt = None if stop else self._next_waypoint_target(item.seq)
            if nxt is not None:  # a pass-through corner: the turn's arc starts before it
                a, b = target - prev, nxt - target
                na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
                if na > 1e-6 and nb > 1e-6:
                    th = math.acos(max(-1.0, min(1.0, float(np.dot(a, b)) / (na * nb))))
                    if th <= BLEND_MAX_TURN_RAD:
                        self.nav.turn_k = math.tan(th / 2.0)
                        self.nav.blend_max_m = 0.5 * min(na, nb)
                    elif th >= STOP_TURN_RAD:  # nearly a reversal: the corner speed is ~0
                        self.nav.stop = True
        elif item.command in (it.NAV_LOITER_TIME, it.NAV_LOITER_UNLIM):
            hold = float(item.param1) if item.command == it.NAV_LOITER_TIME else float("inf")
            hold = hold if hold == float("inf") or math.isfinite(hold) else 0.0
            self.nav = NavLeg(item.seq, item.command, self._item_target(item), radius, hold, True)
        elif item.command == it.NAV_LAND:
            target = self._item_target(item)
            target[2] = self.pos_m[2]
            self.nav = NavLeg(item.seq, item.command, target, radius, 0.0, True)
        else:  # NAV_RETURN_TO_LAUNCH
            self.rtl_phase = "climb"
            self.nav = NavLeg(item.seq, item.command, self.home_m.copy(), radius, 0.0, True)

    def _complete(self, now: float) -> None:
        self.nav = None
        self.running = False
        self.mission_state = it.STATE_COMPLETE
        self.current_seq = max(self.first_seq, len(self.items) - 1)
        self.hold_m = None
        self.events.append(Text(6, "Mission complete"))

    def _finish_nav(self, now: float) -> None:
        assert self.nav is not None
        seq = self.nav.seq
        self.events.append(ItemReached(seq))
        self._leg_from = self.nav.target_m.copy()
        self._start_at(seq + 1, now)
        self._leg_from = None

    # ------------------------------------------------------------------ per tick
    def update(self, now: float, pos_m: np.ndarray, vel_mps: np.ndarray) -> Guidance:
        """Advance modes and mission given the vehicle's state (``vel_mps`` over the ground, as
        its EKF has it: ``model.ground_velocity_mps``); returns what to fly."""
        self.pos_m = np.asarray(pos_m, dtype=float)
        self.vel_mps = np.asarray(vel_mps, dtype=float)
        on_ground = self.pos_m[2] <= self.ground_m + ON_GROUND_M
        if self.landed and not on_ground and self.pos_m[2] > self.ground_m + 0.5:
            self.landed = False
        # ArduPilot enforces fences with FENCE_ENABLE, PX4 with a nonzero GF_ACTION
        if self.armed and bool(self.params.get("FENCE_ENABLE") or self.params.get("GF_ACTION")):
            self._check_fence(now)
        if not self.armed:
            if not on_ground:  # a disarmed copter in the air falls (at the descent limit)
                return self._fly(self.pos_m - np.array([0.0, 0.0, 100.0]), 0.0, True)
            self.landed = True
            return self._idle()
        if self.mode == Mode.AUTO:
            return self._update_auto(now, on_ground)
        if self.mode == Mode.RTL:
            return self._update_rtl(now, on_ground)
        if self.mode == Mode.LAND:
            return self._update_land(now, on_ground, self._hold_point())
        if self.mode == Mode.GUIDED and self.guided_target_m is not None:
            return self._fly(self.guided_target_m, self.speed_mps, True)
        if self.mode == Mode.BRAKE and self.brake_t0 is not None and not self.landed:
            if self._hold_point() is None:  # still braking: ArduCopter's BRAKE profile
                return Guidance(self.pos_m, 0.0, True, True, brake_s=now - self.brake_t0)
        return self._hold()

    def _idle(self) -> Guidance:
        return Guidance(self.pos_m, 0.0, True, False)

    def _fly(self, target_m: np.ndarray, speed_mps: float, stop: bool) -> Guidance:
        return Guidance(np.asarray(target_m, dtype=float), float(speed_mps), stop, True)

    def _hold_point(self) -> np.ndarray | None:
        """Brake to a stop, then hold where the vehicle came to rest."""
        capture = BRAKE_CAPTURE_MPS if self.brake_t0 is not None else HOLD_CAPTURE_MPS
        if self.hold_m is None and math.hypot(self.vel_mps[0], self.vel_mps[1]) < capture:
            self.hold_m = self.pos_m.copy()
        return self.hold_m

    def _hold(self) -> Guidance:
        if self.landed:
            return self._idle()
        point = self._hold_point()
        return self._fly(
            self.pos_m if point is None else point, 0.0 if point is None else 2.0, True
        )

    def _update_land(self, now: float, on_ground: bool, xy: np.ndarray | None) -> Guidance:
        if on_ground and self.vel_mps[2] <= 0.05:
            self.landed = True
            self.hold_m = None
            if self.mode in (Mode.LAND, Mode.RTL):
                self.events.append(Text(6, "Land complete"))
                self.disarm(now, reason="landed")
            return self._idle()
        height = float(self.pos_m[2] - self.ground_m)
        land_mps = self.params.get("LAND_SPEED", 50.0) / 100.0
        rate = min(
            max(land_mps, 0.5 * height), float(self.params.get("WPNAV_SPEED_DN", 150.0)) / 100.0 * 2
        )
        target = self.pos_m.copy() if xy is None else np.array(xy, dtype=float)
        target[2] = self.pos_m[2] - rate
        return self._fly(target, 2.0, True)

    def _update_rtl(self, now: float, on_ground: bool) -> Guidance:
        assert self.home_m is not None
        if self.landed and self.rtl_phase != "land":
            self.disarm(now, reason="landed")
            return self._idle()
        rtl_up = self.home_m[2] + self.params.get("RTL_ALT", 1500.0) / 100.0
        if self.rtl_phase == "climb":
            target = self.pos_m.copy()
            target[2] = max(self.pos_m[2], rtl_up)
            if self.pos_m[2] >= target[2] - TAKEOFF_TOLERANCE_M:
                self.rtl_phase = "return"
                self._rtl_up = float(target[2])
            return self._fly(target, 0.0, True)
        if self.rtl_phase == "return":
            target = np.array([self.home_m[0], self.home_m[1], self._rtl_up])
            if _dist_h(self.pos_m, self.home_m) < 2.0:
                self.rtl_phase = "land"
            return self._fly(target, self.cruise_default(), True)
        return self._update_land(now, on_ground, self.home_m)

    def _update_auto(self, now: float, on_ground: bool) -> Guidance:
        nav = self.nav
        if not self.running or nav is None:
            return self._hold()
        if nav.command == it.NAV_TAKEOFF:
            return self._update_takeoff(now, on_ground, nav)
        if nav.command == it.NAV_LAND:
            if nav.phase == "go":
                if _dist_h(self.pos_m, nav.target_m) <= nav.radius_m:
                    nav.phase = "descend"
                else:
                    return self._fly(nav.target_m, self.speed_mps, True)
            guidance = self._update_land(now, on_ground, nav.target_m)
            if self.landed:
                self.disarm(now, reason="landed")
                self._finish_nav(now)
            return guidance
        if nav.command == it.NAV_RETURN_TO_LAUNCH:
            if self.landed and self.rtl_phase == "land":
                self.disarm(now, reason="landed")
                self._finish_nav(now)
                return self._idle()
            return self._update_rtl(now, on_ground)
        # WAYPOINT, LOITER_TIME, LOITER_UNLIM
        p, q = self.pos_m, nav.target_m
        column = self._column_climb_mps(now, nav)
        dist = math.sqrt((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 + (p[2] - q[2]) ** 2)
        reach = nav.radius_m
        if not nav.stop and nav.turn_k > 0.0:
            # ArduCopter's S-curve blends into the next leg where an arc within WPNAV_ACCEL of
            # lateral acceleration at the current speed would start, r tan(turn / 2) with
            # r = v^2 / a, but never later than SCURVE_BLEND_K r before the corner (SITL blends
            # even a 6 degree corner over ~0.26 r either side: model.SCURVE_BLEND_K)
            v_h = math.hypot(float(self.vel_mps[0]), float(self.vel_mps[1]))
            accel = self.params.get("WPNAV_ACCEL", 250.0) / 100.0
            k = max(nav.turn_k, SCURVE_BLEND_K)
            arc = min(v_h * v_h / max(accel, 0.1) * k, nav.blend_max_m)
            reach = max(reach, arc)
        # a waypoint the vehicle stops on is arrived at (its hold counting from then) when the
        # S-curve's stop ends on it, not when the vehicle comes within the radius still braking
        # (SITL reported its last waypoint 2.4 s after coming within 2 m, at rest): caught slow
        # over the ground (HOLD_CAPTURE_MPS; ``vel_mps`` is the ground velocity), the stop's tail
        # (v = j t^2 / 2, model.scurve_stop_speed_mps) still takes sqrt(2 v / j)
        v_now = math.hypot(float(self.vel_mps[0]), float(self.vel_mps[1]))
        settled = not nav.stop or v_now < HOLD_CAPTURE_MPS
        if column is not None:  # a column's end: when its climb or descent has stopped too
            settled = settled and abs(float(self.vel_mps[2])) < HOLD_CAPTURE_MPS
        if nav.t_arrived is None and dist <= reach and settled:
            tail_s = math.sqrt(2.0 * v_now / JERK_MPS3) if nav.stop else 0.0
            nav.t_arrived = now + tail_s
        settle_s = 0.0
        if nav.hold_s > 0.0 and nav.origin_m is not None and _dist_h(nav.origin_m, q) >= 0.5:
            # ArduCopter stops ~0.6 m past a held waypoint and creeps back onto it before its
            # hold runs out: STOP_SETTLE_S more than the hold after a horizontal approach
            # (SITL, bench/corners.py --stops; planning.flight counts it as well)
            settle_s = STOP_SETTLE_S
        if nav.t_arrived is not None and now - nav.t_arrived >= nav.hold_s + settle_s:
            self._finish_nav(now)
            return self._update_auto_next(now, on_ground)
        return Guidance(
            np.asarray(nav.target_m, dtype=float),
            float(self.speed_mps),
            nav.stop or nav.t_arrived is not None,
            True,
            nav.origin_m if nav.command == it.NAV_WAYPOINT else None,
            climb_mps=column if nav.t_arrived is None else None,
        )

    def _column_climb_mps(self, now: float, nav: NavLeg) -> float | None:
        """A vertical column (a waypoint straight above or below the last one) on ArduCopter's
        vertical limits: from rest at WPNAV_ACCEL_Z up to WPNAV_SPEED_UP / DN, and stopping on
        the waypoint's height at WPNAV_ACCEL_Z (the position controller's square-root stop).
        SITL took 2.2 s longer over an 18.5 m descent than a 2.5 m/s/s ramp gives. None for
        any other leg."""
        if nav.command != it.NAV_WAYPOINT or nav.origin_m is None or nav.t_start is None:
            return None
        q = nav.target_m
        if _dist_h(nav.origin_m, q) >= COLUMN_H_M or abs(float(q[2] - nav.origin_m[2])) < 1.0:
            return None
        left_m = float(q[2] - self.pos_m[2])
        up = left_m > 0.0
        rate = self.params.get("WPNAV_SPEED_UP" if up else "WPNAV_SPEED_DN", 250.0 if up else 150.0)
        accel = max(self.params.get("WPNAV_ACCEL_Z", 100.0) / 100.0, 0.1)
        vz = min(
            rate / 100.0,
            accel * max(now - nav.t_start, 0.0),
            math.sqrt(2.0 * accel * abs(left_m)),
        )
        return vz if up else -vz

    def _update_takeoff(self, now: float, on_ground: bool, nav: NavLeg) -> Guidance:
        """NAV_TAKEOFF on ArduCopter's profile (``TAKEOFF_*``): it keeps over its takeoff point
        (against the wind too) and climbs at the profile's rate (``Guidance.climb_mps``; the
        target is also a second of that climb above it, for a caller flying targets only)."""
        if nav.t_arrived is None:  # the takeoff's start (a NAV_TAKEOFF never holds): from the
            # ground after the delay, in the air (a mission changed in the climb) at its climb
            vz_now = max(float(self.vel_mps[2]), 0.0)
            nav.t_arrived = (
                now + TAKEOFF_DELAY_S if on_ground else now - vz_now / TAKEOFF_ACCEL_MPS2
            )
        left_m = float(nav.target_m[2] - self.pos_m[2])
        if left_m <= TAKEOFF_DONE_M:
            self._finish_nav(now)
            return self._update_auto_next(now, on_ground)
        if now < nav.t_arrived:
            return Guidance(self.pos_m.copy(), 0.0, True, True)
        climb = self.params.get("WPNAV_SPEED_UP", 250.0) / 100.0
        vz = min(
            climb,
            TAKEOFF_ACCEL_MPS2 * (now - nav.t_arrived),
            math.sqrt(2.0 * TAKEOFF_DECEL_MPS2 * left_m),
        )
        target = nav.target_m.copy()
        target[2] = self.pos_m[2] + vz
        return Guidance(target, 2.0, True, True, climb_mps=vz)

    def _update_auto_next(self, now: float, on_ground: bool) -> Guidance:
        if self.running and self.nav is not None:
            return self._fly(self.nav.target_m, self.speed_mps, self.nav.stop)
        return self._hold()

    # ------------------------------------------------------------------ fence
    def _check_fence(self, now: float) -> None:
        assert self.home_m is not None
        alt_max = None
        fence_type = int(self.params.get("FENCE_TYPE", 5))
        if fence_type & 1 and not self.landed:
            alt_max = float(self.params.get("FENCE_ALT_MAX", 100.0))
        fence = self.fence if fence_type & 4 else Fence()
        breach = fence.check(self.pos_m, float(self.home_m[2]), alt_max)
        if breach == BREACH_NONE:
            if self.breached:
                self.events.append(Text(6, "Fence breach cleared"))
            self.breached = False
            return
        if self.breached:
            return
        self.breached = True
        self.breach_type = breach
        self.breach_count += 1
        self.breach_time_ms = int(now * 1000.0)
        self.events.append(FenceBreached(breach))
        self.events.append(Text(2, "Fence breached"))
        action = int(self.params.get("FENCE_ACTION", 0))
        if self.landed or action == 0:
            return
        if action == 4:
            self.set_mode(Mode.BRAKE, now, "fence")
        elif action == 2:
            self.set_mode(Mode.LAND, now, "fence")
        else:
            self.set_mode(Mode.RTL, now, "fence")
