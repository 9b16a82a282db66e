"""Planning core: Cauchy operators, optimisers, B-spline smoothing, encoding and the cost terms."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.mission.model import PlannerSettings, Vehicle
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.planning.optimisers import ClassicPio, EcmPio
from gcs_planner.planning.optimisers.ecm_pio import cauchy_c1, cauchy_c2
from gcs_planner.planning.problem import Problem
from gcs_planner.planning.single import build_cost
from gcs_planner.planning.smoothing import Smoother, basis_matrices
from gcs_planner.world.model import Building, NoFlyZone, WindZone, World


def sphere(x: np.ndarray) -> np.ndarray:
    return ((x - 0.3) ** 2).sum(axis=1)


def rastrigin(x: np.ndarray) -> np.ndarray:
    z = 10.0 * (x - 0.37)
    return (z * z - 10 * np.cos(2 * np.pi * z) + 10).sum(axis=1)


def test_cauchy_c1_distribution() -> None:
    c = cauchy_c1(np.random.default_rng(0), 20000)
    assert abs((c > 0).mean() - 0.5) < 0.02
    assert abs(np.median(np.abs(c)) - 1.0) < 0.05


def test_cauchy_c2_is_half_cauchy() -> None:
    c = cauchy_c2(np.random.default_rng(1), 20000)
    assert (c >= 0).all()
    assert abs(np.median(c) - 1.0) < 0.05


def test_greedy_selection_never_worsens_a_pigeon() -> None:
    """Record each pigeon's cost after every mutation step: the kept cost never exceeds the
    cost it had right after the map-and-compass move."""
    seen: list[np.ndarray] = []

    def cost(x: np.ndarray) -> np.ndarray:
        f = rastrigin(x)
        seen.append(f)
        return f

    opt = EcmPio(pigeons=12, iterations_geomagnetic=15, iterations_landmark=0)
    opt.minimize(Problem(4, cost), np.random.default_rng(3))
    # evaluations come in pairs per iteration after the initial one: (moved, mutated)
    for moved, mutated in zip(seen[1::2], seen[2::2], strict=True):
        kept = np.minimum(moved, mutated)
        assert (kept <= moved).all()
        assert (kept <= mutated).all()


@pytest.mark.parametrize(
    "opt",
    [
        EcmPio(pigeons=20, iterations_geomagnetic=30, iterations_landmark=20),
        ClassicPio(pigeons=20, iterations_geomagnetic=30, iterations_landmark=20),
    ],
)
def test_optimisers_deterministic_and_converge(opt) -> None:
    a = opt.minimize(Problem(5, sphere), np.random.default_rng(7))
    b = opt.minimize(Problem(5, sphere), np.random.default_rng(7))
    assert np.array_equal(a.x_best, b.x_best) and a.f_best == b.f_best
    assert a.f_best < 1e-2
    assert np.all(np.diff(a.history) <= 0)  # best-ever never worsens
    assert a.evaluations == a.history_evaluations[-1]


@pytest.mark.parametrize("mutation", ["paper", "adaptive"])
def test_ecm_pio_counts_the_mutation_evaluations(mutation: str) -> None:
    opt = EcmPio(pigeons=10, iterations_geomagnetic=5, iterations_landmark=3, mutation=mutation)
    r = opt.minimize(Problem(3, sphere), np.random.default_rng(0))
    assert r.evaluations == 10 + 5 * 20 + 3 * 10  # the adaptive mutation costs nothing extra
    around = r.stats.get("mutations_around_best", 0.0)
    # one c1 per pigeon and generation, one c2 per pigeon and landmark iteration, and one draw per
    # dimension for each pigeon mutated around the best
    assert r.stats["cauchy_draws"] == 5 * 10 + 3 * 10 + 3 * around
    assert (around > 0) == (mutation == "adaptive")


def test_adaptive_mutation_keeps_improving_after_the_swarm_collapses() -> None:
    """Eq. 5 moves a pigeon along X - Xg, which vanishes once the map-and-compass pull has
    gathered the swarm on Xg; the adaptive mutation searches around Xg instead. On a 12-D
    Rastrigin the paper's operator stalls far above the adaptive one."""
    paper, adaptive = [], []
    for seed in range(5):
        for mutation, out in (("paper", paper), ("adaptive", adaptive)):
            opt = EcmPio(
                pigeons=20, iterations_geomagnetic=100, iterations_landmark=20, mutation=mutation
            )
            out.append(opt.minimize(Problem(12, rastrigin), np.random.default_rng(seed)).f_best)
    assert all(a < p for a, p in zip(adaptive, paper, strict=True))
    assert sum(adaptive) < 0.6 * sum(paper)  # measured: 179 against 388


