"""Where an in-flight replan starts a vehicle: one turning radius ahead along its course, and for
a held vehicle planned from its bounded stopping point, along its braking line (the state's
``course``), not towards the next waypoint of the path it was braked off."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from gcs_planner.mission.model import Vehicle
from gcs_planner.planning.emergency import VehicleState, course_of, start_ahead
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.world.model import Building, World


def _open_geometry() -> WorldGeometry:
    far = Building(np.array([[900.0, 900], [910, 900], [910, 910], [900, 910]]), 20.0)
    world = World((far,), np.array([-1000.0, -1000, 0]), np.array([1000.0, 1000, 150]))
    return WorldGeometry.build(world, building_required_m=8.0, no_fly_margin_m=5.0)


def test_the_course_is_the_braking_line_then_the_velocity_then_the_next_waypoint() -> None:
    # the old path's next waypoint lies behind the stop (a corner it braked past)
    vp = SimpleNamespace(waypoints_m=np.array([[0.0, 0, 30], [0, -50, 30], [100, -50, 30]]))
    at_rest = np.zeros(3)
    braked = VehicleState(1, np.array([0.0, 20, 30]), at_rest, 1, course=np.array([0.0, 3.0]))
    assert np.allclose(course_of(braked, vp), [0.0, 1.0])  # type: ignore[arg-type]
    moving = VehicleState(1, np.array([0.0, 20, 30]), np.array([4.0, 0, 0]), 1)
    assert np.allclose(course_of(moving, vp), [1.0, 0.0])  # type: ignore[arg-type]
    hovering = VehicleState(1, np.array([0.0, 20, 30]), at_rest, 1)
    assert np.allclose(course_of(hovering, vp), [0.0, -1.0])  # type: ignore[arg-type]
    degenerate = VehicleState(1, np.array([0.0, 20, 30]), at_rest, 1, course=np.zeros(2))
    assert np.allclose(course_of(degenerate, vp), [0.0, -1.0])  # type: ignore[arg-type]


def test_a_held_vehicle_starts_straight_on_along_its_braking_line() -> None:
    geo = _open_geometry()
    v = Vehicle("v", 1, np.zeros(3), np.array([500.0, 500, 40]), 4.0, 12.0, 3000.0, 10.0)
    vp = SimpleNamespace(waypoints_m=np.array([[0.0, 0, 30], [0, -50, 30], [100, -50, 30]]))
    stop = np.array([0.0, 20, 30])
    st = VehicleState(1, stop, np.zeros(3), 1, course=np.array([0.0, 1.0]))
    p0, note = start_ahead(st, vp, v, geo, 0.25)  # type: ignore[arg-type]
    assert note is None
    assert np.allclose(p0, stop + [0.0, v.turn_radius_m, 0.0])  # ahead on the line, not back


def test_a_vehicle_held_just_inside_the_safety_distance_steps_clear_and_is_replanned() -> None:
    """A copter holding where it flew its path within the tracking tolerance of a building's
    safety distance (seen flying ``small``: at rest 7.74 m from a roof, 8 m required) is
    replanned all the same: its path starts with a short step clear (``way_out``) whose leg
    comes no closer than it already is, and every later leg passes the planner's own test.
    Deeper inside, it is refused with the building named, not a zone."""
    from pathlib import Path

    from gcs_planner.mission.loader import load_mission
    from gcs_planner.planning import emergency, flight
    from gcs_planner.planning.config import PlannerConfig
    from gcs_planner.planning.planner import plan
    from gcs_planner.planning.vehicle_path import geometry_for
    from gcs_planner.world.model import NoFlyZone

    box = Building(np.array([[0.0, 0], [20, 0], [20, 20], [0, 20]]), 50.0)
    world = World((box,), np.array([-200.0, -200, 0]), np.array([200.0, 200, 150]))
    geo = WorldGeometry.build(world, building_required_m=8.0, no_fly_margin_m=5.0)
    here = np.array([27.5, 10.0, 30.0])  # 7.5 m from the wall: 0.5 m inside
    out = emergency.way_out(here, geo, 0.25, 150.0)
    assert out is not None and np.linalg.norm(out - here) <= 3.0 + 1e-9
    assert geo.leg_margins(out[None], out[None])[0] >= 0.25
    assert geo.leg_margins(here[None], out[None])[0] >= geo.leg_margins(here[None], here[None])[0]
    deep = np.array([26.0, 10.0, 30.0])  # 2 m inside: more than the tracking tolerance
    assert flight.TRACKING_TOLERANCE_M < 2.0 and emergency.way_out(deep, geo, 0.25, 150.0) is None
    box_geo = geo

    m = load_mission(Path(__file__).parents[2] / "missions" / "small.yaml")
    cfg = PlannerConfig(settings=m.planner)
    p0 = plan(m, np.random.default_rng(1), config=cfg)
    pos = np.array([143.1, 143.1, 63.5])  # on uav1's climb-out leg, at rest
    geo = geometry_for(m, cfg)
    inside_m = float(geo.leg_margins(pos[None], pos[None])[0])
    assert -flight.TRACKING_TOLERANCE_M < inside_m < -cfg.flown_tolerance_m
    states = [VehicleState(1, pos, np.zeros(3), 2)]
    for vp in p0.vehicles[1:]:
        states.append(VehicleState(vp.sysid, vp.waypoints_m[0].copy(), np.zeros(3), 0))
    fire = NoFlyZone("fire", center_m=np.array([620.0, 640.0]), radius_m=60.0, ceiling_m=400.0)
    res = emergency.replan(m, p0, states, fire, np.random.default_rng(2), also=[1])
    w = res.plan.vehicle(1).waypoints_m
    assert np.allclose(w[0], pos) and np.linalg.norm(w[1] - pos) <= 3.0
    legs = geo.leg_margins(w[:-1], w[1:])
    assert legs[0] >= inside_m - 1e-6  # the step clear comes no closer than it was
    assert legs[1:].min() >= -cfg.flown_tolerance_m
    assert any("steps clear" in n for n in res.notes)
    # deeper inside: refused, and the message names the building (not the new zone)
    why = emergency._start_inside(box_geo, deep, fire, m.planner)
    assert why.startswith("it is 6.00 m from a building") and "8 m safety distance" in why
