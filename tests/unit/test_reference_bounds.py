"""Reference optimum bracket: hand-computed worlds, brute-force clearance, monotonicity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.planning.reference import reference_bounds
from gcs_planner.world.city import CitySpec, generate_city
from gcs_planner.world.model import Building, NoFlyZone, WindZone, World

BOUNDS = (np.array([-100.0, -100.0, 0.0]), np.array([300.0, 300.0, 150.0]))


def _world(buildings=(), zones=(), bounds=BOUNDS) -> World:
    return World(tuple(buildings), bounds[0], bounds[1], no_fly_zones=tuple(zones))


def _box(x0, y0, x1, y1, h) -> Building:
    return Building(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float), float(h))


def _bounds(world, a, b, **kw):
    args = dict(safety_m=10.0, altitude_min_m=10.0, altitude_max_m=120.0)
    args.update(kw)
    return reference_bounds(world, np.asarray(a, float), np.asarray(b, float), **args)


def _brute_clearance(world: World, path: np.ndarray, step_m: float = 0.5) -> float:
    """Smallest 3D distance from densely sampled path points to any building prism."""
    seg = np.diff(path, axis=0)
    pts = [path[:1]]
    for a, d in zip(path[:-1], seg, strict=True):
        n = max(int(np.ceil(np.linalg.norm(d) / step_m)), 1)
        pts.append(a + np.linspace(0, 1, n + 1)[1:, None] * d)
    p = np.concatenate(pts)
    best = math.inf
    for b in world.buildings:
        poly = Polygon(b.footprint_m)
        dh = np.array([poly.exterior.distance(Point(x, y)) for x, y in p[:, :2]])
        inside = np.array([poly.contains(Point(x, y)) for x, y in p[:, :2]])
        dh = np.where(inside, 0.0, dh)
        dv = np.maximum(p[:, 2] - b.height_m, 0.0)
        best = min(best, float(np.hypot(dh, dv).min()))
    return best


def test_single_tall_box_matches_hand_computed_detour():
    # a box 20 x 40 m across the line, too tall to overfly: the path hugs the 10 m round buffer
    w = _world([_box(40, -20, 60, 20, 200)])
    r = _bounds(w, [0, 0, 50], [100, 0, 50], quad_segs=8)
    d = math.hypot(40, 20)
    tangent = math.sqrt(d * d - 100)
    arc = 10 * (math.atan2(20, 40) + math.asin(10 / d))
    exact = 2 * (tangent + arc) + 20
    assert r.lower_m <= exact + 1e-6 <= r.upper_m + 2e-6
    assert r.gap < 1e-3
    assert abs(r.lower_m - exact) / exact < 1e-3


def test_nothing_in_the_way_gives_straight_line_with_takeoff():
    w = _world([_box(200, 200, 220, 220, 100)])  # far from the line
    r = _bounds(w, [0, 0, 0], [100, 50, 50])
    expected = 10.0 + math.sqrt(100**2 + 50**2 + 40**2)  # vertical climb to the band, then straight
    assert r.lower_m == pytest.approx(expected, rel=1e-9)
    assert r.upper_m == pytest.approx(expected, rel=1e-9)
    assert r.vertical_m == pytest.approx(10.0)
    np.testing.assert_allclose(r.upper_path_m[0], [0, 0, 0])
    np.testing.assert_allclose(r.upper_path_m[1], [0, 0, 10])
    np.testing.assert_allclose(r.upper_path_m[-1], [100, 50, 50])


def test_takeoff_altitude_is_one_vertical_segment():
    r = _bounds(_world(), [0, 0, 0], [100, 0, 30], takeoff_altitude_m=30.0)
    assert r.lower_m == pytest.approx(130.0)
    assert r.upper_m == pytest.approx(130.0)


def test_circle_no_fly_zone_detour_hand_computed():
    zone = NoFlyZone("fire", center_m=np.array([100.0, 0.0]), radius_m=30.0, ceiling_m=500.0)
    r = _bounds(_world(zones=[zone]), [0, 0, 50], [200, 0, 50], no_fly_margin_m=10.0, quad_segs=8)
    big_r, d = 40.0, 100.0
    exact = 2 * math.sqrt(d * d - big_r * big_r) + big_r * (math.pi - 2 * math.acos(big_r / d))
    assert r.lower_m <= exact + 1e-6 <= r.upper_m + 2e-6
    assert r.gap < 2e-3


def test_low_building_is_overflown_and_bracket_is_tight():
    # 30 m tall and 100 m wide: climbing over it beats going round; the levels bound the climb
    w = _world([_box(80, -50, 120, 50, 30)])
    r = _bounds(w, [0, 0, 20], [200, 0, 20])
    assert r.lower_m <= r.upper_m
    over = _brute_clearance(w, r.upper_path_m)
    assert over >= 10.0 - 1e-6
    assert r.upper_path_m[:, 2].max() == pytest.approx(40.0, abs=0.01)
    assert r.gap < 0.01


def test_upper_path_clears_every_building_brute_force():
    spec = CitySpec(
        size_m=(300.0, 300.0),
        block_m=60,
        street_m=25,
        height_min_m=20,
        height_max_m=160,
        density=0.8,
        keep_clear_m=((0, 0, 25), (290, 280, 25)),
    )
    bs = generate_city(spec, np.random.default_rng(3))
    w = _world(bs, bounds=(np.array([-50.0, -50.0, 0.0]), np.array([350.0, 350.0, 200.0])))
    r = _bounds(w, [0, 0, 0], [290, 280, 40])
    p = r.upper_path_m
    assert r.lower_m <= r.upper_m
    assert _brute_clearance(w, p) >= 10.0 - 1e-6
    band = p[1:-1, 2] if p[-1, 2] >= 10 else p[1:-2, 2]
    assert band.min() >= 10.0 - 1e-9 and band.max() <= 120.0 + 1e-9
    assert (p[:, :2] >= -50 - 1e-9).all() and (p[:, :2] <= 350 + 1e-9).all()
    assert r.upper_m == pytest.approx(float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bounds_bracket_on_seeded_cities(seed):
    spec = CitySpec(
        size_m=(400.0, 400.0),
        block_m=70,
        street_m=30,
        height_min_m=20,
        height_max_m=150,
        density=0.6,
        keep_clear_m=((0, 0, 30), (400, 380, 30)),
    )
    bs = generate_city(spec, np.random.default_rng(seed))
    w = _world(bs, bounds=(np.array([-50.0, -50.0, 0.0]), np.array([450.0, 450.0, 200.0])))
    r = _bounds(w, [0, 0, 0], [400, 380, 50])
    straight = math.hypot(400, 380) + 10.0
    assert straight - 1e-6 <= r.lower_m <= r.upper_m
    assert r.gap < 0.05  # overflight allowed: the climb term makes the lower bound weaker


def test_lower_bound_monotone_when_adding_a_building():
    a, b = [0, 0, 50], [200, 0, 50]
    base = [_box(60, -30, 80, 10, 200)]
    r0 = _bounds(_world(base), a, b)
    r1 = _bounds(_world([*base, _box(120, -10, 140, 40, 200)]), a, b)
    r2 = _bounds(_world([*base, _box(120, -10, 140, 40, 200), _box(95, -60, 105, 60, 60)]), a, b)
    assert r0.lower_m <= r1.lower_m + 1e-9 <= r2.lower_m + 2e-9
    assert r1.lower_m > r0.lower_m  # the second box really is in the way


def test_ceiling_forbids_overflight_reduces_to_2d_plus_climb():
    # every building too tall: lower = climb + sqrt(L2D^2 + dz^2); the band cannot help
    w = _world([_box(40, -20, 60, 20, 300)])
    flat = _bounds(w, [0, 0, 50], [100, 0, 50], quad_segs=8)
    climb = _bounds(w, [0, 0, 0], [100, 0, 50], quad_segs=8)
    l2d = flat.lower_m
    assert climb.lower_m == pytest.approx(10 + math.hypot(l2d, 40), rel=1e-6)


def test_goal_inside_a_tall_building_is_infeasible():
    w = _world([_box(90, -10, 110, 10, 300)])
    with pytest.raises(InfeasibleMissionError):
        _bounds(w, [0, 0, 50], [100, 0, 50])


def test_hard_wind_zone_is_a_keep_out_cylinder():
    wz = WindZone(np.array([100.0, 0.0]), radius_m=30.0, safety_m=20.0)
    w = World((), BOUNDS[0], BOUNDS[1], wind_zones=(wz,))
    soft = _bounds(w, [0, 0, 50], [200, 0, 50])
    hard = _bounds(w, [0, 0, 50], [200, 0, 50], wind_zones_hard=True, quad_segs=8)
    exact = 2 * math.sqrt(100**2 - 30**2) + 30 * (math.pi - 2 * math.acos(0.3))
    assert soft.upper_m == pytest.approx(200.0)
    assert hard.lower_m <= exact <= hard.upper_m
    assert hard.gap < 2e-3
