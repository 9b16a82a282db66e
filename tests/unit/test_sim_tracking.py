"""vehicles_sim tracks legs the way ArduCopter's WPNav does: along the leg (back onto it after a
push), a shallow pass-through corner rounded within the planner's corner budget, a held corner
flown to the vertex, climbs at the climb-rate limit. (Steady wind is not compensated: the model
has no wind estimator, so a crosswind leaves a standing cross-track error.)"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from vehicles_sim import items as it
from vehicles_sim import model
from vehicles_sim.autopilot import Autopilot, ItemReached, Mode
from vehicles_sim.geo import GeoOrigin, enu_to_lla
from vehicles_sim.params import Params, default_specs

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
DT = 0.1


def _item(seq, cmd, e=0.0, n=0.0, u=0.0, **kw):  # noqa: ANN001, ANN202
    lat, lon, _ = enu_to_lla([e, n, u], ORIGIN)
    xy = (int(round(lat * 1e7)), int(round(lon * 1e7))) if (e or n) else (0, 0)
    return it.MissionItem(seq, 6, cmd, x=xy[0], y=xy[1], z=u, **kw)


def _fly(points, hold_at=(), speed=12.0, wind=None, seconds=400.0, kick_m=None):  # noqa: ANN001, ANN202
    params = Params(default_specs(1, 12.0, "report"))
    state = model.make_fleet(np.zeros((1, 3)), 12.0, 15.0, 5.0, 3.0)
    ap = Autopilot(ORIGIN, params, 0.0, np.zeros(3))
    items = [it.MissionItem(0, 0, it.NAV_WAYPOINT), _item(1, it.NAV_TAKEOFF, u=points[0][2])]
    items.append(it.MissionItem(2, 2, it.DO_CHANGE_SPEED, param1=1, param2=speed))
    for k, p in enumerate(points):
        items.append(_item(3 + k, it.NAV_WAYPOINT, *p, param1=1.0 if k in hold_at else 0.0))
    ap.set_mission(items, 0.0)
    assert ap.set_mode(Mode.GUIDED, 0.0)
    assert ap.arm(0.0)[0] == 0
    assert ap.set_mode(Mode.AUTO, 0.0)
    t, track, done = 0.0, [], False
    while t < seconds and not done:
        g = ap.update(t, state.pos_m[0], state.vel_mps[0])
        origin = np.full((1, 3), np.nan) if g.origin_m is None else g.origin_m[None]
        cmd = model.pursuit_velocity(
            state,
            g.target_m[None],
            np.array([g.speed_mps]),
            np.array([g.stop]),
            np.array([g.active]),
            origin,
        )
        state = model.step(state, model.Commands(cmd), DT, wind, np.random.default_rng(0))
        if kick_m is not None and state.pos_m[0, 1] > 50.0:  # a push sideways, once
            pos = state.pos_m.copy()
            pos[0, :2] += kick_m
            state = replace(state, pos_m=pos)
            kick_m = None
        done = any(
            isinstance(e, ItemReached) and e.seq == len(items) - 1 for e in ap.drain_events()
        )
        track.append(state.pos_m[0].copy())
        t += DT
    return np.array(track)


def _dist_to_polyline(p, w):  # noqa: ANN001, ANN202
    a, b = w[:-1], w[1:]
    ab = b - a
    u = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
    return float(np.linalg.norm(a + u[:, None] * ab - p, axis=1).min())


def test_a_leg_started_off_its_line_is_flown_back_onto_it() -> None:
    # the first leg starts at the takeoff top (0, 0, 30); an item restart puts the vehicle 15 m
    # to the side: it closes onto the line x = 0 instead of flying a diagonal at the target
    w = [(0.0, 0.0, 30.0), (0.0, 600.0, 30.0)]
    track = _fly(w, kick_m=(15.0, 0.0))
    late = track[(track[:, 1] > 150) & (track[:, 1] < 590)]
    assert np.abs(late[:, 0]).max() < 1.0


def test_shallow_corner_is_rounded_like_arducopter_and_sharp_hold_is_flown_to() -> None:
    # 12 deg at 12 m/s, passed through. ArduCopter SITL's S-curve leaves such a corner by about
    # 0.26 r sin(turn / 2), r = v^2 / a (bench/corners.py; 1.6 m here, far more than the arc
    # bound 57.6 (1 / cos 6 deg - 1) = 0.32 m): vehicles_sim cuts it about as much (within the
    # -15..+25 % it showed against SITL's own corners, with some slack)
    w = [(0.0, 0.0, 40.0), (0.0, 300.0, 40.0), (62.4, 593.4, 40.0), (362.4, 593.4, 40.0)]
    track = _fly(w, hold_at=(2,))
    poly = np.array(w)
    dev = [_dist_to_polyline(p, poly) for p in track if p[1] > 5]
    sitl_m = 0.26 * 12.0**2 / 2.5 * np.sin(np.radians(6.0))
    assert 0.75 * sitl_m <= max(dev) < 1.5 * sitl_m
    # ... near the corner only: back on the next leg halfway along it
    mid = track[(track[:, 1] > 420) & (track[:, 1] < 500)]
    assert np.abs(mid[:, 0] - (mid[:, 1] - 300.0) * 62.4 / 293.4).max() < 0.2
    # the held 78 deg corner: the vehicle comes to the vertex itself
    assert np.linalg.norm(track - np.array(w[2]), axis=1).min() < 0.5


def test_a_climbing_leg_keeps_to_the_climb_rate() -> None:
    w = [(0.0, 0.0, 20.0), (100.0, 0.0, 80.0)]  # 31 deg: at 12 m/s that would be 6.2 m/s up
    track = _fly(w)
    vz = np.diff(track[:, 2]) / DT
    assert vz.max() <= 5.0 + 1e-6
    assert np.linalg.norm(track[-1] - np.array(w[-1])) < 3.0


@pytest.mark.parametrize("speed", [6.0, 12.0])
def test_takeoff_column_is_vertical(speed: float) -> None:
    track = _fly([(0.0, 0.0, 30.0), (200.0, 0.0, 30.0)], speed=speed)
    col = track[track[:, 2] < 29.0]
    assert np.abs(col[:, :2]).max() < 0.3


def test_a_mission_changed_in_flight_is_tracked_from_where_the_vehicle_is() -> None:
    params = Params(default_specs(1, 12.0, "report"))
    ap = Autopilot(ORIGIN, params, 0.0, np.zeros(3))
    first = [it.MissionItem(0, 0, it.NAV_WAYPOINT), _item(1, it.NAV_TAKEOFF, u=30.0)]
    first += [_item(2, it.NAV_WAYPOINT, 0.0, 300.0, 30.0), _item(3, it.NAV_WAYPOINT, 0, 600, 30)]
    ap.set_mission(first, 0.0)
    ap.set_mode(Mode.GUIDED, 0.0)
    ap.arm(0.0)
    ap.set_mode(Mode.AUTO, 0.0)
    ap.update(0.0, np.array([0.0, 0.0, 30.0]), np.zeros(3))  # the takeoff completes
    here = np.array([5.0, 120.0, 30.0])
    ap.update(1.0, here, np.array([0.0, 10.0, 0.0]))
    new = first[:2] + [_item(2, it.NAV_WAYPOINT, 200.0, 300.0, 30.0), first[3]]
    ap.set_mission(new, 1.0)
    ap.set_current(3, 1.0)  # a later item than the one being flown: still not "sequencing"
    g = ap.update(1.1, here, np.array([0.0, 10.0, 0.0]))
    assert g.origin_m is not None
    np.testing.assert_allclose(g.origin_m, here)
