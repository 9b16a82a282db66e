"""PURE selection of what is flown: straight legs along the smoothed curve.

An autopilot flies straight legs between uploaded waypoints, not the spline. From the current
sample, take the farthest later sample whose chord passes every hard constraint
(``WorldGeometry.leg_margins >= -tolerance``), then continue from there (greedy string pulling).
Chords are shorter than the arc they replace, so the flown path is never longer than the spline,
and a handful of candidate chords per step keeps the count of clearance queries small.
The vertical takeoff / landing columns are kept as legs of their own.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning import kernels
from gcs_planner.planning.geometry import WorldGeometry, slack_cap
from gcs_planner.planning.separation import segment_distances

FloatArray = NDArray[np.float64]
Margins = Callable[[FloatArray, FloatArray], FloatArray]
USE_KERNELS = True  # tube_margins compiled (kernels.tube_leg_margins); False: numpy


def tube_margins(tubes: Sequence[FloatArray], radius_m: float) -> Margins | None:
    """Leg margins (M,) against other vehicles' paths kept ``radius_m`` away (None: no tubes)."""
    segs = [(np.asarray(t[:-1], float), np.asarray(t[1:], float)) for t in tubes if len(t) >= 2]
    if not segs:
        return None
    qa = np.concatenate([a for a, _ in segs])
    qb = np.concatenate([b for _, b in segs])

    def margins(a: FloatArray, b: FloatArray) -> FloatArray:
        if USE_KERNELS:  # the same values, pair by pair, compiled
            return np.asarray(
                kernels.tube_leg_margins(
                    np.ascontiguousarray(a, dtype=float),
                    np.ascontiguousarray(b, dtype=float),
                    qa,
                    qb,
                    float(radius_m),
                )
            )
        d = segment_distances(a[:, None], b[:, None], qa[None], qb[None])
        return np.asarray(d.min(axis=1) - radius_m, dtype=float)

    return margins


def climb_margins(
    max_climb_tan: float, extra: Margins | None = None, tolerance_m: float = 0.0
) -> Margins:
    """Leg margins (M,) of the climb limit, in metres: how much less a leg climbs or descends
    than ``max_climb_tan`` allows over its horizontal run (negative: too steep), less the
    ``tolerance_m`` that the margins' test grants (the limit itself holds), with ``extra``'s
    margins (the smaller of the two). A chord of a curve that bends in plan view runs shorter
    over the ground than the curve: it can be steeper than any part of the curve, so string
    pulling tests the climb of every chord it picks."""

    def margins(a: FloatArray, b: FloatArray) -> FloatArray:
        d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
        m = max_climb_tan * np.hypot(d[:, 0], d[:, 1]) - np.abs(d[:, 2]) - tolerance_m
        return m if extra is None else np.minimum(m, extra(a, b))

    return margins


@lru_cache(maxsize=4096)
def _far_offsets(m: int, count: int) -> tuple[int, ...]:
    """``round(geomspace(1, m, count))`` as ints: the far candidates' offsets (they depend on
    the samples left, not on where the chord starts; string pulling asks again and again)."""
    return tuple(int(v) for v in np.round(np.geomspace(1, m, count)).astype(np.int64))


def _candidates(i: int, n: int, count: int) -> NDArray[np.int64]:
    """The chord ends tried from sample ``i`` of ``n`` (ascending): the next four, ``count``
    geometrically spaced and ``count`` evenly spaced to the last. The even ones are numpy's
    ``linspace(i + 1, n - 1, count)`` truncated, computed the way numpy computes it
    (``k * step + start``, the last exactly ``stop``) on Python floats: the same integers
    (``tests/unit/test_speed_candidates.py`` compares them with the numpy version), without the
    cost of five small numpy calls per chord end, which was most of a replan's string
    pulling through a dense city."""
    got = set(range(i + 1, min(i + 5, n)))
    got.update(i + o for o in _far_offsets(n - 1 - i, count))
    start, stop = float(i + 1), float(n - 1)
    if count > 1:
        step = (stop - start) / (count - 1)
        if step == 0.0:
            got.add(int(start))
        else:
            got.update(int(float(k) * step + start) for k in range(count - 1))
            got.add(int(stop))
    elif count == 1:
        got.add(int(start))
    return np.array(sorted(c for c in got if i < c < n), dtype=np.int64)


