"""The daemon's journal: atomic snapshots, event log, plan/zone round trips, token file mode."""

from __future__ import annotations

import math
import os
import stat

import numpy as np
import pytest

from gcs_planner.daemon.api import zone_from_request
from gcs_planner.daemon.journal import (
    Journal,
    ensure_token,
    plan_from_json,
    plan_to_json,
    zone_from_json,
    zone_to_json,
)
from gcs_planner.errors import ApiError
from gcs_planner.planning.result import Plan, VehiclePlan
from gcs_planner.world.geodesy import Origin
from gcs_planner.world.model import NoFlyZone

ORIGIN = Origin(47.397742, 8.545594, 488.0)


def _plan() -> Plan:
    wp = np.array([[0.0, 0, 0], [0, 0, 30], [500, 500, 40], [950, 1000, 50]])
    vp = VehiclePlan("uav1", 1, wp, 1400.0, 9.5, True, 3.2, 12.0, wp, wp, np.array([3.0, 2.0]), 100)
    return Plan((vp,), 150.0, math.inf, 40.0, "ecm-pio", 1, 100, {"k3": 10.0})


def test_plan_and_zones_round_trip_and_survive_restart(tmp_path) -> None:
    j = Journal(tmp_path / "state")
    zones = [
        NoFlyZone("fire", center_m=np.array([620.0, 640]), radius_m=60.0, ceiling_m=400.0),
        NoFlyZone("box", polygon_m=np.array([[0.0, 0], [10, 0], [10, 10]])),
    ]
    j.save({"plan": plan_to_json(_plan()), "zones": [zone_to_json(z) for z in zones]})
    j.append_event({"kind": "a"})
    j.append_event({"kind": "b"})
    with open(j.dir / "events.jsonl", "a") as fh:
        fh.write('{"kind": "torn')  # a crash mid-line
    again = Journal(tmp_path / "state")
    st = again.load()
    assert st is not None
    p = plan_from_json(st["plan"])
    assert p.vehicles[0].waypoints_m.shape == (4, 3) and p.vehicles[0].cruise_speed_mps == 9.5
    assert p.min_separation_m == math.inf and p.arrival_time_s == 150.0
    z = [zone_from_json(d) for d in st["zones"]]
    assert z[0].is_circle and z[0].radius_m == 60.0 and z[1].ceiling_m == math.inf
    assert [e["kind"] for e in again.events()] == ["a", "b"]
    assert not [f for f in os.listdir(j.dir) if f.endswith(".tmp")]


def test_corrupt_snapshot_is_kept_aside(tmp_path) -> None:
    j = Journal(tmp_path)
    j.state_path.write_text("{not json")
    assert j.load() is None
    assert (tmp_path / "state.corrupt").exists()


def test_token_file_is_private_and_stable(tmp_path) -> None:
    path = tmp_path / "api-token"
    tok = ensure_token(path)
    assert len(tok) >= 32
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert ensure_token(path) == tok
    assert ensure_token(path, "given") == "given"


def test_zone_requests_are_validated() -> None:
    z = zone_from_request(
        {
            "name": "f",
            "circle": {
                "lat_deg": ORIGIN.lat_deg + 0.001,
                "lon_deg": ORIGIN.lon_deg,
                "radius_m": 50,
            },
            "floor_m": 0,
            "ceiling_m": 100,
        },
        ORIGIN,
        "zone-1",
    )
    assert z.is_circle and z.center_m[1] == pytest.approx(111.2, abs=0.5)
    cw = zone_from_request(
        {"polygon_enu_m": [[0, 0], [0, 10], [10, 10], [10, 0]]}, ORIGIN, "zone-2"
    )
    assert cw.name == "zone-2" and cw.ceiling_m == math.inf
    # stored counter-clockwise whatever the input order
    x, y = cw.polygon_m[:, 0], cw.polygon_m[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
    bad = [
        {"polygon_enu_m": [[0, 0], [1, 1]]},
        {"polygon_enu_m": [[0, 0], [10, 10], [10, 0], [0, 10]]},  # bow tie
        {"circle_enu_m": {"center_m": [0, 0], "radius_m": -1}},
        {"circle_enu_m": {"center_m": [0, 0], "radius_m": 5}, "floor_m": 50, "ceiling_m": 10},
        {
            "circle_enu_m": {"center_m": [0, 0], "radius_m": 5},
            "polygon_enu_m": [[0, 0], [1, 0], [0, 1]],
        },
        {"circle": {"lat_deg": 1.0}},
    ]
    for body in bad:
        with pytest.raises(ApiError):
            zone_from_request(body, ORIGIN, "z")
