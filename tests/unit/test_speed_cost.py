"""The cost's fast paths give bit-identical values to the computations they replace."""

from __future__ import annotations

import numpy as np
import pytest
from city_worlds import small_city_world
from tolerances import assert_close

from gcs_planner.mission.model import PlannerSettings, Vehicle
from gcs_planner.planning import cost as cost_mod
from gcs_planner.planning import field as field_mod
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.cost import PathCost, spline_components
from gcs_planner.planning.field import SlackField
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.single import build_cost


def city_geometry() -> WorldGeometry:
    return WorldGeometry.build(small_city_world(), building_required_m=8.0, no_fly_margin_m=5.0)


def vehicle(start: tuple[float, float], goal: tuple[float, float]) -> Vehicle:
    s, g = np.array([*start, 0.0]), np.array([*goal, 40.0])
    return Vehicle("v", 1, s, g, 4.0, 12.0, 3000.0, 10.0)


def route_cost(geo: WorldGeometry, v: Vehicle) -> PathCost:
    cfg = PlannerConfig(settings=PlannerSettings(waypoints=5, building_safety_m=8.0))
    route = np.array([[*v.start_m[:2], 90.0], [*v.goal_m[:2], 90.0]])
    return build_cost(v, v.start_m, v.goal_m, geo, cfg, frame="route", route_m=route)


def test_step_lengths_are_the_einsum_of_the_steps() -> None:
    d = np.random.default_rng(0).normal(0.0, 7.0, (30, 200, 3))
    want = np.einsum("psk,psk->ps", d, d)
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    assert_close((dx * dx + dz * dz) + dy * dy, want)


@pytest.mark.parametrize("frame", ["route", "line"])
def test_samples_are_the_smoothers_full_path(frame: str) -> None:
    geo = city_geometry()
    v = vehicle((0.0, 0.0), (400.0, 400.0))
    c = route_cost(geo, v)
    if frame == "line":
        cfg = PlannerConfig(settings=PlannerSettings(waypoints=5, building_safety_m=8.0))
        c = build_cost(v, v.start_m, v.goal_m, geo, cfg, frame="line")
    x = np.random.default_rng(1).random((9, c.encoding.dim))
    ctrl, _ = c.encoding.decode(x)
    want = c.smoother.full_path(ctrl, c.encoding.start_m, c.encoding.goal_m)
    got = np.stack(c._samples(spline_components(c.smoother.b0, ctrl)), axis=-1)
    assert_close(got, want)


def test_climb_shortcut_matches_the_full_sum() -> None:
    geo = city_geometry()
    c = route_cost(geo, vehicle((0.0, 0.0), (400.0, 400.0)))
    rng = np.random.default_rng(2)
    sx, sy = rng.normal(0.0, 5.0, (2, 8, 300))
    for scale in (0.5, 6.0, 1e-3):
        sz = rng.normal(0.0, scale, (8, 300))
        seg = np.sqrt((sx * sx + sz * sz) + sy * sy)
        want = np.maximum(np.abs(sz) - c.tan_climb * np.hypot(sx, sy) - 1e-6, 0.0).sum(axis=1)
        assert_close(c._climb(sx, sy, sz, seg), want)
        if scale == 6.0:
            assert want.min() > 0.0  # the steep case took the full branch with nonzero terms
    # steps right at the limit (within roundings): the cheap test must not drop them
    h = rng.uniform(1.0, 10.0, (4, 500))
    sx, sy = h * 0.6, h * 0.8
    sz = c.tan_climb * np.hypot(sx, sy) + rng.uniform(-1e-6, 3e-6, h.shape)
    seg = np.sqrt((sx * sx + sz * sz) + sy * sy)
    want = np.maximum(np.abs(sz) - c.tan_climb * np.hypot(sx, sy) - 1e-6, 0.0).sum(axis=1)
    assert want.max() > 0.0
    assert_close(c._climb(sx, sy, sz, seg), want)


def test_climb_excess_is_what_the_steps_climb_beyond_the_limit() -> None:
    """Independent of the formula: steps built with a known height beyond the climb limit."""
    c = route_cost(city_geometry(), vehicle((0.0, 0.0), (400.0, 400.0)))
    h = np.array([[10.0, 20.0, 5.0, 8.0], [3.0, 3.0, 3.0, 3.0]])  # horizontal step lengths, m
    beyond = np.array([[0.0, 2.0, 0.5, 0.0], [0.0, 0.0, 0.0, 0.0]])  # m above the limit
    sz = c.tan_climb * h + beyond
    sz[0, 2] *= -1.0  # a descent counts like a climb
    sz[1] *= 0.5  # the second path stays well inside the limit
    sx, sy = 0.6 * h, 0.8 * h
    seg = np.sqrt(sx * sx + sy * sy + sz * sz)
    got = c._climb(sx, sy, sz, seg)
    assert got[0] == pytest.approx((2.0 - 1e-6) + (0.5 - 1e-6), abs=1e-9)  # 1e-6: its tolerance
    assert got[1] == 0.0


