"""Indexed prism distance queries (world.query) against a brute-force shapely reference."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs_planner.world.city import CitySpec, generate_city
from gcs_planner.world.model import Building, NoFlyZone, WindZone
from gcs_planner.world.query import PrismSet


def reference_sd(points: np.ndarray, polys: list, floors, ceilings, inflate=0.0) -> np.ndarray:
    """(N, n) signed distances, one prism at a time, with shapely doing the 2D geometry."""
    out = np.empty((len(points), len(polys)))
    pts = shapely.points(points[:, :2])
    for j, poly in enumerate(polys):
        d = shapely.distance(poly.exterior, pts)
        dh = np.where(shapely.contains(poly, pts), -d, d)
        dv = np.maximum(floors[j] - points[:, 2], points[:, 2] - ceilings[j])
        outside = np.hypot(np.maximum(dh, 0), np.maximum(dv, 0))
        out[:, j] = np.where((dh < 0) & (dv < 0), np.maximum(dh, dv), outside) - inflate
    return out


def random_polygon(draw, cx: float, cy: float) -> np.ndarray:
    kind = draw(st.sampled_from(["rect", "rotated", "star", "ell"]))
    w = draw(st.floats(2.0, 40.0))
    h = draw(st.floats(0.3, 40.0))  # includes thin walls
    if kind == "rect":
        return np.array([[cx, cy], [cx + w, cy], [cx + w, cy + h], [cx, cy + h]])
    if kind == "rotated":
        a = draw(st.floats(0.0, np.pi))
        base = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        return base @ rot.T + [cx, cy]
    if kind == "ell":
        return np.array([[0, 0], [w, 0], [w, h / 2], [w / 3, h / 2], [w / 3, h], [0, h]]) + [cx, cy]
    n = draw(st.integers(5, 9))
    ang = np.sort(
        np.array(draw(st.lists(st.floats(0, 2 * np.pi), min_size=n, max_size=n, unique=True)))
    )
    rad = np.array(draw(st.lists(st.floats(3.0, 25.0), min_size=n, max_size=n)))
    return np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], axis=-1)


@st.composite
def worlds(draw):
    n = draw(st.integers(1, 12))
    polys, floors, ceilings = [], [], []
    for _ in range(n):
        cx, cy = draw(st.floats(-80, 80)), draw(st.floats(-80, 80))
        p = random_polygon(draw, cx, cy)
        if not shapely.Polygon(p).is_valid:
            p = np.array([[cx, cy], [cx + 5, cy], [cx + 5, cy + 5], [cx, cy + 5]])
        polys.append(p)
        floors.append(draw(st.sampled_from([0.0, 0.0, 5.0])))
        ceilings.append(floors[-1] + draw(st.floats(1.0, 60.0)))
    seed = draw(st.integers(0, 2**31))
    return polys, np.array(floors), np.array(ceilings), seed


def probe_points(polys, ceilings, rng, n=300) -> np.ndarray:
    """Uniform points plus points just inside/outside corners and just above roofs."""
    uni = np.column_stack([rng.uniform(-120, 130, (n, 2)), rng.uniform(-5, 80, n)])
    extra = []
    for p, c in zip(polys, ceilings, strict=True):
        v = p[rng.integers(len(p), size=6)] + rng.normal(0, 0.7, (6, 2))
        z = np.r_[rng.uniform(0, c, 3), c + rng.uniform(-0.5, 3.0, 3)]
        extra.append(np.column_stack([v, z]))
        centroid = np.asarray(shapely.Polygon(p).representative_point().coords[0])
        extra.append(np.array([[*centroid, c / 2], [*centroid, c + 1.0]]))
    return np.concatenate([uni, *extra])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    worlds(), st.floats(0.5, 30.0), st.sampled_from([0.0, 0.0, 2.5]), st.sampled_from([None, 7.0])
)
def test_signed_distance_and_pairs_match_brute_force(world, radius, inflate, cell):
    polys, floors, ceilings, seed = world
    rng = np.random.default_rng(seed)
    ps = PrismSet.from_polygons(polys, floors, ceilings, inflate_m=inflate, cell_m=cell)
    pts = probe_points(polys, ceilings, rng)
    ref = reference_sd(pts, [shapely.Polygon(p) for p in polys], floors, ceilings, inflate)
    got = ps.signed_distance(pts, radius)
    np.testing.assert_allclose(got, np.minimum(ref.min(axis=1), radius), atol=1e-7)
    np.testing.assert_allclose(ps.penetration(pts), np.maximum(-ref.min(axis=1), 0), atol=1e-7)
    i, k, d = ps.near_pairs(pts, radius)
    ri, rk = np.nonzero(ref < radius)
    assert sorted(zip(i.tolist(), k.tolist(), strict=True)) == sorted(
        zip(ri.tolist(), rk.tolist(), strict=True)
    )
    np.testing.assert_allclose(d, ref[i, k], atol=1e-7)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31), st.floats(1.0, 25.0))
def test_circles_and_no_fly_zones_match_brute_force(seed, radius):
    rng = np.random.default_rng(seed)
    zones = []
    for j in range(int(rng.integers(1, 6))):
        floor = float(rng.choice([0.0, 20.0]))
        ceiling = float(rng.choice([40.0, np.inf]))
        if rng.random() < 0.5:
            zones.append(
                NoFlyZone(
                    f"c{j}",
                    center_m=rng.uniform(-60, 60, 2),
                    radius_m=float(rng.uniform(2, 30)),
                    floor_m=floor,
                    ceiling_m=ceiling,
                )
            )
        else:
            c = rng.uniform(-60, 60, 2)
            tri = c + np.array([[0, 0], [30, 5], [8, 25]]) * rng.uniform(0.3, 1.0)
            zones.append(NoFlyZone(f"p{j}", polygon_m=tri, floor_m=floor, ceiling_m=ceiling))
    ps = PrismSet.from_no_fly_zones(zones)
    polys = [
        shapely.Polygon(z.polygon_m)
        if z.polygon_m is not None
        else shapely.Point(z.center_m).buffer(z.radius_m, quad_segs=256)
        for z in zones
    ]
    pts = np.column_stack([rng.uniform(-100, 100, (400, 2)), rng.uniform(0, 80, 400)])
    ref = reference_sd(pts, polys, [z.floor_m for z in zones], [z.ceiling_m for z in zones])
    np.testing.assert_allclose(
        ps.signed_distance(pts, radius), np.minimum(ref.min(1), radius), atol=2e-3
    )  # the shapely circle is a 1024-gon


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31), st.floats(0.5, 25.0), st.floats(0.0, 6.0))
def test_a_point_not_within_a_zone_box_is_farther_than_the_distance(seed, dist, inflate):
    """``may_be_within`` False proves the signed distance exceeds the distance: the corridor grid
    queries only the cells it leaves True."""
    rng = np.random.default_rng(seed)
    zones = [
        NoFlyZone(
            f"c{j}",
            center_m=rng.uniform(-60, 60, 2),
            radius_m=float(rng.uniform(2, 30)),
            floor_m=float(rng.choice([0.0, 20.0])),
            ceiling_m=float(rng.choice([40.0, np.inf])),
        )
        for j in range(int(rng.integers(1, 4)))
    ]
    ps = PrismSet.from_no_fly_zones(zones, inflate_m=inflate)
    pts = np.column_stack([rng.uniform(-120, 120, (600, 2)), rng.uniform(0, 80, 600)])
    # and each zone's centre at 30 m (inside it): both kinds of point are always there
    pts = np.vstack([pts, [[*z.center_m, 30.0] for z in zones]])
    far = ~ps.may_be_within(pts, dist)
    assert far.any() and (~far).any()
    assert (ps.signed_distance(pts[far], dist + 1.0) > dist).all()


def test_wind_zones_are_exact_circles():
    ps = PrismSet.from_wind_zones([WindZone(np.array([10.0, 0.0]), 5.0, 30.0, ceiling_m=50.0)])
    pts = np.array([[20.0, 0.0, 10.0], [10.0, 3.0, 10.0], [10.0, 0.0, 60.0], [18.0, 0.0, 54.0]])
    np.testing.assert_allclose(ps.signed_distance(pts, 100.0), [5.0, -2.0, 10.0, 5.0])


def test_path_obstacle_distances_is_per_path_minimum():
    rng = np.random.default_rng(3)
    city = generate_city(CitySpec(size_m=(600, 600)), rng)
    ps = PrismSet.from_buildings(city)
    paths = np.cumsum(rng.normal(0, 4, (7, 60, 3)), axis=1) + [300, 300, 40]
    paths[..., 2] = np.clip(paths[..., 2], 0, 120)
    pi, ki, dmin = ps.path_obstacle_distances(paths, 12.0)
    polys = [shapely.Polygon(b.footprint_m) for b in city]
    ref = (
        reference_sd(paths.reshape(-1, 3), polys, np.zeros(len(city)), [b.height_m for b in city])
        .reshape(7, 60, -1)
        .min(axis=1)
    )
    rp, rk = np.nonzero(ref < 12.0)
    assert list(zip(pi.tolist(), ki.tolist(), strict=True)) == list(
        zip(rp.tolist(), rk.tolist(), strict=True)
    )
    np.testing.assert_allclose(dmin, ref[rp, rk], atol=1e-9)
    assert len(pi) > 5  # the walks do pass near buildings


def _dense_truth(ps: PrismSet, a, b, cap, n=8001):
    t = np.linspace(0, 1, n)[:, None, None]
    return ps.signed_distance(a[None] + t * (b - a)[None], cap).min(axis=0)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(worlds(), st.floats(0.0, 15.0))
def test_segment_clearance_is_conservative(world, cap):
    polys, floors, ceilings, seed = world
    rng = np.random.default_rng(seed)
    ps = PrismSet.from_polygons(polys, floors, ceilings)
    a = np.column_stack([rng.uniform(-120, 120, (20, 2)), rng.uniform(0, 70, 20)])
    b = np.column_stack([rng.uniform(-120, 120, (20, 2)), rng.uniform(0, 70, 20)])
    got = ps.segment_clearance(a, b, cap)
    truth = _dense_truth(ps, a, b, cap)
    assert np.all(got <= truth + 0.05)
    assert np.all(got >= truth - 0.05)  # and not uselessly pessimistic: it is a sampled value


def test_segment_clearance_catches_a_thin_wall_between_samples():
    wall = Building(np.array([[50.0, -100.0], [50.2, -100.0], [50.2, 100.0], [50.0, 100.0]]), 30.0)
    ps = PrismSet.from_buildings([wall])
    a, b = np.array([[0.0, 0.0, 10.0]]), np.array([[100.0, 0.0, 10.0]])
    assert ps.segment_clearance(a, b, 5.0)[0] <= -0.1 + 0.05
    # the end points alone see 50 m of clearance
    assert ps.signed_distance(np.r_[a, b], 100.0).min() == pytest.approx(49.8)
    assert ps.polyline_penetration(np.r_[a, b]) == pytest.approx(0.1, abs=0.05)
    above = ps.segment_clearance(a + [0, 0, 25], b + [0, 0, 25], 10.0)
    assert above[0] == pytest.approx(5.0, abs=0.05)


def test_empty_set_reads_far():
    ps = PrismSet.from_buildings([])
    assert ps.n == 0
    np.testing.assert_array_equal(ps.signed_distance(np.zeros((4, 3)), 9.0), 9.0)
    assert ps.near_pairs(np.zeros((4, 3)), 9.0)[0].size == 0
    assert ps.path_obstacle_distances(np.zeros((2, 3, 3)), 9.0)[0].size == 0
    np.testing.assert_array_equal(ps.segment_clearance(np.zeros((1, 3)), np.ones((1, 3)), 4.0), 4.0)


def test_large_radius_and_detailed_footprints():
    rng = np.random.default_rng(11)
    city = list(generate_city(CitySpec(size_m=(700, 700)), rng))
    disc = NoFlyZone("d", center_m=np.array([350.0, 350]), radius_m=30.0).outline_m(200)
    city.append(Building(disc, 70.0))  # one 200-vertex footprint among rectangles
    ps = PrismSet.from_buildings(city, cell_m=None)
    pts = np.column_stack([rng.uniform(-300, 1000, (3000, 2)), rng.uniform(0, 200, 3000)])
    polys = [shapely.Polygon(b.footprint_m) for b in city]
    ref = reference_sd(pts, polys, np.zeros(len(city)), [b.height_m for b in city]).min(axis=1)
    for cap in (3.0, 400.0):
        np.testing.assert_allclose(ps.signed_distance(pts, cap), np.minimum(ref, cap), atol=1e-7)
    assert ps._grid(400.0).table.shape[1] > 100  # noqa: SLF001 - really a crowded index
