"""The daemon's journal: atomic snapshots, event log, plan/zone round trips, token file mode."""

from __future__ import annotations

import json
import math
import os
import stat

import numpy as np
import pytest

from gcs_planner.daemon.api import HttpError, check_zone_reach, json_depth_ok, parse_zone
from gcs_planner.daemon.journal import (
    Journal,
    StateDirError,
    ensure_token,
    plan_from_json,
    plan_to_json,
    zone_from_json,
    zone_to_json,
)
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


def _parse(body: object, name: str = "z"):
    return parse_zone(json.dumps(body).encode(), ORIGIN, name)


def test_zone_requests_are_validated() -> None:
    z = _parse(
        {
            "name": "f",
            "circle": {"center_lla": [ORIGIN.lat_deg + 0.001, ORIGIN.lon_deg], "radius_m": 50},
            "floor_m": 0,
            "ceiling_m": 100,
        },
        "zone-1",
    )
    assert z.is_circle and z.center_m[1] == pytest.approx(111.2, abs=0.5)
    cw = _parse({"polygon_m": [[0, 0], [0, 10], [10, 10], [10, 0]]}, "zone-2")
    assert cw.name == "zone-2" and cw.ceiling_m == math.inf
    # stored counter-clockwise whatever the input order
    x, y = cw.polygon_m[:, 0], cw.polygon_m[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
    circle = {"center_m": [0, 0], "radius_m": 5}
    bad = {
        "two vertices": {"polygon_m": [[0, 0], [1, 1]]},
        "bow tie": {"polygon_m": [[0, 0], [10, 10], [10, 0], [0, 10]]},
        "repeated vertex": {"polygon_m": [[0, 0], [10, 0], [10, 0], [0, 10]]},
        "negative radius": {"circle": {"center_m": [0, 0], "radius_m": -1}},
        "huge radius": {"circle": {"center_m": [0, 0], "radius_m": 1.1e78}},
        "floor above ceiling": {"circle": circle, "floor_m": 50, "ceiling_m": 10},
        "deep floor": {"circle": circle, "floor_m": -1e9},
        "two shapes": {"circle": circle, "polygon_m": [[0, 0], [1, 0], [0, 1]]},
        "no centre": {"circle": {"radius_m": 1.0}},
        "latitude 91": {"circle": {"center_lla": [91, 8], "radius_m": 5}},
        "longitude 200": {"polygon_lla": [[47, 200], [47.1, 8], [47, 8.1]]},
        "number as string": {"circle": {"center_m": ["1", 2], "radius_m": 5}},
        "bool as radius": {"circle": {"center_m": [1, 2], "radius_m": True}},
        "unknown key": {"circle": circle, "colour": "red"},
        "slash in name": {"circle": circle, "name": "a/b"},
        "not an object": [1, 2, 3],
    }
    for why, body in bad.items():
        with pytest.raises(HttpError) as err:
            _parse(body)
        assert err.value.status == 400 and "\n" not in str(err.value), why
    for text in (b"{NaN}", b'{"circle": {"center_m": [NaN, 0], "radius_m": 5}}', b"", b"[" * 5000):
        with pytest.raises(HttpError):
            parse_zone(text, ORIGIN, "z")


def test_json_depth_counts_brackets_outside_strings() -> None:
    assert json_depth_ok(b'{"a": "[[[[[[[[[[[[[[[[[[[["}', limit=2)
    assert not json_depth_ok(b'{"a": [[[1]]]}', limit=3)
    assert json_depth_ok(b'{"a": [[1]], "b": [[2]]}', limit=3)


def test_zone_reach_is_bounded_by_the_mission_bounds() -> None:
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([1000.0, 1000.0, 200.0])
    check_zone_reach(_parse({"circle": {"center_m": [500, 500], "radius_m": 400}}), lo, hi)
    for c, r in (([500, 500], 5000.0), ([1e6, 0], 10.0), ([-2500, 500], 100.0)):
        with pytest.raises(HttpError, match="beyond"):
            check_zone_reach(_parse({"circle": {"center_m": c, "radius_m": r}}), lo, hi)


def test_a_journal_cannot_bring_back_an_invalid_zone() -> None:
    good = zone_to_json(_parse({"polygon_m": [[0, 0], [10, 0], [0, 10]]}))
    assert zone_from_json(good).polygon_m.shape == (3, 2)
    for bad in (
        {**good, "polygon_m": [[0, 0], [10, 0], [10, 0], [0, 10]]},
        {"name": "c", "center_m": [float("nan"), 0], "radius_m": 5},  # the old vocabulary
        {"name": "c", "circle": {"center_m": [0, 0], "radius_m": float("inf")}},
    ):
        with pytest.raises(ValueError):
            zone_from_json(bad)


def test_second_lock_on_a_state_dir_is_a_clean_error(tmp_path) -> None:
    a, b = Journal(tmp_path), Journal(tmp_path)
    a.lock()
    try:
        with pytest.raises(
            StateDirError, match=f"in use by another daemon \\(pid {os.getpid()}\\)"
        ):
            b.lock()
    finally:
        a.unlock()
    b.lock()
    b.unlock()


def test_unwritable_state_dir_is_a_clean_error(tmp_path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(StateDirError, match="cannot use the state directory"):
        Journal(tmp_path / "file" / "state")
