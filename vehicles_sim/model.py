"""Kinematic multicopter model, vectorised over every vehicle of a simulation (pure).

One call of :func:`step` advances all vehicles by one fixed step ``dt_s``. The model owns the
physical limits: horizontal speed, (tangential) acceleration and its rate of change (jerk, as
ArduCopter's S-curves limit it: WPNAV_JERK), turn rate derived from the
minimum turning radius (at speed ``v`` the heading turns at most ``v / R`` rad/s), climb and
descent rates with a vertical acceleration limit, the ground, and an optional steady wind with
Ornstein-Uhlenbeck gusts drawn from a seeded ``numpy.random.Generator``.

Frames: ENU metres about the simulation origin. ``vel_mps`` is the air-relative velocity the
vehicle controls; the ground track adds the wind. ``yaw_rad`` is a compass heading (0 north,
clockwise positive, as MAVLink reports it). Below ``HOVER_SPEED_MPS`` a copter may rotate in place,
so the turn-rate limit applies only to a moving vehicle, and only while the wanted direction is
within 90 degrees of its track (beyond that it brakes along its line, as a copter does).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

HOVER_SPEED_MPS = 0.5
JERK_MPS3 = 1.0  # ArduCopter's WPNAV_JERK default
# ArduCopter's BRAKE (its position controller run to a stop, not WPNAV_ACCEL), fitted to SITL's
# speed profiles (bench/brake.py, ArduCopter 4.7-dev, from 1.5-15.3 m/s). After BRAKE_DELAY_S the
# deceleration builds up at PSC_JERK_XY until it is a sqrt controller of the speed (the shape of
# AC_PosControl's velocity shaping, its constants fitted): near rest BRAKE_K_PER_S times the speed
# (an exponential decay, time constant 1.4 s), sqrt(2 BRAKE_SQRT_MPS3 v) above BRAKE_SQRT_MPS3 / K^2
# (3.3 m/s), so that a fast copter's deceleration peaks lower than the speed over 1.4 s (SITL:
# 4.6 m/s^2 at most from 10 m/s, 5.9 from 15 m/s), never above BRAKE_DECEL_MAX_MPS2. From
# BRAKE_PULL_START_S on, that deceleration is multiplied by 1 + ((t - BRAKE_PULL_START_S) /
# BRAKE_PULL_S)^2: the position loop pulling the copter onto the stop point it has run past ends
# SITL's tail faster than an exponential (measured: deceleration over speed ~0.65/s 2 s in,
# 1.4-2/s 4.5-5 s in from 10-15 m/s). Before, with the plain exponential, the sim rested within
# 1 m of SITL but fell below 0.3 m/s 0.5-1.4 s later from 7-15 m/s. SITL's profiles replayed at
# the sim's 0.1 s step with this shape, BRAKE starting 0-0.1 s after the request (the runner waits
# for its next step): at rest within 0.6 m (6 %) short and 1.2 m (3 %) long of SITL, below 0.3 m/s
# 0.1 s sooner to 0.2 s later.
BRAKE_DELAY_S = 0.1
BRAKE_JERK_MPS3 = 5.0  # PSC_JERK_XY default
BRAKE_K_PER_S = 0.7
BRAKE_SQRT_MPS3 = 1.6
BRAKE_PULL_START_S = 2.2
BRAKE_PULL_S = 2.2
BRAKE_DECEL_MAX_MPS2 = 7.5  # ArduCopter's BRAKE_MODE_DECEL_RATE
AIRBORNE_CLEARANCE_M = 0.1


@dataclass(frozen=True)
class FleetState:
    """State and limits of ``n`` vehicles; every array has ``n`` rows."""

    pos_m: FloatArray  # (n, 3) ENU
    vel_mps: FloatArray  # (n, 3) air-relative ENU
    yaw_rad: FloatArray  # (n,) compass heading
    ground_m: FloatArray  # (n,) ground height (ENU up) under each vehicle
    speed_max_mps: FloatArray  # (n,)
    accel_mps2: FloatArray  # (n,) horizontal tangential acceleration limit
    turn_radius_m: FloatArray  # (n,)
    climb_rate_mps: FloatArray  # (n,)
    descent_rate_mps: FloatArray  # (n,)
    vert_accel_mps2: FloatArray  # (n,)
    gust_mps: FloatArray  # (n, 2) current gust on top of the steady wind
    jerk_mps3: FloatArray  # (n,) horizontal jerk limit (WPNAV_JERK)
    accel_h_mps2: FloatArray  # (n,) current rate of change of the horizontal speed

    @property
    def n(self) -> int:
        return int(self.pos_m.shape[0])

    def airborne(self) -> NDArray[np.bool_]:
        return self.pos_m[:, 2] > self.ground_m + AIRBORNE_CLEARANCE_M


@dataclass(frozen=True)
class Wind:
    """Steady wind plus first-order (Ornstein-Uhlenbeck) gusts, horizontal only."""

    steady_mps: tuple[float, float] = (0.0, 0.0)
    gust_sigma_mps: float = 0.0
    gust_tau_s: float = 5.0


@dataclass(frozen=True)
class Commands:
    """What the autopilots ask for: a desired air-relative velocity per vehicle, ENU m/s."""

    vel_mps: FloatArray  # (n, 3)
    extra: dict[str, FloatArray] = field(default_factory=dict)
    # (n,) seconds since each vehicle's BRAKE began while it brakes (NaN: not braking)
    brake_s: FloatArray | None = None


def make_fleet(
    pos_m: FloatArray,
    speed_max_mps: FloatArray,
    turn_radius_m: FloatArray,
    climb_rate_mps: FloatArray,
    descent_rate_mps: FloatArray,
    accel_mps2: FloatArray | None = None,
    vert_accel_mps2: FloatArray | None = None,
    jerk_mps3: FloatArray | None = None,
) -> FleetState:
    """A fleet at rest on the ground at ``pos_m`` (its up coordinate is taken as the ground)."""
    pos = np.asarray(pos_m, dtype=float).reshape(-1, 3).copy()
    n = pos.shape[0]

    def col(x: FloatArray | None, default: float) -> FloatArray:
        if x is None:
            return np.full(n, default)
        return np.broadcast_to(np.asarray(x, dtype=float), (n,)).copy()

    return FleetState(
        pos_m=pos,
        vel_mps=np.zeros((n, 3)),
        yaw_rad=np.zeros(n),
        ground_m=pos[:, 2].copy(),
        speed_max_mps=col(speed_max_mps, 15.0),
        accel_mps2=col(accel_mps2, 2.5),
        turn_radius_m=col(turn_radius_m, 15.0),
        climb_rate_mps=col(climb_rate_mps, 5.0),
        descent_rate_mps=col(descent_rate_mps, 3.0),
        vert_accel_mps2=col(vert_accel_mps2, 2.5),
        gust_mps=np.zeros((n, 2)),
        jerk_mps3=col(jerk_mps3, JERK_MPS3),
        accel_h_mps2=np.zeros(n),
    )


def ground_velocity_mps(state: FleetState, wind: Wind | None) -> FloatArray:
    """Each vehicle's velocity over the ground (n, 3): its own plus the wind that moved it in
    the last step (the airborne ones; what an autopilot's EKF measures)."""
    vel = state.vel_mps.copy()
    if wind is not None:
        w = np.asarray(wind.steady_mps, dtype=float)[None, :] + state.gust_mps
        vel[:, :2] += w * state.airborne()[:, None]
    return vel


def into_wind(cmd_mps: FloatArray, state: FleetState, wind: Wind | None) -> FloatArray:
    """Velocity commands over the ground (n, 3) as the velocities to fly through the air: the
    position controller flies into the wind it measures (ArduCopter holds a point in wind;
    uncompensated, a stop sat downwind of its waypoint, outside the radius, in 4 m/s)."""
    out = np.array(cmd_mps, dtype=float)
    out[:, :2] -= ground_velocity_mps(state, wind)[:, :2] - state.vel_mps[:, :2]
    return out


def _wrap(angle_rad: FloatArray) -> FloatArray:
    return (angle_rad + np.pi) % (2.0 * np.pi) - np.pi


def step(
    state: FleetState,
    commands: Commands,
    dt_s: float,
    wind: Wind | None = None,
    rng: np.random.Generator | None = None,
) -> FleetState:
    """Advance every vehicle by ``dt_s`` seconds towards its commanded velocity, within limits."""
    cmd = np.asarray(commands.vel_mps, dtype=float)
    v_h = state.vel_mps[:, :2]
    speed = np.hypot(v_h[:, 0], v_h[:, 1])

    # Desired horizontal velocity, clipped to the speed limit.
    vd_h = cmd[:, :2]
    sd = np.hypot(vd_h[:, 0], vd_h[:, 1])
    scale = np.where(sd > state.speed_max_mps, state.speed_max_mps / np.maximum(sd, 1e-9), 1.0)
    vd_h = vd_h * scale[:, None]
    sd = sd * scale

    # Moving: turn the velocity vector at most (v/R) dt and change speed at most a dt. The
    # vehicle's own controller slows down when the wanted direction is far off its track, so
    # that a point inside its turning circle is reached by braking, never by orbiting it.
    theta = np.arctan2(v_h[:, 1], v_h[:, 0])
    theta_d = np.where(sd > 1e-6, np.arctan2(vd_h[:, 1], vd_h[:, 0]), theta)
    err = _wrap(theta_d - theta)
    speed_wanted = sd * np.clip(1.5 * np.cos(err) + 0.5, 0.0, 1.0)
    dv_max = state.accel_mps2 * dt_s
    # speeding up, the acceleration builds up at most at the jerk limit and eases off as the
    # wanted speed nears (sqrt(2 j dv): no overshoot), as an S-curve does; slowing down follows
    # the wanted speed within the acceleration limit (the stopping profile the autopilot asks
    # for, ``scurve_stop_speed_mps``, is itself the jerk-limited one)
    dv_want = speed_wanted - speed
    j = state.jerk_mps3
    acc_goal = np.minimum(
        state.accel_mps2, np.minimum(np.sqrt(2.0 * j * np.abs(dv_want)), np.abs(dv_want) / dt_s)
    )
    acc_prev = np.maximum(state.accel_h_mps2, 0.0)
    acc_up = np.minimum(acc_goal, acc_prev + j * dt_s)
    acc = np.where(dv_want >= 0.0, acc_up, np.maximum(dv_want / dt_s, -state.accel_mps2))
    speed_new = speed + acc * dt_s
    speed_new = np.clip(speed_new, 0.0, state.speed_max_mps)
    # the heading turns at v / R, or faster where the lateral acceleration allows it (a / v: a
    # copter slow off a stop turns on the spot; at v / R alone, one setting off from a held
    # corner while drifting sideways at 0.5 m/s kept that heading as it sped up and flew 1.9 m
    # off its next leg at 16 m/s, 8.65 m from a building with 10 m safety: paper, flown)
    turn_max = (
        np.maximum(speed_new / state.turn_radius_m, state.accel_mps2 / np.maximum(speed_new, 1e-6))
        * dt_s
    )
    theta_new = theta + np.clip(err, -turn_max, turn_max)
    v_moving = speed_new[:, None] * np.stack([np.cos(theta_new), np.sin(theta_new)], axis=1)

    # Hovering: accelerate directly towards the wanted velocity (a copter can go any way),
    # the acceleration building up at the jerk limit when it speeds up.
    dv = vd_h - v_h
    dv_norm = np.hypot(dv[:, 0], dv[:, 1])
    dv_hover = np.where(sd > speed, np.minimum(dv_max, (acc_prev + j * dt_s) * dt_s), dv_max)
    dv_scale = np.where(dv_norm > dv_hover, dv_hover / np.maximum(dv_norm, 1e-9), 1.0)
    v_hover = v_h + dv * dv_scale[:, None]

    # A wanted direction more than 90 degrees off the track (a target behind: a mission changed
    # in flight, a waypoint set back) is not turned towards at v / R: a copter brakes along its
    # line and flies back along it (ArduCopter's WPNav starts the new leg from its stopping
    # point); turning instead swung a 20 m/s vehicle tens of metres off the path it had flown.
    moving = speed > HOVER_SPEED_MPS
    behind = moving & (np.abs(err) > 0.5 * np.pi)
    slower = np.maximum(speed - dv_max, 0.0) / np.maximum(speed, 1e-9)
    v_h_new = np.where(moving[:, None], v_moving, v_hover)
    v_h_new = np.where(behind[:, None], v_h * slower[:, None], v_h_new)
    if commands.brake_s is not None:  # in BRAKE: slowing along its line on BRAKE's profile
        braking = np.isfinite(commands.brake_s)
        decel = brake_decel_mps2(speed, np.nan_to_num(commands.brake_s))
        kept = np.maximum(speed - decel * dt_s, 0.0) / np.maximum(speed, 1e-9)
        v_h_new = np.where(braking[:, None], v_h * kept[:, None], v_h_new)

    # Vertical channel.
    vz_d = np.clip(cmd[:, 2], -state.descent_rate_mps, state.climb_rate_mps)
    dvz_max = state.vert_accel_mps2 * dt_s
    vz = state.vel_mps[:, 2]
    vz_new = vz + np.clip(vz_d - vz, -dvz_max, dvz_max)
    vz_new = np.clip(vz_new, -state.descent_rate_mps, state.climb_rate_mps)

    # Wind moves only what flies.
    gust = state.gust_mps
    wind_h = np.zeros((state.n, 2))
    if wind is not None:
        if wind.gust_sigma_mps > 0.0 and rng is not None:
            a = dt_s / wind.gust_tau_s
            noise = rng.standard_normal((state.n, 2))
            gust = gust * (1.0 - a) + wind.gust_sigma_mps * np.sqrt(2.0 * a) * noise
        wind_h = np.asarray(wind.steady_mps, dtype=float)[None, :] + gust
    airborne = state.airborne()
    wind_h = wind_h * airborne[:, None]

    pos = state.pos_m.copy()
    pos[:, :2] += (v_h_new + wind_h) * dt_s
    pos[:, 2] += vz_new * dt_s
    below = pos[:, 2] <= state.ground_m
    pos[:, 2] = np.maximum(pos[:, 2], state.ground_m)
    vz_new = np.where(below & (vz_new < 0.0), 0.0, vz_new)
    # On the ground a copter does not slide.
    on_ground = pos[:, 2] <= state.ground_m + 1e-9
    v_h_new = np.where((on_ground & (vz_new <= 0.0))[:, None], 0.0, v_h_new)

    speed_out = np.hypot(v_h_new[:, 0], v_h_new[:, 1])
    accel_h = (speed_out - speed) / dt_s
    yaw = np.where(
        speed_out > HOVER_SPEED_MPS, np.arctan2(v_h_new[:, 0], v_h_new[:, 1]), state.yaw_rad
    )
    vel = np.concatenate([v_h_new, vz_new[:, None]], axis=1)
    return replace(
        state,
        pos_m=pos,
        vel_mps=vel,
        yaw_rad=yaw % (2.0 * np.pi),
        gust_mps=gust,
        accel_h_mps2=accel_h,
    )


CARROT_S = 1.0  # how far ahead on the leg a tracking vehicle aims, in seconds of flight
CARROT_MIN_M = 3.0
# ... and at least this many v^2 / a ahead. ArduCopter's S-curves (WPNAV_JERK) blend a pass-through
# corner over about 0.26 v^2 / a either side of it (measured in SITL, bench/corners.py: 10 m at
# 10 m/s, ~23 m when 15 m/s is asked), so it leaves the polyline by ~0.26 v^2 / a sin(turn / 2);
# with 0.3 (blend start and carrot, the planner's bound too: flight.SCURVE_CUT_K) vehicles_sim
# cuts the measured corners within -15 / +25 % of SITL. (0.4, every corner cut more than SITL,
# was tried: then the sim cut more than the planner budgets, and flew 6.9 m past an 8 m safety
# distance on a generated mission: bench/flight_safety.py flown.)
SCURVE_BLEND_K = 0.3


def _carrot(
    pos_m: FloatArray,
    origin_m: FloatArray,
    target_m: FloatArray,
    speed_mps: FloatArray,
    accel_mps2: FloatArray,
) -> FloatArray:
    """Aim points (n, 3): the projection on origin -> target, advanced along it, capped at the
    target; rows without an origin (NaN) or with a degenerate leg aim at the target."""
    leg = target_m - origin_m
    length = np.linalg.norm(leg, axis=1)
    ok = np.isfinite(origin_m).all(axis=1) & (length > 1e-6)
    safe = np.where(ok, length, 1.0)
    u = leg / safe[:, None]
    along = np.einsum("ij,ij->i", np.nan_to_num(pos_m - origin_m), np.nan_to_num(u))
    v = np.asarray(speed_mps, dtype=float)
    ahead = np.maximum(np.maximum(CARROT_MIN_M, CARROT_S * v), SCURVE_BLEND_K * v * v / accel_mps2)
    s = np.clip(along + ahead, 0.0, safe)
    aim = np.nan_to_num(origin_m) + s[:, None] * np.nan_to_num(u)
    return np.where(ok[:, None], aim, target_m)


def brake_decel_mps2(speed_mps: FloatArray, brake_s: FloatArray) -> FloatArray:
    """ArduCopter BRAKE's deceleration at ``brake_s`` seconds into it from ``speed_mps`` (see
    the BRAKE constants above: a jerk-limited build-up, a sqrt controller of the speed, and a
    pull onto the stop point growing with the time braked)."""
    v = np.asarray(speed_mps, dtype=float)
    t = np.asarray(brake_s, dtype=float)
    ramp = BRAKE_JERK_MPS3 * np.maximum(t - BRAKE_DELAY_S, 0.0)
    k, j = BRAKE_K_PER_S, BRAKE_SQRT_MPS3
    linear_mps = j / (k * k)  # below this speed the sqrt controller is linear, k v
    shaped = np.where(
        v < linear_mps, k * v, np.sqrt(2.0 * j * np.maximum(v - 0.5 * linear_mps, 0.0))
    )
    pull = 1.0 + (np.maximum(t - BRAKE_PULL_START_S, 0.0) / BRAKE_PULL_S) ** 2
    return np.minimum(np.minimum(ramp, shaped * pull), BRAKE_DECEL_MAX_MPS2)


def scurve_stop_speed_mps(
    dist_m: FloatArray, cruise_mps: FloatArray, accel_mps2: FloatArray, jerk_mps3: FloatArray
) -> FloatArray:
    """The speed at ``dist_m`` before the end of ArduCopter's jerk-limited stop from
    ``cruise_mps``: its deceleration builds up at ``jerk_mps3`` to at most ``accel_mps2``, holds,
    and eases off at the jerk limit to nothing at rest. Flying this speed against the distance
    left reproduces the S-curve's stop in time (the inverse of the stopping distance from
    cruise, a stop started afresh at every point, decelerated ever more gently near the end and
    made each stop 0.5-1 s longer than SITL's at 7-10 m/s); ``cruise_mps`` beyond the stop.

    Measured backwards from rest: the last ``tj = ap / j`` seconds ``v = j t^2 / 2`` (``ap`` the
    peak deceleration, ``min(a, sqrt(V j))``), then ``ap`` constant, then the first ``tj``
    seconds of the stop, where the speed is a cubic's root (Newton)."""
    d = np.maximum(np.asarray(dist_m, dtype=float), 0.0)
    V = np.maximum(np.asarray(cruise_mps, dtype=float), 1e-6)  # noqa: N806
    j = np.asarray(jerk_mps3, dtype=float)
    ap = np.minimum(np.asarray(accel_mps2, dtype=float), np.sqrt(V * j))
    tj = ap / j
    v_a, d_a = 0.5 * ap * tj, ap * tj * tj / 6.0
    tb = np.maximum(V - 2.0 * v_a, 0.0) / ap
    v_b = v_a + ap * tb
    d_b = d_a + v_a * tb + 0.5 * ap * tb * tb
    d_c = d_b + v_b * tj + 0.5 * ap * tj * tj - j * tj**3 / 6.0
    # the end: the deceleration easing off
    v_end = 0.5 * j * np.cbrt(6.0 * d / j) ** 2
    # the middle: constant deceleration
    s_mid = (np.sqrt(v_a * v_a + 2.0 * ap * np.maximum(d - d_a, 0.0)) - v_a) / ap
    v_mid = v_a + ap * s_mid
    # the start: the deceleration building up; d(s) is increasing there, Newton from s = 0
    # (the first step lands past the root, convexity brings the next ones back onto it)
    s = np.zeros_like(d)
    for _ in range(4):
        f = d_b + v_b * s + 0.5 * ap * s * s - j * s**3 / 6.0 - d
        df = v_b + ap * s - 0.5 * j * s * s
        s = np.clip(s - f / np.maximum(df, 1e-9), 0.0, tj)
    v_start = v_b + ap * s - 0.5 * j * s * s
    return np.where(d <= d_a, v_end, np.where(d <= d_b, v_mid, np.where(d < d_c, v_start, V)))


def pursuit_velocity(
    state: FleetState,
    target_m: FloatArray,
    speed_mps: FloatArray,
    stop_at_target: NDArray[np.bool_],
    active: NDArray[np.bool_],
    origin_m: FloatArray | None = None,
    climb_mps: FloatArray | None = None,
) -> FloatArray:
    """Velocity commands that fly each vehicle straight at its target point (vectorised).

    Horizontal speed is ``speed_mps``, reduced near targets where the vehicle must stop so it
    arrives at rest (on the S-curve's stop, ``scurve_stop_speed_mps``); the vertical rate
    follows the 3-D leg, or closes the height error proportionally close in, or is
    ``climb_mps`` where that is given (finite: a takeoff's profile).
    Inactive vehicles (disarmed, landed) get zero.
    With ``origin_m`` (leg starts, NaN rows for none) a vehicle tracks the straight leg from its
    origin to its target, as ArduCopter's WPNav does, instead of flying at the target from
    wherever it is: it aims at a carrot ``CARROT_S`` seconds ahead of its projection on the leg
    (never past the target), so a cross-track error (a push, a turn) is flown back onto the leg.
    """
    target = np.asarray(target_m, dtype=float)
    aim = target
    if origin_m is not None:
        aim = _carrot(
            state.pos_m, np.asarray(origin_m, dtype=float), target, speed_mps, state.accel_mps2
        )
    to_target = target - state.pos_m
    delta = aim - state.pos_m
    dist_h = np.hypot(delta[:, 0], delta[:, 1])
    dist_target_h = np.hypot(to_target[:, 0], to_target[:, 1])
    dz = delta[:, 2]
    speed = np.minimum(np.asarray(speed_mps, dtype=float), state.speed_max_mps)
    stop = np.asarray(stop_at_target, dtype=bool)
    brake = scurve_stop_speed_mps(dist_target_h, speed, state.accel_mps2, state.jerk_mps3)
    speed = np.where(stop, np.minimum(speed, brake), speed)
    # Fly a straight 3-D line: the horizontal part waits for the vertical part when the height
    # to gain or lose is large, so a vehicle does not arrive above or below its target and orbit.
    rate_z = np.where(dz >= 0.0, state.climb_rate_mps, state.descent_rate_mps)
    t_z = np.abs(dz) / np.maximum(rate_z, 1e-6)
    speed = np.minimum(speed, np.where(t_z > 1e-6, dist_h / np.maximum(t_z, 1e-6), np.inf))
    unit = delta[:, :2] / np.maximum(dist_h, 1e-9)[:, None]
    v_h = unit * speed[:, None]
    # ... and the vertical part follows the horizontal progress (ArduCopter's WPNav tracks the
    # 3-D leg): a shallow long leg climbs along it, not at full rate at its start, which would
    # leave the straight leg the planner checked for clearance. It follows the speed the vehicle
    # flies, not the one it is asked for: while the horizontal speed still builds up (jerk and
    # acceleration limits) a vertical rate set from the commanded speed dipped a descending
    # leg 2 m below its line, 8.3 m from a building with 10 m safety (paper, bench/flight_safety.py).
    # Close in, close the error.
    v_now = np.hypot(state.vel_mps[:, 0], state.vel_mps[:, 1])
    vz_line = dz * np.minimum(speed, v_now + 0.25) / np.maximum(dist_h, 1e-9)
    vz = np.where(dist_h > 1.0, vz_line, 1.0 * dz)
    if climb_mps is not None:
        climb = np.asarray(climb_mps, dtype=float)
        vz = np.where(np.isfinite(climb), climb, vz)
    vz = np.clip(vz, -state.descent_rate_mps, state.climb_rate_mps)
    out = np.concatenate([v_h, vz[:, None]], axis=1)
    return np.where(np.asarray(active, dtype=bool)[:, None], out, 0.0)
