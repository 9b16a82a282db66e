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

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.separation import segment_distances

FloatArray = NDArray[np.float64]
Margins = Callable[[FloatArray, FloatArray], FloatArray]


def tube_margins(tubes: Sequence[FloatArray], radius_m: float) -> Margins | None:
    """Leg margins (M,) against other vehicles' paths kept ``radius_m`` away (None: no tubes)."""
    segs = [(np.asarray(t[:-1], float), np.asarray(t[1:], float)) for t in tubes if len(t) >= 2]
    if not segs:
        return None
    qa = np.concatenate([a for a, _ in segs])
    qb = np.concatenate([b for _, b in segs])

    def margins(a: FloatArray, b: FloatArray) -> FloatArray:
        d = segment_distances(a[:, None], b[:, None], qa[None], qb[None])
        return np.asarray(d.min(axis=1) - radius_m, dtype=float)

    return margins


def _candidates(i: int, n: int, count: int) -> NDArray[np.int64]:
    near = np.arange(i + 1, min(i + 5, n))
    far = np.unique(np.round(np.geomspace(1, n - 1 - i, count)).astype(np.int64) + i)
    lin = np.unique(np.linspace(i + 1, n - 1, count).astype(np.int64))
    c = np.unique(np.concatenate([near, far, lin]))
    return c[(c > i) & (c < n)]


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
        m = _margins(geometry, extra, s[i], s[cand])
        ok = m >= -tolerance_m
        if not ok.any():
            # the curve itself is too close here: take the longest chord that is no worse than
            # the next sample step (instead of crawling sample by sample)
            ok = m >= min(float(m[0]), -tolerance_m) - 0.01
        if not ok.any():
            i += 1
            chosen.append(i)
            continue
        k = int(np.flatnonzero(ok)[-1])
        j = int(cand[k])
        if k + 1 < len(cand) and cand[k + 1] > j + 1:  # refine between the last good and next bad
            fine = np.arange(j + 1, int(cand[k + 1]))
            if len(fine) > candidates:
                fine = np.unique(
                    np.linspace(j + 1, int(cand[k + 1]) - 1, candidates).astype(np.int64)
                )
            okf = _margins(geometry, extra, s[i], s[fine]) >= -tolerance_m
            if okf.any():
                j = int(fine[np.flatnonzero(okf)[-1]])
        chosen.append(j)
        i = j
    return np.array(chosen, dtype=np.int64)


def _margins(
    geometry: WorldGeometry, extra: Margins | None, a: FloatArray, b: FloatArray
) -> FloatArray:
    aa = np.repeat(a[None], len(b), axis=0)
    m = geometry.leg_margins(aa, b)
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
) -> FloatArray:
    """Waypoints (K, 3): the start (on the ground if it was), the chosen spline samples (the
    first is the takeoff top), and the goal (after the vertical descent if it is on the ground)."""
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
    w = np.asarray(waypoints_m, dtype=float)
    return float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum()) if len(w) > 1 else 0.0