def test_skipped_columns_keep_the_building_terms(monkeypatch: pytest.MonkeyPatch) -> None:
    geo = city_geometry()
    box = geo.buildings._box[0]  # start 4 m beside the first building, goal in a clear corner
    start = (float(box[0] + box[2] + 4.0), float(box[1]))
    c = route_cost(geo, vehicle(start, (400.0, 400.0)))
    x = np.random.default_rng(3).random((12, c.encoding.dim))
    px, py, _ = c._samples(spline_components(c.smoother.b0, c.encoding.decode(x)[0]))
    clear = (c._hclear_start_m, c._hclear_goal_m)
    kept = c._near_columns(c._column_strays(px, py), clear, 13.0)
    assert kept is not None and kept.size == c.smoother.n_vertical_start  # goal column skipped
    fast = c.evaluate(x)
    monkeypatch.setattr(PathCost, "_near_columns", staticmethod(lambda *a: None))
    slow = c.evaluate(x)
    assert fast.parts["buildings"].max() > 0.0  # the start column is too close
    assert_close(fast.parts["buildings"], slow.parts["buildings"])
    assert_close(fast.f_solid, slow.f_solid)
    assert_close(fast.cost, slow.cost)


def test_horizontal_clearance_bounds_the_building_distance() -> None:
    geo = city_geometry()
    rng = np.random.default_rng(4)
    for p in rng.uniform([-50, -50, 0], [450, 450, 80], (40, 3)):
        d = float(geo.buildings.signed_distance(p[None], 1000.0)[0])
        assert cost_mod._horizontal_clearance(geo.buildings, p) <= d + 1e-9


def test_deficit_sum_reusing_the_cells_is_the_lower_bound_path(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    geo = city_geometry()
    s = 150
    t = np.linspace(0.0, 1.0, s)
    route = np.stack([400 * t, 400 * t], -1)
    normal = np.tile(np.array([[-1.0, 1.0]]) / np.sqrt(2.0), (s, 1))
    f = SlackField.build(geo, route, normal, 30.0, 10.0, 90.0, step_m=2.0)
    rng = np.random.default_rng(5)
    off = rng.uniform([-40.0, 0.0, 0.0], [40.0, 0.0, 100.0], (9, s, 3))  # some off the grid
    need = rng.uniform(0.5, 3.0, 9)
    fast = f.deficit_sum(off[..., 0], off[..., 2], need)
    monkeypatch.setattr(field_mod, "_pow2", lambda step: False)
    slow = f.deficit_sum(off[..., 0], off[..., 2], need)
    assert fast.max() > 0.0
    assert_close(fast, slow)


def test_skipped_columns_keep_the_tube_terms(monkeypatch: pytest.MonkeyPatch) -> None:
    geo = city_geometry()
    v = vehicle((0.0, 0.0), (400.0, 400.0))
    tube = np.array([[-20.0, 30.0, 0.0], [30.0, -20.0, 60.0], [200.0, 10.0, 60.0]])  # at the start
    cfg = PlannerConfig(settings=PlannerSettings(waypoints=5, building_safety_m=8.0))
    route = np.array([[0.0, 0.0, 90.0], [400.0, 400.0, 90.0]])
    c = build_cost(
        v,
        v.start_m,
        v.goal_m,
        geo,
        cfg,
        frame="route",
        route_m=route,
        tubes=[tube],
        tube_radius_m=21.0,
    )
    x = np.random.default_rng(6).random((12, c.encoding.dim))
    px, py, _ = c._samples(spline_components(c.smoother.b0, c.encoding.decode(x)[0]))
    kept = c._near_columns(c._column_strays(px, py), c._tube_hclear_m, 25.0)
    assert kept is not None and kept.size == c.smoother.n_vertical_start  # goal column skipped
    fast = c.evaluate(x)
    monkeypatch.setattr(PathCost, "_near_columns", staticmethod(lambda *a: None))
    slow = c.evaluate(x)
    assert fast.parts["separation"].max() > 0.0
    assert_close(fast.parts["separation"], slow.parts["separation"])
    assert_close(fast.cost, slow.cost)


def test_spline_components_are_the_stacked_matmul() -> None:
    from gcs_planner.planning.smoothing import basis_matrices

    rng = np.random.default_rng(8)
    for n_ctrl, n_s, n_p in ((12, 803, 45), (7, 191, 30), (12, 50, 1)):
        b0 = basis_matrices(n_ctrl, n_s)[0]
        ctrl = rng.uniform(-40.0, 120.0, (n_p, n_ctrl, 3))
        want = np.matmul(b0, ctrl)
        for k, got in enumerate(spline_components(b0, ctrl)):
            assert_close(got, want[..., k])


def test_memo_remembers_exactly_the_last_calls() -> None:
    geo = city_geometry()
    cfg = PlannerConfig(settings=PlannerSettings(waypoints=5, building_safety_m=8.0))
    v = vehicle((0.0, 0.0), (400.0, 400.0))
    short = route_cost(geo, v)
    short.memo_calls = 12
    for c in (short, build_cost(v, v.start_m, v.goal_m, geo, cfg, frame="line")):
        rng = np.random.default_rng(7)
        first = rng.random((4, c.encoding.dim))
        want = c.evaluate(first).cost
        got = c(first)
        np.testing.assert_array_equal(got, want)
        for _ in range(c.memo_calls):  # calls of fresh pigeons only
            before = c.evaluations
            again = c(np.concatenate([first[:1], rng.random((2, c.encoding.dim))]))
            assert again[0] == want[0]
            # the first pigeon is remembered from the first call for memo_calls calls
            assert c.evaluations - before == 2
        before = c.evaluations
        c(first[1:2])  # evaluated memo_calls + 1 calls ago: expired
        assert c.evaluations - before == 1
    assert route_cost(geo, v).memo_calls >= 1 << 30  # the route frame remembers every call
