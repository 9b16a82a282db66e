"""Mission files: valid files load into domain objects; bad files fail with file:line: field: message."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.errors import MissionFileError
from gcs_planner.mission.loader import embedded_missions, load_mission, load_mission_text

BASE = textwrap.dedent(
    """\
    name: unit
    origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
    world:
      bounds: {min_m: [-50, -50, 0], max_m: [550, 550, 150]}
      buildings:
        - {name: tower, footprint_m: [[200, 200], [260, 200], [260, 260], [200, 260]], height_m: 80}
      wind_zones:
        - {center_m: [400, 100], radius_m: 20}
      no_fly_zones:
        - name: school
          polygon_m: [[300, 400], [350, 400], [350, 450], [300, 450]]
          ceiling_m: 200
    vehicles:
      - name: a
        sysid: 1
        start_m: [0, 0, 0]
        goal_m: [500, 500, 40]
        speed_mps: {min: 4, max: 12}
        range_m: 3000
        turn_radius_m: 15
      - name: b
        sysid: 2
        start_m: [0, 100, 0]
        goal_m: [500, 400, 40]
        speed_mps: {min: 4, max: 12}
        range_m: 3000
        turn_radius_m: 15
    planner:
      pigeons: 20
      iterations: {geomagnetic: 10, landmark: 5}
    events:
      - at_s: 30
        add_no_fly_zone: {name: fire, circle: {center_m: [250, 300], radius_m: 40}}
    """
)


def _replace(old: str, new: str) -> str:
    assert old in BASE, old
    return BASE.replace(old, new, 1)


def test_valid_file_loads_into_domain_objects() -> None:
    m = load_mission_text(BASE, file="unit.yaml")
    assert m.name == "unit"
    assert [v.sysid for v in m.vehicles] == [1, 2]
    assert m.vehicles[0].speed_max_mps == 12
    np.testing.assert_allclose(m.vehicles[0].goal_m, [500, 500, 40])
    assert len(m.world.buildings) == 1 and m.world.buildings[0].height_m == 80
    assert m.world.no_fly_zones[0].name == "school"
    assert m.world.wind_zones[0].safety_m == m.planner.wind_safety_m  # default applied
    assert m.planner.pigeons == 20 and m.planner.iterations_geomagnetic == 10
    assert m.events[0].at_s == 30 and m.events[0].zone.is_circle


def test_lla_start_converts_to_enu() -> None:
    text = _replace("start_m: [0, 0, 0]", "start_lla: [47.0, 8.0, 0]")
    m = load_mission_text(text, file="unit.yaml")
    np.testing.assert_allclose(m.vehicles[0].start_m, [0, 0, 0], atol=1e-6)


# (change to BASE, expected "line: field: message" fragment)
BAD = [
    (
        "speed_mps: {min: 4, max: 12}\n    range_m: 3000\n    turn_radius_m: 15\n  - name: b",
        "speed_mps: {min: -1, max: 12}\n    range_m: 3000\n    turn_radius_m: 15\n  - name: b",
        ":18: vehicles[0].speed_mps.min: must be > 0",
    ),
    (
        "speed_mps: {min: 4, max: 12}\n    range_m: 3000\n    turn_radius_m: 15\n  - name: b",
        "speed_mps: {min: 14, max: 12}\n    range_m: 3000\n    turn_radius_m: 15\n  - name: b",
        ":18: vehicles[0].speed_mps: min (14.0) must be <= max (12.0)",
    ),
    ("  sysid: 2", "  sysid: 1", ":22: vehicles[1].sysid: duplicate system id 1"),
    (
        "turn_radius_m: 15\n  - name: b",
        "turn_radus_m: 15\n  - name: b",
        ":20: vehicles[0].turn_radus_m: unknown key (did you mean 'turn_radius_m'?)",
    ),
    (
        "goal_m: [500, 500, 40]",
        "goal_m: [900, 500, 40]",
        ":17: vehicles[0].goal_m: goal (900, 500) is outside the world bounds",
    ),
    (
        "goal_m: [500, 500, 40]",
        "goal_m: [230, 230, 40]",
        ":17: vehicles[0].goal_m: goal is inside building tower",
    ),
    (
        "goal_m: [500, 500, 40]",
        "goal_m: [320, 420, 40]",
        ":17: vehicles[0].goal_m: goal is inside no-fly zone 'school'",
    ),
    (
        "goal_m: [500, 500, 40]",
        "goal_m: [500, 500, 400]",
        ":17: vehicles[0].goal_m: goal altitude 400.0 m is outside the altitude band",
    ),
    (
        "range_m: 3000\n    turn_radius_m: 15\n  - name: b",
        "range_m: 300\n    turn_radius_m: 15\n  - name: b",
        ":19: vehicles[0].range_m: 300 m is shorter than the straight-line distance",
    ),
    ("  pigeons: 20", "  pigeons: many", ":29: planner.pigeons: must be a whole number"),
    (
        "  pigeons: 20",
        "  algorithm: genetic",
        ":29: planner.algorithm: must be one of 'ecm-pio' or 'pio'",
    ),
    (
        "      ceiling_m: 200",
        "      ceiling_m: -5",
        ":10: world.no_fly_zones[0]: ceiling_m must be above floor_m",
    ),
    (
        "polygon_m: [[300, 400], [350, 400], [350, 450], [300, 450]]",
        "polygon_m: [[300, 400], [350, 400]]",
        ":11: world.no_fly_zones[0].polygon_m: needs at least 3 items",
    ),
    ("  - name: a\n", "  - name: a\n    name: c\n", ":15: vehicles[0].name: duplicate key"),
    (
        "origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}",
        "origin: {lat_deg: 97.0, lon_deg: 8.0, alt_m: 400}",
        ":2: origin.lat_deg: must be <= 90",
    ),
    ("    sysid: 1\n", "", ":14: vehicles[0].sysid: required"),
    ("at_s: 30", "at_s: [30", ": not valid YAML"),
]


@pytest.mark.parametrize(
    ("old", "new", "expected"), BAD, ids=[b[2].split(": ")[-1][:40] for b in BAD]
)
def test_bad_file_gives_one_clear_line(old: str, new: str, expected: str) -> None:
    with pytest.raises(MissionFileError) as info:
        load_mission_text(_replace(old, new), file="m.yaml")
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith("m.yaml")
    assert expected in text, text


def test_missing_file_names_the_embedded_missions(tmp_path: Path) -> None:
    with pytest.raises(MissionFileError, match="no such file"):
        load_mission(tmp_path / "nope.yaml")


def test_embedded_missions_are_listed() -> None:
    assert {"small", "paper"} <= set(embedded_missions())


def test_cli_check_reports_error_without_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from gcs_planner.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text(_replace("  sysid: 2", "  sysid: 1"))
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml:22: vehicles[1].sysid: duplicate system id 1" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("command", ["check", "plan"])
def test_non_utf8_file_is_one_line_naming_the_file(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from gcs_planner.cli import main

    bad = tmp_path / "latin1.yaml"
    bad.write_bytes(BASE.replace("name: unit", "name: unit  # caf\xe9").encode("latin-1"))
    args = [command, str(bad)] + (
        ["--out", str(tmp_path / "out"), "--quiet"] if command == "plan" else []
    )
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"gcs-planner: {bad}:1: not UTF-8 text (byte 0xe9 at offset 17)"
    assert not (tmp_path / "out").exists()


def test_non_utf8_geojson_names_the_geojson(tmp_path: Path) -> None:
    (tmp_path / "city.geojson").write_bytes(b'{"type": "FeatureCollection", "features": []}\n\xff')
    text = BASE.replace("  buildings:\n", "  geojson: city.geojson\n  buildings:\n")
    (tmp_path / "m.yaml").write_text(text, encoding="utf-8")
    with pytest.raises(MissionFileError, match=r"city\.geojson:2: not UTF-8 text \(byte 0xff"):
        load_mission(tmp_path / "m.yaml")


def test_check_v_prints_every_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from gcs_planner.cli import main

    bad = tmp_path / "m.yaml"
    text = _replace("  buildings:", "  bildings:").replace("sysid: 2", "sysid: zero")
    bad.write_text(text.replace("radius_m: 20", "radius_m: -3"), encoding="utf-8")
    assert main(["check", str(bad)]) == 2
    (one,) = capsys.readouterr().err.splitlines()
    assert one.endswith("unknown key (did you mean 'buildings'?) (and 2 more)"), one
    for argv in (["check", "-v", str(bad)], ["-v", "check", str(bad)]):
        assert main(argv) == 2
        lines = capsys.readouterr().err.splitlines()
        assert [line.rsplit(": ", 1)[-1] for line in lines] == [
            "unknown key (did you mean 'buildings'?)",
            "must be > 0",
            "must be a whole number",
            "3 errors",
        ], lines
        assert lines[1].startswith(f"gcs-planner: {bad}:") and "wind_zones[0].radius_m" in lines[1]