def select_legs(
    samples_m: FloatArray,
    geometry: WorldGeometry,
    *,
    tolerance_m: float = 0.25,
    candidates: int = 24,
    extra: Margins | None = None,
) -> FloatArray:
    """Indices into ``samples_m`` (S, 3) of the chosen leg end points (first 0, last S - 1)."""
    s = np.asarray(samples_m, dtype=float)
    n = len(s)
    chosen = [0]
    i = 0
    while i < n - 1:
        cand = _candidates(i, n, candidates)
        k = _last_clear(geometry, extra, s[i], s[cand], tolerance_m)
        if k < 0:
            # the curve itself is too close here: take the longest chord that is no worse than
            # the next sample step (instead of crawling sample by sample)
            # (as booleans too: ``margin >= threshold`` is a clearance test at that tolerance)
            m0 = float(_margins(geometry, extra, s[i], s[cand[:1]], slack_cap(tolerance_m))[0])
            threshold = min(m0, -tolerance_m) - 0.01
            k = _last_clear(geometry, extra, s[i], s[cand], -threshold)
        if k < 0:
            i += 1
            chosen.append(i)
            continue
        j = int(cand[k])
        if k + 1 < len(cand) and cand[k + 1] > j + 1:  # refine between the last good and next bad
            fine = np.arange(j + 1, int(cand[k + 1]))
            if len(fine) > candidates:
                fine = np.unique(
                    np.linspace(j + 1, int(cand[k + 1]) - 1, candidates).astype(np.int64)
                )
            kf = _last_clear(geometry, extra, s[i], s[fine], tolerance_m)
            if kf >= 0:
                j = int(fine[kf])
        chosen.append(j)
        i = j
    return np.array(chosen, dtype=np.int64)


def _last_clear(
    geometry: WorldGeometry, extra: Margins | None, a: FloatArray, b: FloatArray, tol: float
) -> int:
    """The last chord ``a -> b[k]`` with ``_margins(...) >= -tol``, or -1 (only the chords
    that decide it get their exact margins: ``WorldGeometry.last_clear``)."""
    return geometry.last_clear(np.repeat(a[None], len(b), axis=0), b, tol, extra)


def _margins(
    geometry: WorldGeometry,
    extra: Margins | None,
    a: FloatArray,
    b: FloatArray,
    slack_cap_m: float = 1.0,
) -> FloatArray:
    aa = np.repeat(a[None], len(b), axis=0)
    m = geometry.leg_margins(aa, b, slack_cap_m)
    return m if extra is None else np.minimum(m, extra(aa, b))


def flown_waypoints(
    spline_m: FloatArray,
    start_m: FloatArray,
    goal_m: FloatArray,
    ground_start: bool,
    ground_goal: bool,
    geometry: WorldGeometry,
    *,
    tolerance_m: float = 0.25,
    extra: Margins | None = None,
    max_climb_tan: float | None = None,
) -> FloatArray:
    """Waypoints (K, 3): the start (on the ground if it was), the chosen spline samples (the
    first is the takeoff top), and the goal (after the vertical descent if it is on the ground).
    With ``max_climb_tan`` no chosen leg is steeper than that (``climb_margins``)."""
    if max_climb_tan is not None:
        extra = climb_margins(max_climb_tan, extra, tolerance_m)
    idx = select_legs(spline_m, geometry, tolerance_m=tolerance_m, extra=extra)
    pts = [np.asarray(start_m, dtype=float)[None]] if ground_start else []
    pts.append(spline_m[idx])
    if ground_goal:
        pts.append(np.asarray(goal_m, dtype=float)[None])
    w = np.concatenate(pts)
    if not ground_start:
        w[0] = start_m
    if not ground_goal:
        w[-1] = goal_m
    # a zero-length column (an air start that does not climb) must not repeat a waypoint
    keep = np.r_[True, np.linalg.norm(np.diff(w, axis=0), axis=1) > 1e-6]
    return w[keep]


def polyline_length(waypoints_m: FloatArray) -> float:
    """Total length (m) of a polyline (N, 2 or 3); 0 for fewer than two points. The one length
    helper of the planner."""
    w = np.asarray(waypoints_m, dtype=float)
    return float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum()) if len(w) > 1 else 0.0


