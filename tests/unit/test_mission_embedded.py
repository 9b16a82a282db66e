"""The missions shipped in the package load from any directory, and the world exports to GeoJSON."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.cli import main
from gcs_planner.mission.loader import embedded_missions, load_mission
from gcs_planner.world.importers import buildings_from_geojson


@pytest.mark.parametrize("name", ["small", "paper", "downtown"])
def test_embedded_mission_loads(name: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)  # resolution must not depend on the working directory
    assert name in embedded_missions()
    m = load_mission(name)
    assert m.vehicles and m.world.buildings
    tall = [
        b
        for b in m.world.buildings
        if b.height_m + m.planner.building_safety_m > m.planner.altitude_max_m
    ]
    assert tall, "an urban mission needs buildings that cannot be overflown"


def test_paper_mission_matches_the_paper_tables() -> None:
    m = load_mission("paper")
    starts = [tuple(v.start_m) for v in m.vehicles]
    goals = [tuple(v.goal_m) for v in m.vehicles]
    assert starts == [(0, 0, 0), (0, 1000, 0), (1000, 0, 0)]  # Table 2
    assert goals == [(4900, 5000, 50), (5000, 5000, 50), (5000, 4900, 50)]
    s = m.planner
    assert (s.pigeons, s.iterations_geomagnetic, s.iterations_landmark, s.velocity_limit) == (
        50,
        100,
        50,
        1.2,
    )
    span = m.world.bounds_max_m - m.world.bounds_min_m
    assert span[0] >= 5000 and span[1] >= 5000 and len(m.world.buildings) > 1000


def test_world_command_exports_geojson_that_reimports(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "w.geojson"
    assert main(["world", "downtown", "--geojson", str(out)]) == 0
    data = json.loads(out.read_text())
    m = load_mission("downtown")
    again = buildings_from_geojson(data, m.origin)
    assert len(again) == len(m.world.buildings)
    heights = sorted(b.height_m for b in again)
    np.testing.assert_allclose(heights, sorted(b.height_m for b in m.world.buildings))
    kinds = {f["properties"].get("kind") for f in data["features"]}
    assert "no_fly_zone" in kinds or "no-fly" in str(kinds)


def test_check_command_prints_summary(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "small"]) == 0
    out = capsys.readouterr().out
    assert "uav1" in out and "buildings 149" in out and out.strip().endswith("ok")


def test_signing_key_files_are_named_relative_to_the_mission(tmp_path) -> None:  # noqa: ANN001
    import re

    from gcs_planner.mission import load
    from gcs_planner.mission.loader import resolve_mission_path

    text = resolve_mission_path("small").read_text()
    text = re.sub(r"(?m)^vehicles:", "signing_key_file: keys/team.key\nvehicles:", text, count=1)
    text = text.replace("sysid: 1,", "sysid: 1, signing_key_file: keys/uav1.key,", 1)
    (tmp_path / "m.yaml").write_text(text)
    m = load(str(tmp_path / "m.yaml"))
    assert m.signing_key_file == str(tmp_path / "keys" / "team.key")
    keyed = {v.sysid: v.signing_key_file for v in m.vehicles}
    assert keyed[1] == str(tmp_path / "keys" / "uav1.key") and keyed[2] is None
