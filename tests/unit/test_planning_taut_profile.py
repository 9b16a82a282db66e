"""``flown.taut_profile``: the flown path's vertical profile made taut over the roofs under its
plan view, every leg tested exactly, the takeoff and approach columns vertical."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.planning.flown import polyline_length, taut_profile
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.single import leg_check, legs_check
from gcs_planner.world.model import Building, NoFlyZone, World

TAN = float(np.tan(np.radians(30.0)))
REQ = 10.0


def box(x0: float, y0: float, x1: float, y1: float, h: float) -> Building:
    return Building(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float), h)


def roofs(zones: tuple[NoFlyZone, ...] = ()) -> WorldGeometry:
    """A row of 40 m roofs under the way from x = 0 to 600 along y = 0, and one 90 m tower."""
    b = [box(x, -20, x + 40, 20, 40.0) for x in range(60, 540, 60)]
    b.append(box(300, 30, 330, 60, 90.0))  # beside the way: 10 m + clear horizontally
    world = World(
        tuple(b), np.array([-50.0, -100, 0]), np.array([650.0, 100, 150]), no_fly_zones=zones
    )
    return WorldGeometry.build(world, building_required_m=REQ, no_fly_margin_m=5.0)


def high_path() -> np.ndarray:
    """Ground start, a column to 100 m, a cruise at 100 m with a plan-view corner, the approach
    point above the goal at 100 m and the goal at 30 m."""
    return np.array(
        [
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 100.0],
            [250.0, 5.0, 100.0],
            [600.0, 0.0, 100.0],
            [600.0, 0.0, 30.0],
        ]
    )


def profile(geo: WorldGeometry, w: np.ndarray) -> np.ndarray:
    return taut_profile(
        w,
        geo,
        ground_start=True,
        ground_goal=True,
        start_column_lo_m=30.0,
        goal_column_lo_m=30.0,
        altitude_lo_m=10.0,
        max_climb_tan=TAN,
        legs_ok=legs_check(geo, TAN, 0.0),
    )


def on_plan_view(old: np.ndarray, pts: np.ndarray) -> bool:
    """Every point of ``pts`` lies on the plan view of the polyline ``old``."""
    a, b = old[:-1, :2], old[1:, :2]
    for p in pts[:, :2]:
        ab = b - a
        t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
        if float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1))) > 1e-6:
            return False
    return True


def test_the_profile_comes_down_over_low_roofs_and_every_leg_keeps_the_clearance() -> None:
    geo = roofs()
    w = high_path()
    assert (geo.leg_margins(w[:-1], w[1:]) >= 0.0).all()
    got = profile(geo, w)
    assert polyline_length(got) < polyline_length(w) - 50.0  # the 70 m column to the goal, at least
    # safety by construction: the planner's own exact leg test on every leg
    ok = leg_check(geo, TAN, 0.0)
    assert all(ok(a, b) for a, b in zip(got[:-1], got[1:], strict=True))
    assert (geo.leg_margins(got[:-1], got[1:]) >= 0.0).all()
    # the ends, the columns and the plan view are kept
    assert np.array_equal(got[0], w[0]) and np.array_equal(got[-1], w[-1])
    assert np.allclose(got[1, :2], w[0, :2]) and got[1, 2] >= 30.0
    assert on_plan_view(w, got)
    # over the roofs it flies no higher than it must (40 m roofs, 10 m clearance, + a little)
    mid = got[(got[:, 0] > 100) & (got[:, 0] < 500)]
    assert len(mid) and float(mid[:, 2].max()) < 40.0 + REQ + 3.0


def test_the_climb_limit_holds_and_a_tall_roof_near_the_start_makes_the_column_longer() -> None:
    b = (box(20, -20, 60, 20, 80.0),)
    world = World(b, np.array([-50.0, -100, 0]), np.array([650.0, 100, 150]))
    geo = WorldGeometry.build(world, building_required_m=REQ, no_fly_margin_m=5.0)
    w = high_path()
    got = profile(geo, w)
    d = np.diff(got, axis=0)
    run = np.hypot(d[:, 0], d[:, 1])
    sloped = run > 1e-6
    assert (np.abs(d[sloped, 2]) <= TAN * run[sloped] + 1e-6).all()
    assert got[1, 2] > 30.0 + 1.0  # higher than the takeoff altitude: the roof 20 m away
    assert (geo.leg_margins(got[:-1], got[1:]) >= 0.0).all()


def test_legs_the_terrain_does_not_know_of_keep_their_old_height() -> None:
    """A no-fly zone under the way (floor 0, ceiling 70) is not part of the roof terrain: the
    first profile enters it, the exact leg test refuses those legs, and their stretch keeps
    the old height; the result is clear of the zone and still shorter."""
    zone = NoFlyZone("low", center_m=np.array([420.0, 0.0]), radius_m=30.0, ceiling_m=70.0)
    geo = roofs((zone,))
    w = high_path()
    assert (geo.leg_margins(w[:-1], w[1:]) >= 0.0).all()
    got = profile(geo, w)
    assert (geo.leg_margins(got[:-1], got[1:]) >= 0.0).all()
    assert geo.no_fly_clearance(got) >= 0.0
    assert polyline_length(got) < polyline_length(w)
    near = got[np.abs(got[:, 0] - 420.0) < 30.0]
    assert len(near) == 0 or float(near[:, 2].min()) >= 70.0 - 1e-6


def test_an_air_start_and_goal_stay_where_they_are() -> None:
    geo = roofs()
    w = high_path()[1:-1]  # from the top of the column to the approach point, no columns
    got = taut_profile(
        w,
        geo,
        ground_start=False,
        ground_goal=False,
        start_column_lo_m=None,
        goal_column_lo_m=None,
        altitude_lo_m=10.0,
        max_climb_tan=TAN,
        legs_ok=legs_check(geo, TAN, 0.0),
    )
    assert np.array_equal(got[0], w[0]) and np.array_equal(got[-1], w[-1])
    assert polyline_length(got) <= polyline_length(w) + 1e-9
    assert (geo.leg_margins(got[:-1], got[1:]) >= 0.0).all()


@pytest.mark.parametrize("tolerance", [0.0, 0.25])
def test_legs_check_is_leg_check_leg_by_leg(tolerance: float) -> None:
    geo = roofs()
    rng = np.random.default_rng(4)
    a = rng.uniform([-50, -100, 0], [650, 100, 150], (60, 3))
    b = a + rng.normal(0, 60, (60, 3))
    b[::7, :2] = a[::7, :2]  # vertical legs
    many = legs_check(geo, TAN, tolerance)(a, b)
    one = leg_check(geo, TAN, tolerance)
    assert many.tolist() == [one(x, y) for x, y in zip(a, b, strict=True)]


def test_the_compiled_upper_hull_is_concave_and_above_every_point() -> None:
    from gcs_planner.planning import kernels

    rng = np.random.default_rng(7)
    s = np.cumsum(rng.uniform(0.1, 3.0, 400))
    z = rng.uniform(0.0, 50.0, 400)
    hull = kernels.upper_hull(s, z)
    assert hull[0] == 0 and hull[-1] == len(s) - 1
    assert (np.interp(s, s[hull], z[hull]) >= z - 1e-9).all()
    slopes = np.diff(z[hull]) / np.diff(s[hull])
    assert (np.diff(slopes) < 0.0).all()