def tauten(
    waypoints_m: FloatArray,
    geometry: WorldGeometry,
    *,
    fixed: NDArray[np.bool_],
    max_climb_tan: float,
    altitude_lo_m: float,
    altitude_hi_m: float,
    tolerance_m: float = 0.25,
    rounds: int = 6,
    extra: Margins | None = None,
    start_column_lo_m: float | None = None,
    goal_column_lo_m: float | None = None,
) -> FloatArray:
    """Shorten the flown legs locally (a documented post-process of every flown path).

    Each free waypoint is pulled towards the straight line through its neighbours (the full way,
    half, a quarter or an eighth, the first that keeps both adjacent legs clear and within the climb
    limit and the altitude band), and dropped when its neighbours see each other. Moves only
    shorten the path (the triangle inequality), so the result is never longer than the input.
    With ``start_column_lo_m`` / ``goal_column_lo_m`` the top of the takeoff column (waypoint 1)
    and the approach point (waypoint -2) may slide down to that altitude when the leg beyond them
    stays clear and within the climb limit: a shorter column plus a climbing leg."""
    w = np.asarray(waypoints_m, dtype=float).copy()
    fx = np.asarray(fixed, dtype=bool).copy()
    alphas = np.array([1.0, 0.5, 0.25, 0.125])

    def climb_ok(a: FloatArray, b: FloatArray) -> NDArray[np.bool_]:
        d = b - a
        return np.abs(d[:, 2]) <= max_climb_tan * np.hypot(d[:, 0], d[:, 1]) + 1e-6

    def slide(k: int, nxt: int, lo: float) -> None:
        z = float(w[k, 2])
        if len(w) < 3 or lo >= z - 0.5:
            return
        cand = np.repeat(w[k][None], 8, axis=0)
        cand[:, 2] = np.linspace(lo, z, 9)[:-1]  # lowest first
        other = np.repeat(w[nxt][None], 8, axis=0)
        m = geometry.leg_margins(cand, other)
        col = np.repeat(w[k - 1 if k > 0 else 0][None], 8, axis=0) if k == 1 else other
        if extra is not None:
            m = np.minimum(m, extra(cand, other))
        ok = (m >= -tolerance_m) & climb_ok(cand, other)
        if k == 1:
            ok &= geometry.leg_margins(col, cand) >= -tolerance_m
        if ok.any():
            w[k] = cand[int(np.flatnonzero(ok)[0])]

    if start_column_lo_m is not None:
        slide(1, 2, start_column_lo_m)

    for _ in range(rounds):
        moved = False
        i = 1
        while i < len(w) - 1:
            if fx[i]:
                i += 1
                continue
            a, p, b = w[i - 1], w[i], w[i + 1]
            ab = b - a
            t = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
            target = a + t * ab
            if np.linalg.norm(target - p) < 0.05:
                i += 1
                continue
            cand = p[None] + alphas[:, None] * (target - p)[None]
            cand[:, 2] = np.clip(cand[:, 2], altitude_lo_m, altitude_hi_m)
            # drop the waypoint outright if its neighbours see each other
            legs_a = np.concatenate([a[None], np.repeat(a[None], 4, 0), cand])
            legs_b = np.concatenate([b[None], cand, np.repeat(b[None], 4, 0)])
            ok = climb_ok(legs_a, legs_b)
            clear = geometry.legs_clear(legs_a[ok], legs_b[ok], tolerance_m)
            if extra is not None and clear.any():
                sel = np.flatnonzero(clear)
                clear[sel] = extra(legs_a[ok][sel], legs_b[ok][sel]) >= -tolerance_m
            ok[ok] = clear
            if ok[0]:
                w = np.delete(w, i, axis=0)
                fx = np.delete(fx, i)
                moved = True
                continue
            good = ok[1:5] & ok[5:9]
            if good.any():
                w[i] = cand[int(np.flatnonzero(good)[0])]
                moved = True
            i += 1
        if not moved:
            break
    if goal_column_lo_m is not None and len(w) >= 3:
        slide(len(w) - 2, len(w) - 3, goal_column_lo_m)
    return w


def _upper_hull(s: FloatArray, z: FloatArray) -> NDArray[np.int64]:
    """Indices of the upper convex hull of the points ``(s, z)`` (``s`` strictly increasing),
    first and last included: the taut string above them (compiled: ``kernels.upper_hull``)."""
    return np.asarray(
        kernels.upper_hull(
            np.ascontiguousarray(s, dtype=float), np.ascontiguousarray(z, dtype=float)
        )
    )


