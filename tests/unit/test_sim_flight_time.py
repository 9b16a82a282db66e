"""vehicles_sim flies a path in the time planning.flight says: the model the team's common
arrival time comes from (S-curve stretches between stops, a hold and its settle at each held
corner, corners passed through at speed) and the simulator's autopilot and physics agree."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from gcs_planner.planning import flight
from vehicles_sim import items as it
from vehicles_sim import model
from vehicles_sim.autopilot import Autopilot, ItemReached, Mode
from vehicles_sim.geo import GeoOrigin, enu_to_lla
from vehicles_sim.params import Params, default_specs

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)


def _items(w: np.ndarray, speed: float) -> list[it.MissionItem]:
    hold = flight.holds(np.vstack([[0.0, 0.0, 0.0], w]), speed)[1:]
    out = [
        it.MissionItem(0, 0, it.NAV_WAYPOINT),
        it.MissionItem(1, 3, it.NAV_TAKEOFF, z=float(w[0, 2])),
        it.MissionItem(2, 2, it.DO_CHANGE_SPEED, param1=1, param2=speed, param3=-1),
    ]
    for k, p in enumerate(w[1:], start=1):
        lat, lon, _ = enu_to_lla(np.asarray(p, float), ORIGIN)
        out.append(
            it.MissionItem(
                len(out), 6, it.NAV_WAYPOINT, param1=flight.STOP_HOLD_S if hold[k] else 0.0,
                x=round(lat * 1e7), y=round(lon * 1e7), z=float(p[2]),
            )
        )  # fmt: skip
    return out


def _reached_s(
    items: list[it.MissionItem],
    speed: float,
    params: Params | None = None,
    on_step: Callable[[float, model.FleetState, list[int]], None] | None = None,
    wind_mps: tuple[float, float] | None = None,
) -> dict[int, float]:
    """When each item was reported reached, flown as the simulator's runner flies it (ground
    velocity to the autopilot, commands into the wind, the autopilot's climb rate where it gives
    one); ``on_step(t, state, seqs reached in that step)`` after each step."""
    params = params or Params(default_specs(1, speed, "report"))
    s = model.make_fleet(np.zeros((1, 3)), speed, 15.0, 5.0, 3.0)
    wind = None if wind_mps is None else model.Wind(wind_mps)
    rng = np.random.default_rng(0)
    ap = Autopilot(ORIGIN, params, 0.0, np.zeros(3))
    ap.set_mission(items, 0.0)
    ap.set_mode(Mode.GUIDED, 0.0)
    ap.arm(0.0)
    ap.set_mode(Mode.AUTO, 0.0)
    t, out = 0.0, {}
    while t < 600.0 and len(items) - 1 not in out:
        g = ap.update(t, s.pos_m[0], model.ground_velocity_mps(s, wind)[0])
        origin = np.full((1, 3), np.nan) if g.origin_m is None else g.origin_m[None]
        climb = np.array([np.nan if g.climb_mps is None else g.climb_mps])
        cmd = model.pursuit_velocity(
            s, g.target_m[None], np.array([g.speed_mps]), np.array([g.stop]),
            np.array([g.active]), origin, climb,
        )  # fmt: skip
        s = model.step(s, model.Commands(model.into_wind(cmd, s, wind)), 0.1, wind, rng)
        t += 0.1
        seqs = [e.seq for e in ap.drain_events() if isinstance(e, ItemReached)]
        out.update({q: t for q in seqs})
        if on_step is not None:
            on_step(t, s, seqs)
    return out


@pytest.mark.parametrize("speed", [5.0, 10.0])
def test_vehicles_sim_flies_a_path_of_stops_in_the_model_time(speed: float) -> None:
    # a zigzag at 30 m: held 90 and 135 degree corners, one 40 m leg, a 2 degree corner passed
    w = np.array(
        [[0, 0, 30], [0, 150, 30], [150, 150, 30], [44, 44, 30], [44, 84, 30], [49.2, 233.9, 30]],
        dtype=float,
    )
    st = flight.stops(w, speed)
    assert st[1:4].all() and not st[4]
    t_model = flight.waypoint_times_s(w, speed, 5.0, 3.0, stop_speed_mps=speed)
    reached = _reached_s(_items(w, speed), speed)
    first, last = 1, len(w) + 1  # item seq of w[0] (NAV_TAKEOFF to its top) and of w[-1]
    flown = reached[last] - reached[first]
    # measured: 151.5 s against the model's 151.6 at 5 m/s, 95.0 against 95.7 at 10 m/s (the
    # simulator stops on ArduCopter's S-curve and reports a stop reached at its end, as SITL
    # does; SITL flew planned paths 0.05-0.4 s per stretch faster than the model)
    assert flown == pytest.approx(t_model[-1] - t_model[0], rel=0.015)


@pytest.mark.parametrize("wind", [(0.0, 0.0), (1.0, 0.0), (0.0, -2.5), (-4.0, 0.0)])
def test_takeoff_and_the_last_stop_are_reached_in_wind(wind: tuple[float, float]) -> None:
    # the takeoff climbs on its profile over its point whatever the wind, and the last
    # waypoint (a stop with no hold: reached at rest over the ground) is reached; before, a
    # drift of 1 m stopped the takeoff's climb (0.3 m/s of wind), and a stop sat downwind of
    # its waypoint (its speed through the air never under the capture speed)
    w = np.array([[0.0, 0.0, 30.0], [200.0, 0.0, 30.0]])
    items = _items(w, 10.0)
    reached = _reached_s(items, 10.0, wind_mps=wind)
    assert 1 in reached and len(items) - 1 in reached, reached
    calm = flight.takeoff_s(30.0, 2.5)  # default_specs' WPNAV_SPEED_UP
    assert reached[1] == pytest.approx(calm, abs=0.8)


def test_a_vertical_column_is_flown_on_the_vertical_limits_and_reached_at_rest() -> None:
    """A held stop, then an 18.5 m descent straight down (uav1's last leg in ``small``): the
    simulator speeds up and stops at WPNAV_ACCEL_Z (SITL took 11.5 s over it from the held
    stop, the model says 11.1 s; at 2.5 m/s/s it said 9.3 s), reports the column's foot
    reached only once the descent has stopped, and never sinks below it."""
    speed = 6.0
    w = np.array([[0, 0, 50], [120, 0, 50], [120, 0, 31.5], [250, 0, 31.5]], dtype=float)
    st = flight.stops(w, speed)
    assert st[1] and st[2]
    t_model = flight.waypoint_times_s(w, speed, 5.0, 3.0, stop_speed_mps=speed)
    top, foot = 3, 4  # item seqs of w[1] and w[2] (w[0] is the takeoff, seq 1)
    params = Params(default_specs(1, speed, "report"))
    params.set("WPNAV_SPEED_DN", 300.0)
    vz_at: dict[int, float] = {}
    low = [np.inf]

    def watch(t: float, s: model.FleetState, seqs: list[int]) -> None:
        vz_at.update({q: float(s.vel_mps[0, 2]) for q in seqs})
        if top in vz_at:  # from the column's top on
            low[0] = min(low[0], float(s.pos_m[0, 2]))

    reached = _reached_s(_items(w, speed), speed, params, watch)
    flown = reached[foot] - reached[top]
    # each waypoint is reported after its hold: the top's (and its settle after a level
    # approach) before the column, the foot's (no settle: a vertical approach) after it
    column_s = t_model[2] - t_model[1] - flight.STOP_SETTLE_S
    assert flown == pytest.approx(column_s, abs=0.5), (flown, column_s)  # measured 9.9 / 10.17
    assert abs(vz_at[foot]) < 0.5
    assert low[0] >= 31.5 - 0.3


@pytest.mark.parametrize("speed", [6.0, 10.0])
def test_the_time_left_of_a_vehicle_in_motion_is_timed_from_its_speed(speed: float) -> None:
    """The arrival trim times each vehicle's remaining flight from where it is, moving as it
    moves (``start_speed_mps``). Flown in vehicles_sim: mid-leg at cruise speed, and just out of
    a held corner while speeding up again, the model's time left matches the flight; timed from
    rest it is seconds too long, which made the trim speed vehicles up into early arrivals."""
    w = np.array([[0, 0, 40], [0, 300, 40], [160, 300, 40], [160, 360, 40]], dtype=float)
    assert flight.stops(w, speed)[1:3].all()
    samples: list[tuple[float, np.ndarray, np.ndarray]] = []

    def watch(t: float, s: model.FleetState, seqs: list[int]) -> None:
        samples.append((t, s.pos_m[0].copy(), s.vel_mps[0].copy()))

    reached = _reached_s(_items(w, speed), speed, on_step=watch)
    end_s = reached[len(w) + 1]  # the last waypoint's item
    corner_s = reached[3]  # w[1]'s item, reported after its hold: setting off again
    checked = 0
    for t, pos, vel in samples:
        mid_leg = 10.0 < pos[1] < 150.0 and pos[0] < 1.0
        leaving = corner_s < t < corner_s + 4.0
        if not (mid_leg or leaving):
            continue
        k = 1 if pos[0] < 1.0 and pos[1] < 299.0 else 2
        rest = np.vstack([pos, w[k:]])
        v0 = float(np.linalg.norm(vel))
        left_s = end_s - t
        moving = flight.arrival_time_s(rest, speed, 5.0, 3.0, start_speed_mps=v0)
        from_rest = flight.arrival_time_s(rest, speed, 5.0, 3.0)
        # measured: within -0.58..+0.05 s at 6 m/s, -0.50..+0.40 s at 10; from rest up to
        # +2.5 and +3.65 s
        assert moving == pytest.approx(left_s, abs=0.8), (t, v0, moving, left_s)
        if v0 > 0.8 * speed:
            assert from_rest - left_s > 1.5  # the ramp from rest it does not fly
        checked += 1
    assert checked > 20
