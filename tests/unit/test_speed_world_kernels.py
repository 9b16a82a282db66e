"""The compiled box-prism queries (``world.kernels``) give the numpy path's answers bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from city_worlds import small_city_world

from gcs_planner.world import query
from gcs_planner.world.query import PrismSet


def both(monkeypatch: pytest.MonkeyPatch, fn):  # type: ignore[no-untyped-def]
    fast = fn()
    monkeypatch.setattr(query, "USE_KERNELS", False)
    slow = fn()
    monkeypatch.setattr(query, "USE_KERNELS", True)
    return fast, slow


@pytest.mark.parametrize("inflate", [0.0, 5.0])
def test_box_queries_are_the_numpy_queries(monkeypatch: pytest.MonkeyPatch, inflate: float) -> None:
    world = small_city_world()
    ps = PrismSet.from_buildings(world.buildings)
    if inflate:
        ps = PrismSet(
            ps._kind[: ps.n].tolist(),
            ps._box[: ps.n],
            [None] * ps.n,
            np.zeros((ps.n, 3)),
            inflate_m=inflate,
        )
    assert ps._compiled  # the generated city's buildings are boxes
    rng = np.random.default_rng(3)
    # points all over the city and beyond it, inside buildings and above the roofs
    p = rng.uniform([-120.0, -120.0, -5.0], [520.0, 520.0, 90.0], (5000, 3))
    for radius in (0.0, 3.0, 12.0, 40.0):
        fast, slow = both(monkeypatch, lambda r=radius: ps.near_pairs(p, r))
        assert fast[0].size > 0 or radius == 0.0
        for a, b in zip(fast, slow, strict=True):
            np.testing.assert_array_equal(a, b)
    for cap in (0.0, 10.0, 300.0):
        fast, slow = both(monkeypatch, lambda c=cap: ps.signed_distance(p, c))
        np.testing.assert_array_equal(fast, slow)
        assert (fast < 0).any()  # some points are inside a building
    a, b = p[:300], p[300:600]
    fast, slow = both(monkeypatch, lambda: ps.segment_clearance(a, b, 20.0))
    np.testing.assert_array_equal(fast, slow)


def test_polygon_sets_keep_the_numpy_path() -> None:
    tri = PrismSet.from_polygons([np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])], [0.0], [20.0])
    assert not tri._compiled  # a triangle needs the exact polygon test
    d = tri.signed_distance(np.array([[6.0, 6.0, 5.0]]), 50.0)
    assert d[0] == pytest.approx(np.hypot(1.0, 1.0), abs=1e-9)  # beyond the hypotenuse


def test_near_buildings_below_the_height_cap_in_one_pass_is_the_filtered_query(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``WorldGeometry.near_buildings``: the fused kernel (height cap and pairs in one pass)
    gives the pairs of the cap's filter followed by ``near_pairs``, bit for bit."""
    from gcs_planner.planning.geometry import WorldGeometry

    geo = WorldGeometry.build(small_city_world(), building_required_m=8.0, no_fly_margin_m=5.0)
    assert geo.cap is not None and geo.buildings._compiled
    rng = np.random.default_rng(4)
    # most points above the roofs (the cap drops them), some beside and inside buildings, some
    # beyond the raster
    p = rng.uniform([-200.0, -200.0, -5.0], [600.0, 600.0, 150.0], (20000, 3))
    for radius in (3.0, 12.0, geo.cap.radius_m):
        fast = geo.near_buildings(p, radius)
        monkeypatch.setattr(PrismSet, "near_pairs_below", lambda self, *a, **k: None)
        slow = geo.near_buildings(p, radius)
        monkeypatch.undo()
        assert fast[0].size > 0
        kept = geo.cap.may_be_near(p, radius)
        assert 0 < kept.sum() < len(p)  # the cap drops points and keeps others
        for a, b in zip(fast, slow, strict=True):
            np.testing.assert_array_equal(a, b)