def _chord_gap(s: FloatArray, z: FloatArray, a: int, b: int) -> float:
    """How far the chord from point ``a`` to point ``b`` passes below the points between."""
    if b - a < 2:
        return 0.0
    mid = np.arange(a + 1, b)
    chord = z[a] + (z[b] - z[a]) * (s[mid] - s[a]) / (s[b] - s[a])
    return float((z[mid] - chord).max())


def _thin_string(
    s: FloatArray, z: FloatArray, forced: NDArray[np.bool_], lift_m: float
) -> NDArray[np.bool_]:
    """Which points ``(s, z)`` of a concave string (``s`` increasing; its first and last and
    the ``forced`` ones kept) a string through only the kept ones needs: from each kept point
    the farthest later one whose chord passes no skipped point by more than ``lift_m`` below
    it; then a kept point closer than ``PROFILE_MIN_LEG_M`` to a neighbour goes too when the
    chord between its neighbours allows it (short legs make corners an autopilot cannot pass
    within the corner budget)."""
    n = len(s)
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    keep |= forced
    k = 0
    while k < n - 1:
        j = k + 1
        while j < n - 1 and not keep[j] and _chord_gap(s, z, k, j + 1) <= lift_m:
            j += 1
        keep[j] = True
        k = j
    idx = [int(i) for i in np.flatnonzero(keep)]
    m = 1
    while m < len(idx) - 1:
        a, i, b = idx[m - 1], idx[m], idx[m + 1]
        short = min(s[i] - s[a], s[b] - s[i]) < PROFILE_MIN_LEG_M
        if not forced[i] and short and _chord_gap(s, z, a, b) <= lift_m:
            del idx[m]
            continue
        m += 1
    out = np.zeros(n, dtype=bool)
    out[idx] = True
    return out


def _roof_heights(geometry: WorldGeometry) -> FloatArray | None:
    """The buildings' roof heights in ``geometry.buildings``' order, or None when those are
    not prisms (a mesh world: its solids, not its prisms, are what the legs are tested on)."""
    from gcs_planner.world.query import PrismSet

    if not isinstance(geometry.buildings, PrismSet):
        return None
    key = ("roof_heights",)
    if key not in geometry.static_memo:
        geometry.static_memo[key] = np.array(
            [b.height_m for b in geometry.world.buildings], dtype=float
        )
    heights: FloatArray = geometry.static_memo[key]
    return heights if len(heights) == geometry.buildings.n else None


PROFILE_SPACING_M = 2.0  # the plan-view step of ``taut_profile``'s roof terrain
# the string is laid over the terrain raised by this much and thinned to the knots that keep it
# no lower than the terrain itself: a few knots instead of one every few metres over the roofs
PROFILE_LIFT_M = 0.5
PROFILE_MIN_LEG_M = 5.0  # see ``_thin_string``
PROFILE_ATTEMPTS = 3  # profiles tried (the failing legs' stretches kept at their old height)


