"""The planner's fast paths give the values of the straightforward computations they replace."""

from __future__ import annotations

import numpy as np
import pytest
from city_worlds import small_city_world

from gcs_planner.mission.model import Mission, PlannerSettings, Vehicle
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.field import SlackField
from gcs_planner.planning.geometry import WorldGeometry, slack_cap
from gcs_planner.planning.planner import plan
from gcs_planner.world.geodesy import Origin
from gcs_planner.world.model import WindZone, World
from gcs_planner.world.query import PrismSet


def city_world(wind=()) -> World:
    return small_city_world(wind)


WIND = (
    WindZone(np.array([200.0, 200.0]), 40.0, 20.0, 0.0, 1000.0),
    WindZone(np.array([100.0, 300.0]), 25.0, 20.0, 30.0, 70.0),  # a slab: the sampled query
)


def geometry(world: World) -> WorldGeometry:
    return WorldGeometry.build(world, building_required_m=8.0, no_fly_margin_m=5.0)


def test_wind_leg_clearance_matches_the_sampled_query() -> None:
    geo = geometry(city_world(WIND))
    rng = np.random.default_rng(0)
    a = rng.uniform([-50, -50, 0], [450, 450, 100], (400, 3))
    b = a + rng.normal(0.0, 120.0, (400, 3)) * [1, 1, 0.2]
    want = PrismSet.from_wind_zones(WIND).segment_clearance(a, b, 1.0)
    got = geo.wind_leg_clearance(a, b, 1.0)
    assert (want < 1.0).any() and (want < 0.0).any()  # the sample has near and entering legs
    np.testing.assert_allclose(got, want, atol=0.05)


def test_field_box_columns_and_deficit_match_the_per_node_bound() -> None:
    geo = geometry(city_world(WIND))
    s = 120
    t = np.linspace(0.0, 1.0, s)
    route = np.stack([400 * t, 400 * t], -1)
    normal = np.tile(np.array([[-1.0, 1.0]]) / np.sqrt(2.0), (s, 1))
    f = SlackField.build(geo, route, normal, 30.0, 10.0, 90.0, step_m=2.0)
    # the same table from per-node prism queries
    lat = -30.0 + 2.0 * np.arange(f.slack.shape[1])
    z = np.minimum(10.0 + 2.0 * np.arange(f.slack.shape[2]), 90.0)
    xy = route[:, None] + normal[:, None] * lat[None, :, None]
    pts = np.concatenate(
        [
            np.repeat(xy[:, :, None], len(z), 2),
            np.broadcast_to(z, xy.shape[:2] + z.shape)[..., None],
        ],
        -1,
    ).reshape(-1, 3)
    ref = np.minimum(8.0, geo.buildings.signed_distance(pts, 16.0) - 8.0)
    ref = np.minimum(ref, geo.wind.signed_distance(pts, 8.0)).reshape(f.slack.shape)
    assert (ref < 0).any()
    np.testing.assert_allclose(f.slack, ref.astype(np.float32), atol=1e-5)
    rng = np.random.default_rng(1)
    la = rng.uniform(-40.0, 40.0, (7, s))  # some points outside the grid
    al = rng.uniform(0.0, 100.0, (7, s))
    need = rng.uniform(0.5, 3.0, 7)
    full = np.maximum(need[:, None] - f.lower_bound(la, al), 0.0)
    np.testing.assert_allclose(f.deficit(la, al, need), full, atol=1e-9)
    np.testing.assert_allclose(f.deficit_sum(la, al, need), full.sum(axis=1), rtol=1e-9)


def test_cost_call_reuses_repeated_pigeons_with_the_same_values() -> None:
    from gcs_planner.planning.single import build_cost

    geo = geometry(city_world())
    v = Vehicle("v", 1, np.array([0.0, 0, 0]), np.array([400.0, 400, 40]), 4.0, 12.0, 3000.0, 10.0)
    cfg = PlannerConfig(settings=PlannerSettings(waypoints=4))
    cost = build_cost(v, v.start_m, v.goal_m, geo, cfg)
    rng = np.random.default_rng(2)
    x = rng.random((6, cost.encoding.dim))
    first = cost(x)
    y = np.concatenate([x[[4, 1]], rng.random((2, cost.encoding.dim))])
    before = cost.evaluations
    again = cost(y)
    assert cost.evaluations - before == 2  # only the two new pigeons were evaluated
    np.testing.assert_array_equal(again[:2], first[[4, 1]])
    np.testing.assert_array_equal(again, cost.evaluate(y).cost)


@pytest.mark.timeout(60)
def test_plan_with_an_injected_map_is_the_serial_plan() -> None:
    world = city_world()
    fast = PlannerSettings(pigeons=12, iterations_geomagnetic=8, iterations_landmark=4, waypoints=4)
    vs = (
        Vehicle("a", 1, np.array([0.0, 0, 0]), np.array([400.0, 400, 40]), 4.0, 12.0, 3000.0, 10.0),
        Vehicle("b", 2, np.array([400.0, 0, 0]), np.array([0.0, 400, 40]), 4.0, 12.0, 3000.0, 10.0),
    )
    m = Mission("t", Origin(47.0, 8.0, 400.0), world, vs, fast)
    calls: list[int] = []

    def reversed_map(fn, items):  # runs the tasks in the other order, as a pool might
        items = list(items)
        calls.append(len(items))
        out = {i: fn(t) for i, t in reversed(list(enumerate(items)))}
        return [out[i] for i in range(len(items))]

    p = plan(m, np.random.default_rng(3))
    q = plan(m, np.random.default_rng(3), map_fn=reversed_map)
    assert calls == [2]
    for a, b in zip(p.vehicles, q.vehicles, strict=True):
        np.testing.assert_array_equal(a.waypoints_m, b.waypoints_m)


@pytest.mark.parametrize("tol", [0.25, -0.5, -3.0, 1.0])
def test_legs_clear_are_the_margin_booleans(tol: float) -> None:
    geo = geometry(city_world(WIND))
    rng = np.random.default_rng(4)
    a = rng.uniform([-50, -50, 5], [450, 450, 100], (300, 3))
    b = a + rng.normal(0.0, 80.0, (300, 3)) * [1, 1, 0.1]
    # a negative tolerance asks for slack beyond the safety distance: the margins are read far
    # enough to see it (geometry.slack_cap), so some legs pass even at -3 m
    want = geo.leg_margins(a, b, slack_cap(tol)) >= -tol
    if tol in (0.25, -3.0):
        assert want.any() and not want.all()
    np.testing.assert_array_equal(geo.legs_clear(a, b, tol), want)
