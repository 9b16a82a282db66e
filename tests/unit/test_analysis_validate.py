"""The independent validator: exact distances, the whole flight read from items, and a
property-based run over the generated mission family (few examples here; many in bench/)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs_planner.analysis import exact
from gcs_planner.analysis.family import generated_mission
from gcs_planner.analysis.validate import flight_from_items, validate
from gcs_planner.errors import InfeasibleMissionError
from gcs_planner.mavlink.items import CMD_NAV_LAND, mission_items, mission_items_from_waypoints
from gcs_planner.mission import load
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.planner import plan
from gcs_planner.planning.vehicle_path import check_endpoints, geometry_for


def _dense_prism(a, b, fp, z0, z1, n=4001):
    """Brute force (for the test only): many points along the segment, distance to the prism."""
    from shapely.geometry import Point, Polygon

    poly = Polygon(fp)
    best = np.inf
    for t in np.linspace(0, 1, n):
        p = a + t * (b - a)
        dxy = poly.exterior.distance(Point(p[0], p[1]))
        inside = poly.contains(Point(p[0], p[1]))
        dz = max(0.0, z0 - p[2], p[2] - z1)
        d = dz if inside else np.hypot(dxy, dz)
        best = min(best, d)
    return best


@pytest.mark.parametrize("seed", range(6))
def test_segment_prism_matches_brute_force(seed) -> None:
    rng = np.random.default_rng(seed)
    fp = np.array([[0.0, 0], [30, 0], [30, 20], [12, 20], [12, 35], [0, 35]])  # an L
    a = rng.uniform(-40, 70, 3)
    b = rng.uniform(-40, 70, 3)
    got = exact.segment_prism_m(a, b, fp, 0.0, 25.0)
    ref = _dense_prism(a, b, fp, 0.0, 25.0)
    if ref > 0:
        assert got == pytest.approx(ref, abs=0.05)  # the dense reference is within ~0.04 m
        assert got <= ref + 1e-9  # exact is never above any sampled point
    else:
        assert got <= 1e-9


def test_segment_segment_exact_cases() -> None:
    z = np.zeros(3)
    # skew crossing lines 5 m apart vertically
    d = exact.segment_segment_m(
        np.array([-10.0, 0, 0]),
        np.array([10.0, 0, 0]),
        np.array([0.0, -10, 5]),
        np.array([0.0, 10, 5]),
    )
    assert d == pytest.approx(5.0)
    # parallel, offset along: end to end
    d = exact.segment_segment_m(
        z, np.array([1.0, 0, 0]), np.array([4.0, 3, 0]), np.array([9.0, 3, 0])
    )
    assert d == pytest.approx(np.sqrt(18.0))
    # a degenerate segment (a point)
    d = exact.segment_segment_m(z, z, np.array([-1.0, 2, 0]), np.array([1.0, 2, 0]))
    assert d == pytest.approx(2.0)


def test_cylinder_distance() -> None:
    c = np.array([0.0, 0.0])
    d = exact.segment_cylinder_m(
        np.array([-50.0, 20, 10]), np.array([50.0, 20, 10]), c, 10.0, 0, 100
    )
    assert d == pytest.approx(10.0, abs=1e-6)
    d = exact.segment_cylinder_m(np.array([-50.0, 0, 10]), np.array([50.0, 0, 10]), c, 10.0, 0, 100)
    assert d < 0


def test_small_plan_items_validate_as_the_whole_flight(small_plan) -> None:
    m, p = small_plan
    items = {vp.sysid: mission_items(vp, m.vehicle(vp.sysid), m.origin) for vp in p.vehicles}
    r = validate(m, items, planned_arrival_s=p.arrival_time_s)
    assert r.ok, r.violations
    for vp in p.vehicles:
        f = flight_from_items(items[vp.sysid], m.origin, m.vehicle(vp.sysid))
        # home on the ground at the datum, the landing column down to the ground at the goal
        assert f.points_m[0, 2] == pytest.approx(0.0, abs=1e-6)
        assert f.points_m[-1, 2] == pytest.approx(0.0, abs=1e-6)
        np.testing.assert_allclose(f.points_m[f.arrival], m.vehicle(vp.sysid).goal_m, atol=0.02)
        # the report's length is the whole flight's
        assert r.length_m[vp.sysid] == pytest.approx(vp.length_m, abs=0.1)
        assert items[vp.sysid][0].z == pytest.approx(m.origin.alt_m)  # home AMSL = the datum


def test_validator_catches_a_landing_column_through_a_roof(small_plan) -> None:
    m, p = small_plan
    b = m.world.buildings[0]
    cx, cy = np.asarray(b.footprint_m, float).mean(axis=0)
    v = m.vehicles[0]
    wps = np.array([[0.0, 0, 0], [0.0, 0, 140], [cx, cy, 140], [cx, cy, b.height_m + 16]])
    wps = np.vstack([wps, [[cx, cy, 0.0]]])
    its = mission_items_from_waypoints(wps, 8.0, v, m.origin, takeoff=True)
    assert its[-1].command == CMD_NAV_LAND
    mm = replace(m, vehicles=(v,))
    r = validate(mm, {v.sysid: its})
    assert any("from building" in x for x in r.violations)
    assert r.min_clearance_m < 0
    # ... and the planner refuses that goal with final_action land up front
    geo = geometry_for(mm, PlannerConfig(settings=m.planner))
    with pytest.raises(InfeasibleMissionError, match="landing column"):
        check_endpoints(replace(v, goal_m=wps[3]), v.start_m, geo)


def test_validator_catches_separation_and_sharp_pass_through_corner(small_plan) -> None:
    m, _ = small_plan
    a, b = m.vehicles[0], m.vehicles[1]
    wa = np.array([[0.0, 0, 0], [0.0, 0, 60], [300, 300, 60], [600, 0, 60]])
    wb = np.array([[0.0, 200, 0], [0.0, 200, 66], [300, 300, 66], [600, 250, 66]])
    ia = mission_items_from_waypoints(
        wa, 8.0, replace(a, final_action="loiter"), m.origin, takeoff=True
    )
    ib = mission_items_from_waypoints(
        wb, 8.0, replace(b, final_action="loiter"), m.origin, takeoff=True
    )
    # make the 90 deg corner a pass-through (the builder holds there)
    ia = [replace(it, param1=0.0) if it.command == 16 else it for it in ia]
    r = validate(replace(m, vehicles=(a, b)), {a.sysid: ia, b.sysid: ib})
    # the mission's default 4d rule: b passes a's corner point ~15 s after a, inside 30 s
    assert any("apart when one runs up to 30 s late" in x for x in r.violations), r.violations
    assert not any(x.endswith(" m required)") and "flights" in x for x in r.violations)
    assert any("corner" in x for x in r.violations)
    # the 3d rule: the paths themselves are 6 m apart
    m3 = replace(m, vehicles=(a, b), planner=replace(m.planner, separation_rule="3d"))
    r3 = validate(m3, {a.sysid: ia, b.sysid: ib})
    assert any("flights" in x and "apart" in x for x in r3.violations)
    assert not any("late" in x for x in r3.violations)
    # with a buffer shorter than their ~15 s the 4d rule accepts the crossing
    m4 = replace(m, vehicles=(a, b), planner=replace(m.planner, separation_buffer_s=5.0))
    assert not any("apart" in x for x in validate(m4, {a.sysid: ia, b.sysid: ib}).violations)


@settings(
    max_examples=2,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(seed=st.integers(0, 10_000), n=st.just(3))
def test_generated_missions_plan_and_validate(seed, n) -> None:
    m = generated_mission(seed, n)
    p = plan(m, np.random.default_rng(seed))
    items = {vp.sysid: mission_items(vp, m.vehicle(vp.sysid), m.origin) for vp in p.vehicles}
    r = validate(m, items, planned_arrival_s=p.arrival_time_s)
    assert r.ok, r.violations


def test_exported_plan_and_waypoints_files_validate(tmp_path) -> None:  # noqa: ANN001
    """What an operator loads into QGroundControl / Mission Planner is what was checked."""
    import json

    from gcs_planner.cli import main
    from gcs_planner.export.qgc_plan import read_qgc_plan
    from gcs_planner.export.wpl import parse_wpl

    assert main(["plan", "small", "--out", str(tmp_path), "--quiet", "--no-plot"]) == 0
    m = load("small")
    doc = json.loads((tmp_path / "report.json").read_text())
    names = {v.name: v.sysid for v in m.vehicles}
    from_plan = {names[n]: read_qgc_plan(tmp_path / f"{n}.plan")[0] for n in names}
    from_wpl = {names[n]: parse_wpl((tmp_path / f"{n}.waypoints").read_text()) for n in names}
    for items in (from_plan, from_wpl):
        r = validate(m, items, planned_arrival_s=doc["arrival_time_s"])
        assert r.ok, r.violations
        for v in doc["vehicles"]:
            assert r.length_m[v["sysid"]] == pytest.approx(v["length_m"], abs=0.1)
