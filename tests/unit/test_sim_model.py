"""Kinematic limits of vehicles_sim.model: speed, acceleration, turn radius, climb, ground, wind."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicles_sim import model

DT = 0.1


def _fleet(n: int) -> model.FleetState:
    rng = np.random.default_rng(0)
    pos = np.zeros((n, 3))
    pos[:, :2] = rng.uniform(-50, 50, (n, 2))
    return model.make_fleet(
        pos,
        speed_max_mps=np.linspace(8.0, 15.0, n),
        turn_radius_m=np.linspace(10.0, 25.0, n),
        climb_rate_mps=4.0,
        descent_rate_mps=2.0,
    )


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 6))
def test_limits_never_exceeded_under_random_commands(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    s = _fleet(n)
    wind = model.Wind((2.0, -1.0), gust_sigma_mps=1.0)
    for _ in range(120):
        cmd = rng.uniform(-30, 30, (n, 3))
        new = model.step(s, model.Commands(cmd), DT, wind, rng)
        v0 = np.hypot(s.vel_mps[:, 0], s.vel_mps[:, 1])
        v1 = np.hypot(new.vel_mps[:, 0], new.vel_mps[:, 1])
        assert np.all(v1 <= s.speed_max_mps + 1e-9)
        # Ground contact stops a copter at once (no sliding); in the air the limit holds.
        flying = new.pos_m[:, 2] > new.ground_m + 1e-9
        assert np.all((np.abs(v1 - v0) <= s.accel_mps2 * DT + 1e-9)[flying])
        assert np.all(new.vel_mps[:, 2] <= s.climb_rate_mps + 1e-9)
        assert np.all(new.vel_mps[:, 2] >= -s.descent_rate_mps - 1e-9)
        assert np.all(new.pos_m[:, 2] >= s.ground_m - 1e-9)
        # Turn rate bound where the vehicle was moving (hover allows turning in place): v / R,
        # or a / v where the lateral acceleration allows more (slow, a copter turns quickly)
        moving = (v0 > model.HOVER_SPEED_MPS) & (v1 > 1e-6)
        h0 = np.arctan2(s.vel_mps[:, 1], s.vel_mps[:, 0])
        h1 = np.arctan2(new.vel_mps[:, 1], new.vel_mps[:, 0])
        dh = np.abs((h1 - h0 + np.pi) % (2 * np.pi) - np.pi)
        rate = np.maximum(v1 / s.turn_radius_m, s.accel_mps2 / np.maximum(v1, 1e-6))
        assert np.all(dh[moving] <= (rate * DT)[moving] + 1e-9)
        s = new


def test_turning_circle_is_not_tighter_than_min_radius() -> None:
    s = model.make_fleet(np.array([[0.0, 0.0, 30.0]]), 12.0, 20.0, 5.0, 3.0)
    s = model.replace(s, vel_mps=np.array([[12.0, 0.0, 0.0]]), ground_m=np.array([0.0]))
    track = []
    for _ in range(400):
        # Ask for a velocity pointing 80 degrees left of the current track: a continuous hard turn.
        v = s.vel_mps[0, :2]
        ang = np.arctan2(v[1], v[0]) + np.radians(80)
        cmd = np.array([[12.0 * np.cos(ang), 12.0 * np.sin(ang), 0.0]])
        s = model.step(s, model.Commands(cmd), DT)
        track.append(s.pos_m[0, :2].copy())
    pts = np.array(track[50:])
    # Radius through consecutive triples (circumradius) never below R (discretisation slack 1%).
    a, b, c = pts[:-2], pts[1:-1], pts[2:]
    ab, bc, ca = (np.linalg.norm(x, axis=1) for x in (b - a, c - b, a - c))
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    radius = ab * bc * ca / np.maximum(2 * cross, 1e-12)
    assert radius.min() >= 20.0 * 0.99
    # And it really turns (the test would pass trivially for a straight line).
    assert radius.max() < 25.0


def test_wind_moves_only_airborne_vehicles_and_gusts_are_seeded() -> None:
    pos = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 20.0]])
    s = model.make_fleet(pos, 10.0, 15.0, 5.0, 3.0)
    s = model.replace(s, ground_m=np.zeros(2))
    wind = model.Wind((3.0, 0.0), gust_sigma_mps=0.5)
    hover = model.Commands(np.zeros((2, 3)))
    a = b = s
    for _ in range(50):
        a = model.step(a, hover, DT, wind, np.random.default_rng(1))
    for _ in range(50):
        b = model.step(b, hover, DT, wind, np.random.default_rng(1))
    assert np.allclose(a.pos_m[0], [0, 0, 0])
    assert a.pos_m[1, 0] > 10.0  # drifted east about 3 m/s * 5 s
    assert np.allclose(a.pos_m, b.pos_m)


def test_pursuit_reaches_target_and_stops() -> None:
    s = model.make_fleet(np.array([[0.0, 0.0, 0.0]]), 10.0, 15.0, 5.0, 3.0)
    target = np.array([[80.0, -40.0, 25.0]])
    for _ in range(400):
        cmd = model.pursuit_velocity(
            s, target, np.array([10.0]), np.array([True]), np.array([True])
        )
        s = model.step(s, model.Commands(cmd), DT)
    assert np.linalg.norm(s.pos_m[0] - target[0]) < 0.5
    assert np.linalg.norm(s.vel_mps[0]) < 0.5


def test_shallow_and_steep_legs_are_flown_along_the_straight_3d_line() -> None:
    # Two vehicles at speed on the leg's direction: a long shallow climb (horizontal speed is the
    # bottleneck) and a steep one (climb rate is). Both must stay on the straight leg, as
    # ArduCopter's WPNav does; climbing at full rate first would leave it.
    start = np.array([[0.0, 0.0, 30.0], [0.0, 100.0, 30.0]])
    s = model.make_fleet(start, 10.0, 15.0, 5.0, 3.0)
    s = model.FleetState(**{**s.__dict__, "vel_mps": np.array([[8.0, 0.0, 0.0], [3.0, 0.0, 0.0]])})
    target = np.array([[400.0, 0.0, 45.0], [40.0, 100.0, 70.0]])
    worst = np.zeros(2)
    for _ in range(1500):
        cmd = model.pursuit_velocity(
            s, target, np.array([8.0, 8.0]), np.array([True, True]), np.array([True, True])
        )
        s = model.step(s, model.Commands(cmd), DT)
        d = target - start
        frac = np.clip(((s.pos_m - start)[:, :2] * d[:, :2]).sum(1) / (d[:, :2] ** 2).sum(1), 0, 1)
        line_z = start[:, 2] + frac * d[:, 2]
        worst = np.maximum(worst, np.abs(s.pos_m[:, 2] - line_z))
    assert np.all(np.linalg.norm(s.pos_m - target, axis=1) < 0.5)
    assert worst[0] < 2.0 and worst[1] < 4.0, worst


def test_a_target_behind_is_reached_by_braking_along_the_line_not_by_a_turn() -> None:
    # at 20 m/s north with a 30 m turning radius, the target 200 m behind: the vehicle brakes on
    # its line and flies back along it (as ArduCopter does), never swinging out sideways
    state = model.make_fleet(np.zeros((1, 3)), 20.0, 30.0, 5.0, 3.0)
    state = model.replace(
        state,
        pos_m=np.array([[0.0, 0.0, 50.0]]),
        vel_mps=np.array([[0.0, 20.0, 0.0]]),
        ground_m=np.zeros(1),
    )
    target = np.array([[0.0, -200.0, 50.0]])
    xs = []
    for _ in range(600):
        cmd = model.pursuit_velocity(
            state, target, np.array([20.0]), np.array([True]), np.array([True])
        )
        state = model.step(state, model.Commands(cmd), 0.1)
        xs.append(state.pos_m[0, 0])
    assert max(abs(x) for x in xs) < 0.5
    assert np.linalg.norm(state.pos_m[0] - target[0]) < 2.0


def test_speeding_up_is_jerk_limited_as_an_s_curve() -> None:
    # from rest towards a far target at 10 m/s: the acceleration builds up at most at the jerk
    # limit (WPNAV_JERK), never above WPNAV_ACCEL, and 10 m/s is reached after v / a + a / j
    s = model.make_fleet(np.array([[0.0, 0.0, 0.0]]), 10.0, 15.0, 5.0, 3.0)
    s = model.replace(s, pos_m=np.array([[0.0, 0.0, 30.0]]), ground_m=np.zeros(1))
    target = np.array([[0.0, 2000.0, 30.0]])
    prev_acc, reached_s, t = 0.0, None, 0.0
    while t < 20.0:
        cmd = model.pursuit_velocity(
            s, target, np.array([10.0]), np.array([True]), np.array([True])
        )
        s = model.step(s, model.Commands(cmd), DT)
        t += DT
        acc = float(s.accel_h_mps2[0])
        assert acc <= prev_acc + float(s.jerk_mps3[0]) * DT + 1e-9
        assert acc <= float(s.accel_mps2[0]) + 1e-9
        prev_acc = acc
        if reached_s is None and np.hypot(*s.vel_mps[0, :2]) >= 10.0 - 1e-6:
            reached_s = t
    assert reached_s is not None
    assert abs(reached_s - (10.0 / 2.5 + 2.5 / 1.0)) < 0.5, reached_s


@pytest.mark.parametrize("cruise", [2.0, 4.0, 6.25, 9.5, 15.0])
def test_stop_speed_is_the_jerk_limited_stop_against_the_distance_left(cruise: float) -> None:
    # the S-curve stop integrated forward in time: the deceleration builds up at j to at most a,
    # holds, eases off to nothing at rest; the speed at each distance left must be the profile's
    a, j, dt = 2.5, 1.0, 1e-4
    peak = min(a, np.sqrt(cruise * j))
    t_j, t_b = peak / j, max(cruise - peak * peak / j, 0.0) / peak
    t = np.arange(0.0, 2 * t_j + t_b, dt)
    decel = np.minimum.reduce([j * t, np.full_like(t, peak), peak - j * (t - t_j - t_b)])
    v = np.maximum(cruise - np.cumsum(decel) * dt, 0.0)
    x = np.cumsum(v) * dt
    left = x[-1] - x
    got = model.scurve_stop_speed_mps(left, np.full_like(left, cruise), a, j)
    np.testing.assert_allclose(got, v, atol=2e-3)
    # the stopping distance is the familiar one: v (v / a + a / j) / 2, v sqrt(v / j) below a^2 / j
    want = (
        cruise * (cruise / a + a / j) / 2 if cruise >= a * a / j else cruise * np.sqrt(cruise / j)
    )
    assert x[-1] == pytest.approx(want, rel=1e-3)
    # beyond it the cruise is kept
    assert (
        model.scurve_stop_speed_mps(np.array([want + 1.0]), np.array([cruise]), a, j)[0] == cruise
    )


def test_a_leg_flown_from_rest_keeps_its_line_while_the_speed_builds_up() -> None:
    # paper at 10 % loss: from a stop, a leg descending 35 m over 149 m at 16 m/s (the descent
    # rate, 3 m/s, bounds it). While the horizontal speed built up, a vertical rate taken from the
    # commanded speed sank the vehicle 2 m below its line, 8.3 m from a building (10 m safety)
    start = np.array([[0.0, 0.0, 119.0]])
    s = model.make_fleet(np.zeros((1, 3)), 16.0, 15.0, 5.0, 3.0)
    s = model.replace(s, pos_m=start.copy(), ground_m=np.zeros(1))
    target = np.array([[149.0, 0.0, 84.5]])
    worst = 0.0
    for _ in range(600):
        cmd = model.pursuit_velocity(
            s, target, np.array([16.0]), np.array([True]), np.array([True]), start
        )
        s = model.step(s, model.Commands(cmd), DT)
        frac = np.clip(s.pos_m[0, 0] / 149.0, 0.0, 1.0)
        worst = max(worst, abs(s.pos_m[0, 2] - (119.0 - 34.5 * frac)))
    assert np.linalg.norm(s.pos_m[0] - target[0]) < 0.5
    assert worst < 0.5, worst


def test_setting_off_from_a_held_corner_keeps_the_next_leg() -> None:
    """paper, flown: uav2 crept back 0.87 m past a 48 degree corner during its hold and set off
    from there drifting east at 0.5 m/s; its heading then turned at v / R (0.02 rad/s) while it
    sped up, and it flew 1.9 m off its next leg at 16 m/s, 8.65 m from a building with 10 m
    safety. A copter that slow turns at the lateral acceleration's a / v: it keeps the leg."""
    corner = np.array([[0.0, 0.0, 100.0]])
    s = model.make_fleet(np.zeros((1, 3)), 20.0, 30.0, 5.0, 3.0)
    s = model.replace(
        s, pos_m=np.array([[0.0, -0.87, 100.0]]), vel_mps=np.array([[0.55, 0.0, 0.0]]),
        ground_m=np.zeros(1),
    )  # fmt: skip
    target = np.array([[90.0, 78.5, 100.0]])
    u = (target[0, :2] - corner[0, :2]) / np.linalg.norm(target[0, :2] - corner[0, :2])
    worst = 0.0
    for _ in range(150):
        cmd = model.pursuit_velocity(
            s, target, np.array([19.0]), np.array([True]), np.array([True]), corner
        )
        s = model.step(s, model.Commands(cmd), DT)
        rel = s.pos_m[0, :2] - corner[0, :2]
        if rel @ u > 5.0:
            worst = max(worst, abs(rel[0] * u[1] - rel[1] * u[0]))
    # measured 0.59 m (it starts 0.66 m off the leg); turning at v / R alone, 7.8 m
    assert worst < 0.8, worst


