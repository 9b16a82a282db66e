"""PURE time coordination of a team (paper section 3.2, eqs. 13-14) and path lengthening.

With lengths L_i and per-vehicle speed ranges [Vmin_i, Vmax_i], a common arrival time t exists iff
``max_i L_i / Vmax_i <= min_i L_i / Vmin_i`` (the window). Eq. 13 picks its midpoint
``t_r = 1/2 (max L / Vmax + min L / Vmin)`` (identical to the paper's formula when all vehicles share
one speed range) and eq. 14 gives ``V_i = L_i / t_r``.

When the window is empty, the vehicles whose paths are too short wait at the top of their takeoff
column first (a start delay: ``coordinate_paths`` with ``hold_max_s``; no length added); where
that is not possible (an airborne start, a longer wait than allowed) they get a loiter: laps of a regular
polygon (a circle the autopilot flies as straight legs, radius at least the turn radius) inserted at
a point of their path where every leg of it is clear, so that their new length fits the window
with ``loiter_slack`` of speed margin. If no such loiter is clear, coordination fails.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning import flight

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Coordination:
    arrival_time_s: float
    speeds_mps: tuple[float, ...]
    window_s: tuple[float, float]  # (earliest common arrival, latest)
    holds_s: tuple[float, ...] = ()  # start hold per vehicle (empty: none)

    def hold_s(self, k: int) -> float:
        return float(self.holds_s[k]) if self.holds_s else 0.0


def time_window(
    lengths_m: Sequence[float], vmin_mps: Sequence[float], vmax_mps: Sequence[float]
) -> tuple[float, float]:
    L = np.asarray(lengths_m, dtype=float)
    return float(np.max(L / np.asarray(vmax_mps))), float(np.min(L / np.asarray(vmin_mps)))


def coordinate(
    lengths_m: Sequence[float], vmin_mps: Sequence[float], vmax_mps: Sequence[float]
) -> Coordination | None:
    """Eqs. 13-14 with per-vehicle limits; None when the window is empty."""
    lo, hi = time_window(lengths_m, vmin_mps, vmax_mps)
    if lo > hi * (1 + 1e-9):
        return None
    t_r = 0.5 * (lo + hi)
    speeds = tuple(
        float(np.clip(L / t_r, a, b)) for L, a, b in zip(lengths_m, vmin_mps, vmax_mps, strict=True)
    )
    return Coordination(t_r, speeds, (lo, hi))


def required_extra_m(
    lengths_m: Sequence[float], vmin_mps: Sequence[float], vmax_mps: Sequence[float], slack: float
) -> FloatArray:
    """Extra length per vehicle that makes the window non-empty (0 for the long ones)."""
    lo, _ = time_window(lengths_m, vmin_mps, vmax_mps)
    need = lo * np.asarray(vmin_mps, dtype=float) * (1.0 + slack)
    return np.maximum(need - np.asarray(lengths_m, dtype=float), 0.0)


def loiter_polygon(
    at_m: FloatArray,
    heading: FloatArray,
    extra_m: float,
    min_radius_m: float,
    *,
    vertices: int = 12,
    side: float = 1.0,
    max_radius_m: float = 150.0,
) -> FloatArray:
    """Waypoints (n * vertices, 3) of n laps around a regular polygon that starts and ends at
    ``at_m`` (excluded at the start, included at each lap's end), tangent to ``heading``, with a
    total length of ``extra_m`` (more when one lap at the turn radius is longer)."""
    k = vertices
    per_radius = 2 * k * math.sin(math.pi / k)  # perimeter / radius
    laps = max(1, math.ceil(extra_m / (per_radius * max_radius_m)))
    r = extra_m / (laps * per_radius)
    # the legs' distance from the centre (the inscribed radius) is what must not be tighter
    # than the turn radius; a loiter shorter than one such lap is lengthened to one
    r_min = min_radius_m / math.cos(math.pi / k)
    while r < r_min and laps > 1:
        laps -= 1
        r = extra_m / (laps * per_radius)
    r = max(r, r_min)
    h = np.asarray(heading[:2], dtype=float)
    n = float(np.hypot(*h))
    u = h / n if n > 1e-9 else np.array([1.0, 0.0])
    normal = side * np.array([-u[1], u[0]])
    centre = np.asarray(at_m[:2], dtype=float) + r * normal
    a0 = math.atan2(-normal[1], -normal[0])
    ang = a0 + side * 2 * math.pi * np.arange(1, k + 1) / k
    ring = np.stack(
        [centre[0] + r * np.cos(ang), centre[1] + r * np.sin(ang), np.full(k, float(at_m[2]))],
        axis=-1,
    )
    ring[-1] = at_m
    return np.tile(ring, (laps, 1))


def lengthen(
    waypoints_m: FloatArray,
    extra_m: float,
    min_radius_m: float,
    legs_clear: Callable[[FloatArray, FloatArray], bool],
    altitude_min_m: float,
    vertices: int = 12,
    *,
    points_fail: Callable[[FloatArray], NDArray[np.bool_]] | None = None,
) -> tuple[FloatArray, int] | None:
    """Insert a clear loiter of ``extra_m`` into a flown path (K, 3); returns (new waypoints,
    index of the waypoint the loiter starts at) or None. Tried at each airborne waypoint, the
    last (closest to the goal) first, on both sides and with smaller radii (more laps).

    ``points_fail`` (per point (N,), True where no leg ending there can be clear): the vertices
    of a waypoint's eight rings are tested in one call first, and ``legs_clear`` asked only of
    the rings with none failing; the first ring ``legs_clear`` passes is the same. (In a dense
    city most rings cross a building, and testing their legs one ring at a time is costly.)"""
    w = np.asarray(waypoints_m, dtype=float)
    if extra_m <= 0:
        return w, -1
    order = [i for i in range(len(w) - 1, -1, -1) if w[i, 2] >= altitude_min_m - 1e-6]
    for i in order:
        heading = w[i] - w[i - 1] if i > 0 else w[min(i + 1, len(w) - 1)] - w[i]
        rings = [
            loiter_polygon(
                w[i],
                heading,
                extra_m,
                min_radius_m,
                vertices=vertices,
                side=side,
                max_radius_m=max(max_r, min_radius_m),
            )
            for max_r in (150.0, 80.0, 40.0, max(min_radius_m, 10.0))
            for side in (1.0, -1.0)
        ]
        skip = [False] * len(rings)
        if points_fail is not None:
            bad = points_fail(np.concatenate(rings))
            bounds = np.cumsum([0] + [len(r) for r in rings])
            skip = [bool(bad[bounds[k] : bounds[k + 1]].any()) for k in range(len(rings))]
        for ring, skipped in zip(rings, skip, strict=True):
            if skipped:
                continue
            legs = np.concatenate([w[i : i + 1], ring])
            if legs_clear(legs[:-1], legs[1:]):
                return np.concatenate([w[: i + 1], ring, w[i + 1 :]]), i
    return None


def model_times(
    paths_m: Sequence[FloatArray],
    vmin_mps: Sequence[float],
    vmax_mps: Sequence[float],
    climb_mps: Sequence[float],
    descent_mps: Sequence[float],
) -> tuple[list[float], list[float]]:
    """Each path's arrival by the flight-time model (``flight.arrival_time_s``) at its top
    speed and at its lowest, ``stop_speed_mps`` the top speed in both."""
    t_fast = [
        flight.arrival_time_s(w, b, c, d, stop_speed_mps=b)
        for w, b, c, d in zip(paths_m, vmax_mps, climb_mps, descent_mps, strict=True)
    ]
    t_slow = [
        flight.arrival_time_s(w, a, c, d, stop_speed_mps=b)
        for w, a, b, c, d in zip(paths_m, vmin_mps, vmax_mps, climb_mps, descent_mps, strict=True)
    ]
    return t_fast, t_slow


def coordinate_paths(
    paths_m: Sequence[FloatArray],
    vmin_mps: Sequence[float],
    vmax_mps: Sequence[float],
    climb_mps: Sequence[float],
    descent_mps: Sequence[float],
    *,
    hold_max_s: float = 0.0,
    slack: float = 0.1,
) -> Coordination | None:
    """Eqs. 13-14 on the flight-time model instead of length over speed: the window is
    ``[max_i T_i(Vmax_i), min_i T_i(Vmin_i)]``, its midpoint the arrival time, and each speed
    the one whose model time is that arrival.

    When the window is empty and ``hold_max_s`` > 0, the vehicles that would arrive early even
    at their lowest speed (``slack`` above it) wait at the top of their takeoff column instead
    (a start delay, ``flight.can_hold_at_start``): the arrival is the earliest common one with
    ``slack`` of margin, ``t = (1 + slack) max_i T_i(Vmax_i)``. None when even that fails."""
    t_fast, t_slow = model_times(paths_m, vmin_mps, vmax_mps, climb_mps, descent_mps)
    lo, hi = max(t_fast), min(t_slow)
    if lo <= hi + 1e-6:
        t_r = 0.5 * (lo + hi)
        speeds = tuple(
            flight.speed_for_time_mps(w, t_r, a, b, c, d)
            for w, a, b, c, d in zip(
                paths_m, vmin_mps, vmax_mps, climb_mps, descent_mps, strict=True
            )
        )
        return Coordination(t_r, speeds, (lo, hi))
    if hold_max_s <= 0.0:
        return None
    t_r = (1.0 + slack) * lo
    holds, speeds_h = [], []
    for w, a, b, c, d in zip(paths_m, vmin_mps, vmax_mps, climb_mps, descent_mps, strict=True):
        v_easy = min(a * (1.0 + slack), b)
        t_easy = flight.arrival_time_s(w, v_easy, c, d, stop_speed_mps=b)
        # whole seconds: ArduCopter stores a waypoint's hold time as an integer
        h = float(math.ceil(max(t_r - t_easy, 0.0) - 1e-9))
        if h > 0.0 and (h > hold_max_s or not flight.can_hold_at_start(w)):
            return None
        holds.append(h)
        speeds_h.append(flight.speed_for_time_mps(w, t_r, a, b, c, d, start_hold_s=h))
    return Coordination(t_r, tuple(speeds_h), (lo, hi), tuple(holds))


def earliest_together(
    paths_m: Sequence[FloatArray],
    vmin_mps: Sequence[float],
    vmax_mps: Sequence[float],
    climb_mps: Sequence[float],
    descent_mps: Sequence[float],
) -> Coordination:
    """The coordination when the window is empty and nothing can lengthen the short paths: the
    arrival is the earliest the slowest to arrive can make (``max_i T_i(Vmax_i)``), every vehicle
    that can arrive then does, and the others fly their lowest speed and arrive before it (the
    smallest spread speeds alone give)."""
    t_fast, t_slow = model_times(paths_m, vmin_mps, vmax_mps, climb_mps, descent_mps)
    t_r = max(t_fast)
    speeds = tuple(
        flight.speed_for_time_mps(w, t_r, a, b, c, d)
        for w, a, b, c, d in zip(paths_m, vmin_mps, vmax_mps, climb_mps, descent_mps, strict=True)
    )
    return Coordination(t_r, speeds, (t_r, min(t_slow)))


def slid_arrival_s(planned_s: float, earliest_s: Sequence[float], max_slide_s: float) -> float:
    """The team's common arrival time in flight: the planned one, or later when a vehicle can
    no longer make it even at its top speed (held during a replan, slowed by the wind), so the
    others slow down to arrive with it instead of ahead of it; at most ``max_slide_s`` later
    (under the 4d rule part of the timing buffer the plan's separation holds within)."""
    late_s = max((float(t) for t in earliest_s), default=-math.inf)
    return float(planned_s + min(max(late_s - planned_s, 0.0), max(max_slide_s, 0.0)))
