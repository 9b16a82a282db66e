"""PURE a vehicle that holds in the air is an obstacle: which flying vehicles must yield to it.

The team's separation is planned in space and time (the 4D rule lets two paths cross when the
vehicles pass the crossing at different times). A vehicle that stops in the air (a refused
resume, a failed replan, an operator's hold) breaks that timing: it stays where it stopped,
possibly on another vehicle's path, for as long as it holds. :func:`obstructions` finds every
vehicle flying its mission whose path over the next ``look_s`` seconds (plus the distance it
needs to stop) comes within ``separation_m`` of a vehicle holding in the air; such a vehicle
must hold before it gets there, and may go on only once the way is clear again
(:func:`clear_of_held`). Positions and paths are ENU metres; times are the vehicles' own.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning.separation import path_distance

FloatArray = NDArray[np.float64]

LOOK_S = 15.0  # how far ahead (seconds of flight at its speed) a flying vehicle's path is tested


@dataclass(frozen=True)
class Flying:
    """A vehicle flying its mission: its remaining path (from where it is) and its speed."""

    path_m: FloatArray  # (K, 3), the first row where it is now
    speed_mps: float
    brake_mps2: float  # the deceleration it stops with


@dataclass(frozen=True)
class Obstruction:
    flying: int  # the sysid that must yield
    held: int  # the sysid holding in its way
    distance_m: float  # closest approach of the flying one's path ahead to the held one


def ahead(path_m: FloatArray, length_m: float) -> FloatArray:
    """The first ``length_m`` metres of a polyline (at least its first point)."""
    w = np.asarray(path_m, dtype=float).reshape(-1, 3)
    if len(w) < 2 or length_m <= 0.0:
        return w[:1]
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if length_m >= cum[-1]:
        return w
    k = int(np.searchsorted(cum, length_m, side="right"))  # cum[k-1] <= length < cum[k]
    u = (length_m - cum[k - 1]) / max(seg[k - 1], 1e-12)
    return np.vstack([w[:k], w[k - 1] + u * (w[k] - w[k - 1])])


def reach_m(f: Flying, look_s: float = LOOK_S) -> float:
    """How far along its path a flying vehicle is tested: ``look_s`` of flight and its stop."""
    v = max(f.speed_mps, 0.0)
    return v * look_s + v * v / (2.0 * max(f.brake_mps2, 0.1))


def obstructions(
    held_m: Mapping[int, FloatArray],
    flying: Mapping[int, Flying],
    separation_m: float,
    look_s: float = LOOK_S,
) -> list[Obstruction]:
    """Every (flying, held) pair where the flying vehicle's path ahead passes within
    ``separation_m`` of where the held one is (the nearest held vehicle per flying one)."""
    out = []
    for s, f in sorted(flying.items()):
        path = ahead(f.path_m, reach_m(f, look_s))
        worst: Obstruction | None = None
        for h, p in sorted(held_m.items()):
            if h == s:
                continue
            d = path_distance(path, np.asarray(p, dtype=float).reshape(1, 3))
            if d < separation_m and (worst is None or d < worst.distance_m):
                worst = Obstruction(s, h, d)
        if worst is not None:
            out.append(worst)
    return out


def clear_of_held(
    path_m: FloatArray, held_m: Mapping[int, FloatArray], separation_m: float, reach: float
) -> bool:
    """True when the first ``reach`` metres of ``path_m`` keep ``separation_m`` from every
    vehicle holding in the air (the yielding vehicle may go on)."""
    path = ahead(path_m, reach)
    return all(
        path_distance(path, np.asarray(p, dtype=float).reshape(1, 3)) >= separation_m
        for p in held_m.values()
    )
