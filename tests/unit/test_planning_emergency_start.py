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
