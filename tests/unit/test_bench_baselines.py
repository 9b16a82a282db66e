"""Smoke tests of the benchmark's baselines: budgets, determinism, the planner building them, scenarios."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import baselines as bl  # noqa: E402
import scenarios as sc  # noqa: E402

from gcs_planner.planning import optimisers  # noqa: E402
from gcs_planner.planning.problem import Problem  # noqa: E402


def _sphere(dim: int = 6) -> Problem:
    target = np.linspace(0.2, 0.8, dim)
    return Problem(dim, lambda x: np.sum((x - target) ** 2, axis=1))


@pytest.mark.parametrize("method", bl.PYMOO_METHODS)
def test_baseline_respects_budget_and_improves(method):
    p = _sphere()
    budget = 1000
    res = bl.PymooOptimiser(method, pigeons=20).minimize(
        p, np.random.default_rng(0), max_evaluations=budget
    )
    assert res.evaluations <= budget
    assert res.evaluations > budget - 20  # stops only when the next batch would not fit
    assert p.evaluations == res.evaluations
    first = float(p.cost(p.initial(np.random.default_rng(0), 20, p.dim)).min())
    assert res.f_best <= first
    assert np.all(np.diff(res.history) <= 1e-15)  # best-so-far never worsens
    if method != "random":
        assert res.f_best < 1e-2


@pytest.mark.parametrize("method", bl.PYMOO_METHODS)
def test_baseline_is_deterministic_per_seed(method):
    a = bl.PymooOptimiser(method, pigeons=10).minimize(
        _sphere(), np.random.default_rng(7), max_evaluations=300
    )
    b = bl.PymooOptimiser(method, pigeons=10).minimize(
        _sphere(), np.random.default_rng(7), max_evaluations=300
    )
    assert a.f_best == b.f_best
    np.testing.assert_array_equal(a.x_best, b.x_best)


def test_pio_gets_ecm_pio_budget():
    from gcs_planner.planning.config import PlannerConfig

    cfg = PlannerConfig()
    s = bl.pio_config(cfg).settings
    land = sum(
        max(s.pigeons // 2**k, cfg.pio_min_pigeons) for k in range(1, s.iterations_landmark + 1)
    )
    spent = s.pigeons * (1 + s.iterations_geomagnetic) + land
    assert 0 <= bl.budget_of(cfg) - spent < s.pigeons


def test_plan_with_builds_the_baseline_inside_the_planner():
    from gcs_planner.mission.loader import load_mission
    from gcs_planner.planning.config import PlannerConfig
    from gcs_planner.planning.planner import geometry_for

    m = load_mission("downtown")
    settings = m.planner.__class__(
        **{
            **m.planner.__dict__,
            "pigeons": 8,
            "iterations_geomagnetic": 5,
            "iterations_landmark": 3,
        }
    )
    cfg = PlannerConfig(settings=settings, polish_evaluations=0)
    geo = geometry_for(m, cfg)
    res = bl.plan_with("random", m.vehicles[0], geo, cfg, np.random.default_rng(1))
    assert isinstance(optimisers.make("random", pigeons=8), bl.PymooOptimiser)
    # the random search spent ECM-PIO's budget, to within one batch (plus the frame probe, if any)
    assert bl.budget_of(cfg) - 8 <= res.evaluations <= bl.budget_of(cfg) + 20
    assert res.length_m > 0
    with pytest.raises(ValueError, match="unknown algorithm 'nope'"):
        optimisers.make("nope")


def test_popup_states_walk_the_legs():
    from gcs_planner.planning.result import Plan, VehiclePlan

    w = np.array([[0.0, 0, 0], [0, 0, 30], [100, 0, 30]])
    vp = VehiclePlan("a", 1, w, 130.0, 10.0, True, 0.0, 10.0, w, w)
    plan = Plan((vp,), 13.0, 0.0, 0.0, "ecm-pio", 1, 0)
    st = sc.popup_states(plan, 5.0)[0]
    np.testing.assert_allclose(st.position_m, [20, 0, 30])
    assert st.next_waypoint_index == 2
    np.testing.assert_allclose(st.velocity_mps, [10, 0, 0])
    assert sc.popup_states(plan, 100.0)[0].arrived


def test_city_variants_differ_in_the_named_knob():
    base = sc.scenario("city-base").mission.world.buildings
    dense = sc.scenario("city-dense").mission.world.buildings
    assert len(dense) > len(base)
    towers = sc.scenario("city-towers").mission.world.buildings
    assert max(b.height_m for b in towers) > max(b.height_m for b in base)
