"""``gcs-planner plan``: the files it writes parse back and agree with the plan."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcs_planner.cli import main
from gcs_planner.export.qgc_plan import read_qgc_plan
from gcs_planner.export.wpl import parse_wpl
from gcs_planner.mavlink.items import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_LAND,
    CMD_NAV_TAKEOFF,
    CMD_NAV_WAYPOINT,
)
from gcs_planner.planning import flight

MISSION = """
name: cli-test
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
world:
  bounds: {min_m: [-60, -60, 0], max_m: [460, 460, 120]}
  city: {seed: 3, size_m: [400, 400], block_m: 70, street_m: 30, height_m: [15, 60], density: 0.5,
         keep_clear_m: [[0, 0, 30], [400, 400, 30], [400, 0, 30], [0, 400, 30]]}
  no_fly_zones:
    - {name: stadium, circle: {center_m: [200, 380], radius_m: 20}, floor_m: 0, ceiling_m: 300}
vehicles:
  - {name: a, sysid: 1, start_m: [0, 0, 0], goal_m: [400, 400, 40], speed_mps: {min: 4, max: 12},
     range_m: 3000, turn_radius_m: 10}
  - {name: b, sysid: 2, start_m: [400, 0, 0], goal_m: [0, 400, 40], speed_mps: {min: 4, max: 12},
     range_m: 3000, turn_radius_m: 10}
planner:
  pigeons: 12
  iterations: {geomagnetic: 15, landmark: 8}
  waypoints: 5
  safety_m: {building: 8, wind: 30, no_fly: 5}
  separation_m: 15
  altitude_m: {min: 10, max: 100}
  seed: 2
"""


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("plan")
    (d / "m.yaml").write_text(MISSION)
    rc = main(["plan", str(d / "m.yaml"), "--out", str(d / "out"), "--quiet", "--seed", "5"])
    assert rc == 0
    return d / "out"


def test_report_has_the_documented_keys(out) -> None:
    r = json.loads((out / "report.json").read_text())
    assert {"mission", "planner", "arrival_time_s", "min_separation_m", "vehicles"} <= set(r)
    assert {"algorithm", "seed", "evaluations", "wall_time_s", "settings"} <= set(r["planner"])
    assert r["planner"]["seed"] == 5 and r["planner"]["evaluations"] > 0
    for v in r["vehicles"]:
        assert {
            "name",
            "sysid",
            "feasible",
            "length_m",
            "cruise_speed_mps",
            "cost",
            "min_clearance_m",
            "waypoints_enu_m",
            "waypoints_lla",
        } <= set(v)
        assert v["feasible"]
        w = np.array(v["waypoints_enu_m"])
        assert np.linalg.norm(np.diff(w, axis=0), axis=1).sum() == pytest.approx(
            v["length_m"], abs=0.05
        )
        assert len(v["waypoints_lla"]) == len(w)
        lat, lon, _ = v["waypoints_lla"][0]
        assert abs(lat - 47.397742) < 0.01 and abs(lon - 8.545594) < 0.01
        # the one flight-time model (climb 5, descent 3 m/s; stops decided at the 12 m/s top)
        t = flight.arrival_time_s(w, v["cruise_speed_mps"], 5.0, 3.0, stop_speed_mps=12.0)
        assert t == pytest.approx(r["arrival_time_s"], abs=0.01)


def test_qgc_plan_and_wpl_parse_back(out) -> None:
    r = json.loads((out / "report.json").read_text())
    for v in r["vehicles"]:
        items, polygons, circles = read_qgc_plan(out / f"{v['name']}.plan")
        cmds = [it.command for it in items]
        assert CMD_NAV_TAKEOFF in cmds and CMD_DO_CHANGE_SPEED in cmds
        speed = next(it for it in items if it.command == CMD_DO_CHANGE_SPEED)
        assert speed.param2 == pytest.approx(v["cruise_speed_mps"], rel=1e-6)
        wps = [it for it in items if it.command == CMD_NAV_WAYPOINT]
        # every waypoint after the start up to the goal; the landing column is the NAV_LAND
        assert len(wps) == flight.arrival_index(np.array(v["waypoints_enu_m"]))
        land = next(it for it in items if it.command == CMD_NAV_LAND)
        assert land.lat_deg == pytest.approx(v["waypoints_lla"][-1][0], abs=1e-6)
        assert wps[-1].lat_deg == pytest.approx(v["waypoints_lla"][-1][0], abs=1e-6)
        assert len(circles) == 1 and not polygons
        text = (out / f"{v['name']}.waypoints").read_text()
        assert text.startswith("QGC WPL 110")
        wpl = parse_wpl(text)
        assert [it.command for it in wpl[1:]] == cmds


def test_plot_written(out) -> None:
    png = (out / "plan.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000


def test_infeasible_mission_is_one_line_exit_2(tmp_path, capsys) -> None:
    bad = MISSION.replace("range_m: 3000", "range_m: 100", 1)
    (tmp_path / "m.yaml").write_text(bad)
    rc = main(["plan", str(tmp_path / "m.yaml"), "--out", str(tmp_path / "o"), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "infeasible" in err and "range" in err and err.count("\n") == 1


def test_separation_switches_reach_the_planner(tmp_path) -> None:
    (tmp_path / "m.yaml").write_text(MISSION)
    args = ["plan", str(tmp_path / "m.yaml"), "--out", str(tmp_path / "o"), "--quiet", "--no-plot"]
    rc = main([*args, "--seed", "5", "--separation-rule", "4d", "--separation-pick", "shortest"])
    assert rc == 0
    st = json.loads((tmp_path / "o" / "report.json").read_text())["planner"]["settings"]
    assert st["separation_rule"] == "4d" and st["separation_pick"] == "shortest"