# ArduCopter SITL 4.7-dev's BRAKE from steady flight (bench/brake.py, speed-up 5): flown m/s ->
# (metres on until at rest, seconds until slower than 0.3 m/s, seconds from 1 to 0.3 m/s)
SITL_BRAKE = {1.49: (2.34, 2.38, 1.64), 5.10: (9.27, 4.18, 1.36), 10.12: (20.82, 4.74, 0.94),
              15.30: (35.36, 5.08, 0.70)}  # fmt: skip


def test_brake_profile_is_arducopters_over_the_fleet() -> None:
    # one fleet, one numpy step for all: each copter braked from steady flight as BRAKE's profile
    # says, one more flying on (not braking); at rest within 5 % (0.6 m) of SITL, below 0.3 m/s
    # within 0.3 s of it, and the tail from 1 to 0.3 m/s as short as SITL's (an exponential decay
    # with the profile's 1.4 s, the earlier model, took 1.7 s: 0.7-1.0 s longer from 10-15 m/s)
    speeds = np.array([*SITL_BRAKE, 10.0])
    n = speeds.size
    s = model.make_fleet(np.zeros((n, 3)), 20.0, 15.0, 5.0, 3.0)
    vel = np.zeros((n, 3))
    vel[:, 1] = speeds
    s = model.replace(s, pos_m=np.tile([0.0, 0.0, 30.0], (n, 1)), vel_mps=vel, ground_m=np.zeros(n))
    brake_s = np.where(np.arange(n) < n - 1, 0.0, np.nan)
    below_1, below_03 = np.full(n, np.nan), np.full(n, np.nan)
    for k in range(1, 101):  # 10 s
        s = model.step(s, model.Commands(vel, brake_s=brake_s), DT)
        t, brake_s = k * DT, brake_s + DT
        speed = np.hypot(s.vel_mps[:, 0], s.vel_mps[:, 1])
        below_1 = np.where(np.isnan(below_1) & (speed < 1.0), t, below_1)
        below_03 = np.where(np.isnan(below_03) & (speed < 0.3), t, below_03)
    assert s.vel_mps[-1, 1] == pytest.approx(10.0) and s.pos_m[-1, 1] == pytest.approx(100.0)
    flown_m = s.pos_m[:, 1]
    for i, (rest_m, stopped_s, tail_s) in enumerate(SITL_BRAKE.values()):
        # slower than 0.1 m/s the autopilot holds (BRAKE_CAPTURE_MPS): what is left is < 0.1 m
        assert flown_m[i] == pytest.approx(rest_m, rel=0.05, abs=0.6), speeds[i]
        assert below_03[i] == pytest.approx(stopped_s, abs=0.3), speeds[i]
        assert below_03[i] - below_1[i] == pytest.approx(tail_s, abs=0.3), speeds[i]
