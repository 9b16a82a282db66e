"""``flight._Timing.times_s`` (a cruise-speed search calls it ~25 times per path) on Python
floats with each stretch's length taken once gives the per-call numpy version's times bit for
bit: paths with stops, holds, columns and climb-limited legs, at many speeds."""

from __future__ import annotations

import numpy as np

from gcs_planner.planning import flight


def _times_reference(t: flight._Timing, speed_mps: float) -> np.ndarray:
    """The straightforward version: numpy scalars, each stretch's sum at every call."""
    k = t.k
    if k < 2:
        return np.zeros(k)
    length, vert_s, accel = t.length, t.vert_s, t.accel_mps2
    v = max(float(speed_mps), 1e-9)
    leg_s = np.where(t.vertical, vert_s, np.maximum(t.horiz / v, vert_s))
    extra = np.zeros(k - 1)
    for legs, vloss, ramps_up, held in t.stretches:
        if vloss is not None:
            up = down = vloss
        else:
            lsum = float(length[legs].sum())

            def ramps_s(leg: int, lsum: float = lsum) -> float:
                u = float(length[leg] / max(leg_s[leg], 1e-9))
                return max(flight._stretch_s(lsum, u, accel) - lsum / u, 0.0)

            up = ramps_s(int(legs[0])) if ramps_up else 0.0
            down = ramps_s(int(legs[-1]))
        extra[legs[0]] += 0.5 * up
        extra[legs[-1]] += 0.5 * down
        if held:
            extra[legs[0]] += held
    if t.start_hold is not None:
        extra[t.start_hold[0]] += t.start_hold[1]
    return np.concatenate([[0.0], np.cumsum(leg_s + extra)])


def test_times_are_the_per_call_numpy_times() -> None:
    rng = np.random.default_rng(17)
    for case in range(60):
        n = int(rng.integers(2, 30))
        w = np.cumsum(rng.normal(0.0, 1.0, (n, 3)) * [80.0, 80.0, 15.0], axis=0)
        w[:, 2] = np.abs(w[:, 2]) + 10.0
        if case % 3 == 0:  # a takeoff column from the ground, a landing column
            w = np.vstack([[w[0, 0], w[0, 1], 0.0], w, [w[-1, 0], w[-1, 1], 0.0]])
        if case % 4 == 1:  # short legs (ramps that never reach the speed), repeated corners
            w[1::2] = w[::2][: len(w[1::2])] + rng.normal(0.0, 2.0, (len(w[1::2]), 3))
        for from_rest in (True, False):
            t = flight._Timing(w, 12.0, 3.0, 2.0, from_rest, flight.ACCEL_MPS2, case % 2 * 7.5)
            for speed in (0.5, 2.0, 5.3, 8.0, 12.0, 15.0):
                np.testing.assert_array_equal(t.times_s(speed), _times_reference(t, speed))


def test_remembered_timings_are_a_fresh_timings_and_follow_the_path_not_the_array() -> None:
    """``waypoint_times_s`` and ``speed_for_time_mps`` reuse a path's speed-independent part
    (``flight._timing``): the times are a fresh ``_Timing``'s bit for bit, and a path changed in
    place (the same array object) gets its new times, not the remembered ones."""
    rng = np.random.default_rng(5)
    w = np.cumsum(rng.normal(0.0, 1.0, (12, 3)) * [80.0, 80.0, 15.0], axis=0)
    w[:, 2] = np.abs(w[:, 2]) + 10.0
    w = np.vstack([[w[0, 0], w[0, 1], 0.0], w])
    for _ in range(2):  # the second time from the memo
        for speed in (3.0, 9.5, 12.0):
            fresh = flight._Timing(w, 12.0, 3.0, 2.0, True, flight.ACCEL_MPS2, 0.0)
            got = flight.waypoint_times_s(w, speed, 3.0, 2.0, stop_speed_mps=12.0)
            np.testing.assert_array_equal(got, fresh.times_s(speed))
    before = flight.arrival_time_s(w, 9.5, 3.0, 2.0, stop_speed_mps=12.0)
    w[5:, :2] += 300.0  # in place: a longer leg 4
    after = flight.arrival_time_s(w, 9.5, 3.0, 2.0, stop_speed_mps=12.0)
    fresh = flight._Timing(w, 12.0, 3.0, 2.0, True, flight.ACCEL_MPS2, 0.0)
    assert after == float(fresh.times_s(9.5)[flight.arrival_index(w)])
    assert after > before
    t_s = 0.5 * (before + after)
    v = flight.speed_for_time_mps(w, t_s, 2.0, 12.0, 3.0, 2.0)
    assert abs(flight.arrival_time_s(w, v, 3.0, 2.0, stop_speed_mps=12.0) - t_s) < 1e-3
