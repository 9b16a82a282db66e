"""PURE seeded procedural city: street grid, blocks, building footprints with random heights.

(Spec type fixed here so the mission schema can build it; ``generate_city`` is implemented below.)
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CitySpec:
    """Parameters of a procedural city laid out from ``origin_m`` over ``size_m``."""

    size_m: tuple[float, float] = (1000.0, 1000.0)  # east, north extent
    origin_m: tuple[float, float] = (0.0, 0.0)  # south-west corner, ENU
    block_m: float = 80.0  # block edge length between streets
    street_m: float = 25.0  # street (canyon) width
    height_min_m: float = 15.0
    height_max_m: float = 90.0
    height_spread: float = 1.0  # 0 = all mid-height, 1 = uniform over [min, max], >1 = heavy tail of towers
    density: float = 0.7  # fraction of lots built on
    lots_per_block: int = 2  # buildings per block edge (lots_per_block**2 lots per block)
    jitter: float = 0.15  # random shrink / offset of each footprint within its lot, fraction of lot size
    keep_clear_m: tuple[tuple[float, float, float], ...] = ()  # (east, north, radius): no buildings there
    seed: int = 0
