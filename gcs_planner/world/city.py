"""PURE seeded procedural city: street grid, blocks, building footprints with random heights.

(Spec type fixed here so the mission schema can build it; ``generate_city`` is implemented below.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_planner.world.model import Building

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CitySpec:
    """Parameters of a procedural city laid out from ``origin_m`` over ``size_m``."""

    size_m: tuple[float, float] = (1000.0, 1000.0)  # east, north extent
    origin_m: tuple[float, float] = (0.0, 0.0)  # south-west corner, ENU
    block_m: float = 80.0  # block edge length between streets
    street_m: float = 25.0  # street (canyon) width
    height_min_m: float = 15.0
    height_max_m: float = 90.0
    height_spread: float = (
        1.0  # 0 = all mid-height, 1 = uniform over [min, max], >1 = heavy tail of towers
    )
    density: float = 0.7  # fraction of lots built on
    lots_per_block: int = 2  # buildings per block edge (lots_per_block**2 lots per block)
    jitter: float = (
        0.15  # random shrink / offset of each footprint within its lot, fraction of lot size
    )
    keep_clear_m: tuple[
        tuple[float, float, float], ...
    ] = ()  # (east, north, radius): no buildings there
    seed: int = 0
    l_shape_fraction: float = 0.0  # share of buildings with one corner cut out (L-shaped polygons)


def _heights(u: FloatArray, spec: CitySpec) -> FloatArray:
    """Map uniform draws to heights: spread 0 -> all mid-height, 1 -> uniform, > 1 -> mostly low
    with a tail of towers (``u ** spread``)."""
    lo, hi = spec.height_min_m, spec.height_max_m
    s = spec.height_spread
    if s <= 1.0:
        return (lo + hi) / 2.0 + s * (u - 0.5) * (hi - lo)
    return lo + (hi - lo) * u**s


def generate_city(spec: CitySpec, rng: np.random.Generator) -> tuple[Building, ...]:
    """Axis-aligned rectangular buildings on a street grid (deterministic for a given ``rng``).

    Blocks of ``block_m`` sit between streets of ``street_m`` (the first street straddles the
    city's edge, half inside), each cut into ``lots_per_block**2`` lots. A lot is built with
    probability ``density``; its footprint is the lot with each side set back by a random
    fraction in ``[0.02, 0.02 + jitter]`` of the lot size (so neighbours never touch and the lots
    look shrunk and offset). Buildings reaching into a ``keep_clear_m`` disc are dropped.
    """
    pitch = spec.block_m + spec.street_m
    nbx = max(int(spec.size_m[0] // pitch), 1)
    nby = max(int(spec.size_m[1] // pitch), 1)
    k = max(int(spec.lots_per_block), 1)
    lot = spec.block_m / k
    # lot lower-left corners, one row per lot
    bx, by, lx, ly = np.meshgrid(
        np.arange(nbx), np.arange(nby), np.arange(k), np.arange(k), indexing="ij"
    )
    x0 = spec.origin_m[0] + spec.street_m / 2 + bx.ravel() * pitch + lx.ravel() * lot
    y0 = spec.origin_m[1] + spec.street_m / 2 + by.ravel() * pitch + ly.ravel() * lot
    n = x0.size
    built = rng.random(n) < spec.density
    setback = lot * (0.02 + spec.jitter * rng.random((n, 4)))  # west, east, south, north
    heights = _heights(rng.random(n), spec)
    west, east = x0 + setback[:, 0], x0 + lot - setback[:, 1]
    south, north = y0 + setback[:, 2], y0 + lot - setback[:, 3]
    ok = built & (east - west > 1.0) & (north - south > 1.0)
    for cx, cy, radius in spec.keep_clear_m:
        dx = np.maximum(np.maximum(west - cx, cx - east), 0.0)
        dy = np.maximum(np.maximum(south - cy, cy - north), 0.0)
        ok &= np.hypot(dx, dy) >= radius
    ell = rng.random(n) < spec.l_shape_fraction
    corner = rng.integers(0, 4, n)
    cut = rng.uniform(0.35, 0.6, (n, 2))
    out: list[Building] = []
    for i in np.flatnonzero(ok):
        fp = np.array(
            [[west[i], south[i]], [east[i], south[i]], [east[i], north[i]], [west[i], north[i]]]
        )
        if ell[i]:
            fp = _cut_corner(fp, int(corner[i]), float(cut[i, 0]), float(cut[i, 1]))
        out.append(Building(footprint_m=fp, height_m=float(heights[i]), name=f"b{len(out)}"))
    return tuple(out)


def _cut_corner(rect: FloatArray, k: int, fa: float, fb: float) -> FloatArray:
    """The CCW rectangle with the corner ``k`` replaced by a notch (an L-shaped hexagon): the
    notch spans ``fa`` of the edge towards the previous vertex and ``fb`` towards the next."""
    v, prev, nxt = rect[k], rect[k - 1], rect[(k + 1) % 4]
    a = v + fa * (prev - v)
    b = v + fb * (nxt - v)
    return np.concatenate([rect[:k], [a, a + fb * (nxt - v), b], rect[k + 1 :]])
