"""vehicles_sim.fence geometry (inclusion/exclusion polygons and circles, altitude) and validation."""

from __future__ import annotations

import numpy as np

from vehicles_sim import items as it
from vehicles_sim.fence import BREACH_BOUNDARY, BREACH_MAXALT, BREACH_NONE, Fence, validate_fence
from vehicles_sim.geo import GeoOrigin, enu_to_lla

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)


def vertex(seq: int, cmd: int, e: float, n: float, count: int) -> it.MissionItem:
    lat, lon, _ = enu_to_lla([e, n, 0.0], ORIGIN)
    return it.MissionItem(
        seq, 5, cmd, param1=count, x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), mission_type=1
    )


def circle(seq: int, cmd: int, e: float, n: float, r: float) -> it.MissionItem:
    lat, lon, _ = enu_to_lla([e, n, 0.0], ORIGIN)
    return it.MissionItem(
        seq, 5, cmd, param1=r, x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), mission_type=1
    )


def square(start: int, cmd: int, e0: float, n0: float, half: float) -> list[it.MissionItem]:
    pts = [
        (e0 - half, n0 - half),
        (e0 + half, n0 - half),
        (e0 + half, n0 + half),
        (e0 - half, n0 + half),
    ]
    return [vertex(start + i, cmd, e, n, 4) for i, (e, n) in enumerate(pts)]


def test_inclusion_exclusion_polygons_and_circles() -> None:
    items = (
        square(0, it.FENCE_POLYGON_INCLUSION, 0, 0, 200)
        + square(4, it.FENCE_POLYGON_EXCLUSION, 100, 100, 30)
        + [
            circle(8, it.FENCE_CIRCLE_EXCLUSION, -100, -100, 20),
            circle(9, it.FENCE_CIRCLE_INCLUSION, 0, 0, 250),
        ]
    )
    assert validate_fence(items) is None
    fence = Fence.from_items(items, ORIGIN)
    assert not fence.empty
    check = lambda e, n, u=10.0: fence.check(np.array([e, n, u]), 0.0, 50.0)  # noqa: E731
    assert check(0, 0) == BREACH_NONE
    assert check(100, 100) == BREACH_BOUNDARY  # inside the exclusion square
    assert check(-100, -95) == BREACH_BOUNDARY  # inside the exclusion circle
    assert check(210, 0) == BREACH_BOUNDARY  # outside the inclusion square
    assert check(0, 0, 60) == BREACH_MAXALT
    assert check(-100, -60) == BREACH_NONE


def test_invalid_fences_are_refused() -> None:
    assert validate_fence([vertex(0, 5001, 0, 0, 2), vertex(1, 5001, 10, 0, 2)]) is not None
    bowtie = [
        vertex(i, 5001, e, n, 4) for i, (e, n) in enumerate([(0, 0), (10, 10), (10, 0), (0, 10)])
    ]
    assert "intersects" in (validate_fence(bowtie) or "")
    short_run = square(0, 5001, 0, 0, 10)[:3]  # says 4 vertices, has 3
    assert validate_fence(short_run) is not None
    assert validate_fence([circle(0, 5003, 0, 0, 0.0)]) is not None
