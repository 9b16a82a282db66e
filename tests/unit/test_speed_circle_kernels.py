"""Circle prisms (circular no-fly and wind zones) take the compiled queries (``world.kernels``)
and get the numpy path's answers bit for bit: the bounding box first, the exact circle only
where the box is below the query's threshold, as ``PrismSet._pair_sd`` does."""

from __future__ import annotations

import numpy as np
import pytest
from city_worlds import small_city_world

from gcs_planner.world import query
from gcs_planner.world.model import NoFlyZone, WindZone
from gcs_planner.world.query import KIND_CIRCLE, PrismSet


def both(monkeypatch: pytest.MonkeyPatch, fn):  # type: ignore[no-untyped-def]
    fast = fn()
    monkeypatch.setattr(query, "USE_KERNELS", False)
    slow = fn()
    monkeypatch.setattr(query, "USE_KERNELS", True)
    return fast, slow


def _zones(inflate: float) -> PrismSet:
    zs = [
        NoFlyZone(name="a", center_m=np.array([200.0, 180.0]), radius_m=60.0, floor_m=0.0,
                  ceiling_m=120.0),
        NoFlyZone(name="b", center_m=np.array([330.0, 300.0]), radius_m=25.0, floor_m=30.0,
                  ceiling_m=70.0),
        NoFlyZone(name="c", center_m=np.array([-40.0, 420.0]), radius_m=250.0, floor_m=0.0,
                  ceiling_m=500.0),
    ]  # fmt: skip
    return PrismSet.from_no_fly_zones(zs, inflate_m=inflate)


def _wind() -> PrismSet:
    return PrismSet.from_wind_zones(
        [
            WindZone(center_m=np.array([100.0, 100.0]), radius_m=40.0, safety_m=60.0),
            WindZone(center_m=np.array([260.0, 90.0]), radius_m=15.0, safety_m=20.0,
                     floor_m=10.0, ceiling_m=60.0),
        ]
    )  # fmt: skip


def _mixed() -> PrismSet:
    """The small city's boxes with circles among them (one set: both kinds in a grid row)."""
    ps = PrismSet.from_buildings(small_city_world().buildings)
    rng = np.random.default_rng(7)
    m = 40
    c = np.column_stack([rng.uniform(0, 400, (m, 2)), rng.uniform(3.0, 30.0, m)])
    box = np.column_stack([c[:, 0], c[:, 1], c[:, 2], c[:, 2], np.zeros(m),
                           rng.uniform(10, 90, m)])  # fmt: skip
    kinds = [*ps._kind[: ps.n].tolist(), *[KIND_CIRCLE] * m]
    circles = np.concatenate([np.zeros((ps.n, 3)), c])
    return PrismSet(kinds, np.concatenate([ps._box[: ps.n], box]), [None] * (ps.n + m), circles)


SETS = {
    "zones": lambda: _zones(0.0),
    "zones-inflated": lambda: _zones(10.0),
    "wind": _wind,
    "mixed": _mixed,
}


@pytest.mark.parametrize("name", sorted(SETS))
def test_circle_queries_are_the_numpy_queries(monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    ps = SETS[name]()
    assert ps._compiled and ps._needs_refine  # circles: compiled, refined past the box
    rng = np.random.default_rng(11)
    # inside, on and around the circles, their boxes' corners, above and below the slabs
    p = rng.uniform([-320.0, -150.0, -20.0], [560.0, 700.0, 560.0], (6000, 3))
    for radius in (0.0, 3.0, 12.0, 40.0, 300.0):
        fast, slow = both(monkeypatch, lambda r=radius: ps.near_pairs(p, r))
        for a, b in zip(fast, slow, strict=True):
            np.testing.assert_array_equal(a, b)
    for cap in (0.0, 1.0, 10.0, 300.0, 1000.0):
        fast, slow = both(monkeypatch, lambda c=cap: ps.signed_distance(p, c))
        np.testing.assert_array_equal(fast, slow)
        assert (fast < 0).any()  # some points are inside a prism


@pytest.mark.parametrize("name", sorted(SETS))
def test_circle_segment_clearance_is_the_numpy_branch_and_bound(
    monkeypatch: pytest.MonkeyPatch, name: str
) -> None:
    ps = SETS[name]()
    rng = np.random.default_rng(13)
    a = rng.uniform([-320.0, -150.0, 0.0], [560.0, 700.0, 200.0], (500, 3))
    # long legs across the zones and short chords beside them
    b = np.where(
        (np.arange(500) % 2 == 0)[:, None],
        rng.uniform([-320.0, -150.0, 0.0], [560.0, 700.0, 200.0], (500, 3)),
        a + rng.normal(0.0, 6.0, (500, 3)),
    )
    for cap in (0.0, 1.0, 1.5, 11.0, 60.0, 1000.0):  # one ring and two (and more: numpy)
        fast, slow = both(monkeypatch, lambda c=cap: ps.segment_clearance(a, b, c))
        np.testing.assert_array_equal(fast, slow)
        assert (fast < cap).any()
        for settle in (-0.2, 1e-6, 0.5):
            fast, slow = both(
                monkeypatch, lambda c=cap, s=settle: ps.segment_clearance(a, b, c, settle_m=s)
            )
            np.testing.assert_array_equal(fast, slow)
        fast, slow = both(
            monkeypatch, lambda c=cap: ps.segment_clearance(a, b, c, stop_below=(0.5, 0.25))
        )
        np.testing.assert_array_equal(fast, slow)


def test_polygon_zones_keep_the_numpy_path() -> None:
    z = NoFlyZone(
        name="tri", polygon_m=np.array([[0.0, 0.0], [50.0, 0.0], [0.0, 50.0]]), floor_m=0.0,
        ceiling_m=100.0,
    )  # fmt: skip
    ps = PrismSet.from_no_fly_zones([z], inflate_m=5.0)
    assert not ps._compiled


@pytest.mark.parametrize("inflate", [0.0, 10.0])
def test_segments_beside_a_zone_skip_no_nearer_sample(
    monkeypatch: pytest.MonkeyPatch, inflate: float
) -> None:
    """Legs passing a zone at about the query's reach: those the plan-view bound proves far
    read ``cap`` without sampling, the others are sampled; every value is the numpy one."""
    zone = NoFlyZone(name="a", center_m=np.array([200.0, 180.0]), radius_m=60.0, ceiling_m=120.0)
    ps = PrismSet.from_no_fly_zones([zone], inflate_m=inflate)
    for cap in (1.0, 11.0):
        step = min(max(cap, 2.0), 50.0)
        reach = 60.0 + inflate + cap + step
        offsets = np.array([-3.0, -0.5, -0.01, 0.0, 0.005, 0.02, 0.5, 3.0, 40.0])
        y = 180.0 + reach + offsets
        # level legs tangent to the grown circle (its top), and slanted ones through the zone
        a = np.column_stack([np.full_like(y, -100.0), y, np.full_like(y, 50.0)])
        b = np.column_stack([np.full_like(y, 500.0), y, np.full_like(y, 60.0)])
        a2 = a + [0.0, -reach - 5.0, 0.0]
        aa, bb = np.concatenate([a, a2]), np.concatenate([b, b])
        fast, slow = both(monkeypatch, lambda c=cap, p=aa, q=bb: ps.segment_clearance(p, q, c))
        np.testing.assert_array_equal(fast, slow)
        assert (fast[: len(y)][offsets > 0.02] == cap).all()
        assert (fast < cap).any()
