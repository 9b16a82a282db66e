"""Procedural city (world.city.generate_city): determinism, streets, keep-clear discs, heights."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from gcs_planner.world.city import CitySpec, generate_city


def _boxes(city) -> np.ndarray:
    return np.array([[*b.footprint_m.min(axis=0), *b.footprint_m.max(axis=0)] for b in city])


def test_same_seed_same_city_other_seed_other_city():
    spec = CitySpec(size_m=(800, 600))
    a = generate_city(spec, np.random.default_rng(5))
    b = generate_city(spec, np.random.default_rng(5))
    c = generate_city(spec, np.random.default_rng(6))
    assert len(a) == len(b) > 20
    assert all(
        np.array_equal(x.footprint_m, y.footprint_m) and x.height_m == y.height_m
        for x, y in zip(a, b, strict=True)
    )
    assert len(a) != len(c) or any(x.height_m != y.height_m for x, y in zip(a, c, strict=False))


def test_streets_are_free_and_buildings_stay_inside():
    spec = CitySpec(
        size_m=(1000, 1000),
        origin_m=(-200.0, 50.0),
        block_m=80,
        street_m=25,
        jitter=0.3,
        density=1.0,
    )
    boxes = _boxes(generate_city(spec, np.random.default_rng(1)))
    pitch = spec.block_m + spec.street_m
    for axis, origin in ((0, spec.origin_m[0]), (1, spec.origin_m[1])):
        lo = (boxes[:, axis] - origin - spec.street_m / 2) % pitch
        hi = (boxes[:, axis + 2] - origin - spec.street_m / 2) % pitch
        assert np.all(lo <= spec.block_m) and np.all(hi <= spec.block_m)  # never in a street
        # same block on both sides: the footprint does not straddle a street
        assert np.all(
            np.floor((boxes[:, axis] - origin) / pitch)
            == np.floor((boxes[:, axis + 2] - origin) / pitch)
        )
    assert boxes[:, 0].min() >= -200 and boxes[:, 2].max() <= 800
    assert boxes[:, 1].min() >= 50 and boxes[:, 3].max() <= 1050
    polys = [shapely.box(*b) for b in boxes]
    tree = shapely.STRtree(polys)
    left, right = tree.query(polys, predicate="intersects")
    assert np.all(left == right)  # no two buildings touch


def test_keep_clear_discs_are_respected():
    pads = ((0.0, 0.0, 60.0), (500.0, 500.0, 45.0), (333.0, 700.0, 30.0))
    spec = CitySpec(size_m=(1000, 1000), density=1.0, keep_clear_m=pads)
    city = generate_city(spec, np.random.default_rng(2))
    full = generate_city(CitySpec(size_m=(1000, 1000), density=1.0), np.random.default_rng(2))
    assert len(city) < len(full)
    for cx, cy, r in pads:
        d = [shapely.Point(cx, cy).distance(shapely.Polygon(b.footprint_m)) for b in city]
        assert min(d) >= r


@pytest.mark.parametrize("spread", [0.0, 0.5, 1.0, 3.0])
def test_heights_within_range_and_shaped(spread):
    spec = CitySpec(size_m=(2000, 2000), height_min_m=20, height_max_m=100, height_spread=spread)
    h = np.array([b.height_m for b in generate_city(spec, np.random.default_rng(3))])
    assert h.min() >= 20 and h.max() <= 100
    if spread == 0.0:
        np.testing.assert_allclose(h, 60.0)
    if spread == 3.0:
        assert np.median(h) < 40 and h.max() > 90  # mostly low, a few towers


def test_paper_scale_city_has_thousands_of_ccw_rectangles():
    city = generate_city(CitySpec(size_m=(5000, 5000)), np.random.default_rng(0))
    assert 3000 < len(city) < 10000
    fp = np.stack([b.footprint_m for b in city])
    x, y = fp[..., 0], fp[..., 1]
    area2 = np.sum(x * np.roll(y, -1, axis=1) - y * np.roll(x, -1, axis=1), axis=1)
    assert np.all(area2 > 0)  # counter-clockwise, as world.model requires
    density = len(city) / (CitySpec().lots_per_block ** 2 * (5000 // 105) ** 2)
    assert 0.6 < density < 0.8


def test_l_shapes_are_valid_ccw_and_inside_their_lot():
    spec = CitySpec(size_m=(800, 800), l_shape_fraction=0.5)
    city = generate_city(spec, np.random.default_rng(8))
    plain = generate_city(CitySpec(size_m=(800, 800)), np.random.default_rng(8))
    ells = [b for b in city if len(b.footprint_m) == 6]
    assert 0.3 * len(city) < len(ells) < 0.7 * len(city)
    assert len(city) == len(plain)  # same lots built: the notch never removes a building
    for b, p in zip(city, plain, strict=True):
        poly = shapely.Polygon(b.footprint_m)
        assert poly.is_valid and poly.exterior.is_ccw
        assert shapely.Polygon(p.footprint_m).contains(poly.buffer(-1e-9))
        if len(b.footprint_m) == 6:
            ratio = poly.area / shapely.Polygon(p.footprint_m).area
            assert 1 - 0.6 * 0.6 <= ratio <= 1 - 0.35 * 0.35
