"""Leg tests that ask for slack beyond the safety distance can pass (regression: the margins
were capped at 1 m, so a corridor asking for ~2 m beyond it never found a clear leg)."""

from __future__ import annotations

import numpy as np

from gcs_planner.planning import corridor
from gcs_planner.planning.cost import sampling_margin
from gcs_planner.planning.geometry import WorldGeometry, slack_cap
from gcs_planner.world.model import Building, WindZone, World


def one_tower(wind: bool = False) -> WorldGeometry:
    sq = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]])
    zones = (WindZone(np.array([200.0, 200.0]), 15.0, 10.0, 0.0, 1000.0),) if wind else ()
    world = World(
        (Building(sq, 80.0),),
        np.array([-100.0, -100.0, 0.0]),
        np.array([300.0, 300, 100]),
        zones,
        (),
    )
    return WorldGeometry.build(world, building_required_m=10.0, no_fly_margin_m=5.0)


def test_a_leg_with_more_slack_than_asked_passes_and_one_with_less_fails() -> None:
    for geo in (one_tower(), one_tower(wind=True)):
        # legs along the tower's east face, 12.5 m and 11.5 m away: 2.5 m and 1.5 m of slack
        a = np.array([[32.5, -50.0, 40.0], [31.5, -50.0, 40.0]])
        b = np.array([[32.5, 70.0, 40.0], [31.5, 70.0, 40.0]])
        np.testing.assert_array_equal(geo.legs_clear(a, b, -2.0), [True, False])
        assert geo.last_clear(a, b, -2.0) == 0
        m = geo.leg_margins(a, b, slack_cap(-2.0))
        np.testing.assert_allclose(m, [2.5, 1.5], atol=0.05)
        # the safety distance itself stays exact: 1 m tolerance lets the 1.5 m-slack leg in
        np.testing.assert_array_equal(geo.legs_clear(a, b, -1.2), [True, True])
        np.testing.assert_array_equal(geo.legs_clear(a, b, 0.25), [True, True])


def test_slack_cap_is_one_metre_for_the_usual_tolerances() -> None:
    assert slack_cap(0.25) == slack_cap(0.0) == slack_cap(-0.5) == 1.0
    assert slack_cap(-2.3) == 2.8


def test_corridor_legs_keep_the_slack_they_ask_for() -> None:
    geo = one_tower()
    spacing = 10.0
    extra = float(sampling_margin(10.0, 1.5 * spacing)) + 0.3  # what corridor.route asks for
    r = corridor.route(
        geo,
        np.array([10.0, -80.0, 0.0]),
        np.array([10.0, 100.0, 40.0]),
        60.0,
        5.0,
        spacing_m=spacing,
    )
    assert r is not None and len(r) >= 3  # the route goes round the tower
    d = geo.buildings.segment_clearance(r[:-1], r[1:], 100.0) - 10.0
    assert d.min() >= extra - 0.05  # every leg keeps the slack (within the query's 0.05 m)
