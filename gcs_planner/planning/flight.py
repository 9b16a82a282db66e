"""PURE the one model of how a planned path is flown: where the vehicle stops, how long it takes.

Everything that times or checks a flight uses this module: team coordination (one arrival time,
a cruise speed each), the 4D separation timeline, the MAVLink item builder (which waypoints hold)
and the daemon's in-flight arrival trim.

Corners. ArduCopter rounds a pass-through waypoint (S-curves, WPNAV_ACCEL) instead of flying the
polyline. A corner of 3D turn angle ``theta`` flown at ``v`` on an arc whose lateral
acceleration stays within ``a`` has radius ``r = v^2 / a`` and leaves the polyline by at most
``r (1 / cos(theta / 2) - 1)`` (the arc's midpoint to the vertex); ArduCopter's jerk-limited
S-curve starts blending about 0.26 r before the corner whatever its angle (measured in SITL,
bench/corners.py), so it misses the vertex by ~0.26 r sin(theta / 2), far more on a shallow
corner; the bound is the larger of the two, the blend's with ``SCURVE_CUT_K`` = 0.3 (at 12 m/s
a corner of at most ~3.3 degrees is passed through). A corner is passed through
only when that cut, at the vehicle's *maximum* speed, is at most ``CORNER_CUT_BUDGET_M`` and the
arc's tangent length ``r tan(theta / 2)`` fits in half of each adjacent leg, neither shorter
than ``PASS_LEG_MIN_M``; every other corner,
and both ends of every vertical column, is a *stop*: the item gets a hold time (param1 =
``STOP_HOLD_S``), which makes ArduCopter (and vehicles_sim) decelerate to rest on the waypoint, so
the flown geometry is the checked polyline there. Flown clearance is then the planned clearance
minus at most the corner budget and the tracking error: ``TRACKING_TOLERANCE_M`` in all.

Time. The cruise speed is a horizontal speed: DO_CHANGE_SPEED sets ArduCopter's horizontal
WPNAV speed, and its S-curve flies a sloped leg with the horizontal component at that speed
(the vertical one at most the climb or descent rate), so a leg's time is its horizontal length
over the speed (SITL flew a 100 m leg descending 33 m at 4.16 m/s in the time of its 100 m, not
of its 106 m). Between two stops the vehicle accelerates from rest, cruises and brakes to rest again
on ArduCopter's jerk-limited S-curve (acceleration at most ``ACCEL_MPS2``, its rate of change
at most ``JERK_MPS3``, WPNAV_JERK: ``l / v + v / a + a / j`` on a long stretch, ``l / v + 2
sqrt(v / j)`` when ``v < a^2 / j``, the peak speed's profile when the stretch is too short to
reach ``v``); a held stop reached on a leg that is not vertical costs ``STOP_SETTLE_S`` more
than its hold (SITL overshoots the
vertex by ~0.6 m, comes to rest and creeps back before it sets off: measured with
bench/corners.py --stops, 3.5-3.9 s per stop over the trapezoid at 4-10 m/s, of which the
S-curve explains 2.4-2.5 s); each leg takes at least its height change over the climb
or descent rate (a steep leg is flown at the vertical rate whatever the cruise speed); vertical
columns are flown at the climb / descent rate with ``VERT_ACCEL_MPS2``, a takeoff from the
ground on ArduCopter's takeoff profile (``takeoff_s``); a stop corner adds its hold. The time is non-increasing in the cruise speed, so a speed for a given time is found by
bisection. Arrival is at the last airborne waypoint: a final landing column (a vertical leg
down to the ground) is flown after arrival.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

ACCEL_MPS2 = 2.5  # ArduCopter WPNAV_ACCEL default, 250 cm/s/s
JERK_MPS3 = 1.0  # ArduCopter WPNAV_JERK default, 1 m/s/s/s
STOP_SETTLE_S = 0.9  # a held stop's time beyond its hold and the S-curve (SITL, bench/corners.py)
# vertical columns in flight ramp at ArduCopter's WPNAV_ACCEL_Z default (100 cm/s/s, read back
# from SITL); SITL took 11.5 s over an 18.5 m descent after a held stop (2.5 m/s/s gave 9.3 s)
VERT_ACCEL_MPS2 = 1.0
# A takeoff column from the ground (NAV_TAKEOFF) on ArduCopter's profile, fitted to SITL (4.7-dev,
# to 30 m at 2.5 and 5 m/s: 16.3 and 13.9 s to within 1 m of the top): ~2.5 s on the ground
# (TKOFF_SLEW_TIME, motor spool), the climb speeding up at WPNAV_ACCEL_Z (1 m/s/s) and easing
# into the altitude at half that, complete at rest on it
TAKEOFF_DELAY_S = 2.5
TAKEOFF_ACCEL_MPS2 = 1.0
TAKEOFF_DECEL_MPS2 = 0.5
CORNER_CUT_BUDGET_M = 0.5  # a pass-through corner may leave the polyline by at most this
SCURVE_CUT_K = 0.3  # ArduCopter SITL cut 6-14 deg corners by 0.26 v^2 / a sin(turn / 2)
TRACKING_TOLERANCE_M = 1.0  # flown clearance may undercut the planned safety by at most this
STOP_HOLD_S = 1.0  # hold at a stop corner (ArduCopter stores whole seconds)
# a corner beside a shorter leg is a stop: the exported items' rounding (1e-7 deg, 1 cm) turns
# the angle of a 1.9 m leg by 0.12 deg, and an arc that fitted it by 2 cm no longer did in the
# validator (family mission 33, seed 2, after the taut profile)
PASS_LEG_MIN_M = 5.0
VERTICAL_H_M = 0.5  # a leg with less horizontal extent than this is a vertical column
ON_GROUND_M = 1.0  # below this a point is on the ground


def _legs(w: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    seg = np.diff(w, axis=0)
    return seg, np.linalg.norm(seg, axis=1), np.hypot(seg[:, 0], seg[:, 1])


def turn_angles_rad(waypoints_m: FloatArray) -> FloatArray:
    """The 3D turn angle at each waypoint (K,); 0 at both ends and beside zero-length legs."""
    w = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
    out = np.zeros(len(w))
    if len(w) < 3:
        return out
    seg, length, _ = _legs(w)
    u = seg / np.maximum(length, 1e-12)[:, None]
    cos = np.clip(np.einsum("ij,ij->i", u[:-1], u[1:]), -1.0, 1.0)
    ok = (length[:-1] > 1e-9) & (length[1:] > 1e-9)
    out[1:-1] = np.where(ok, np.arccos(cos), 0.0)
    return out


def corner_cut_m(
    turn_rad: FloatArray, speed_mps: float, accel_mps2: float = ACCEL_MPS2
) -> FloatArray:
    """How far a corner passed at ``speed_mps`` leaves its polyline: the larger of an arc within
    ``accel_mps2`` of lateral acceleration (its midpoint to the vertex, ``r (1 / cos(turn / 2)
    - 1)``, ``r = v^2 / a``) and ArduCopter's S-curve blend, which SITL was measured to start
    ~0.26 r before the corner whatever the angle (bench/corners.py), ``SCURVE_CUT_K r
    sin(turn / 2)``; infinite for a reversal."""
    th = np.asarray(turn_rad, dtype=float)
    r = speed_mps**2 / accel_mps2
    half = np.minimum(th / 2.0, math.pi / 2 - 1e-9)
    cut = np.maximum(r * (1.0 / np.cos(half) - 1.0), SCURVE_CUT_K * r * np.sin(half))
    return np.where(th >= math.pi - 1e-6, np.inf, cut)


def corner_tangent_m(
    turn_rad: FloatArray, speed_mps: float, accel_mps2: float = ACCEL_MPS2
) -> FloatArray:
    """Where that arc starts before (and ends after) the vertex, along each leg."""
    th = np.asarray(turn_rad, dtype=float)
    r = speed_mps**2 / accel_mps2
    return r * np.tan(np.minimum(th / 2.0, math.pi / 2 - 1e-9))


def landing_column(waypoints_m: FloatArray) -> bool:
    """True when the path ends with a vertical leg down to the ground (flown after arrival)."""
    w = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
    if len(w) < 2:
        return False
    d = w[-1] - w[-2]
    return bool(
        w[-1, 2] < ON_GROUND_M and d[2] < -ON_GROUND_M and math.hypot(d[0], d[1]) < VERTICAL_H_M
    )


def arrival_index(waypoints_m: FloatArray) -> int:
    """Index of the waypoint whose reaching is arrival (the top of a final landing column)."""
    n = len(np.asarray(waypoints_m).reshape(-1, 3))
    return n - 2 if landing_column(waypoints_m) else n - 1


def stops(
    waypoints_m: FloatArray, speed_max_mps: float, accel_mps2: float = ACCEL_MPS2
) -> BoolArray:
    """Which waypoints (K,) the vehicle comes to rest on (see the module docstring)."""
    w = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
    k = len(w)
    out = np.ones(k, dtype=bool)
    if k < 3:
        return out
    _, length, horiz = _legs(w)
    vertical = horiz < VERTICAL_H_M
    th = turn_angles_rad(w)
    cut = corner_cut_m(th, speed_max_mps, accel_mps2)
    tan = corner_tangent_m(th, speed_max_mps, accel_mps2)
    inner = np.arange(1, k - 1)
    shorter = np.minimum(length[inner - 1], length[inner])
    fits = (tan[inner] <= 0.5 * shorter) & (shorter >= PASS_LEG_MIN_M)
    passing = (cut[inner] <= CORNER_CUT_BUDGET_M) & fits
    passing &= ~vertical[inner - 1] & ~vertical[inner]
    out[inner] = ~passing
    # a corner passed at speed must leave room to stop at the next stop: closer than the
    # S-curve's stopping distance at the top speed, it is a stop itself (vehicles_sim flew
    # through such a corner 6 m before a landing column's top and came back: 10.7 s more than
    # the model, 8 s late at the goal after the taut profile; family-1 at 0 % loss)
    stop_m = _ramp(float(speed_max_mps), accel_mps2, JERK_MPS3)[1]
    to_stop_m = 0.0
    for i in range(k - 2, 0, -1):
        to_stop_m = 0.0 if out[i + 1] else to_stop_m
        to_stop_m += float(length[i])
        if not out[i] and to_stop_m < stop_m:
            out[i] = True
    return out


def loiter_shape(speed_max_mps: float, turn_radius_m: float) -> tuple[int, float]:
    """(vertices, inscribed radius) of a loiter polygon whose corners an *arc* at the top speed
    would pass within the corner budget (each arc fitting its sides), no tighter than the turn
    radius. Under the S-curve bound of ``corner_cut_m`` these corners are stops (a hold each):
    the wait is flown stop-and-go on the checked polygon, and timed so by this model."""
    r = speed_max_mps**2 / ACCEL_MPS2
    half = math.acos(1.0 / (1.0 + CORNER_CUT_BUDGET_M / r))
    k = max(12, math.ceil(math.pi / (0.95 * half)))
    return k, max(turn_radius_m, 1.02 * r)


def holds(
    waypoints_m: FloatArray, speed_max_mps: float, accel_mps2: float = ACCEL_MPS2
) -> BoolArray:
    """Which waypoints (K,) get a hold item (``STOP_HOLD_S``) to make the vehicle stop there:
    the stop corners before arrival, but not the takeoff column's top (NAV_TAKEOFF ends at rest)
    nor the ends of the path (the mission starts and ends at rest anyway)."""
    w = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
    out = stops(w, speed_max_mps, accel_mps2).copy()
    out[0] = False
    out[arrival_index(w) :] = False
    if len(w) > 1 and math.hypot(*(w[1, :2] - w[0, :2])) < VERTICAL_H_M and w[0, 2] < ON_GROUND_M:
        out[1] = False
    return out


def _ramp(speed_mps: float, accel_mps2: float, jerk_mps3: float) -> tuple[float, float]:
    """(time, distance) of a jerk-limited S-curve from rest to ``speed_mps`` (or back)."""
    v, a, j = speed_mps, accel_mps2, jerk_mps3
    t = v / a + a / j if v >= a * a / j else 2.0 * math.sqrt(v / j)
    return t, 0.5 * v * t


def _moving_loss_s(start_mps: float, speed_mps: float, length_m: float, accel_mps2: float) -> float:
    """Time a stretch of ``length_m`` (rest at its end) takes beyond ``length_m / speed_mps``
    when it starts at ``start_mps``: as the S-curve from rest that passes ``start_mps`` where
    this stretch starts (a stretch longer by the ramp's distance to that speed, less the ramp's
    time); a start faster than the cruise speed is taken as the cruise speed (the time it gains
    slowing down is not counted)."""
    u = max(speed_mps, 1e-9)
    v0 = min(max(start_mps, 0.0), u)
    t0, d0 = _ramp(v0, accel_mps2, JERK_MPS3)
    return max(_stretch_s(length_m + d0, u, accel_mps2) - t0 - length_m / u, 0.0)


def _stretch_s(
    length_m: float, speed_mps: float, accel_mps2: float, jerk_mps3: float | None = JERK_MPS3
) -> float:
    """Rest-to-rest time over ``length_m`` at most ``speed_mps``: ArduCopter's jerk-limited
    S-curve (``jerk_mps3``), or the trapezoid (``None``: constant acceleration)."""
    if length_m <= 0.0:
        return 0.0
    v, a = max(speed_mps, 1e-9), accel_mps2
    if jerk_mps3 is None:
        if length_m >= v * v / a:
            return length_m / v + v / a
        return 2.0 * math.sqrt(length_m / a)
    j = jerk_mps3
    t_ramp, d_ramp = _ramp(v, a, j)
    if 2.0 * d_ramp <= length_m:
        return 2.0 * t_ramp + (length_m - 2.0 * d_ramp) / v
    # too short to reach v: the peak speed whose two ramps cover the stretch
    half = 0.5 * length_m
    peak = (half * half * j) ** (1.0 / 3.0)  # v * sqrt(v / j) = half, when v < a^2 / j
    if peak >= a * a / j:  # v (v / a + a / j) / 2 = half
        peak = 0.5 * (-a * a / j + math.sqrt((a * a / j) ** 2 + 8.0 * a * half))
    return 2.0 * _ramp(peak, a, j)[0]


def takeoff_s(height_m: float, climb_rate_mps: float) -> float:
    """Time of a takeoff column of ``height_m`` from the ground to rest on its top (``TAKEOFF_*``):
    the delay, then a climb speeding up at one rate and slowing down at another."""
    if height_m <= 0.0:
        return 0.0
    a, b, c = TAKEOFF_ACCEL_MPS2, TAKEOFF_DECEL_MPS2, max(climb_rate_mps, 1e-9)
    ramps_m = 0.5 * c * c * (1.0 / a + 1.0 / b)
    if height_m >= ramps_m:
        return TAKEOFF_DELAY_S + height_m / c + 0.5 * c * (1.0 / a + 1.0 / b)
    peak = math.sqrt(2.0 * height_m / (1.0 / a + 1.0 / b))
    return TAKEOFF_DELAY_S + peak / a + peak / b


def waypoint_times_s(
    waypoints_m: FloatArray,
    speed_mps: float,
    climb_rate_mps: float,
    descent_rate_mps: float,
    *,
    stop_speed_mps: float | None = None,
    from_rest: bool = True,
    accel_mps2: float = ACCEL_MPS2,
    start_hold_s: float = 0.0,
    start_speed_mps: float | None = None,
) -> FloatArray:
    """Times (K,) at which the vehicle reaches each waypoint, from 0 at the first.

    ``start_hold_s``: a hold at the top of the takeoff column (``start_hold_index``) before the
    vehicle sets off: the start delay that coordinates arrival without lengthening the path.

    ``stop_speed_mps`` decides the stop corners (default ``speed_mps``; the planner passes the
    vehicle's maximum so the stops do not change with the assigned speed); ``from_rest=False``
    for a vehicle already cruising at the first point; ``start_speed_mps`` for one moving at
    that speed along the first leg (the daemon's remaining path: ``_Timing.times_s``)."""
    sv = float(stop_speed_mps if stop_speed_mps is not None else speed_mps)
    timing = _timing(
        waypoints_m, sv, climb_rate_mps, descent_rate_mps, from_rest, accel_mps2, start_hold_s
    )
    return timing.times_s(speed_mps, start_speed_mps)


def _timing(
    waypoints_m: FloatArray,
    stop_speed_mps: float,
    climb_rate_mps: float,
    descent_rate_mps: float,
    from_rest: bool,
    accel_mps2: float,
    start_hold_s: float,
) -> _Timing:
    """``_Timing`` of a path, remembered for the last paths asked about: a coordination asks
    for the same path's times at its top and lowest speeds and then searches its speed (three
    builds of the same speed-independent part), and the loiter attempts ask again."""
    w = np.ascontiguousarray(np.asarray(waypoints_m, dtype=float).reshape(-1, 3))
    return _timing_of(
        w.tobytes(),
        float(stop_speed_mps),
        float(climb_rate_mps),
        float(descent_rate_mps),
        bool(from_rest),
        float(accel_mps2),
        float(start_hold_s),
    )


@lru_cache(maxsize=64)
def _timing_of(
    w_bytes: bytes,
    stop_speed_mps: float,
    climb_rate_mps: float,
    descent_rate_mps: float,
    from_rest: bool,
    accel_mps2: float,
    start_hold_s: float,
) -> _Timing:
    """(A pure function of its arguments: a ``_Timing`` is never changed after it is built.)"""
    w = np.frombuffer(w_bytes, dtype=float).reshape(-1, 3)
    return _Timing(
        w, stop_speed_mps, climb_rate_mps, descent_rate_mps, from_rest, accel_mps2, start_hold_s
    )


class _Timing:
    """The speed-independent part of ``waypoint_times_s`` for one path (its legs, stops, holds
    and stretches between stops), so that a search over the cruise speed does it once."""

    def __init__(
        self,
        waypoints_m: FloatArray,
        stop_speed_mps: float,
        climb_rate_mps: float,
        descent_rate_mps: float,
        from_rest: bool,
        accel_mps2: float,
        start_hold_s: float,
    ) -> None:
        w = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
        self.k = k = len(w)
        self.accel_mps2 = accel_mps2
        self.start_hold: tuple[int, float] | None = None
        if k < 2:
            return
        seg, self.length, self.horiz = _legs(w)
        horiz = self.horiz
        dz = seg[:, 2]
        self.vertical = horiz < VERTICAL_H_M
        self.rate = np.where(dz > 0, climb_rate_mps, descent_rate_mps)
        self.vert_s = np.abs(dz) / np.maximum(self.rate, 1e-9)
        st = stops(w, stop_speed_mps, accel_mps2)
        hold = holds(w, stop_speed_mps, accel_mps2)
        # per stretch between stops: (its legs, first and last leg, vertical loss or None,
        # whether its start ramps up, its held start's extra time)
        self.stretches: list[tuple[NDArray[np.intp], float | None, bool, float]] = []
        bounds = np.flatnonzero(st)
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            legs = np.arange(a, b)
            vloss: float | None = None
            if self.vertical[legs].all():
                r = float(self.rate[legs[0]])
                height = float(np.abs(dz[legs]).sum())
                if a == 0 and from_rest and w[0, 2] < ON_GROUND_M and dz[0] > 0.0:
                    loss = takeoff_s(height, r) - float(self.vert_s[legs].sum())
                else:
                    loss = _stretch_s(height, r, VERT_ACCEL_MPS2, None) - float(
                        self.vert_s[legs].sum()
                    )
                vloss = max(loss, 0.0)
            ramps_up = not (a == 0 and not from_rest)  # cruising already at the first point
            held = 0.0
            if hold[a]:
                held = STOP_HOLD_S + (STOP_SETTLE_S if a > 0 and not self.vertical[a - 1] else 0.0)
            self.stretches.append((legs, vloss, ramps_up, held))
        # what ``times_s`` reads of each stretch, as Python numbers: its first and last legs
        # and its length (the same sum as before, taken once instead of at every speed)
        self._ends = [
            (int(legs[0]), int(legs[-1]), float(self.length[legs].sum()), vloss, ramps_up, held)
            for legs, vloss, ramps_up, held in self.stretches
        ]
        self._length_list = [float(v) for v in self.length]
        if start_hold_s > 0.0:
            self.start_hold = (start_hold_index(w), float(start_hold_s))

    def times_s(self, speed_mps: float, start_speed_mps: float | None = None) -> FloatArray:
        """Times (K,) at each waypoint at cruise speed ``speed_mps``; ``start_speed_mps`` the
        speed along the first leg at the first point (a vehicle in motion): the first stretch
        then ramps from it (``_moving_loss_s``) instead of from rest."""
        k = self.k
        if k < 2:
            return np.zeros(k)
        horiz, vert_s, accel = self.horiz, self.vert_s, self.accel_mps2
        v = max(float(speed_mps), 1e-9)
        leg_s = np.where(self.vertical, vert_s, np.maximum(horiz / v, vert_s))
        # the acceleration loss of each stretch between stops, split over its first and last
        # legs: the speed ramps at the speed each end leg is flown at along it (the S-curve runs
        # along the 3-D leg; a climb- or descent-limited leg is flown slower than the cruise
        # speed, and its S-curve ramps are shorter)
        # (Python floats: the same IEEE operations as on numpy scalars, without their cost)
        lengths = self._length_list
        secs = leg_s.tolist()
        extra = [0.0] * (k - 1)
        for first, last, lsum, vloss, ramps_up, held in self._ends:
            if vloss is not None:
                up = down = vloss
            else:
                u_last = lengths[last] / max(secs[last], 1e-9)
                down = max(_stretch_s(lsum, u_last, accel) - lsum / u_last, 0.0)
                up = 0.0
                if ramps_up:
                    u = lengths[first] / max(secs[first], 1e-9)
                    if first == 0 and start_speed_mps is not None:
                        # its whole loss from its speed now, less the share its end takes
                        up = 2.0 * (_moving_loss_s(start_speed_mps, u, lsum, accel) - 0.5 * down)
                    else:
                        up = max(_stretch_s(lsum, u, accel) - lsum / u, 0.0)
            extra[first] += 0.5 * up
            extra[last] += 0.5 * down
            if held:
                extra[first] += held
        if self.start_hold is not None:
            extra[self.start_hold[0]] += self.start_hold[1]
        return np.concatenate([[0.0], np.cumsum(np.maximum(leg_s + np.array(extra), 0.0))])


def can_hold_at_start(waypoints_m: FloatArray) -> bool:
    """True when the path starts with a takeoff column from the ground (a start hold is flown
    at its top, on the NAV_WAYPOINT there)."""
    w = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
    return bool(
        len(w) > 2
        and w[0, 2] < ON_GROUND_M
        and math.hypot(*(w[1, :2] - w[0, :2])) < VERTICAL_H_M
        and w[1, 2] > w[0, 2] + ON_GROUND_M
    )


def start_hold_index(waypoints_m: FloatArray) -> int:
    """The leg a start hold delays: the one leaving the takeoff column's top (index 1)."""
    return 1 if can_hold_at_start(waypoints_m) else 0


def arrival_time_s(
    waypoints_m: FloatArray,
    speed_mps: float,
    climb_rate_mps: float,
    descent_rate_mps: float,
    *,
    stop_speed_mps: float | None = None,
    from_rest: bool = True,
    start_hold_s: float = 0.0,
    start_speed_mps: float | None = None,
) -> float:
    """Time from the first waypoint to arrival (``arrival_index``) under this model."""
    w = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
    if len(w) < 2:
        return 0.0
    t = waypoint_times_s(
        w,
        speed_mps,
        climb_rate_mps,
        descent_rate_mps,
        stop_speed_mps=stop_speed_mps,
        from_rest=from_rest,
        start_hold_s=start_hold_s,
        start_speed_mps=start_speed_mps,
    )
    return float(t[arrival_index(w)])


# how closely ``speed_for_time_mps`` finds the speed: DO_CHANGE_SPEED carries it as a float32
# (7 digits: ~1e-6 m/s at cruise speeds); the arrival time moves by (length / speed^2) times this
SPEED_RESOLUTION_MPS = 1e-6


def speed_for_time_mps(
    waypoints_m: FloatArray,
    time_s: float,
    speed_min_mps: float,
    speed_max_mps: float,
    climb_rate_mps: float,
    descent_rate_mps: float,
    *,
    from_rest: bool = True,
    start_hold_s: float = 0.0,
    start_speed_mps: float | None = None,
) -> float:
    """The cruise speed in [min, max] whose ``arrival_time_s`` is ``time_s`` (the nearer limit
    when none is); stops are decided at ``speed_max_mps``. Where several speeds give the time
    (a path of short stretches stops gaining from speed) the lowest is returned."""
    w = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
    if len(w) < 2:
        return float(speed_min_mps)

    timing = _timing(
        w, speed_max_mps, climb_rate_mps, descent_rate_mps, from_rest, ACCEL_MPS2, start_hold_s
    )
    k_arrival = arrival_index(w)

    def duration_s(speed: float) -> float:
        return float(timing.times_s(speed, start_speed_mps)[k_arrival])

    lo, hi = float(speed_min_mps), float(speed_max_mps)
    if duration_s(hi) >= time_s:
        return hi
    if duration_s(lo) <= time_s:
        return lo
    while hi - lo > SPEED_RESOLUTION_MPS:  # the duration does not rise with the speed
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if duration_s(mid) > time_s else (lo, mid)
    return 0.5 * (lo + hi)
