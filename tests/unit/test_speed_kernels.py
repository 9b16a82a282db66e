"""The compiled cost (``planning.kernels``, both frames) gives the numpy evaluation's values.

Random encodings over whole swarms and one pigeon at a time, in worlds with buildings, a no-fly
zone, a wind zone and another vehicle's path; costs and every violation term within 1e-9
(``tolerances``): the kernels sum in another order than numpy, nothing else differs.
"""

from __future__ import annotations

import numpy as np
import pytest
from city_worlds import small_city_world
from tolerances import assert_close

from gcs_planner.mission.model import PlannerSettings, Vehicle
from gcs_planner.planning import kernels
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.cost import PathCost
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.single import build_cost
from gcs_planner.planning.smoothing import basis_matrices
from gcs_planner.world.model import NoFlyZone, WindZone


def costs(kind: str) -> PathCost:
    wind = (WindZone(np.array([223.8, 371.1]), 8.0, 10.0),) if kind == "wind" else ()
    zones = (
        (NoFlyZone("z", polygon_m=np.array([[180.0, 220.0], [230.0, 220.0], [230.0, 270.0]])),)
        if kind == "zone"
        else ()
    )
    geo = WorldGeometry.build(
        small_city_world(wind=wind, zones=zones), building_required_m=8.0, no_fly_margin_m=5.0
    )
    start, goal = np.array([0.0, 0.0, 0.0]), np.array([400.0, 400.0, 40.0])
    v = Vehicle("v", 1, start, goal, 4.0, 12.0, 3000.0, 10.0)
    cfg = PlannerConfig(settings=PlannerSettings(waypoints=6, building_safety_m=8.0))
    route = np.array([[0.0, 0.0, 90.0], [60.0, 300.0, 90.0], [400.0, 400.0, 90.0]])
    tubes = [np.array([[0.0, 400.0, 50.0], [400.0, 0.0, 50.0]])] if kind == "tube" else []
    if kind.startswith("line"):  # the line frame: exact building queries, curvature checked
        v = Vehicle("v", 1, start, goal, 4.0, 12.0, 3000.0, 40.0)
        tubes = [np.array([[0.0, 400.0, 50.0], [400.0, 0.0, 50.0]])] if kind == "line-tube" else []
        return build_cost(v, start, goal, geo, cfg, frame="line", tubes=tubes, tube_radius_m=15.0)
    return build_cost(
        v, start, goal, geo, cfg, frame="route", route_m=route, tubes=tubes, tube_radius_m=15.0
    )


def both(c: PathCost, x: np.ndarray):  # type: ignore[no-untyped-def]
    c.use_kernels = True
    fast = c.evaluate(x)
    c.use_kernels = False
    slow = c.evaluate(x)
    c.use_kernels = True
    return fast, slow


@pytest.mark.parametrize("kind", ["buildings", "wind", "zone", "tube", "line", "line-tube"])
def test_compiled_route_cost_is_the_numpy_cost(kind: str) -> None:
    c = costs(kind)
    assert c.use_kernels  # both frames take the kernels by default
    rng = np.random.default_rng(11)
    # uniform pigeons, and pigeons near the band's top and the corridor's edges (clipped)
    x = np.concatenate(
        [
            rng.random((40, c.encoding.dim)),
            np.clip(rng.normal(0.5, 0.6, (40, c.encoding.dim)), 0, 1),
        ]
    )
    if kind.startswith("line"):  # and near-straight paths over the roofs (feasible ones)
        enc = c.encoding
        line = np.array([enc.encode(enc.straight_mid(a), a, a) for a in (85.0, 90.0, 95.0)])
        near = np.clip(line[rng.integers(0, 3, 30)] + rng.normal(0, 0.01, (30, enc.dim)), 0, 1)
        x = np.concatenate([x, near])
    fast, slow = both(c, x)
    np.testing.assert_array_equal(fast.feasible, slow.feasible)
    assert 0 < int(fast.feasible.sum()) < len(x)  # both kinds of pigeon are compared
    assert_close(fast.cost, slow.cost)
    assert_close(fast.length_m, slow.length_m)
    assert_close(fast.violation, slow.violation)
    assert_close(fast.f_solid, slow.f_solid)
    assert_close(fast.f_wind, slow.f_wind)
    for k, v in slow.parts.items():
        assert_close(fast.parts[k], v)
    # the obstacles are in the comparison (the route frame's field holds all but the columns')
    if kind.startswith("line"):
        assert slow.parts["buildings"].max() > 0.0
        assert slow.f_solid.max() > 0.0  # the paper's l_i term (kernels.inverse_nearest_sum)
        assert slow.parts["curvature"].max() > 0.0 and slow.parts["climb"].max() > 0.0
        assert kind == "line" or slow.parts["separation"].max() > 0.0
    else:
        assert slow.parts["field"].max() > 0.0
    assert kind != "wind" or slow.f_wind.max() > 0.0
    # one pigeon at a time gives the swarm's values (nothing couples the pigeons)
    for i in range(0, len(x), 9):
        one = c.evaluate(x[i : i + 1])
        assert_close(one.cost, fast.cost[i : i + 1])


def test_band_holds_every_non_zero_of_the_basis() -> None:
    rng = np.random.default_rng(12)
    for n_ctrl, n_s in ((12, 803), (8, 191), (4, 40), (12, 16)):
        b0 = basis_matrices(n_ctrl, n_s)[0]
        j0, w = kernels.band(b0)
        c = rng.uniform(-50.0, 150.0, n_ctrl)
        want = b0 @ c
        got = np.array([w[s] @ c[j0[s] : j0[s] + w.shape[1]] for s in range(n_s)])
        assert_close(got, want)
        full = np.zeros_like(b0)
        for s in range(n_s):
            full[s, j0[s] : j0[s] + w.shape[1]] = w[s]
        np.testing.assert_array_equal(full, b0)  # nothing outside the band was dropped
    with pytest.raises(ValueError):
        kernels.band(np.eye(6)[:, ::-1] + np.eye(6))  # a row whose non-zeros are 5 apart


def test_inverse_nearest_sum_is_the_numpy_sum_also_at_zero_distance() -> None:
    """Per path, the prisms' ``1 / max(l, eps)`` in ascending prism order; a sample on a prism
    with ``eps = 0`` gives inf, as numpy's division does, instead of raising."""
    path = np.array([0, 0, 0, 2, 2])
    prism = np.array([3, 1, 3, 0, 0])
    d = np.array([4.0, 2.0, 1.0, 0.5, 0.25])
    got = kernels.inverse_nearest_sum(path, prism, d, 3, 5, 1e-3)
    np.testing.assert_array_equal(got, [1.0 / 2.0 + 1.0 / 1.0, 0.0, 4.0])
    inf = kernels.inverse_nearest_sum(np.array([1]), np.array([0]), np.array([0.0]), 2, 1, 0.0)
    assert inf[0] == 0.0 and inf[1] == np.inf  # path 1 sits on prism 0
