"""vehicles_sim.autopilot: mission execution, in-flight change, fence actions, arming checks."""

from __future__ import annotations

import numpy as np
import pytest

from vehicles_sim import items as it
from vehicles_sim import model
from vehicles_sim.autopilot import Autopilot, FenceBreached, ItemReached, Mode
from vehicles_sim.geo import GeoOrigin, enu_to_lla
from vehicles_sim.params import Params, default_specs

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
DT = 0.1


class Rig:
    """One autopilot flying the kinematic model, stepped in lockstep."""

    def __init__(
        self, fence_action: str = "report", home: bool = True, speed_max_mps: float = 12.0
    ) -> None:
        self.params = Params(default_specs(1, speed_max_mps, fence_action))
        self.state = model.make_fleet(np.zeros((1, 3)), speed_max_mps, 15.0, 5.0, 3.0)
        self.ap = Autopilot(ORIGIN, self.params, 0.0, np.zeros(3) if home else None)
        self.t = 0.0
        self.events: list[object] = []

    def run(self, seconds: float, until=None, dt: float = DT) -> None:  # noqa: ANN001
        end = self.t + seconds
        while self.t < end:
            g = self.ap.update(self.t, self.state.pos_m[0], self.state.vel_mps[0])
            cmd = model.pursuit_velocity(
                self.state,
                g.target_m[None],
                np.array([g.speed_mps]),
                np.array([g.stop]),
                np.array([g.active]),
            )
            brake_s = None if g.brake_s is None else np.array([g.brake_s])
            self.state = model.step(self.state, model.Commands(cmd, brake_s=brake_s), dt)
            self.events += self.ap.drain_events()
            self.t += dt
            if until is not None and until(self):
                return

    def reached(self) -> list[int]:
        return [e.seq for e in self.events if isinstance(e, ItemReached)]

    @property
    def pos(self) -> np.ndarray:
        return self.state.pos_m[0]


def item(
    seq: int, cmd: int, e: float = 0.0, n: float = 0.0, u: float = 0.0, **kw: float
) -> it.MissionItem:
    lat, lon, _ = enu_to_lla([e, n, u], ORIGIN)
    xy = (int(round(lat * 1e7)), int(round(lon * 1e7))) if (e or n) else (0, 0)
    return it.MissionItem(seq, 6, cmd, x=xy[0], y=xy[1], z=u, **kw)


def square_mission() -> list[it.MissionItem]:
    return [
        it.MissionItem(0, 0, it.NAV_WAYPOINT),
        item(1, it.NAV_TAKEOFF, u=15),
        it.MissionItem(2, 2, it.DO_CHANGE_SPEED, param1=1, param2=8.0),
        item(3, it.NAV_WAYPOINT, 80, 0, 20),
        item(4, it.NAV_WAYPOINT, 80, 80, 20),
        item(5, it.NAV_LOITER_TIME, 0, 80, 20, param1=2.0),
        item(6, it.NAV_LAND, 5, 5, 0),
    ]


def start(rig: Rig, mission: list[it.MissionItem]) -> None:
    rig.ap.set_mission(mission, rig.t)
    assert rig.ap.set_mode(Mode.GUIDED, rig.t)
    assert rig.ap.arm(rig.t)[0] == it.RESULT_ACCEPTED
    assert rig.ap.set_mode(Mode.AUTO, rig.t)


def test_mission_runs_item_by_item_and_ends_landed_disarmed() -> None:
    rig = Rig()
    start(rig, square_mission())
    rig.run(200, until=lambda r: not r.ap.armed)
    assert rig.reached() == [1, 2, 3, 4, 5, 6]
    assert rig.ap.mission_state == it.STATE_COMPLETE
    assert rig.ap.landed and not rig.ap.armed
    assert np.hypot(*(rig.pos[:2] - 5.0)) < 2.5 and rig.pos[2] == pytest.approx(0.0, abs=0.05)
    assert rig.ap.speed_mps == 8.0


def test_pass_through_waypoint_keeps_speed() -> None:
    rig = Rig()
    start(rig, square_mission())
    speeds = []

    def at_wp3(r: Rig) -> bool:
        if 3 in r.reached() and not speeds:
            speeds.append(float(np.hypot(*r.state.vel_mps[0, :2])))
        return bool(speeds)

    rig.run(100, until=at_wp3)
    assert speeds and speeds[0] > 4.0  # a stop-and-go copter would be near 0 here


def test_mission_changed_in_flight_restarts_current_nav_command() -> None:
    rig = Rig()
    start(rig, square_mission())
    rig.run(100, until=lambda r: r.ap.current_seq == 3 and r.pos[0] > 30)
    assert rig.ap.current_seq == 3
    new = square_mission()
    new[3] = item(3, it.NAV_WAYPOINT, 0, -60, 25)  # same seq, a different place
    rig.ap.set_mission(new, rig.t)
    assert rig.ap.current_seq == 3
    assert rig.ap.nav is not None and rig.ap.nav.target_m[1] == pytest.approx(-60, abs=0.5)
    rig.run(100, until=lambda r: 3 in r.reached())
    assert np.linalg.norm(rig.pos - [0, -60, 25]) < 3.0
    rig.run(200, until=lambda r: not r.ap.armed)
    assert rig.reached() == [1, 2, 3, 4, 5, 6]


