"""Where a vehicle rejoins a path: never behind it (pure).

A mission uploaded late (a replan that took seconds, a resync after a link loss) must not begin
where the plan assumed the vehicle would be: it may be past that point, and a vehicle sent back
to it turns back along its own track. :func:`rejoin` finds where the vehicle is along the path
(the closest point of its legs; on near-ties the earliest, so no planned part is skipped) and
returns the path from there: the vehicle's position, then every later vertex. The connecting leg
(position to the first of those vertices) is the one the planner never saw; the daemon checks it
(``world.legs_clear``) before it uploads.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
TIE_M = 1.0  # legs this much farther than the closest still count as "as close" (earliest wins)


def rejoin(path_m: FloatArray, position_m: FloatArray) -> tuple[FloatArray, int]:
    """(position + the vertices of ``path_m`` after the point closest to it, index in ``path_m``
    of the first vertex kept). ``path_m`` (K >= 2, 3); the kept vertices are at least one."""
    path = np.asarray(path_m, dtype=float)
    p = np.asarray(position_m, dtype=float)
    a, b = path[:-1], path[1:]
    d = b - a
    n2 = np.einsum("ij,ij->i", d, d)
    t = np.where(n2 > 1e-12, np.einsum("ij,ij->i", p - a, d) / np.maximum(n2, 1e-12), 1.0)
    t = np.clip(t, 0.0, 1.0)
    dist = np.linalg.norm(a + d * t[:, None] - p, axis=1)
    close = np.flatnonzero(dist <= dist.min() + TIE_M)
    leg = int(close[0])
    first = leg + 1
    if first < len(path) - 1 and float(np.linalg.norm(path[first] - p)) < 0.5:
        first += 1  # already at that vertex: the next one is where it goes
    return np.vstack([p[None, :], path[first:]]), first