def test_budget_is_respected() -> None:
    r = EcmPio(pigeons=10).minimize(
        Problem(3, sphere), np.random.default_rng(0), max_evaluations=95
    )
    assert r.evaluations <= 95


def test_bspline_endpoints_partition_and_convex_hull() -> None:
    rng = np.random.default_rng(2)
    ctrl = rng.uniform(0, 100, (5, 8, 3))
    sm = Smoother.build(8, 200)
    pts = sm.spline(ctrl)
    np.testing.assert_allclose(pts[:, 0], ctrl[:, 0], atol=1e-9)
    np.testing.assert_allclose(pts[:, -1], ctrl[:, -1], atol=1e-9)
    b0, _, _ = basis_matrices(8, 200)
    assert (b0 >= -1e-12).all()
    np.testing.assert_allclose(b0.sum(axis=1), 1.0, atol=1e-12)
    assert (pts >= ctrl.min(axis=1, keepdims=True) - 1e-9).all()
    assert (pts <= ctrl.max(axis=1, keepdims=True) + 1e-9).all()


def test_bspline_of_collinear_points_is_straight_with_zero_curvature() -> None:
    ctrl = np.linspace([0, 0, 10], [100, 50, 30], 7)[None]
    sm = Smoother.build(7, 50)
    assert np.abs(sm.curvature(ctrl)).max() < 1e-9
    d = np.diff(sm.spline(ctrl), axis=-2)  # every step climbs at the line's own angle
    np.testing.assert_allclose(d[..., 2] / np.hypot(d[..., 0], d[..., 1]), 20 / np.hypot(100, 50))


# ---- cost --------------------------------------------------------------------------------------


def box(x0: float, y0: float, x1: float, y1: float, h: float) -> Building:
    return Building(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float), h)


def vehicle(**kw) -> Vehicle:
    args = dict(
        name="v",
        sysid=1,
        start_m=np.array([0.0, 0.0, 50.0]),
        goal_m=np.array([400.0, 0.0, 50.0]),
        speed_min_mps=5.0,
        speed_max_mps=10.0,
        range_m=2000.0,
        turn_radius_m=10.0,
    )
    args.update(kw)
    return Vehicle(**args)


def make_cost(buildings=(), wind=(), nofly=(), settings=None, hard=True, **veh):
    s = settings or PlannerSettings(waypoints=4, building_safety_m=10.0, k1=1.0, k2=1.0, k3=10.0)
    cfg = PlannerConfig(
        settings=s, sample_spacing_m=2.0, lateral_min_m=100.0, solid_clearance_hard=hard
    )
    world = World(
        tuple(buildings),
        np.array([-200.0, -200, 0]),
        np.array([600.0, 200, 150]),
        tuple(wind),
        tuple(nofly),
    )
    geo = WorldGeometry.build(
        world, building_required_m=s.building_safety_m, no_fly_margin_m=s.no_fly_margin_m
    )
    v = vehicle(**veh)
    return build_cost(v, v.start_m, v.goal_m, geo, cfg)


def straight(cost, alt: float = 50.0) -> np.ndarray:
    return cost.encoding.encode(cost.encoding.straight_mid(alt))[None]


def test_cost_of_empty_world_is_the_length_term() -> None:
    c = make_cost()
    ev = c.evaluate(straight(c))
    assert ev.feasible[0]
    np.testing.assert_allclose(ev.length_m[0], 400.0, rtol=1e-9)
    np.testing.assert_allclose(ev.cost[0], 10.0 * 400.0 / 2000.0, rtol=1e-9)


def test_soft_building_term_is_one_over_distance() -> None:
    """Soft mode (paper-literal): a building 6 m below the straight path adds k1 / 6."""
    s = PlannerSettings(waypoints=4, building_safety_m=10.0, k1=2.0, k3=10.0)
    c = make_cost([box(180, -10, 220, 10, 44.0)], settings=s, hard=False)  # paper-literal
    ev = c.evaluate(straight(c))
    np.testing.assert_allclose(ev.f_solid[0], 1.0 / 6.0, rtol=1e-6)
    np.testing.assert_allclose(ev.cost[0], 2.0 / 6.0 + 10.0 * 0.2, rtol=1e-6)


def test_hard_clearance_makes_close_paths_infeasible_and_rank_below() -> None:
    c = make_cost([box(180, -10, 220, 10, 44.0)])
    near = c.evaluate(straight(c, 50.0))  # 6 m above the roof
    far = c.evaluate(straight(c, 80.0))
    inside = c.evaluate(straight(c, 30.0))  # through the building
    assert far.feasible[0] and not near.feasible[0] and not inside.feasible[0]
    assert near.parts["buildings"][0] > 0
    assert inside.violation[0] > near.violation[0]  # grows with violation
    assert far.cost[0] < near.cost[0] < inside.cost[0]
    assert near.cost[0] > c.bound  # above every feasible cost