def taut_profile(
    waypoints_m: FloatArray,
    geometry: WorldGeometry,
    *,
    ground_start: bool,
    ground_goal: bool,
    start_column_lo_m: float | None,
    goal_column_lo_m: float | None,
    altitude_lo_m: float,
    max_climb_tan: float,
    legs_ok: Callable[[FloatArray, FloatArray], NDArray[np.bool_]],
    spacing_m: float = PROFILE_SPACING_M,
) -> FloatArray:
    """The path with the same plan view and the shortest vertical profile over the roofs under
    it (a documented post-process of the flown path; ``PlannerConfig.taut_profile``).

    Unrolled along the plan view (arc length ``s``), a path over prisms is clear when it stays
    above a terrain: at each point, the roofs within the clearance ``r`` horizontally, each
    plus ``sqrt(r^2 - d^2)`` at horizontal distance ``d``. The shortest profile above a
    terrain is the taut string over it (its upper convex hull; the terrain first raised where
    it climbs more steeply than ``max_climb_tan``), from the top of the takeoff
    column (no lower than ``start_column_lo_m``) to the approach point above the goal (no
    lower than ``goal_column_lo_m``); the columns stay vertical and take what the string does
    not. The terrain is sampled every ``spacing_m`` with the clearance grown by half a step
    and is never taken above the path's own height (where the path is, it is clear). Every
    leg of the result is tested with ``legs_ok`` (the planner's exact leg test: clearance,
    zones, tubes, climb limit); the stretches of failing legs keep their old height in the
    next try, and after ``PROFILE_ATTEMPTS`` the path is returned unchanged. The result is
    returned only when it is shorter."""
    w = np.asarray(waypoints_m, dtype=float)
    heights = _roof_heights(geometry)
    i0 = 1 if ground_start else 0
    i1 = len(w) - 2 if ground_goal else len(w) - 1
    if heights is None or i1 - i0 < 1 or len(w) < 3:
        return w
    cruise = w[i0 : i1 + 1]
    seg = np.linalg.norm(np.diff(cruise[:, :2], axis=0), axis=1)
    if float(seg.min()) <= 1e-6:
        return w  # a vertical leg inside the cruise: not a profile over a plan view
    cum = np.r_[0.0, np.cumsum(seg)]
    total = float(cum[-1])
    s = np.unique(np.r_[np.linspace(0.0, total, int(total / spacing_m) + 2), cum])
    xy = np.stack([np.interp(s, cum, cruise[:, 0]), np.interp(s, cum, cruise[:, 1])], -1)
    z_old = np.interp(s, cum, cruise[:, 2])
    req = geometry.building_required_m
    reach = req + spacing_m / 2.0 + 0.05
    ip, ib, d = geometry.buildings.near_pairs(np.column_stack([xy, np.zeros(len(s))]), reach)
    terrain = np.full(len(s), float(altitude_lo_m))
    if ip.size:
        dh = np.maximum(d, 0.0)
        np.maximum.at(terrain, ip, heights[ib] + np.sqrt(np.maximum(reach * reach - dh * dh, 0.0)))
    # no climb steeper than the limit: the least terrain above it whose slopes keep it (a cone
    # of slope ``max_climb_tan`` under every sample, one cumulative maximum each way); the old
    # path keeps the limit above the terrain, so it stays above this one too
    up = np.maximum.accumulate(terrain + max_climb_tan * s) - max_climb_tan * s
    down = np.maximum.accumulate((terrain - max_climb_tan * s)[::-1])[::-1] + max_climb_tan * s
    terrain = np.minimum(np.maximum(up, down), z_old)
    z_start = (
        float(w[i0, 2]) if not ground_start or start_column_lo_m is None else start_column_lo_m
    )
    z_goal = float(w[i1, 2]) if not ground_goal or goal_column_lo_m is None else goal_column_lo_m
    old_m = polyline_length(w)
    for _ in range(PROFILE_ATTEMPTS):
        z = terrain.copy()
        z[0] = max(z[0], min(z_start, float(w[i0, 2])))
        z[-1] = max(z[-1], min(z_goal, float(w[i1, 2])))
        # lifted a little (no higher than the old path: the band), for the thinning below
        z[1:-1] = np.minimum(z[1:-1] + PROFILE_LIFT_M, np.maximum(z_old[1:-1], z[1:-1]))
        hull = _upper_hull(s, z)
        # the string's corners and the plan view's, thinned (the plan view's are kept)
        knots = np.unique(np.r_[cum, s[hull]])
        kz = np.interp(knots, s[hull], z[hull])
        keep = _thin_string(knots, kz, np.isin(knots, cum), PROFILE_LIFT_M)
        knots, kz = knots[keep], kz[keep]
        pts = np.column_stack(
            [np.interp(knots, cum, cruise[:, 0]), np.interp(knots, cum, cruise[:, 1]), kz]
        )
        new = np.concatenate([w[:i0], pts, w[i1 + 1 :]])
        at = np.r_[np.zeros(i0), knots, np.full(len(w) - 1 - i1, total)]  # each point's s
        keep = np.r_[True, np.linalg.norm(np.diff(new, axis=0), axis=1) > 1e-6]
        new, at = new[keep], at[keep]
        ok = legs_ok(new[:-1], new[1:])
        if bool(ok.all()):
            return new if polyline_length(new) < old_m - 1e-6 else w
        for k in np.flatnonzero(~ok):  # those stretches keep the old height next time
            near = (s >= at[k] - spacing_m) & (s <= at[k + 1] + spacing_m)
            terrain[near] = z_old[near]
    return w