def test_set_current_jumps_and_reports() -> None:
    rig = Rig()
    start(rig, square_mission())
    rig.run(60, until=lambda r: r.ap.current_seq == 3)
    assert rig.ap.set_current(5, rig.t)
    assert (
        rig.ap.current_seq == 5
        and rig.ap.nav is not None
        and rig.ap.nav.command == it.NAV_LOITER_TIME
    )
    assert not rig.ap.set_current(99, rig.t)


def fence_items(half_m: float) -> list[it.MissionItem]:
    corners = [(-half_m, -half_m), (half_m, -half_m), (half_m, half_m), (-half_m, half_m)]
    out = []
    for i, (e, n) in enumerate(corners):
        lat, lon, _ = enu_to_lla([e, n, 0], ORIGIN)
        out.append(
            it.MissionItem(
                i,
                5,
                it.FENCE_POLYGON_INCLUSION,
                param1=4,
                x=int(lat * 1e7),
                y=int(lon * 1e7),
                mission_type=1,
            )
        )
    return out


@pytest.mark.parametrize(
    "action, mode", [("report", Mode.AUTO), ("brake", Mode.BRAKE), ("rtl", Mode.RTL)]
)
def test_fence_breach_actions(action: str, mode: Mode) -> None:
    rig = Rig(fence_action=action)
    rig.params.set("FENCE_ENABLE", 1)
    rig.ap.set_fence(fence_items(50.0))
    start(rig, square_mission())
    rig.run(100, until=lambda r: r.ap.breached)
    assert rig.ap.breach_count == 1 and any(isinstance(e, FenceBreached) for e in rig.events)
    assert rig.ap.mode == mode
    breach_pos = rig.pos.copy()
    rig.run(60)
    if action == "brake":
        assert np.linalg.norm(rig.pos[:2] - breach_pos[:2]) < 25.0  # stopped near the boundary
        assert np.hypot(*rig.state.vel_mps[0, :2]) < 0.5
    if action == "rtl":
        rig.run(100, until=lambda r: not r.ap.armed)
        assert np.hypot(*rig.pos[:2]) < 3.0 and rig.ap.landed and not rig.ap.armed
    if action == "report":
        assert rig.ap.breach_count == 1  # still breached: counted once


# ArduCopter SITL 4.7-dev from steady GUIDED flight to BRAKE (bench/brake.py, speed-up 5; 12 and
# 15 m/s with WPNAV_SPEED and ANGLE_MAX raised): speed m/s -> (metres flown on along its line until
# at rest, seconds until slower than 0.3 m/s)
SITL_BRAKE = {1.49: (2.34, 2.38), 3.04: (5.12, 3.58), 5.10: (9.27, 4.18), 7.15: (13.73, 4.48),
              10.12: (20.82, 4.74), 12.26: (26.71, 4.92), 15.30: (35.36, 5.08)}  # fmt: skip


@pytest.mark.parametrize("speed_mps", sorted(SITL_BRAKE))
def test_brake_stops_where_arducopter_sitl_does(speed_mps: float) -> None:
    """BRAKE from steady flight: at rest as far on as ArduCopter's (within 5 %, 0.6 m), slower
    than 0.3 m/s as soon (within 0.3 s), and within the daemon's bound of an ArduPilot hold
    (autopilots.ardupilot, supervisor.hold)."""
    from gcs_planner.autopilots.ardupilot import ArduPilot
    from gcs_planner.supervisor.hold import StopLimits, braking_distance_m

    rig = Rig(speed_max_mps=20.0)
    mission = [
        it.MissionItem(0, 0, it.NAV_WAYPOINT),
        item(1, it.NAV_TAKEOFF, u=20),
        it.MissionItem(2, 2, it.DO_CHANGE_SPEED, param1=1, param2=speed_mps),
        item(3, it.NAV_WAYPOINT, 0, 3000, 20),
    ]
    start(rig, mission)
    rig.run(600, until=lambda r: r.pos[1] > 300.0)
    assert abs(rig.state.vel_mps[0, 1] - speed_mps) < 0.05  # steady on its leg
    p0, t0 = rig.pos.copy(), rig.t
    assert rig.ap.set_mode(Mode.BRAKE, rig.t)
    rig.run(30, until=lambda r: np.hypot(*r.state.vel_mps[0, :2]) < 0.3)
    stopped_s = rig.t - t0
    rig.run(30, until=lambda r: np.hypot(*r.state.vel_mps[0, :2]) < 0.02)
    rig.run(2.0)  # it holds where it came to rest
    flown_m = float(rig.pos[1] - p0[1])
    rest_m, sitl_stopped_s = SITL_BRAKE[speed_mps]
    assert flown_m == pytest.approx(rest_m, rel=0.05, abs=0.6)
    assert stopped_s == pytest.approx(sitl_stopped_s, abs=0.3)
    ap = ArduPilot()
    assert ap.hold_decel_mps2 is not None
    lim = StopLimits(ap.hold_decel_mps2, response_s=ap.hold_response_s)
    assert flown_m <= braking_distance_m(speed_mps, lim)