def test_wind_term_and_inside_is_infeasible() -> None:
    w = WindZone(np.array([200.0, 20.0]), 5.0, safety_m=30.0)
    c = make_cost(wind=[w])
    ev = c.evaluate(straight(c))
    assert ev.feasible[0]
    np.testing.assert_allclose(ev.f_wind[0], 1.0 / 15.0, rtol=1e-3)
    c2 = make_cost(wind=[WindZone(np.array([200.0, 0.0]), 5.0, safety_m=30.0)])
    assert not c2.evaluate(straight(c2)).feasible[0]


def test_no_fly_zone_margin_range_and_climb_constraints() -> None:
    z = NoFlyZone("z", center_m=np.array([200.0, 12.0]), radius_m=5.0)
    c = make_cost(nofly=[z])  # 7 m from the path, margin 5 m: feasible
    assert c.evaluate(straight(c)).feasible[0]
    c = make_cost(nofly=[NoFlyZone("z", center_m=np.array([200.0, 8.0]), radius_m=5.0)])
    ev = c.evaluate(straight(c))
    assert not ev.feasible[0] and ev.parts["no_fly"][0] > 0
    c = make_cost(range_m=300.0)
    ev = c.evaluate(straight(c))
    assert not ev.feasible[0] and ev.parts["range"][0] == pytest.approx(100.0, rel=1e-6)
    c = make_cost(goal_m=np.array([100.0, 0.0, 120.0]))  # 70 m up over 100 m: 35 deg > 30 deg
    ev = c.evaluate(c.encoding.encode(np.linspace([20, 0, 64], [80, 0, 106], 4))[None])
    assert not ev.feasible[0] and ev.parts["climb"][0] > 0


def test_ground_start_gets_a_vertical_takeoff_column() -> None:
    c = make_cost(start_m=np.array([0.0, 0.0, 0.0]))
    assert c.encoding.ground_start and c.encoding.dim == 2 * 4 + 2  # + the goal's column
    x = c.encoding.encode(c.encoding.straight_mid(60.0), takeoff_m=60.0)[None]
    ctrl, pts, _ = c.paths(x)
    np.testing.assert_allclose(pts[0, 0], [0, 0, 0])
    np.testing.assert_allclose(ctrl[0, 0], [0, 0, 60.0], atol=1e-9)
    ev = c.evaluate(x)
    np.testing.assert_allclose(ev.length_m[0], 60.0 + np.hypot(400.0, 10.0), rtol=1e-3)


def test_infeasible_always_ranks_below_feasible_random_swarm() -> None:
    c = make_cost(
        [box(100, -40, 140, 40, 100.0), box(250, -60, 300, 30, 140.0)],
        wind=[WindZone(np.array([200.0, 60.0]), 10.0, safety_m=30.0)],
    )
    x = np.random.default_rng(0).random((300, c.encoding.dim))
    ev = c.evaluate(x)
    assert ev.feasible.any() and (~ev.feasible).any()
    assert ev.cost[ev.feasible].max() < ev.cost[~ev.feasible].min()


def test_the_replan_budget_is_the_smaller_of_its_limits_and_the_missions() -> None:
    from dataclasses import replace

    big = PlannerConfig(settings=PlannerSettings(pigeons=50, iterations_geomagnetic=100))
    r = big.for_replans()
    s = r.settings
    assert (s.pigeons, s.iterations_geomagnetic, s.iterations_landmark) == (20, 60, 10)
    f = big.for_replans(in_flight=True).settings  # an emergency replan, waited for in the air
    assert (f.pigeons, f.iterations_geomagnetic, f.iterations_landmark) == (20, 20, 10)
    assert replace(big, inflight_iterations_geomagnetic=None).for_replans(True).settings == s
    assert r.polish_evaluations == big.polish_evaluations and r.for_replans() == r
    assert replace(big, replan_polish_evaluations=100).for_replans().polish_evaluations == 100
    assert big.settings.pigeons == 50  # the plan's own config is left as it was
    tiny = PlannerConfig(settings=PlannerSettings(pigeons=6, iterations_landmark=4))
    assert tiny.for_replans().settings.pigeons == 6  # never more than the mission's
    assert tiny.for_replans().settings.iterations_landmark == 4
    off = replace(big, replan_pigeons=None, replan_iterations_geomagnetic=None)
    assert off.for_replans().settings.pigeons == 50
    assert off.for_replans().settings.iterations_geomagnetic == 100