def test_altitude_fence() -> None:
    rig = Rig(fence_action="report")
    rig.params.set("FENCE_ENABLE", 1)
    rig.params.set("FENCE_ALT_MAX", 12)
    start(rig, square_mission())
    rig.run(30, until=lambda r: r.ap.breached)
    assert rig.ap.breached and rig.ap.breach_type == 2  # FENCE_BREACH_MAXALT


def test_arming_checks() -> None:
    no_home = Rig(home=False)
    assert no_home.ap.arm(0.0)[0] != it.RESULT_ACCEPTED
    rig = Rig()
    assert rig.ap.mission_start(0.0)[0] == it.RESULT_DENIED  # empty mission
    rig.ap.set_mission(square_mission(), 0.0)
    rig.ap.set_mode(Mode.AUTO, 0.0)
    assert rig.ap.arm(0.0)[0] == it.RESULT_FAILED  # Copter does not arm in AUTO
    rig.params.set("AUTO_OPTIONS", 1)
    assert rig.ap.arm(0.0)[0] == it.RESULT_ACCEPTED


def test_mavsdk_flow_arm_then_start_mission() -> None:
    rig = Rig()
    rig.ap.set_mission(square_mission(), 0.0)
    assert rig.ap.arm(0.0)[0] == it.RESULT_ACCEPTED  # in STABILIZE, like MAVSDK's arm()
    assert rig.ap.set_mode(Mode.AUTO, 0.0)  # DO_SET_MODE p1=129
    assert rig.ap.mission_start(0.0)[0] == it.RESULT_ACCEPTED
    rig.run(20, until=lambda r: 1 in r.reached())
    assert rig.reached()[:1] == [1] and rig.pos[2] > 14.0


def test_guided_takeoff_then_rtl_lands_and_disarms() -> None:
    rig = Rig()
    rig.ap.set_mode(Mode.GUIDED, 0.0)
    assert rig.ap.takeoff(10.0, 0.0)[0] == it.RESULT_FAILED  # not armed
    rig.ap.arm(0.0)
    assert rig.ap.takeoff(10.0, 0.0)[0] == it.RESULT_ACCEPTED
    rig.run(20)
    assert rig.pos[2] == pytest.approx(10.0, abs=0.5) and not rig.ap.landed
    assert rig.ap.disarm(rig.t)[0] == it.RESULT_FAILED  # flying, not forced
    rig.ap.set_mode(Mode.RTL, rig.t)
    rig.run(60, until=lambda r: not r.ap.armed)
    assert rig.ap.landed and not rig.ap.armed


def test_do_jump_repeats_then_continues() -> None:
    mission = [
        it.MissionItem(0, 0, it.NAV_WAYPOINT),
        item(1, it.NAV_TAKEOFF, u=10),
        item(2, it.NAV_WAYPOINT, 30, 0, 10),
        item(3, it.NAV_WAYPOINT, 0, 0, 10, param2=3.0),
        it.MissionItem(4, 2, it.DO_JUMP, param1=2, param2=2),
        item(5, it.NAV_LAND, 1, 1, 0),
    ]
    rig = Rig()
    start(rig, mission)
    rig.run(300, until=lambda r: not r.ap.armed)
    # The jump itself is "reached" only when it falls through (its repeats are spent).
    assert rig.reached() == [1, 2, 3, 2, 3, 2, 3, 4, 5]


def test_mission_current_total_excludes_home_and_is_uint16_max_without_mission() -> None:
    rig = Rig()
    assert rig.ap.mission_total() == 0xFFFF  # "no mission", not 0 ("not supported")
    rig.ap.set_mission([item(0, it.NAV_WAYPOINT), item(1, it.NAV_TAKEOFF, u=10.0)], 0.0)
    assert rig.ap.mission_total() == 1


def test_repeated_auto_does_not_refly_a_finished_mission() -> None:
    """A ground station resending "set mode AUTO" after a lost ACK (MAVSDK does at 30 % loss)
    must not restart a mission that ended hovering in AUTO: ArduCopter ignores a set to the
    mode it is already in."""
    rig = Rig()
    mission = [
        it.MissionItem(0, 0, it.NAV_WAYPOINT),
        item(1, it.NAV_TAKEOFF, u=10),
        item(2, it.NAV_WAYPOINT, 40, 0, 10),
    ]
    start(rig, mission)
    rig.run(60.0, until=lambda r: r.ap.mission_state == it.STATE_COMPLETE)
    assert rig.ap.mission_state == it.STATE_COMPLETE and rig.ap.mode == Mode.AUTO
    reached = rig.reached()
    assert rig.ap.set_mode(Mode.AUTO, rig.t)  # accepted, and nothing else happens
    rig.run(10.0)
    assert rig.ap.mission_state == it.STATE_COMPLETE
    assert rig.reached() == reached
    assert float(np.hypot(rig.pos[0] - 40.0, rig.pos[1])) < 3.0  # still at the last waypoint
